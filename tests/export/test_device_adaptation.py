"""The device's label-free daily routine: ``renormalize`` and ``self_train`` of the exported controller.

The reference is the days scenario's own ``self_training`` step (issue 15): an RLSC / RF-RLSC
learner fit on day 1, the day's raw calibration windows normalized with that day's own
statistics (``min_max_fit`` / ``min_max_apply``), then
:func:`deltacl.scenarios.adaptation.self_train_day` (the selection of ``self_training_step``,
then ``learner.update`` with the pseudo-labels). The controller under test is
the TorchScript module saved and re-loaded (the file a device gets), in float64 and float32.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deltacl.data.synthetic import SyntheticDelta
from deltacl.export.build import controller_from_checkpoint, load_controller, save_controller
from deltacl.export.formats import load_exported, save_exported
from deltacl.export.parity import day_pair, markdown
from deltacl.learners import RFRLSC, RLSC
from deltacl.learners.pseudo_labels import select_confident
from deltacl.scenarios.adaptation import SelfTraining, self_train_day, self_training_step
from deltacl.scenarios.checkpoint import save_checkpoint
from deltacl.scenarios.experiences import DaySplits, Split
from deltacl.signal.normalize import MinMaxStats, min_max_apply, min_max_fit
from test_controller import CHAIN, SMALL, stream_decisions

THRESHOLD, CLASS_CAP = 0.3, 0.6  # fixed, not tuned: the tests assert only that some but not all windows are selected
LEARNERS = {
    "rlsc": lambda: RLSC(lam=0.1),
    "rf_rlsc": lambda: RFRLSC(lam=0.01, gamma=0.5, n_features=96, seed=2),
    "rlsc_forgetting": lambda: RLSC(lam=0.1, forgetting=0.9),
}
MODEL_STATE = ("factor", "targets", "weights64", "weights", "bias", "seen", "tick_offset")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """``(recordings, day splits, signal meta)`` of one small synthetic subject (3 days)."""
    dataset = SyntheticDelta(cache_dir=tmp_path_factory.mktemp("adapt") / "cache", **SMALL)
    recordings = dataset.load_subject("P01")
    days = [DaySplits.from_windows(CHAIN.features(r), 2, 7) for r in recordings]
    first = recordings[0]
    meta = {"fs": first.fs, "powerline": first.powerline, "n_channels": first.n_channels, "class_names": list(first.class_names)}
    return recordings, days, meta


def calibration(day: DaySplits):
    return day.windows.select(day.calibration_mask)


def fit_day1(study, name: str):
    """The learner fit on day 1's calibration split (normalized with its own statistics)."""
    _, days, _ = study
    cal = calibration(days[0])
    minimum, _, scale = min_max_fit(cal.features)
    return LEARNERS[name]().fit(min_max_apply(cal.features, minimum, scale), cal.labels)


def _checkpoint(study, tmp_path, learner=None):
    """A run's checkpoint of ``learner`` (default: RLSC fit on day 1) with day 1's statistics."""
    _, days, meta = study
    ckpt = tmp_path / "P01__0__incremental.pt"
    stats = MinMaxStats.fit(calibration(days[0]).features)
    save_checkpoint(ckpt, learner or fit_day1(study, "rlsc"), subject="P01", stats=stats, norm_source="calibration", chain=CHAIN, signal_meta=meta)
    return ckpt


def device(study, learner, tmp_path, dtype):
    """The learner as the saved and re-loaded TorchScript controller."""
    meta = study[2]
    ckpt = _checkpoint(study, tmp_path, learner)
    path = save_controller(controller_from_checkpoint(ckpt, dtype=dtype), tmp_path / f"controller_{dtype}.pt".replace("torch.", ""))
    return load_controller(path, fs=meta["fs"], n_channels=meta["n_channels"])


def state_of(controller) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in controller.state_dict().items()}


def assert_same_state(before: dict[str, torch.Tensor], controller, names=None) -> None:
    after = controller.state_dict()
    for name in names or before:
        assert torch.equal(before[name], after[name]), name


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("name", list(LEARNERS))
def test_device_self_training_equals_the_offline_learner(study, tmp_path, name, dtype):
    recordings, days, _ = study
    learner = fit_day1(study, name)
    controller = device(study, learner, tmp_path, dtype)
    cal = calibration(days[1])  # the day's calibration windows, labels unused
    controller.renormalize(cal.features)
    minimum, _, scale = min_max_fit(cal.features)
    x = min_max_apply(cal.features, minimum, scale)
    index, labels = self_training_step(learner, x, THRESHOLD, CLASS_CAP)
    assert 0 < index.numel() < x.shape[0]

    got_index, got_labels = controller.pseudo_labels(cal.features, THRESHOLD, CLASS_CAP)
    assert torch.equal(got_index, index) and torch.equal(got_labels, labels)  # the same windows, the same labels
    # independently of select_confident: each added window's margin is above the threshold, its label the best score
    scores = learner.scores(x)[index].numpy()
    ranked = np.sort(scores, axis=1)
    assert (ranked[:, -1] - ranked[:, -2] > THRESHOLD).all()
    assert (learner.classes.numpy()[scores.argmax(1)] == labels.numpy()).all()

    assert controller.self_train(cal.features, THRESHOLD, CLASS_CAP) == index.numel()
    added = self_train_day(learner, Split(x, cal.labels, cal.repetitions), SelfTraining(THRESHOLD, CLASS_CAP))  # the scenario's step
    assert added.count == index.numel()
    assert float((controller.weights64[:, learner.classes] - learner.weights).abs().max()) < 1e-10
    assert float((torch.triu(controller.factor) - learner.factor).abs().max()) < 1e-10

    # the next ticks: a later day streamed through the adapted controller decides as the adapted learner
    test_day = recordings[2]
    raw, _, ticks = stream_decisions(controller, test_day)
    offline_x = min_max_apply(CHAIN.features(test_day).features, minimum, scale)
    assert torch.equal(raw, learner.predict(offline_x))
    tol = 1e-10 if dtype == torch.float64 else 1e-5
    assert float((ticks.double()[:, learner.classes] - learner.scores(offline_x)).abs().max()) < tol


