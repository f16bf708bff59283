"""The Hydra application: every config composes and instantiates; the CLI runs and fails clearly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra.utils import instantiate

from conftest import TINY
from deltacl.app import available
from deltacl.learners import registry


def test_scenario_is_not_in_the_defaults(compose):
    assert "scenario" not in compose([])
    assert compose(["+scenario=days"]).scenario._target_.endswith("DaysScenario")


@pytest.mark.parametrize("learner", available("learner"))
def test_every_learner_config_instantiates_a_registered_learner(learner, compose):
    model = instantiate(compose([f"learner={learner}"]).learner)
    assert registry()[model.name] is type(model)


@pytest.mark.parametrize("preprocessing", available("preprocessing"))
def test_every_preprocessing_config_instantiates(preprocessing, compose):
    cfg = compose([f"preprocessing={preprocessing}"])
    chain = instantiate(cfg.preprocessing.chain)
    assert chain.mode in ("zero_phase", "causal") and cfg.preprocessing.normalization == "calibration"


@pytest.mark.parametrize("scenario", available("scenario"))
def test_every_scenario_config_instantiates(scenario, compose):
    from deltacl.scenarios.days import DaysScenario

    built = instantiate(compose([f"+scenario={scenario}"]).scenario)
    assert isinstance(built, DaysScenario) and built.settings and built.calibration_repetitions >= 1


def test_dataset_configs_compose(tmp_path, compose):
    assert set(available("dataset")) >= {"synthetic", "delta"}
    ds = instantiate(compose(["dataset=delta", f"dataset.root={tmp_path}"]).dataset)
    assert ds.root == tmp_path and ds.fs == 2000.0


def cli(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "DELTACL_CACHE": str(tmp_path / "cache")}
    return subprocess.run(
        [sys.executable, "-m", "deltacl", f"hydra.run.dir={tmp_path / 'run'}", "progress=false", *args],
        capture_output=True, text=True, env=env, timeout=300,
    )


def test_missing_scenario_lists_the_choices(tmp_path):
    result = cli([], tmp_path)
    assert result.returncode == 2
    assert "+scenario=<name>" in result.stderr and "'days'" in result.stderr


def test_impossible_band_edge_fails_before_any_work(tmp_path):
    result = cli(["+scenario=days", "dataset.fs=1000.0", "preprocessing.chain.band_high=500.0"], tmp_path)
    assert result.returncode == 2
    assert "preprocessing.chain.band_high" in result.stderr and "Nyquist" in result.stderr
    assert not (tmp_path / "cache").exists()  # no data was generated


def test_bad_learner_value_fails_clearly(tmp_path):
    result = cli(["+scenario=days", "learner.lam=-1", *TINY[:-1]], tmp_path)
    assert result.returncode == 2 and "learner.lam: expected a finite number > 0" in result.stderr
    assert "Traceback" not in result.stderr


def test_missing_required_value_names_the_key(tmp_path):
    result = cli(["+experiment=paper"], tmp_path)
    assert result.returncode == 2 and "dataset.root" in result.stderr and "Traceback" not in result.stderr


def test_tiny_run_leaves_every_artifact(tmp_path):
    result = cli(["+scenario=days", *TINY], tmp_path)
    assert result.returncode == 0, result.stderr
    run = tmp_path / "run"
    assert "incr-batch" in result.stdout and "ACC" in result.stdout
    for name in ("config.yaml", "results.csv", "summary.json"):
        assert (run / name).is_file()
    assert list((run / "tensorboard").rglob("events.out.tfevents.*"))
    assert len(list((run / "checkpoints").glob("*.pt"))) == 3
    summary = json.loads((run / "summary.json").read_text())
    assert summary["learner"] == "rf_rlsc" and len(summary["settings"]["batch"]["per_day"]) == 3
    assert not (run / "controllers").exists()
    # the same command again resumes: nothing recomputed, same results
    before = (run / "results.csv").read_text()
    again = cli(["+scenario=days", *TINY], tmp_path)
    assert again.returncode == 0 and (run / "results.csv").read_text() == before


def test_export_at_the_end_of_a_run(tmp_path):
    result = cli(["+scenario=days", "preprocessing=causal", "export.enabled=true", *TINY], tmp_path)
    assert result.returncode == 0, result.stderr
    controllers = list((tmp_path / "run" / "controllers").glob("*.pt"))
    assert [p.name for p in controllers] == ["P01__0-1-2__incremental.pt"]
    import torch

    assert torch.jit.load(str(controllers[0])).hop == 50
