"""Interrupted work: a sweep killed with SIGKILL and resumed, result files corrupted and the run repeated.

:func:`kill_and_resume` kills the tiny sweep (:data:`SWEEP`, :data:`SWEEP_UNITS` units of work,
in a forkserver child) at seeded random points (during data generation, feature extraction,
training, part writing and consolidation alike), resumes it and compares ``results.csv`` with an
uninterrupted reference: no row lost, none duplicated, the file byte-identical.
:func:`corrupt_and_rerun` damages a finished run in each way of :func:`corruptions` (parts
truncated, garbled, of another unit; ``results.csv`` truncated or with garbage) and reruns it:
each must be detected with a warning naming the file and repaired. :func:`checkpoints_load`
loads every checkpoint with ``torch.load(weights_only=True)``.
``tests/reliability/test_interrupted.py`` runs them; ``python -m deltacl.reliability`` counts.

Example:
    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "a.csv").write_text("h\\n1\\n2\\n"), (folder / "b.csv").write_text("h\\n2\\n2\\n")
    >>> compare_rows(folder / "a.csv", folder / "b.csv")
    {'compared': 2, 'lost': 1, 'extra': 1, 'duplicated': 1, 'identical': 0}
"""

from __future__ import annotations

import csv
import io
import os
import random
import shutil
import signal
import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Any, Callable

from deltacl.errors import DeltaclError
from deltacl.testing.numerics import one_thread


#: the tiny sweep of tests/scenarios/test_resume.py: 3 days x 4 repetitions of 0.5 s at 1 kHz,
#: every day order (6 orders in 3 groups) x 3 settings = 9 units of work
SWEEP = {"fs": 1000.0, "repetition_s": 0.5, "n_repetitions": 4, "n_days": 3}
SWEEP_UNITS = 9


def sweep(run_dir: str, cache: str, child: bool = False) -> None:
    """Run the tiny sweep into ``run_dir``.

    Args:
        child: this is a process that may be killed: one torch thread (the 2-core machines
            are shared), warnings silenced, and a thread lock for tqdm (its default, a
            multiprocessing lock, would leak a semaphore at every SIGKILL).
    """
    from deltacl.data.synthetic import SyntheticDelta
    from deltacl.learners import RFRLSC
    from deltacl.scenarios.days import DaysScenario
    from deltacl.scenarios.runner import StudyConfig, run_study
    from deltacl.signal.chain import SignalChain

    if child:
        import threading

        from tqdm import tqdm

        tqdm.set_lock(threading.RLock())
        warnings.simplefilter("ignore")
    with one_thread():
        dataset = SyntheticDelta(cache, **SWEEP)
        run_study(dataset, SignalChain(band_high=450.0), lambda: RFRLSC(n_features=300), DaysScenario(orders="all"), run_dir, StudyConfig(learner_cls=RFRLSC, progress=False))


def _context():
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")  # children fork from a clean server: fast, no inherited threads
    # not the harness itself: a child re-imports the parent's __main__ (deltacl.reliability
    # under `python -m deltacl.reliability`), which must not be imported already
    ctx.set_forkserver_preload(["deltacl.scenarios.runner", "deltacl.data.synthetic", "deltacl.learners", "deltacl.signal.chain"])
    return ctx


def start_sweep(run_dir: Path, cache: Path):
    proc = _context().Process(target=sweep, args=(str(run_dir), str(cache), True), daemon=True)
    proc.start()
    return proc


def run_sweep(run_dir: Path, cache: Path, timeout: float = 600) -> float:
    """Run the sweep to completion in a child process; returns its wall time."""
    start = time.perf_counter()
    proc = start_sweep(run_dir, cache)
    proc.join(timeout)
    if proc.exitcode != 0:
        raise RuntimeError(f"the sweep in {run_dir} failed (exit code {proc.exitcode})")
    return time.perf_counter() - start


def csv_rows(path: Path) -> list[tuple[str, ...]]:
    with open(path, newline="", encoding="utf-8") as f:
        return [tuple(row) for row in csv.reader(f)]


