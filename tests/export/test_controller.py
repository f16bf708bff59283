"""The exported controller: parity with the offline causal pipeline, on-device update, errors."""

from __future__ import annotations

import subprocess
import sys
import warnings
from collections import Counter

import numpy as np
import pytest
import torch

from deltacl.data.synthetic import SyntheticDelta
from deltacl.errors import ConfigError, DataFormatError
from deltacl.export.build import controller_from_checkpoint, load_controller, save_controller
from deltacl.learners import RFRLSC
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import DaySplits
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats

SMALL = dict(n_days=3, fs=1000.0, repetition_s=0.5, n_repetitions=4)
CHAIN = SignalChain(mode="causal", band_high=450.0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A causal run on small synthetic data; returns (run folder, dataset, checkpoint)."""
    root = tmp_path_factory.mktemp("export")
    dataset = SyntheticDelta(cache_dir=root / "cache", **SMALL)
    run_dir = root / "run"
    run_study(dataset, CHAIN, lambda: RFRLSC(lam=0.01, gamma=0.5, n_features=96, seed=2), DaysScenario(), run_dir, StudyConfig(learner_cls=RFRLSC, progress=False))
    ckpt = run_dir / "checkpoints" / "P01__0-1-2__incremental.pt"
    return run_dir, dataset, ckpt


def stream_decisions(controller, recording):
    """Reset at every run (clip), feed hop-sized blocks; collect raw/voted decisions and scores."""
    raw, voted, scores = [], [], []
    for start, stop in recording.runs():
        controller.reset()
        for a in range(start, stop - controller.hop + 1, controller.hop):
            g, r, s = controller.step(recording.emg[a : a + controller.hop])
            if r >= 0:
                raw.append(r)
                voted.append(g)
                scores.append(s)
    return torch.tensor(raw), torch.tensor(voted), torch.stack(scores)


def offline(ckpt_path, recording):
    ckpt = torch.load(ckpt_path, weights_only=True)
    model = RFRLSC().load_state_dict(ckpt["state"])
    stats = MinMaxStats(ckpt["norm_min"], ckpt["norm_max"])
    feats = CHAIN.features(recording)
    x = stats.apply(feats.features)
    return model, model.predict(x), model.scores(x), feats


def reference_vote(decisions: list[int], runs: list[int], n_vote: int) -> list[int]:
    """Majority of the last n_vote raw decisions since the last reset; ties -> most recent."""
    out, history = [], []
    for d, new_run in zip(decisions, runs):
        if new_run:
            history = []
        history.append(d)
        recent = history[-n_vote:]
        counts = Counter(recent)
        best = max(counts.values())
        out.append(next(x for x in reversed(recent) if counts[x] == best))
    return out


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_streaming_a_day_through_the_saved_controller_matches_offline(trained, tmp_path, dtype):
    run_dir, dataset, ckpt = trained
    path = save_controller(controller_from_checkpoint(ckpt, n_vote=5, dtype=dtype), tmp_path / "controller.pt")
    controller = load_controller(path, fs=1000.0, n_channels=64)
    day = dataset.load_subject("P01")[2]
    raw, voted, scores = stream_decisions(controller, day)
    model, preds, ref_scores, feats = offline(ckpt, day)
    assert raw.shape == preds.shape == (len(feats),)
    assert torch.equal(raw, preds)  # every decision identical
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    assert float((scores.double() - ref_scores).abs().max()) < tol
    firsts = []
    for seg in day.segments():
        n = (seg.length - controller.window) // controller.hop + 1
        firsts += [True] + [False] * (n - 1)
    assert voted.tolist() == reference_vote(raw.tolist(), firsts, 5)


def test_device_update_equals_the_python_learner(trained):
    _, dataset, ckpt = trained
    controller = torch.jit.script(controller_from_checkpoint(ckpt, dtype=torch.float32))
    model, *_ = offline(ckpt, dataset.load_subject("P01")[0])
    day = DaySplits.from_windows(CHAIN.features(dataset.load_subject("P01")[1]), 2, 7)
    stats = day.stats("calibration")
    cal = day.windows.select(day.calibration_mask)
    controller.calibrate(cal.features)
    assert torch.equal(controller.norm_min64, stats.minimum)
    controller.update(cal.features, cal.labels)
    model.update(stats.apply(cal.features), cal.labels)
    assert float((controller.weights64[:, model.classes] - model.weights).abs().max()) < 1e-8
    assert float((torch.triu(controller.factor) - model.factor).abs().max()) < 1e-8


def test_device_features_equal_the_offline_causal_chain(trained):
    _, dataset, ckpt = trained
    controller = torch.jit.script(controller_from_checkpoint(ckpt))
    rec = dataset.load_subject("P01")[0]
    feats = CHAIN.features(rec)
    start, stop = rec.runs()[5]
    got = controller.features(rec.emg[start:stop])
    n = got.shape[0]
    assert torch.allclose(got, feats.features[5 * n : 6 * n], rtol=1e-10, atol=0)


def test_fresh_process_loads_and_runs(trained, tmp_path):
    _, _, ckpt = trained
    path = save_controller(controller_from_checkpoint(ckpt), tmp_path / "c.pt")
    code = (
        "import torch; c = torch.jit.load(%r); c.reset()\n"
        "out = [c.step(torch.randn(c.hop, c.n_channels))[1] for _ in range(10)]\n"
        "print(out[-1] in range(len(c.class_names)), c.fs, c.class_names[0])" % str(path)
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["True", "1000.0", "rest"]


def test_wrong_block_shape_fails_clearly(trained):
    _, _, ckpt = trained
    controller = torch.jit.script(controller_from_checkpoint(ckpt))
    with pytest.raises(Exception, match=r"expected a block of shape \(hop, channels\) = \(50, 64\), got \(50, 32\)"):
        controller.step(torch.zeros(50, 32))
    with pytest.raises(Exception, match=r"got \(64, 50\)"):
        controller.step(torch.zeros(64, 50))


def test_loading_for_the_wrong_setup_fails_clearly(trained, tmp_path):
    _, _, ckpt = trained
    path = save_controller(controller_from_checkpoint(ckpt), tmp_path / "c.pt")
    with pytest.raises(DataFormatError, match="fs.*2000.0 Hz.*1000.0 Hz"):
        load_controller(path, fs=2000.0)
    with pytest.raises(DataFormatError, match="n_channels.*32 channels.*64"):
        load_controller(path, n_channels=32)


def test_export_cli_from_a_run_folder(trained, tmp_path):
    run_dir, _, _ = trained
    out = tmp_path / "controller.pt"
    result = subprocess.run([sys.executable, "-m", "deltacl.export", str(run_dir), "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert out.is_file() and "controller written" in result.stdout
    assert "deprecated" not in result.stderr


def test_export_out_path_that_cannot_be_a_file_is_one_clear_line(trained, tmp_path):
    """--out an existing folder, or a path under a file: one line naming --out's path (not the temp file)."""
    run_dir, _, _ = trained
    (tmp_path / "a_file").write_text("x")
    for out, why in ((tmp_path, "an existing folder"), (tmp_path / "a_file" / "c.pt", "is a file")):
        result = subprocess.run([sys.executable, "-m", "deltacl.export", str(run_dir), "--out", str(out)], capture_output=True, text=True, timeout=120)
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-800:]
        assert f"{out}: field '--out'" in result.stderr and why in result.stderr and ".tmp" not in result.stderr


