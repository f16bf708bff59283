"""Controller files are code: a manifest verified before loading; untrusted checkpoint and
kpca files end in one DataFormatError naming the file (issue 11, "Security")."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest
import torch

from deltacl import testing as rel
from deltacl.errors import DataFormatError
from deltacl.export.build import controller_from_checkpoint, load_controller, manifest_path, save_controller

TAMPERED = ["one bit flipped", "truncated to half", "bytes appended", "another controller swapped in", "manifest missing", "manifest not JSON",
            "manifest sha256 edited", "manifest fs edited", "code in the file (__setstate__), legit manifest", "garbage bytes, verify=False",
            "empty file, verify=False"]
UNTRUSTED = ["checkpoint: garbage bytes", "checkpoint: truncated", "checkpoint: pickle that runs code", "checkpoint: a list, not a dict",
             "checkpoint: factor of the wrong shape", "checkpoint: NaN targets", "checkpoint: float classes", "checkpoint: norm_min missing",
             "checkpoint: a directory named like one", "kpca sample: garbage bytes", "kpca sample: pickle that runs code",
             "kpca sample: features missing", "kpca sample: NaN features"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("secure")
    ckpt = rel.controller_checkpoint(root / "ckpt" / "S1__0__incremental.pt")
    other = rel.controller_checkpoint(root / "ckpt2" / "S1__0__incremental.pt", seed=1)
    good = save_controller(controller_from_checkpoint(ckpt), root / "good" / "controller.pt")
    swapped = save_controller(controller_from_checkpoint(other), root / "other" / "controller.pt")
    return root, ckpt, good, swapped


def test_save_writes_a_manifest_that_load_verifies(exported):
    _, _, good, _ = exported
    record = json.loads(manifest_path(good).read_text())
    assert manifest_path(good).name == "controller.pt.manifest.json"
    assert record["sha256"] == hashlib.sha256(good.read_bytes()).hexdigest() and record["size_bytes"] == good.stat().st_size
    assert record["file"] == "controller.pt" and record["format"] == "deltacl-controller-manifest/1"
    assert {k: record[k] for k in ("fs", "n_channels", "window", "hop", "dtype", "n_classes")} == {
        "fs": 1000.0, "n_channels": 8, "window": 100, "hop": 50, "dtype": "float32", "n_classes": 4}
    assert {"config_hash", "deltacl_version", "torch_version", "class_names", "fault_limit", "safe_gesture"} <= set(record)
    assert load_controller(good, fs=1000.0, n_channels=8).hop == 50


@pytest.mark.parametrize("case", TAMPERED)
def test_a_tampered_controller_is_refused_before_it_is_loaded(exported, tmp_path, case):
    _, _, good, swapped = exported
    cases = rel.tampered_controller_cases(good, swapped, tmp_path)
    assert set(cases) == set(TAMPERED)
    assert cases[case]() == "clean"


def test_without_verification_a_controller_file_runs_its_own_code(tmp_path):
    """Why the manifest is checked first, and why a controller must come from a trusted source."""
    evil = rel.write_evil_controller(tmp_path / "controller.pt")
    assert rel.evil_code_ran(evil, verify=False)
    assert not rel.evil_code_ran(evil, verify=True)  # no manifest: refused before torch.jit.load


@pytest.mark.parametrize("case", UNTRUSTED)
def test_an_untrusted_checkpoint_or_kpca_file_ends_in_one_data_format_error(exported, tmp_path, case):
    _, ckpt, _, _ = exported
    cases = rel.untrusted_file_cases(tmp_path, ckpt)
    assert set(cases) == set(UNTRUSTED)
    assert cases[case]() == "clean"
    assert not (tmp_path / "pickle-code-ran").exists()


def test_export_cli_on_a_garbage_checkpoint_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "S1__0__incremental.pt"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    result = subprocess.run([sys.executable, "-m", "deltacl.export", str(bad), "--out", str(tmp_path / "c.pt")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()] and result.stderr.startswith("deltacl.export: error: ")
    assert str(bad) in result.stderr and "Traceback" not in result.stderr


def test_report_cli_on_a_garbage_kpca_sample_exits_2_with_one_line(tmp_path, capsys):
    from deltacl.learners.rlsc import RLSC
    from deltacl.report.__main__ import main
    from deltacl.scenarios.days import DaysScenario
    from deltacl.scenarios.runner import StudyConfig, run_study

    data = tmp_path / "data"
    rel.write_delta_study(data, n_subjects=1)
    run = tmp_path / "run"
    run_study(rel.delta_dataset(data), rel.chain(), lambda: RLSC(lam=0.1), DaysScenario(), run, StudyConfig(learner_cls=RLSC, progress=False, checkpoints=False))
    sample = next((run / "kpca").glob("*.pt"))
    sample.write_bytes(b"\x80\x04garbage")
    assert main([str(run), "--out", str(tmp_path / "report")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("deltacl.report: error: ") and str(sample) in err and len(err.splitlines()) == 1


def test_verify_false_still_checks_the_recording_setup(exported):
    _, _, good, _ = exported
    with pytest.raises(DataFormatError, match="n_channels.*64 channels"):
        load_controller(good, n_channels=64, verify=False)
    module = load_controller(good, verify=False)
    assert isinstance(module, torch.jit.ScriptModule)
