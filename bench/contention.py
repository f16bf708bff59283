"""Benchmarks on a busy machine: a spinning process pinned to one core, and the rows side by side.

``python -m bench --contended [NAME ...] [--quick] [--threads N]`` runs each selected benchmark
twice in this process, first as is ("idle": whatever else the machine runs), then with
:class:`Spinner` (a pure-Python busy loop in a subprocess pinned to core 0 with
``os.sched_setaffinity``), and prints one table: every recorded row's idle and contended time
and their ratio, with the load average at the start and the end. Target: every row within
2x of idle. The benchmarks' own tables are captured (not printed) in this mode.

Rows: a benchmark calls :func:`record` for each timing it prints; ``record`` does nothing
unless a :func:`collect` block is open, so ``run(repeats, quick) -> bool`` works as before.

Example:
    >>> with collect() as rows:
    ...     record("daily update", 0.005)
    >>> rows
    [('daily update', 0.005)]
    >>> record("outside a collect block: dropped", 1.0)
    >>> ratio_table({"b": [("x", 0.010)]}, {"b": [("x", 0.025)]}).splitlines()[2]
    'b         | x   | 10.0 ms | 25.0 ms   | 2.50x | FAIL (> 2x)'
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

TARGET_RATIO = 2.0
SPIN = "import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True:\n    pass\n"

_rows: list[tuple[str, float]] | None = None


def record(row: str, seconds: float) -> None:
    """Note one row's time (seconds) for :func:`collect`; a no-op outside a collect block."""
    if _rows is not None:
        _rows.append((str(row), float(seconds)))


@contextlib.contextmanager
def collect() -> Iterator[list[tuple[str, float]]]:
    """The ``(row, seconds)`` pairs :func:`record` notes inside the block, in order."""
    global _rows
    saved, _rows = _rows, []
    try:
        yield _rows
    finally:
        _rows = saved


class Spinner:
    """A busy subprocess pinned to ``core`` while the block runs (killed by its own pid after).

    ``Spinner.available()`` is false where ``os.sched_setaffinity`` is missing (macOS,
    Windows) or the core does not exist; then the contended run is refused, not faked.
    """

    def __init__(self, core: int = 0) -> None:
        self.core = int(core)
        self.process: subprocess.Popen | None = None

    @staticmethod
    def available(core: int = 0) -> bool:
        return hasattr(os, "sched_setaffinity") and core in os.sched_getaffinity(0)

    def __enter__(self) -> "Spinner":
        self.process = subprocess.Popen([sys.executable, "-c", SPIN, str(self.core)])
        time.sleep(0.3)  # let it start spinning before the first timing
        if self.process.poll() is not None:
            raise RuntimeError(f"bench.contention: the spinner exited at once (status {self.process.returncode})")
        return self

    def __exit__(self, *exc: object) -> None:
        assert self.process is not None
        self.process.kill()
        self.process.wait()


def run_rows(run: Callable[..., bool], repeats: int | None, quick: bool, show: bool = False) -> tuple[list[tuple[str, float]], bool]:
    """``run(repeats=..., quick=...)`` with its rows collected (and its output captured unless ``show``)."""
    out = io.StringIO()
    with contextlib.ExitStack() as stack:
        rows = stack.enter_context(collect())
        if not show:
            stack.enter_context(contextlib.redirect_stdout(out))
            stack.enter_context(contextlib.redirect_stderr(out))
        passed = bool(run(repeats=repeats, quick=quick))
    return list(rows), passed


def fastest(runs: list[list[tuple[str, float]]]) -> list[tuple[str, float]]:
    """Per row (in the first run's order), the smallest time over ``runs``: a load burst in one round does not count.

    >>> fastest([[("a", 2.0), ("b", 1.0)], [("a", 1.5), ("b", 3.0)]])
    [('a', 1.5), ('b', 1.0)]
    """
    best: dict[str, float] = {}
    for rows in runs:
        for row, t in rows:
            best[row] = min(t, best.get(row, t))
    return [(row, best[row]) for row, _ in runs[0]] if runs else []