def test_renormalize_changes_no_weights_and_is_calibrate(study, tmp_path):
    _, days, _ = study
    controller = device(study, fit_day1(study, "rf_rlsc"), tmp_path, torch.float32)
    before = state_of(controller)
    cal = calibration(days[1])
    controller.renormalize(cal.features)
    assert_same_state(before, controller, MODEL_STATE)  # factor, targets, weights bit-identical
    minimum, _, scale = min_max_fit(cal.features)
    assert torch.equal(controller.norm_min64, minimum) and torch.equal(controller.norm_scale64, scale)
    renormalized = state_of(controller)
    controller.calibrate(calibration(days[2]).features)
    controller.calibrate(cal.features)  # the old name: the same method
    assert_same_state(renormalized, controller)


def test_self_train_with_nothing_confident_changes_nothing(study, tmp_path):
    _, days, _ = study
    controller = device(study, fit_day1(study, "rlsc_forgetting"), tmp_path, torch.float32)
    cal = calibration(days[1])
    controller.renormalize(cal.features)
    before = state_of(controller)
    assert controller.self_train(cal.features, 1e9, CLASS_CAP) == 0  # no forgetting step either
    assert_same_state(before, controller)


def test_refused_self_training_input_changes_nothing(study, tmp_path):
    _, days, _ = study
    controller = device(study, fit_day1(study, "rf_rlsc"), tmp_path, torch.float32)
    cal = calibration(days[1]).features
    controller.renormalize(cal)
    before = state_of(controller)
    nan = cal.clone()
    nan[3, 2] = float("nan")
    refused = [
        ((nan, THRESHOLD, CLASS_CAP), r"Controller.self_train: 1 RMS values are NaN or infinite, the first in window 3; nothing was changed"),
        ((-cal, THRESHOLD, CLASS_CAP), r"Controller.self_train: expected raw RMS windows in \[0, fault_limit"),
        ((cal[:, :5], THRESHOLD, CLASS_CAP), r"Controller.self_train: expected non-empty \(n, channels\) RMS windows with channels = 64"),
        ((cal, -0.1, CLASS_CAP), r"select_confident: threshold must be >= 0"),
        ((cal, THRESHOLD, 0.0), r"select_confident: class_cap must be finite and > 0"),
        ((cal, THRESHOLD, float("inf")), r"Controller.self_train: threshold and class_cap must be finite numbers"),
        ((cal, float("nan"), CLASS_CAP), r"Controller.self_train: threshold and class_cap must be finite numbers"),
    ]
    for args, message in refused:
        with pytest.raises(Exception, match=message):
            controller.self_train(*args)
        assert_same_state(before, controller)


def test_export_packages_renormalize_and_say_why_they_cannot_self_train(study, tmp_path):
    _, days, _ = study
    learner = fit_day1(study, "rlsc")
    controller = device(study, learner, tmp_path, torch.float32)
    ckpt = tmp_path / "P01__0__incremental.pt"
    package = load_exported(save_exported(controller_from_checkpoint(ckpt), tmp_path / "c.pt2", "export", ckpt))
    before = {k: v.clone() for k, v in package.state.items()}
    cal = calibration(days[1]).features
    package.renormalize(cal)
    controller.renormalize(cal)
    assert torch.equal(package.norm_min64, controller.norm_min64) and torch.equal(package.norm_scale64, controller.norm_scale64)
    for name in ("factor", "targets", "weights64", "seen"):
        assert torch.equal(package.state[f"c.{name}"], before[f"c.{name}"]), name
    with pytest.raises(NotImplementedError, match="runs only in the TorchScript controller"):
        package.self_train(cal, THRESHOLD, CLASS_CAP)


def test_torch_export_cannot_express_the_selection(study, tmp_path):
    """Why there is no self-training program (formats.SELF_TRAIN_NOT_EXPORTED): the rule's data-dependent shapes."""
    controller = controller_from_checkpoint(_checkpoint(study, tmp_path))

    class Selection(torch.nn.Module):
        def forward(self, scores: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return select_confident(scores, THRESHOLD, CLASS_CAP)

    scores = controller.scores_of_features(calibration(study[1][1]).features).double()
    with pytest.raises(Exception, match="data-dependent"):
        torch.export.export(Selection(), (scores,), strict=False)


def test_the_parity_table_tool_agrees_on_small_data(study, tmp_path):
    """``python -m deltacl.export.parity`` (the README's numbers on real data), one row on small data."""
    recordings, days, _ = study
    row = day_pair(recordings, CHAIN, days, "rf_rlsc", 0, 1, torch.float32, THRESHOLD, CLASS_CAP, tmp_path)
    assert row["same selection"] and 0 < row["added"] < row["windows"] and row["max |dW|"] < 1e-10
    assert row["same decisions"] == 1.0 and row["max |dscore|"] < 1e-5 and row["ticks"] > 100
    assert markdown([row]).splitlines()[0].startswith("| learner | days | dtype |")
