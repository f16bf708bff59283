"""The exported controller under sensor faults and bad daily calibrations (issue 11).

Fault policy (``deltacl/export/controller.py``): a NaN / Inf / out-of-range sample is held
(never enters the filter), counted in ``n_faults``; while the RMS window holds one the hand
gets the safe gesture; the controller recovers by itself. ``calibrate`` / ``features`` /
``update`` refuse bad input before touching any state.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from deltacl import testing as rel
from deltacl.data.synthetic import SyntheticDelta
from deltacl.errors import ConfigError
from deltacl.export.build import controller_from_checkpoint, load_controller, save_controller
from deltacl.export.controller import Controller
from deltacl.learners import RFRLSC
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats

STREAM_CASES = rel.stream_fault_cases()
CALIBRATION_CASES = rel.calibration_cases()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return rel.controller_checkpoint(tmp_path_factory.mktemp("ctrl") / "S1__0__incremental.pt")


@pytest.fixture(scope="module")
def emg():
    return rel.controller_emg(6000, seed=3)[0]


def scripted(checkpoint, **kw):
    return torch.jit.script(controller_from_checkpoint(checkpoint, **kw))


@pytest.mark.parametrize("case", list(STREAM_CASES))
def test_a_stream_fault_is_held_counted_and_forgotten_within_a_window(checkpoint, emg, case):
    clean = rel.stream_controller(scripted(checkpoint), emg)
    faulty, faulted = STREAM_CASES[case](emg)
    controller = scripted(checkpoint)
    report = rel.compare_fault_stream(controller, clean, rel.stream_controller(controller, faulty), faulted)
    assert report["nonfinite_ticks"] == 0, report
    assert report["faulted_not_safe"] == 0, report
    assert report["differ_outside"] == 0, report
    assert report["n_faults"] == report["injected"], report


def test_one_1e30_sample_no_longer_disturbs_the_next_seconds(checkpoint, emg):
    """Before: a 1e30 sample moved the decisions for ~10 s; now exactly one window (+ vote) is affected."""
    clean = rel.stream_controller(scripted(checkpoint), emg)
    faulty = emg.clone()
    faulty[1000, 2] = 1e30
    got = rel.stream_controller(scripted(checkpoint), faulty)
    scores = [(a - b).abs().max().item() for a, b in zip(clean.scores[60:], got.scores[60:])]  # from 1 s after the fault
    assert max(scores) < 1e-3


def test_the_safe_gesture_is_configurable_and_by_name(checkpoint, emg):
    controller = scripted(checkpoint, safe_gesture="open")
    assert controller.safe_gesture == 2
    faulty = emg.clone()
    faulty[2011, 0] = float("nan")
    got = rel.stream_controller(controller, faulty)
    window = rel.fault_window_ticks([(2011, 0)], controller.hop, controller.n_blocks)
    assert {got.gestures[t] for t in window} == {2} and {got.raw[t] for t in window} == {2}
    assert controller.n_fault_ticks == len(window) and controller.faulted is False
    with pytest.raises(ConfigError, match="safe_gesture"):
        controller_from_checkpoint(checkpoint, safe_gesture="wave")


def test_fault_counters_are_attributes_of_the_loaded_file(checkpoint, emg, tmp_path):
    path = save_controller(controller_from_checkpoint(checkpoint, fault_limit=5000.0), tmp_path / "c.pt")
    controller = load_controller(path)
    assert controller.fault_limit == 5000.0 and controller.n_faults == 0
    faulty = emg.clone()
    faulty[3000:3004, 1] = 6000.0  # in float range, beyond this device's limit
    rel.stream_controller(controller, faulty)
    assert controller.n_faults == 4
    controller.reset()
    assert controller.n_faults == 4  # a lifetime diagnostic: reset() forgets the signal, not the count


def _windows(n: int = 40, seed: int = 1) -> torch.Tensor:
    return torch.rand(n, rel.CTRL_CH, dtype=torch.float64, generator=torch.Generator().manual_seed(seed)) * 30 + 5


@pytest.mark.parametrize("case", list(CALIBRATION_CASES))
def test_a_refused_daily_call_leaves_the_controller_bit_identical(checkpoint, emg, case):
    controller = scripted(checkpoint)
    rel.stream_controller(controller, emg[:1000])  # some filter state, votes and counters to keep
    before = rel.controller_state(controller)
    with pytest.raises(Exception) as refused:
        CALIBRATION_CASES[case](controller)
    assert re.match(r"builtins\.(ValueError|RuntimeError): Controller\.\w+: ", str(refused.value).strip().splitlines()[-1])
    assert rel.same_state(before, rel.controller_state(controller))
    # and the next valid update is exactly a clean controller's
    fresh = scripted(checkpoint)
    rel.stream_controller(fresh, emg[:1000])
    labels = torch.arange(40) % len(rel.CTRL_CLASSES)
    for c in (controller, fresh):
        c.calibrate(_windows())
        c.update(_windows(seed=2), labels)
    assert torch.equal(controller.factor, fresh.factor) and torch.equal(controller.weights64, fresh.weights64)
    assert torch.equal(controller.targets, fresh.targets) and torch.equal(controller.norm_min64, fresh.norm_min64)


def test_refusals_say_what_was_wrong(checkpoint):
    controller = scripted(checkpoint)
    labels = torch.arange(40) % 4
    nan = _windows()
    nan[3, 1] = float("nan")
    with pytest.raises(Exception, match=r"Controller.update: 1 RMS values are NaN or infinite, the first in window 3"):
        controller.update(nan, labels)
    with pytest.raises(Exception, match=r"expected integer labels \(int64, int32, int16 or int8\), got uint8"):
        controller.update(_windows(), labels.to(torch.uint8))
    with pytest.raises(Exception, match=r"Controller.step: expected real samples .* got complex64"):
        controller.step(torch.zeros(controller.hop, rel.CTRL_CH, dtype=torch.complex64))
    segment = rel.controller_emg(2000)[0]
    segment[700, 3] = float("inf")
    with pytest.raises(Exception, match=r"Controller.features: the segment holds 1 faulted samples .* the first at sample 700"):
        controller.features(segment)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.int32])
def test_only_float32_and_float64_ticks(checkpoint, dtype):
    with pytest.raises(ConfigError, match="export.dtype.*float32"):
        controller_from_checkpoint(checkpoint, dtype=dtype)
    eager = controller_from_checkpoint(checkpoint)
    with pytest.raises(ValueError, match="dtype must be torch.float32 or torch.float64"):
        Controller(
            sos=eager.filter.sos, fs=eager.fs, n_channels=eager.n_channels, window=eager.window, hop=eager.hop,
            norm_min=eager.norm_min64, norm_max=eager.norm_min64 + 1, omega=eager.omega64, phase=eager.phase64,
            factor=eager.factor, targets=eager.targets, classes=torch.arange(4), class_names=eager.class_names, dtype=dtype,
        )


# -- the acceptance stream: a synthetic day with faults every minute ---------------------------
@pytest.fixture(scope="module")
def day_controller(tmp_path_factory):
    """RF-RLSC on the causal features of one synthetic DELTA-like day (140 s at 1 kHz) and that day."""
    root = tmp_path_factory.mktemp("day")
    day = SyntheticDelta(cache_dir=root / "cache", n_days=1, fs=1000.0, repetition_s=2.0, n_repetitions=10, subjects=["P01"]).load_subject("P01")[0]
    chain = SignalChain(mode="causal", band_high=450.0)
    feats = chain.features(day)
    stats = MinMaxStats(feats.features.min(0).values, feats.features.max(0).values)
    model = RFRLSC(lam=0.01, gamma=0.5, n_features=96, seed=2).fit(stats.apply(feats.features), feats.labels)
    payload = {
        "fs": day.fs, "powerline": day.powerline, "n_channels": day.emg.shape[1], "class_names": list(day.class_names), "learner": "rf_rlsc",
        "state": model.state_dict(), "norm_min": stats.minimum, "norm_max": stats.maximum,
        "chain": {k: (list(v) if isinstance(v, tuple) else v) for k, v in chain.describe().items()},
    }
    torch.save(payload, root / "S__0__incremental.pt")
    path = save_controller(controller_from_checkpoint(root / "S__0__incremental.pt"), root / "controller.pt")
    return path, day


def test_a_day_with_a_nan_an_inf_burst_and_a_1e30_every_minute(day_controller):
    path, day = day_controller
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        clean = rel.stream_controller(load_controller(path), day.emg)
        faulty, faulted = rel.inject_faults(day.emg, every=int(60 * day.fs))
        controller = load_controller(path)
        got = rel.stream_controller(controller, faulty)
    finally:
        torch.set_num_threads(threads)
    report = rel.compare_fault_stream(controller, clean, got, faulted)
    print(f"\nfault day: {report}")  # the measurement (timing is not asserted: bench controller)
    assert report["ticks"] == 2800 and report["injected"] == 2 * (1 + 30 + 1)
    assert report["nonfinite_ticks"] == 0
    assert report["faulted_not_safe"] == 0
    assert report["differ_outside"] == 0
    assert report["n_faults"] == report["injected"]
    assert report["fault_ticks"] == 2 * 3 * controller.n_blocks  # every faulted window fell back to rest


# -- intercept: the learner's [z, 1] features (the lead's RLSC change), solved independently here
def _intercept_state(x: np.ndarray, y: np.ndarray, lam: float, n_labels: int, omega=None, phase=None) -> dict:
    """RLSC on ``[phi(x), 1]`` in numpy: ``R = chol(Phi^T Phi + lam I)``, ``b = Phi^T Y``."""
    phi = x if omega is None else np.sqrt(2.0 / omega.shape[1]) * np.cos(x @ omega + phase)
    phi = np.hstack([phi, np.ones((len(x), 1))])
    gram = phi.T @ phi + lam * np.eye(phi.shape[1])
    targets = phi.T @ np.eye(n_labels)[y]
    state = {"factor": torch.from_numpy(np.linalg.cholesky(gram).T.copy()), "targets": torch.from_numpy(targets), "classes": torch.arange(n_labels),
             "forgetting": torch.tensor(1.0, dtype=torch.float64), "fit_intercept": torch.tensor(True), "lam": torch.tensor(lam)}
    if omega is not None:
        state |= {"omega": torch.from_numpy(omega), "phase": torch.from_numpy(phase)}
    return state


@pytest.mark.parametrize("rff", [False, True], ids=["rlsc", "rf_rlsc"])
def test_intercept_scores_and_device_update_match_an_independent_solve(checkpoint, tmp_path, rff):
    rng = np.random.default_rng(0)
    base = torch.load(checkpoint, weights_only=True)
    lo, hi = base["norm_min"].numpy(), base["norm_max"].numpy()
    raw = lo + (hi - lo) * rng.uniform(0, 1.2, (200, rel.CTRL_CH))
    y = rng.integers(0, 4, 200)
    omega = rng.normal(0, 1.0, (rel.CTRL_CH, 24)) if rff else None
    phase = rng.uniform(0, 2 * np.pi, 24) if rff else None
    x = (raw - lo) / (hi - lo)
    state = _intercept_state(x[:120], y[:120], 0.1, 4, omega, phase)
    torch.save({**base, "state": state}, tmp_path / "S__0__incremental.pt")
    controller = torch.jit.script(controller_from_checkpoint(tmp_path / "S__0__incremental.pt", dtype=torch.float64))
    assert controller.fit_intercept and controller.factor.shape == (x.shape[1] + 1 if not rff else 25,) * 2

    def np_scores(st, feats):
        w = np.linalg.solve(st["factor"].numpy().T @ st["factor"].numpy(), st["targets"].numpy())
        phi = feats if omega is None else np.sqrt(2.0 / omega.shape[1]) * np.cos(feats @ omega + phase)
        return np.hstack([phi, np.ones((len(feats), 1))]) @ w

    got = controller.scores_of_features(torch.from_numpy(raw)).numpy()
    assert np.abs(got - np_scores(state, x)).max() < 1e-9
    # on-device update with the rest (same normalization): equals RLSC re-solved on all 200 in numpy
    controller.update(torch.from_numpy(raw[120:]), torch.from_numpy(y[120:]))
    full = _intercept_state(x, y, 0.1, 4, omega, phase)
    assert np.abs(controller.scores_of_features(torch.from_numpy(raw)).numpy() - np_scores(full, x)).max() < 1e-8
    assert np.abs(controller.factor.numpy().T @ controller.factor.numpy() - full["factor"].numpy().T @ full["factor"].numpy()).max() < 1e-8
