"""Interrupted and damaged work: nothing lost, nothing duplicated, nothing silently appended.

The sweep is the tiny synthetic one of ``tests/scenarios/test_resume.py`` (3 days, every day
order: 9 units of work), run in child processes forked from a clean server so that a kill
costs no interpreter start (:func:`deltacl.testing.interrupt.kill_and_resume`).

* **SIGKILL at random points** (seeded): >= 5 kills, each after 0-2 more parts plus a random
  delay of up to one unit's time, then a final resume; ``results.csv`` must be byte-identical
  to the uninterrupted run's, no visible part may ever be half-written, and every checkpoint
  must exist and load with ``torch.load(..., weights_only=True)``.
* **Corrupted results**: a part truncated mid-row, with garbage bytes, a wrong header, an
  accuracy of 1.5, a non-number, another unit's rows, or emptied; ``results.csv`` truncated,
  with garbage appended, or with a wrong header. Rerunning must never append to them: a bad
  part is moved to ``parts/corrupt/`` with a warning naming it and its unit is recomputed; a bad
  ``results.csv`` is rewritten from the parts with a warning. The result equals the reference.
* The slow variant kills the real command (``python -m deltacl``) at random points too.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import pytest
import torch

from deltacl.errors import DataFormatError
from deltacl.testing.interrupt import (
    SWEEP_UNITS,
    checkpoints_load,
    compare_rows,
    corrupt_and_rerun,
    corruptions,
    kill_and_resume,
    run_sweep,
)
from deltacl.scenarios.store import ResultStore, check_rows


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    base = tmp_path_factory.mktemp("reference")
    run_sweep(base / "run", base / "cache")
    return base / "run", base / "cache"


def test_reference_run_is_complete(reference):
    run, _ = reference
    rows = check_rows(run / "results.csv")
    assert len(rows) == 18 * 3 * 3 * 2  # streams x steps x days x test repetitions
    assert len(list((run / "parts").glob("*.csv"))) == SWEEP_UNITS and (run / "summary.json").is_file()


def test_sigkill_at_random_points_then_resume_gives_exactly_the_uninterrupted_rows(reference, tmp_path):
    result = kill_and_resume(tmp_path, kills=6, seed=20240301, reference=reference[0])
    assert result["kills"] >= 5, result
    assert result["half_written_parts_seen"] == 0, "a visible part file was incomplete after a kill"
    assert result["lost"] == 0 and result["duplicated"] == 0 and result["extra"] == 0, result
    assert result["identical"] == 1 and result["compared"] == 324, result
    run = result["run_dir"]
    assert not list((run / "parts").glob(".*.tmp"))  # leftovers of killed writers are removed
    assert sorted(p.name for p in (run / "checkpoints").glob("*.pt")) == sorted(p.name for p in (reference[0] / "checkpoints").glob("*.pt"))
    assert not (run / "parts" / "corrupt").exists()


def test_every_checkpoint_loads_as_plain_tensors(reference):
    run, _ = reference
    loaded, failures = checkpoints_load(run)
    assert failures == [] and loaded == len(list((run / "checkpoints").iterdir())) + len(list((run / "kpca").iterdir()))
    for path in (run / "checkpoints").iterdir():
        payload = torch.load(path, weights_only=True)
        assert isinstance(payload["state"], dict) and all(isinstance(v, torch.Tensor) for v in payload["state"].values())
        assert payload["subject"] == "P01" and isinstance(payload["norm_min"], torch.Tensor)


def test_a_units_checkpoint_is_written_before_its_part(reference, tmp_path, monkeypatch):
    """The part marks a unit done: a kill after it must never leave the unit without its checkpoint."""
    from deltacl.testing.interrupt import sweep

    seen = []
    original = ResultStore.write

    def write(self, key, rows):
        seen.append(len(list((self.run_dir / "checkpoints").glob("*.pt"))))
        original(self, key, rows)

    monkeypatch.setattr(ResultStore, "write", write)
    sweep(str(tmp_path / "run"), str(reference[1]))
    assert seen == list(range(1, SWEEP_UNITS + 1))


@pytest.mark.parametrize("name", list(corruptions()))
def test_corrupted_results_are_repaired_never_appended(reference, tmp_path, name):
    run, cache = reference
    [report] = corrupt_and_rerun(tmp_path, run, cache, only=[name])
    assert report["refused"] is None
    assert report["identical"] == 1 and report["lost"] == 0 and report["duplicated"] == 0, report
    assert len(report["warnings"]) == 1, report["warnings"]
    message = report["warnings"][0]
    if name.startswith("part"):
        assert report["quarantined"] == ["P01__first1__batch__rf_rlsc.csv"]
        assert "parts/P01__first1__batch__rf_rlsc.csv" in message and "moved to" in message and "recomputed" in message
    else:
        assert report["quarantined"] == [] and "results.csv" in message and "rewritten from the 9 parts" in message


def test_a_part_damaged_after_the_store_opened_is_refused_not_consolidated(reference, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(reference[0], run)
    store = ResultStore(run)
    part = sorted(store.parts.glob("*.csv"))[0]
    part.write_text(part.read_text()[:-20])
    with pytest.raises(DataFormatError) as exc:
        store.consolidate()
    assert str(part) in str(exc.value) and "truncated" in str(exc.value)
    assert (run / "results.csv").read_bytes() == (reference[0] / "results.csv").read_bytes()  # untouched


# --------------------------------------------------------------------------- the real command, killed


ARGS = [
    "+scenario=days", "scenario.orders=all", "dataset.fs=1000.0", "dataset.repetition_s=0.5", "dataset.n_repetitions=4",
    "dataset.n_days=3", "preprocessing.chain.band_high=450.0", "learner.n_features=300", "logger=none", "progress=false",
]


def cli(run_dir, cache) -> subprocess.Popen:
    env = {**os.environ, "DELTACL_CACHE": str(cache), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "deltacl", f"hydra.run.dir={run_dir}", *ARGS], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.slow
def test_the_command_killed_at_random_points_resumes_exactly(reference, tmp_path):
    """``python -m deltacl`` itself, SIGKILLed >= 5 times: after 0-3 more parts plus a random delay."""
    rng = random.Random(7)
    run_dir, cache = tmp_path / "killed", tmp_path / "cache"
    kills = 0
    for _ in range(20):
        if kills >= 5:
            break
        before = len(list((run_dir / "parts").glob("*.csv"))) if (run_dir / "parts").is_dir() else 0
        step = rng.choice([0, 1, 1, 2, 3])
        target = min(before + step, SWEEP_UNITS - 1)
        proc = cli(run_dir, cache)
        deadline = time.time() + 300
        while proc.poll() is None and time.time() < deadline and len(list((run_dir / "parts").glob("*.csv"))) < target:
            time.sleep(0.01)
        time.sleep(rng.uniform(1.0, 4.0) if step == 0 else rng.uniform(0.0, 0.2))  # 0: during start-up or loading
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
        for part in (run_dir / "parts").glob("*.csv"):
            check_rows(part, part.name)  # never a visible half-written part
        if (run_dir / "summary.json").exists():  # claims to be complete: then it is
            assert compare_rows(reference[0] / "results.csv", run_dir / "results.csv")["identical"] == 1
    proc = cli(run_dir, cache)
    assert proc.wait(timeout=600) == 0, proc.stderr.read().decode()
    assert kills >= 5
    assert compare_rows(reference[0] / "results.csv", run_dir / "results.csv")["identical"] == 1