def compare_rows(reference: Path, result: Path) -> dict[str, int]:
    """Rows of two results files: compared, lost (in the reference only), duplicated, and
    whether the files are byte-identical."""
    ref, got = csv_rows(reference), csv_rows(result)
    ref_count, got_count = Counter(ref[1:]), Counter(got[1:])
    lost = sum((ref_count - got_count).values())
    extra = sum((got_count - ref_count).values())
    duplicated = sum(c - 1 for c in got_count.values() if c > 1)
    return {"compared": len(ref) - 1, "lost": lost, "extra": extra, "duplicated": duplicated, "identical": int(reference.read_bytes() == result.read_bytes())}


def visible_parts_valid(run_dir: Path) -> bool:
    """Every visible part file passes :func:`~deltacl.scenarios.store.check_rows`."""
    from deltacl.scenarios.store import check_rows

    for part in (run_dir / "parts").glob("*.csv"):
        try:
            check_rows(part, part.name)
        except DeltaclError:
            return False
    return True


def kill_and_resume(workdir: Path, kills: int = 6, seed: int = 0, reference: Path | None = None) -> dict[str, Any]:
    """Kill the sweep with SIGKILL ``kills`` times at seeded random points, resume it, compare.

    A kill point is "after ``r`` more parts appeared (``r`` in 0..3, at most 8 in all), plus a random delay of
    up to one unit's time", so kills land during data generation, feature extraction, training,
    part writing and consolidation alike. The killed sweep uses its own data cache, so the
    first kills may also hit the synthetic data generation.
    """
    import json

    rng = random.Random(seed)
    workdir = Path(workdir)
    if reference is None:
        reference = workdir / "reference"
        run_sweep(reference, workdir / "cache-reference")
    unit = float(json.loads((reference / "summary.json").read_text())["elapsed_s"]) / SWEEP_UNITS
    run_dir, cache = workdir / "killed", workdir / "cache-killed"
    done, attempts, resumed, finished_early, half_written, points = 0, 0, 0, 0, 0, []
    while done < kills and attempts < 10 * kills:
        attempts += 1
        before = len(list((run_dir / "parts").glob("*.csv"))) if (run_dir / "parts").is_dir() else 0
        resumed += run_dir.is_dir()
        target, delay = min(before + rng.choice([0, 1, 2, 3]), SWEEP_UNITS - 1), rng.uniform(0.0, unit)
        proc = start_sweep(run_dir, cache)
        deadline = time.monotonic() + 300
        while proc.is_alive() and time.monotonic() < deadline and len(list((run_dir / "parts").glob("*.csv"))) < target:
            time.sleep(0.005)
        time.sleep(delay)
        if proc.is_alive():
            os.kill(proc.pid, signal.SIGKILL)
            proc.join()
            done += 1
            points.append((target - before, round(delay, 3)))
            if not visible_parts_valid(run_dir):
                half_written += 1
        else:
            proc.join()
            if (run_dir / "summary.json").exists():  # finished before the kill: start a new sweep
                finished_early += 1
                shutil.rmtree(run_dir)
    parts_before_resume = len(list((run_dir / "parts").glob("*.csv")))
    resumed += run_dir.is_dir()
    run_sweep(run_dir, cache)
    rows = compare_rows(reference / "results.csv", run_dir / "results.csv")
    return {
        "kills": done,
        "attempts": attempts,
        "points": points,
        "parts_before_final_resume": parts_before_resume,
        "half_written_parts_seen": half_written,
        "resumes": resumed,
        "finished_before_the_kill": finished_early,
        **rows,
        "reference": reference,
        "run_dir": run_dir,
    }