@pytest.mark.parametrize("norm_source", ["day", "frozen", None])
def test_export_warns_when_the_model_was_not_normalized_as_the_device_does(trained, tmp_path, norm_source):
    _, _, ckpt = trained
    payload = torch.load(ckpt, weights_only=True)
    assert payload["norm_source"] == "calibration"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the run's own checkpoint: no warning
        controller_from_checkpoint(ckpt)
    if norm_source is None:
        del payload["norm_source"]
    else:
        payload["norm_source"] = norm_source
    path = tmp_path / "S__0__incremental.pt"
    torch.save(payload, path)
    shown = repr(norm_source) if norm_source else "'not recorded'"
    with pytest.warns(UserWarning, match=rf"{path}: the model was trained with min-max statistics from {shown} .* the device calibrates them from the day's calibration recording"):
        controller = controller_from_checkpoint(path)
    assert torch.equal(controller.norm_min64, payload["norm_min"].double())  # exported as it is, the device recalibrates


def test_export_takes_the_learner_kind_from_the_checkpoint_name(trained, tmp_path):
    _, _, ckpt = trained
    payload = torch.load(ckpt, weights_only=True)
    for name in ("knn", "no such learner", None):
        torch.save({**payload, "learner": name}, tmp_path / "other.pt")
        with pytest.raises(ConfigError, match=r"learner: expected an RLSC-family learner with an exact update \(rf_rlsc, rlsc\)"):
            controller_from_checkpoint(tmp_path / "other.pt")
