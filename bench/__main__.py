"""Run benchmarks and print their tables: ``python -m bench [NAME ...] [--repeats N] [--quick] [--contended] [--threads N]``.

Each benchmark is a module ``bench.<name>`` with ``run(repeats: int, quick: bool) -> bool``
that prints its own table and returns whether every target it checks passed; it may also
note each timing with :func:`bench.contention.record` (a no-op unless collected). Timings
are informative (no asserts); the exit status is 0 unless a benchmark raised, or ``--strict``
is given and a target failed.

Torch's thread count is set once for the whole run: ``--threads N`` (default: the config's
``threads.default``, 1: :mod:`deltacl.threads`); ``--threads 0`` keeps torch's own setting
(2 on a 2-core machine, the setting that stalls when another process is busy). A benchmark
may still pin its own count (``predict`` and ``controller`` run single-threaded, as a device).

``--contended`` runs the selected benchmarks (default: update, predict, controller,
selection) idle, then with a busy process pinned to core 0, and prints each recorded row's
two times and their ratio (:mod:`bench.contention`; target: every row within 2x of idle).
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
    "threads": "bench.threads",
    "e2e": "bench.e2e",
    "sweep": "bench.sweep",
    "filtering": "bench.filtering",
    "report": "bench.report",
}
#: what ``--contended`` runs when no name is given
CONTENDED = ("update", "predict", "controller", "selection")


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
    parser.add_argument("--contended", action="store_true", help=f"each benchmark idle, then with a busy process on core 0, rows side by side (default names: {', '.join(CONTENDED)})")
    parser.add_argument("--threads", type=int, default=None, help="torch threads for the run (default: the config's threads.default; 0 = torch's own setting)")
    parser.add_argument("--show", action="store_true", help="with --contended: print the benchmarks' own tables too")
    parser.add_argument("--rounds", type=int, default=1, help="with --contended: (idle, contended) pairs per benchmark, fastest time per row kept (default 1)")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; choose from {sorted(BENCHMARKS)}")
    if args.repeats is not None and args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.threads is not None and args.threads < 0:
        parser.error("--threads must be >= 0")
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    return args


def configured_threads() -> int | None:
    """``threads.default`` of ``conf/config.yaml`` (the count a run uses), ``None`` if null."""
    from omegaconf import OmegaConf

    from deltacl.app import config_dir
    from deltacl.threads import DEFAULT_THREADS, ThreadPolicy

    node = OmegaConf.load(config_dir() / "config.yaml").get("threads", DEFAULT_THREADS)
    return ThreadPolicy.from_config(node).count("default")


def set_threads(requested: int | None) -> None:
    """Torch's intra-op thread count for this process (see the module docstring)."""
    count = configured_threads() if requested is None else (requested or None)
    if count is not None:
        torch.set_num_threads(count)


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    set_threads(args.threads)
    print(machine())
    print(load())
    if args.contended:
        from bench.contention import contended

        names = args.names or list(CONTENDED)
        runs = {name: importlib.import_module(BENCHMARKS[name]).run for name in names}
        threads = torch.get_num_threads()
        passed = contended(runs, args.repeats, args.quick, load, show=args.show, reset=lambda: torch.set_num_threads(threads), rounds=args.rounds)
        return 1 if args.strict and not passed else 0
    passed, threads = True, torch.get_num_threads()
    for name in args.names or list(BENCHMARKS):
        torch.set_num_threads(threads)  # a benchmark may have pinned its own count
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