def fmt_s(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} us"
    return f"{seconds * 1e3:.1f} ms" if seconds < 1.0 else f"{seconds:.2f} s"


def ratio_table(idle: dict[str, list[tuple[str, float]]], busy: dict[str, list[tuple[str, float]]]) -> str:
    """One line per row: benchmark, row, idle, contended, contended / idle, within 2x."""
    head = ("benchmark", "row", "idle", "contended", "ratio", "within 2x")
    lines = []
    for name, rows in idle.items():
        other = dict(busy.get(name, []))
        for row, t_idle in rows:
            t_busy = other.get(row)
            if t_busy is None:
                lines.append((name, row, fmt_s(t_idle), "-", "-", "-"))
                continue
            r = t_busy / t_idle if t_idle > 0 else float("inf")
            lines.append((name, row, fmt_s(t_idle), fmt_s(t_busy), f"{r:.2f}x", "PASS" if r <= TARGET_RATIO else f"FAIL (> {TARGET_RATIO:g}x)"))
    widths = [max(len(str(c)) for c in col) for col in zip(head, *lines)]
    out = [" | ".join(str(c).ljust(w) for c, w in zip(head, widths)).rstrip(), "-+-".join("-" * w for w in widths)]
    out += [" | ".join(str(c).ljust(w) for c, w in zip(line, widths)).rstrip() for line in lines]
    return "\n".join(out)


def all_within(idle: dict[str, list[tuple[str, float]]], busy: dict[str, list[tuple[str, float]]]) -> bool:
    """True when every row has a contended figure within 2x of its idle one."""
    for name, rows in idle.items():
        other = dict(busy.get(name, []))
        if any(row not in other or other[row] > TARGET_RATIO * t for row, t in rows):
            return False
    return True


def contended(runs: dict[str, Callable[..., bool]], repeats: int | None, quick: bool, load: Callable[[], str], core: int = 0,
              show: bool = False, reset: Callable[[], None] | None = None, rounds: int = 1) -> bool:
    """Each benchmark idle, then with a spinner on ``core``; prints the side-by-side table.

    Returns True when every row is within 2x of idle. Each benchmark's idle and contended
    runs follow each other, so a change in the machine's other load hits one pair, not a side.
    ``reset()`` runs before each run (e.g. restores torch's thread count a benchmark changed).
    ``rounds > 1`` repeats the (idle, contended) pair and keeps each row's fastest time per side.
    """
    reset = reset or (lambda: None)
    if not Spinner.available(core):
        raise RuntimeError(f"bench.contention: cannot pin a busy process to core {core} here (needs os.sched_setaffinity)")
    idle: dict[str, list[tuple[str, float]]] = {}
    busy: dict[str, list[tuple[str, float]]] = {}
    import torch

    print(f"contended run: each benchmark idle, then with a pure-Python spin loop pinned to core {core}; torch threads {torch.get_num_threads()}; {load()}")
    for name, run in runs.items():
        pairs: tuple[list, list] = ([], [])
        spent = [0.0, 0.0]
        for _ in range(rounds):
            for side, spin in ((0, False), (1, True)):
                reset()
                with Spinner(core) if spin else contextlib.nullcontext():
                    start = time.perf_counter()
                    pairs[side].append(run_rows(run, repeats, quick, show)[0])
                    spent[side] += time.perf_counter() - start
        idle[name], busy[name] = fastest(pairs[0]), fastest(pairs[1])
        print(f"  {name}: {len(idle[name])} rows, idle {spent[0]:.1f} s, contended {spent[1]:.1f} s ({rounds} round(s)); {load()}")
        if not idle[name]:
            print(f"  {name}: records no rows (add bench.contention.record calls to it)")
    print()
    print(ratio_table(idle, busy))
    ok = all_within(idle, busy)
    print(f"\nevery row within {TARGET_RATIO:g}x of idle: {'PASS' if ok else 'FAIL'}; {load()}")
    return ok
