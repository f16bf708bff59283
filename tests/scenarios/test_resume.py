"""A run killed with SIGKILL mid-way and started again loses no row and duplicates none."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from deltacl.scenarios.store import check_rows

ARGS = [
    "+scenario=days",
    "scenario.orders=all",  # 3 days -> 6 orders in 3 groups (first day) x 3 settings = 9 units
    "dataset.fs=1000.0",
    "dataset.repetition_s=0.5",
    "dataset.n_repetitions=4",
    "dataset.n_days=3",
    "preprocessing.chain.band_high=450.0",
    "learner.n_features=300",
    "logger=none",
    "progress=false",
]


def run(run_dir, cache, wait: bool = True) -> subprocess.Popen:
    env = {**os.environ, "DELTACL_CACHE": str(cache)}
    proc = subprocess.Popen([sys.executable, "-m", "deltacl", f"hydra.run.dir={run_dir}", *ARGS], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if wait:
        assert proc.wait(timeout=600) == 0, proc.stderr.read().decode()
    return proc


@pytest.mark.slow
def test_sigkill_then_rerun_gives_exactly_the_uninterrupted_rows(tmp_path):
    cache = tmp_path / "cache"
    run(tmp_path / "reference", cache)
    reference = (tmp_path / "reference" / "results.csv").read_text().splitlines()
    assert len(reference) == 1 + 18 * 3 * 3 * 2  # header + streams x steps x days x test repetitions

    killed_dir = tmp_path / "killed"
    kills = 0
    for target in (2, 5):  # kill twice, at different points (9 parts in all)
        proc = run(killed_dir, cache, wait=False)
        deadline = time.time() + 300
        while time.time() < deadline and len(list((killed_dir / "parts").glob("*.csv"))) < target:
            if proc.poll() is not None:
                break
            time.sleep(0.02)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            kills += 1
        # never a visible half-written part: a killed writer leaves at most its ``.<name>.<pid>.tmp``
        # (hidden, never read as a part), and every visible part is complete
        for part in (killed_dir / "parts").glob("*.csv"):
            check_rows(part, part.name)
    assert kills >= 1
    assert not (killed_dir / "results.csv").exists() or len((killed_dir / "results.csv").read_text().splitlines()) <= len(reference)
    run(killed_dir, cache)
    assert (killed_dir / "results.csv").read_text().splitlines() == reference