def corruptions() -> dict[str, Callable[[Path], None]]:
    """Ways to damage a finished run's result files, by name (each applied to one run folder)."""

    def part(run_dir: Path) -> Path:
        return sorted((run_dir / "parts").glob("*.csv"))[3]

    def truncate_mid_row(run_dir: Path) -> None:
        p = part(run_dir)
        text = p.read_text()
        p.write_text(text[: len(text) // 2 + 7])

    def garbage(run_dir: Path) -> None:
        p = part(run_dir)
        data = bytearray(p.read_bytes())
        data[len(data) // 3 : len(data) // 3 + 40] = bytes(range(200, 240))
        p.write_bytes(bytes(data))

    def wrong_header(run_dir: Path) -> None:
        p = part(run_dir)
        p.write_text(p.read_text().replace("accuracy", "acc", 1))

    def accuracy_out_of_range(run_dir: Path) -> None:
        p = part(run_dir)
        lines = p.read_text().splitlines(keepends=True)
        cells = next(csv.reader([lines[1]]))
        cells[10] = "1.5"
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        p.write_text("".join([lines[0], buf.getvalue(), *lines[2:]]))

    def not_a_number(run_dir: Path) -> None:
        p = part(run_dir)
        lines = p.read_text().splitlines(keepends=True)
        p.write_text("".join([lines[0], lines[1].replace(",calibration,", ",calibration,", 1).replace(",0,", ",zero,", 1), *lines[2:]]))

    def another_units_rows(run_dir: Path) -> None:
        parts = sorted((run_dir / "parts").glob("*.csv"))
        parts[3].write_bytes(parts[4].read_bytes())

    def empty_part(run_dir: Path) -> None:
        part(run_dir).write_text("")

    def results_truncated(run_dir: Path) -> None:
        p = run_dir / "results.csv"
        text = p.read_text()
        p.write_text(text[: len(text) // 2 + 5])

    def results_garbage_appended(run_dir: Path) -> None:
        with open(run_dir / "results.csv", "ab") as f:
            f.write(b"\x00\xff garbage, not a row\n")

    def results_wrong_header(run_dir: Path) -> None:
        p = run_dir / "results.csv"
        p.write_text(p.read_text().replace("subject", "Subject", 1))

    return {
        "part truncated mid-row": truncate_mid_row,
        "part with garbage bytes": garbage,
        "part with a wrong header": wrong_header,
        "part with accuracy 1.5": accuracy_out_of_range,
        "part with a non-number": not_a_number,
        "part holding another unit's rows": another_units_rows,
        "part emptied": empty_part,
        "results.csv truncated mid-row": results_truncated,
        "results.csv with garbage appended": results_garbage_appended,
        "results.csv with a wrong header": results_wrong_header,
    }


def corrupt_and_rerun(workdir: Path, reference: Path, cache: Path, only: list[str] | None = None) -> list[dict[str, Any]]:
    """For each of :func:`corruptions` (or those named in ``only``): copy the finished reference
    run, damage it, run the sweep again in it, and report what happened (warnings, quarantined
    parts, rows against the reference)."""
    out = []
    for i, (name, damage) in enumerate(corruptions().items()):
        if only is not None and name not in only:
            continue
        run_dir = Path(workdir) / f"corrupt{i}"
        shutil.copytree(reference, run_dir)
        (run_dir / "summary.json").unlink()  # as if the run had stopped before the end
        damage(run_dir)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.filterwarnings("ignore", message=".*constant over the normalization.*")
            try:
                sweep(str(run_dir), str(cache))
                refused = None
            except DeltaclError as exc:
                refused = str(exc)
        messages = [str(w.message) for w in caught if "corrupt" in str(w.message) or "rewritten" in str(w.message)]
        quarantined = sorted(p.name for p in (run_dir / "parts" / "corrupt").glob("*")) if (run_dir / "parts" / "corrupt").is_dir() else []
        rows = compare_rows(reference / "results.csv", run_dir / "results.csv") if refused is None else {}
        out.append({"corruption": name, "refused": refused, "warnings": messages, "quarantined": quarantined, **rows, "run_dir": run_dir})
    return out


def checkpoints_load(run_dir: Path) -> tuple[int, list[str]]:
    """Load every file under ``checkpoints/`` (and ``kpca/``) with ``torch.load(weights_only=True)``;
    returns ``(files loaded, failures)``."""
    import torch

    loaded, failures = 0, []
    for path in sorted([*(run_dir / "checkpoints").glob("*"), *(run_dir / "kpca").glob("*")]):
        try:
            torch.load(path, weights_only=True)
            loaded += 1
        except Exception as exc:  # noqa: BLE001
            failures.append(f"{path.name}: {type(exc).__name__}: {exc}")
    return loaded, failures

