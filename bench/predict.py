"""Prediction latency and throughput of every registered learner, side by side.

Each learner of :func:`deltacl.learners.registry` is built with its default hyperparameters
(those of ``conf/learner/<name>.yaml``) and fitted on one DELTA-sized calibration day:
2 repetitions x 7 classes x 37 windows = 518 windows of 64 channels (Gaussian blobs,
min-max normalized per channel to [0, 1]). Then, single-threaded (``torch.set_num_threads(1)``,
as on the prosthesis' controller):

* single window: ``learner.predict`` of one ``(1, 64)`` window (a different test window each
  call, input checks included), median and p99 over ``--calls`` calls after a warm-up;
* batch: ``learner.predict`` of the 2072 test windows (8 repetitions), median over repeats,
  as windows per second.

The last columns divide each learner's median single-window latency by RF-RLSC's and by
RLSC's: the paper reports (RF-)RLSC predicting 10 to 1000 times faster than the baselines.
Timings are informative; nothing is asserted.

Run: ``python -m bench.predict [--calls N] [--repeats N] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import dataclass

import numpy as np
import torch

from bench.contention import record
from deltacl.learners import Learner, registry

CLASSES, WINDOWS, CHANNELS = 7, 37, 64
TRAIN_REPS, TEST_REPS = 2, 8
REFERENCES = ("rf_rlsc", "rlsc")


@dataclass
class Row:
    """One learner's timings (seconds) and test accuracy."""

    name: str
    median: float
    p99: float
    batch: float  # seconds for the whole test set
    n_batch: int
    accuracy: float


def day(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Calibration ``(518, 64)``, ``(518,)`` and test ``(2072, 64)``, ``(2072,)`` windows of one day.

    Class blobs around centers in [0.2, 0.8]; both splits are min-max normalized with the
    calibration split's per-channel statistics (as a device must).
    """
    g = torch.Generator().manual_seed(seed)
    centers = 0.2 + 0.6 * torch.rand(CLASSES, CHANNELS, generator=g, dtype=torch.float64)

    def windows(reps: int) -> tuple[torch.Tensor, torch.Tensor]:
        y = torch.arange(CLASSES).repeat_interleave(WINDOWS).repeat(reps)
        return centers[y] + 0.1 * torch.randn(y.shape[0], CHANNELS, generator=g, dtype=torch.float64), y

    (x, y), (xt, yt) = windows(TRAIN_REPS), windows(TEST_REPS)
    low, span = x.min(0).values, x.max(0).values - x.min(0).values
    return (x - low) / span, y, (xt - low) / span, yt


def single_window(model: Learner, xt: torch.Tensor, calls: int) -> np.ndarray:
    """Seconds of ``calls`` one-window ``predict`` calls, cycling through ``xt: (m, d)``."""
    windows = [xt[i : i + 1] for i in range(xt.shape[0])]
    for w in windows[:20]:  # warm-up
        model.predict(w)
    times = np.empty(calls)
    for i in range(calls):
        w = windows[i % len(windows)]
        start = time.perf_counter()
        model.predict(w)
        times[i] = time.perf_counter() - start
    return times


def batch_time(model: Learner, xt: torch.Tensor, repeats: int) -> float:
    """Median seconds of ``predict(xt)`` over ``repeats`` (after one warm-up)."""
    model.predict(xt)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.predict(xt)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def measure(name: str, cls: type[Learner], data: tuple[torch.Tensor, ...], calls: int, repeats: int) -> Row:
    x, y, xt, yt = data
    model = cls().fit(x, y)
    times = single_window(model, xt, calls)
    accuracy = float((model.predict(xt) == yt).double().mean())
    return Row(name, float(np.median(times)), float(np.percentile(times, 99)), batch_time(model, xt, repeats), int(xt.shape[0]), accuracy)


def fmt_us(seconds: float) -> str:
    return f"{seconds * 1e6:.1f}"


def ratio(row: Row, rows: dict[str, Row], reference: str) -> str:
    return f"{row.median / rows[reference].median:.1f}x" if reference in rows else "-"


def table(rows: list[Row]) -> str:
    """The printed table, one line per learner, fastest single window first."""
    by_name = {r.name: r for r in rows}
    head = ("learner", "single median us", "single p99 us", "batch windows/s", "vs rf_rlsc", "vs rlsc", "test acc")
    lines = [
        (r.name, fmt_us(r.median), fmt_us(r.p99), f"{r.n_batch / r.batch:,.0f}", ratio(r, by_name, "rf_rlsc"), ratio(r, by_name, "rlsc"), f"{r.accuracy:.3f}")
        for r in sorted(rows, key=lambda r: r.median)
    ]
    widths = [max(len(str(c)) for c in col) for col in zip(head, *lines)]
    out = [" | ".join(str(c).ljust(w) for c, w in zip(head, widths)), "-+-".join("-" * w for w in widths)]
    out += [" | ".join(str(c).ljust(w) for c, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


def claim(rows: list[Row]) -> str:
    """Whether every other learner's single-window median is >= 10x RF-RLSC's and RLSC's."""
    by_name = {r.name: r for r in rows}
    refs = [by_name[n] for n in REFERENCES if n in by_name]
    if not refs:
        return "paper claim: no RLSC learner registered"
    slowest_ref = max(r.median for r in refs)
    others = [r for r in rows if r.name not in REFERENCES]
    holds = [r.name for r in others if r.median >= 10 * slowest_ref]
    fails = [f"{r.name} ({r.median / slowest_ref:.1f}x)" for r in others if r.median < 10 * slowest_ref]
    return f"paper claim ((RF-)RLSC >= 10x faster per window): holds for {', '.join(holds) or 'none'}; not for {', '.join(fails) or 'none'}"


def run(repeats: int | None = None, quick: bool = False, calls: int = 500) -> bool:
    """Print the table (the harness entry point); there are no pass/fail targets."""
    repeats = repeats or (3 if quick else 10)
    data = day()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = [measure(name, cls, data, calls, repeats) for name, cls in registry().items()]
    finally:
        torch.set_num_threads(threads)
    print(f"fit on {data[0].shape[0]} windows x {CHANNELS} features x {CLASSES} classes; single window: {calls} calls; batch: {data[2].shape[0]} windows, median of {repeats}; torch threads = 1; default hyperparameters")
    for name, cls in registry().items():
        print(f"  {name}: {cls().hyperparameters()} (update_rule={cls.update_rule})")
    print(table(rows))
    print(claim(rows))
    for r in rows:  # for python -m bench --contended
        record(f"{r.name}: predict 1 window, median", r.median)
        record(f"{r.name}: predict {r.n_batch} windows", r.batch)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.predict", description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=500, help="single-window predict calls per learner (default 500)")
    parser.add_argument("--repeats", type=int, default=None, help="batch repetitions (default 10; 3 with --quick)")
    parser.add_argument("--quick", action="store_true", help="fewer batch repetitions")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.calls < 1 or (args.repeats is not None and args.repeats < 1):
        parser.error("--calls and --repeats must be >= 1")
    print(f"machine: {platform.processor() or platform.machine()} ({platform.system()}), os.cpu_count()={os.cpu_count()}, torch {torch.__version__}")
    run(repeats=args.repeats, quick=args.quick, calls=args.calls)
    return 0


if __name__ == "__main__":
    sys.exit(main())
