"""A sweep: 4 learners x 25 synthetic DELTA-size subjects x 3 days, every day order, fast selection,
two local workers; wall time with the feature cache cold and warm, and the share of the
workers' time spent getting features (filtering, or reading the cache).

The command (one fresh process, as a user types it)::

    python -m deltacl -m hydra/launcher=local +scenario=days dataset.n_subjects=25 dataset.n_days=3 \\
        scenario.orders=all selection=fast learner=rlsc,rf_rlsc,lda,knn

Each job writes ``feature_cache.json`` (hits, misses, ``read_s``, ``filter_s``); the share is
their sum over the jobs divided by the workers' time (wall x 2). Target: <= 10 % with the cache
warm. The data are generated once before the timings (untimed). ``--quick``: 2 subjects.
``python -m bench sweep`` or ``python -m bench.sweep [--quick] [--subjects N]``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

LEARNERS = ("rlsc", "rf_rlsc", "lda", "knn")
WORKERS, N_DAYS, SHARE_TARGET = 2, 3, 0.10


def command(sweep_dir: Path, features: Path, n_subjects: int) -> list[str]:
    return [
        sys.executable, "-m", "deltacl", "-m", "hydra/launcher=local", f"hydra.launcher.n_jobs={WORKERS}", "+scenario=days",
        f"dataset.n_subjects={n_subjects}", f"dataset.n_days={N_DAYS}", "scenario.orders=all", "selection=fast",
        f"learner={','.join(LEARNERS)}", f"hydra.sweep.dir={sweep_dir}", f"cache.dir={features}", "progress=false",
    ]


def feature_seconds(sweep_dir: Path) -> dict[str, float]:
    """Sums of every job's ``feature_cache.json``."""
    totals = {"read_s": 0.0, "filter_s": 0.0, "hits": 0, "misses": 0, "jobs": 0}
    for record in sweep_dir.glob("*/feature_cache.json"):
        stats = json.loads(record.read_text())
        for key in ("read_s", "filter_s", "hits", "misses"):
            totals[key] += stats[key]
        totals["jobs"] += 1
    return totals


def run(repeats: int | None = None, quick: bool = False, n_subjects: int | None = None) -> bool:
    from bench.e2e import load_line, timed
    from deltacl.data.synthetic import SyntheticDelta

    n_subjects = n_subjects or (2 if quick else 25)
    print(load_line())
    started = time.perf_counter()
    SyntheticDelta(n_subjects=n_subjects, n_days=N_DAYS)  # the jobs' data set (same config digest), generated once
    print(f"data: {n_subjects} subjects x {N_DAYS} days ready in {time.perf_counter() - started:.1f} s (untimed)")
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        tmp = Path(tmp)
        for phase in ("cold", "warm"):
            sweep_dir = tmp / phase
            wall, _ = timed(command(sweep_dir, tmp / "features", n_subjects), env)
            totals = feature_seconds(sweep_dir)
            rows.append((phase, wall, totals))
    print(f"\nsweep: {len(LEARNERS)} learners x {n_subjects} subjects x {N_DAYS} days, orders=all, selection=fast, {WORKERS} workers, OMP_NUM_THREADS={env['OMP_NUM_THREADS']}")
    print(f"{'feature cache':<13} | {'wall s':>7} | {'jobs':>4} | {'subject hits':>12} | {'misses':>6} | {'filtering s':>11} | {'cache reads s':>13} | {'share of worker time':>20}")
    ok = True
    for phase, wall, t in rows:
        share = (t["filter_s"] + t["read_s"]) / (wall * WORKERS)
        print(f"{phase:<13} | {wall:7.1f} | {t['jobs']:4d} | {t['hits']:12d} | {t['misses']:6d} | {t['filter_s']:11.2f} | {t['read_s']:13.2f} | {share:19.1%}")
        if phase == "warm":
            ok = share <= SHARE_TARGET
            print(f"\nwarm: features take {share:.1%} of the workers' time (target <= {SHARE_TARGET:.0%}: {'PASS' if ok else 'FAIL'})")
    print(load_line())
    return ok


if __name__ == "__main__":
    args = sys.argv[1:]
    count = int(args[args.index("--subjects") + 1]) if "--subjects" in args else None
    sys.exit(0 if run(quick="--quick" in args, n_subjects=count) or "--strict" not in args else 1)
