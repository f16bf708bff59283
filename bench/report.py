"""The report on a 25-subject sweep: ``python -m deltacl.report`` timed in a fresh process.

1. Build (once, cached under ``runs/bench_report/s<N>/``): 4 learners (RLSC, RF-RLSC, LDA,
   kNN) x N synthetic subjects x 3 settings (batch, incremental, joint) x all 3! = 6 orders of
   3 days, each learner one real run of the study (``build_study(cfg).run(...)``) with
   ``selection=fast`` (so 3 first days x 25 subjects x 3 learners with a grid = 225 selection
   tables and 75 M studies, as in the 25-subject flexemg sweep that took the report 391 s).
   Small days (see :data:`DATA`): 1 kHz, 64 channels, 7 classes x 4 repetitions of 1 s, so
   every kPCA sample holds the full 3 x 400 windows a run stores.
2. Time ``python -m deltacl.report <4 run folders> --out <dir> --timings FILE`` in a fresh
   process, side by side in the same run: the default report (a process pool, one worker per
   idle core: cores less the load average), the same with one worker per core and in one process
   (``--workers 1``: what the pool gains), and every figure in
   one process (``--selection-figures --workers 1``: the figures the report drew before), each
   with the report's own breakdown (loading, each figure kind, TensorBoard, tables).
   Target: the default report <= 60 s for 25 subjects.

``python -m bench report`` (``--quick``: 4 subjects).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LEARNERS = ("rlsc", "rf_rlsc", "lda", "knn")
#: the synthetic days (``dataset.*``): small enough that building 25 subjects takes minutes
DATA = {"n_days": 3, "fs": 1000.0, "repetition_s": 1.0, "n_repetitions": 4}
TARGET_S = 60.0
ROOT = Path("runs") / "bench_report"
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
CASES = (
    ("default (one worker per idle core)", []),
    (f"pool, one worker per core (--workers {CORES})", ["--workers", str(CORES)]),
    ("one process (--workers 1)", ["--workers", "1"]),
    ("every figure, one process (as before)", ["--selection-figures", "--workers", "1"]),
)


def overrides(n_subjects: int, cache: Path) -> list[str]:
    data = [f"dataset.{k}={v}" for k, v in DATA.items()]
    return [
        "+scenario=days", "scenario.orders=all", "scenario.settings=[batch,incremental,joint]", "scenario.evaluate=summary",
        "selection=fast", f"dataset.cache_dir={cache}", f"dataset.n_subjects={n_subjects}", *data,
        "checkpoints=false", "progress=false", "logger=none",
    ]


def build(n_subjects: int, root: Path = ROOT) -> list[Path]:
    """The run folders of the 4 learners under ``root/s<n_subjects>``, built unless a marker
    with the same overrides says they are complete; returns them."""
    from hydra import compose, initialize_config_dir

    from deltacl.app import config_dir
    from deltacl.scenarios.study import build_study

    folder = root / f"s{n_subjects}"
    marker = folder / "built.json"
    base = overrides(n_subjects, folder / "data")
    runs = [folder / name for name in LEARNERS]
    wanted = {"overrides": base, "learners": list(LEARNERS)}
    if marker.is_file() and {k: v for k, v in json.loads(marker.read_text()).items() if k in wanted} == wanted:
        return runs
    started = time.perf_counter()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        for name, run_dir in zip(LEARNERS, runs):
            t = time.perf_counter()
            build_study(compose(config_name="config", overrides=[*base, f"learner={name}"])).run(run_dir, verbose=False)
            print(f"built {run_dir} in {time.perf_counter() - t:.1f} s", flush=True)
    marker.write_text(json.dumps({**wanted, "build_s": time.perf_counter() - started}))
    return runs


def time_report(runs: list[Path], out: Path, extra: list[str]) -> tuple[float, dict, int]:
    """Wall time of ``python -m deltacl.report`` in a fresh process, its own breakdown
    (``--timings``), and the number of files it wrote."""
    cmd = [sys.executable, "-m", "deltacl.report", *map(str, runs), "--out", str(out), "--timings", str(out / "timings.json"), *extra]
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ})
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}:\n{done.stderr[-3000:]}")
    breakdown = json.loads((out / "timings.json").read_text())
    return wall, breakdown, len(done.stdout.split())


def warm_up(runs: list[Path]) -> None:
    """Untimed: the imports once (``--help``) and every stored file read, so the first case
    timed does not pay for a cold disk cache alone."""
    subprocess.run([sys.executable, "-m", "deltacl.report", "--help"], capture_output=True, check=True)
    for path in (p for run in runs for p in run.rglob("*") if p.is_file()):
        path.read_bytes()


def load() -> str:
    return f"{os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "?"


def run(repeats: int | None = None, quick: bool = False) -> bool:
    n_subjects = 4 if quick else 25
    t0 = time.perf_counter()
    runs = build(n_subjects)
    built = json.loads((runs[0].parent / "built.json").read_text()).get("build_s")
    print(f"results: {n_subjects} subjects x {len(LEARNERS)} learners ({', '.join(LEARNERS)}) x 3 settings x 6 orders of 3 days, "
          f"selection=fast; data {DATA}; under {runs[0].parent} (built in {built:.0f} s; this call {time.perf_counter() - t0:.1f} s)")
    warm_up(runs)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in CASES:
            before = load()
            results[label] = (*time_report(runs, Path(tmp) / str(len(results)), extra), before, load())
    default_wall = results[CASES[0][0]][0]
    ok = quick or default_wall <= TARGET_S
    lines = [f"{'report (fresh process)':40s} {'wall s':>8s} {'files':>6s} {'vs default':>10s} {'load before/after':>18s}"]
    for label, (wall, _, files, before, after) in results.items():
        lines.append(f"{label:40s} {wall:>8.1f} {files:>6d} {wall / default_wall:>9.1f}x {before + ' / ' + after:>18s}")
    target = f"target: default <= {TARGET_S:.0f} s for 25 subjects: " + ("(not checked with --quick)" if quick else "PASS" if ok else "FAIL")
    print("\n".join(lines))
    print(target)
    for label, (_, breakdown, *_rest) in results.items():
        print(f"\nwhere the time goes ({label}; seconds in the report process, figures summed over workers):")
        print(f"  {'step':40s} {'count':>6s} {'s':>8s}")
        for step, (count, seconds) in breakdown.items():
            print(f"  {step:40s} {count:>6d} {seconds:>8.2f}")
    return ok

