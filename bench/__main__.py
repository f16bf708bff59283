"""Run benchmarks and print their tables: ``python -m bench [NAME ...] [--repeats N] [--quick]``.

Each benchmark is a module ``bench.<name>`` with ``run(repeats: int, quick: bool) -> bool``
that prints its own table and returns whether every target it checks passed. Timings are
informative (no asserts); the exit status is 0 unless a benchmark raised, or ``--strict``
is given and a target failed.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import sys
import time

import torch

BENCHMARKS: dict[str, str] = {
    "update": "bench.update",
    "predict": "bench.predict",
    "controller": "bench.controller",
    "selection": "bench.selection",
    "study": "bench.study",
    "selection_study": "bench.selection_study",
    "report": "bench.report",
}


def machine() -> str:
    """One line: CPU, cores, torch threads and version."""
    cpu = platform.processor() or platform.machine()
    return f"machine: {cpu} ({platform.system()}), os.cpu_count()={os.cpu_count()}, torch.get_num_threads()={torch.get_num_threads()}, torch {torch.__version__}"


def load() -> str:
    """The 1-minute load average, flagged when other work competes for the cores."""
    if not hasattr(os, "getloadavg"):
        return "load: unknown"
    one = os.getloadavg()[0]
    busy = one > 0.5 * (os.cpu_count() or 1)
    return f"load average (1 min): {one:.2f}" + ("  ** busy machine: timings are inflated, rerun when idle **" if busy else "")


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"benchmarks to run (default: all of {', '.join(BENCHMARKS)})")
    parser.add_argument("--repeats", type=int, default=None, help="timed repetitions per measurement (default: the benchmark's)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and samples (a smoke run)")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 when a target fails")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; choose from {sorted(BENCHMARKS)}")
    if args.repeats is not None and args.repeats < 1:
        parser.error("--repeats must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    print(machine())
    print(load())
    passed = True
    for name in args.names or list(BENCHMARKS):
        module = importlib.import_module(BENCHMARKS[name])
        start = time.perf_counter()
        print(f"\n== {name} ==")
        passed &= bool(module.run(repeats=args.repeats, quick=args.quick))
        print(f"({name}: {time.perf_counter() - start:.1f} s)")
    print(load())
    print(f"\nall targets: {'PASS' if passed else 'FAIL'}")
    return 1 if args.strict and not passed else 0


if __name__ == "__main__":
    sys.exit(main())
