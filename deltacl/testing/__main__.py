"""Reliability as measured figures: ``python -m deltacl.reliability [--quick]``.

Runs the measurable parts of the reliability suite (``tests/reliability/``) and prints the
Markdown table of the README (:mod:`deltacl.testing.table`); every number comes from running
it in this command. ``python -m deltacl.testing`` is the same command.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from deltacl.testing.table import measure, run_folder_rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deltacl.reliability", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer fuzz examples and kills, fault cases through the loaders only (about 2 minutes)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the work files in this folder (default: a temporary folder, removed)")
    parser.add_argument("--only", choices=["all", "run-folder"], default="all", help="run-folder: only the run-folder / config-value rows (about 30 s)")
    args = parser.parse_args(argv)
    import torch

    started = time.perf_counter()
    workdir = Path(tempfile.mkdtemp(prefix="deltacl-reliability-")) if args.keep is None else args.keep
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        log = lambda m: print(m, file=sys.stderr)  # noqa: E731
        lines, ok = (["| What | Tried | Result |", "| --- | --- | --- |"], True) if args.only == "run-folder" else measure(args.quick, workdir, log=log)
        extra, extra_ok = run_folder_rows(workdir, log=log)
        lines, ok = lines + extra, ok and extra_ok
    finally:
        if args.keep is None:
            shutil.rmtree(workdir, ignore_errors=True)
    command = "python -m deltacl.reliability" + (" --quick" if args.quick else "") + (" --only run-folder" if args.only == "run-folder" else "")
    print(f"\nMeasured by `{command}` in {time.perf_counter() - started:.0f} s ({os.cpu_count()} CPUs, torch {torch.__version__}):\n")
    print("\n".join(lines))
    if not ok:
        print("\nreliability: SOME CHECKS FAILED (see above)", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
