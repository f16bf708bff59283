"""Defects found in review of issues 10 and 11 (each test fails on the reviewed code).

Small data: the tiny synthetic study of the issues' repros, and a numpy-written folder.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from deltacl.learners import RLSC

TINY = [
    "+scenario=days", "dataset.n_days=3", "dataset.fs=1000.0", "dataset.repetition_s=0.5", "dataset.n_repetitions=4",
    "learner=rlsc", "logger=none", "progress=false",
]


def deltacl(*args: str, multirun: bool = False) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "deltacl", *(["-m"] if multirun else []), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def one_line_refusal(result: subprocess.CompletedProcess, key: str) -> None:
    assert "Traceback" not in result.stderr, result.stderr[-1500:]
    assert result.returncode == 2, (result.returncode, result.stderr[-1500:])
    lines = [l for l in result.stderr.splitlines() if l.startswith("deltacl: error:")]
    assert len(lines) == 1 and key in lines[0], result.stderr[-1500:]


# -- a refused exact update must leave the Python learner as it was (issue 11: no half-applied update)
def test_rlsc_update_that_fails_leaves_the_learner_unchanged():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(50, 4, generator=g, dtype=torch.float64)
    y = torch.randint(0, 3, (50,), generator=g)
    model, clean = RLSC().fit(x, y), RLSC().fit(x, y)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    try:
        model.update(x[:10] * 1e200, y[:10])  # finite, but its Gram overflows: refused
    except (FloatingPointError, ValueError):
        pass
    after = model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before), [k for k in before if not torch.equal(before[k], after[k])]
    x2 = torch.rand(20, 4, generator=g, dtype=torch.float64)
    y2 = torch.randint(0, 3, (20,), generator=g)
    model.update(x2, y2)  # today: FloatingPointError forever (the kept Gram holds inf)
    clean.update(x2, y2)
    assert torch.allclose(model.weights, clean.weights, atol=1e-10)


# -- the run-folder fingerprint covers the config only: changed recordings silently reuse old results
def _write_day(path: Path, rng: np.random.Generator, swap: bool) -> None:
    fs, ch, hold, gap = 200.0, 8, 200, 60
    pattern = np.random.default_rng(7).uniform(0.5, 4.0, (4, ch))
    pattern[0] = 0.3
    emg, labels, reps = [], [], []
    for r in range(4):
        for c in range(4):
            emg += [rng.standard_normal((hold, ch)) * pattern[c], rng.standard_normal((gap, ch)) * 0.3]
            label = {1: 2, 2: 1}.get(c, c) if swap else c
            labels += [label] * hold + [-1] * gap
            reps += [r] * hold + [-1] * gap
    np.savez(path, emg=np.concatenate(emg).astype(np.float32), labels=np.array(labels), repetitions=np.array(reps),
             fs=np.asarray(fs), powerline=np.asarray(50.0), class_names=np.array(["rest", "fist", "open", "pinch"]))


def _batch_rows(run: Path) -> list[tuple]:
    with open(run / "results.csv") as f:
        return sorted((r["order"], r["day"], r["test_repetition"], r["accuracy"]) for r in csv.DictReader(f) if r["setting"] == "batch")


def test_rerun_after_the_recordings_changed_does_not_reuse_old_results(tmp_path):
    root = tmp_path / "study" / "S01"
    root.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for day in range(3):
        _write_day(root / f"day{day + 1}.npz", rng, swap=False)
    args = ["+scenario=days", "dataset=folder", f"dataset.root={tmp_path / 'study'}", "learner=rlsc", "logger=none", "progress=false"]
    assert deltacl(*args, f"hydra.run.dir={tmp_path / 'run'}").returncode == 0
    rng = np.random.default_rng(1)
    for day in (1, 2):  # the lab fixes days 2 and 3 (other labels): results must change
        _write_day(root / f"day{day + 1}.npz", rng, swap=True)
    again = deltacl(*args, f"hydra.run.dir={tmp_path / 'run'}")
    fresh = deltacl(*args, f"hydra.run.dir={tmp_path / 'fresh'}")
    assert fresh.returncode == 0
    if again.returncode == 0:  # resumed: then it must be the new data's results
        assert _batch_rows(tmp_path / "run") == _batch_rows(tmp_path / "fresh")
    else:  # or refused, naming the data
        one_line_refusal(again, "dataset")


# -- a refused run must not rewrite the record of the run folder it refused
def test_refused_rerun_keeps_the_folders_hydra_record(tmp_path):
    run = tmp_path / "run"
    assert deltacl(*TINY, "learner.lam=1.0", f"hydra.run.dir={run}").returncode == 0
    refused = deltacl(*TINY, "learner.lam=7.0", f"hydra.run.dir={run}")
    assert refused.returncode == 2
    assert "lam: 7.0" not in (run / ".hydra" / "config.yaml").read_text()  # today: Hydra wrote lam 7 over the real record
    assert "learner.lam=7.0" not in (run / ".hydra" / "overrides.yaml").read_text()


# -- grid values: one deltacl error line, not a traceback after the data were loaded
def test_fast_path_grid_with_a_non_positive_lambda_is_one_line(tmp_path):
    result = deltacl(*TINY, "selection=fast", "~selection.grids.rlsc.lam", "+selection.grids.rlsc.lam=[-1,0]", f"hydra.run.dir={tmp_path / 'run'}")
    one_line_refusal(result, "lam")


def test_grid_where_every_point_is_skipped_is_one_line(tmp_path):
    result = deltacl(*TINY, "learner=knn", "selection=fast", "~selection.grids.knn.k", "+selection.grids.knn.k=[1000]", f"hydra.run.dir={tmp_path / 'run'}")
    one_line_refusal(result, "selection.grids.knn")


def test_grid_n_features_is_memory_checked_like_the_learner(tmp_path):
    result = deltacl(
        *TINY, "learner=rf_rlsc", "selection=fast", "~selection.grids.rf_rlsc.n_features", "+selection.grids.rf_rlsc.n_features=[10000000]",
        f"hydra.run.dir={tmp_path / 'run'}",
    )
    one_line_refusal(result, "n_features")


# -- refusals that the config alone decides come before any work
def test_export_safe_gesture_is_checked_before_the_study(tmp_path):
    run = tmp_path / "run"
    result = deltacl(*TINY, "export.enabled=true", "export.safe_gesture=fist", f"hydra.run.dir={run}")
    one_line_refusal(result, "export.safe_gesture")
    assert not (run / "results.csv").exists()  # today: the whole study ran first


def test_one_calibration_repetition_with_segment_folds_is_refused_before_the_data(tmp_path):
    run = tmp_path / "run"
    result = deltacl(*TINY, "selection=fast", "scenario.calibration_repetitions=1", f"hydra.run.dir={run}")
    one_line_refusal(result, "selection.folds")
    assert not (run / "kpca").exists()  # today: data generated and kpca written first


def test_a_bad_job_of_a_sweep_does_not_drop_the_jobs_after_it(tmp_path):
    sweep = tmp_path / "sweep"
    result = deltacl(*TINY, "learner.lam=1.0,-1.0,2.0", f"hydra.sweep.dir={sweep}", multirun=True)
    if result.returncode == 2 and not (sweep / "0" / "results.csv").exists():
        return  # refused before any job ran: fine
    assert (sweep / "2" / "results.csv").exists(), result.stderr[-1500:]  # today: job 0 ran, job 1 refused, job 2 never ran


# -- a damaged stored selection on resume: one line (or recomputed), not a JSONDecodeError traceback
def test_corrupt_stored_selection_on_resume_is_not_a_traceback(tmp_path):
    run = tmp_path / "run"
    assert deltacl(*TINY, "selection=fast", f"hydra.run.dir={run}").returncode == 0
    for p in (run / "parts").glob("*.csv"):
        p.unlink()
    (run / "results.csv").unlink()
    (run / "selection" / "P01__day0__rlsc.json").write_text('{"chosen": {"lam": ')  # e.g. a damaged disk block
    result = deltacl(*TINY, "selection=fast", f"hydra.run.dir={run}")
    assert "Traceback" not in result.stderr, result.stderr[-1500:]
    if result.returncode != 0:
        one_line_refusal(result, "P01__day0__rlsc.json")


# -- README: 512 Hz "needs nothing else"; window/hop rounded independently break the controller (102 % 26)
def test_512_hz_study_with_export_is_refused_before_the_study_or_exports(tmp_path):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
    from test_new_datasets import write_study

    root = write_study(tmp_path / "study", 512.0, 8, hold_s=1.0, reps=3, days=2)
    run = tmp_path / "run"
    result = deltacl(
        "+scenario=days", "dataset=folder", f"dataset.root={root}", "learner=rlsc", "logger=none", "progress=false",
        "preprocessing=causal", "export.enabled=true", f"hydra.run.dir={run}",
    )
    if result.returncode == 0:
        assert list((run / "controllers").glob("*.pt"))
    else:  # today: rc 2 after the whole study (results.csv written), "window (102) must be a positive multiple of hop (26)"
        one_line_refusal(result, "preprocessing.chain")
        assert not (run / "results.csv").exists()
