"""The scripted controller's tick against a pipeline written separately with numpy / scipy.

The tick reads folded maps (RMS scale, min-max step and the random features' scale inside the
first map and the weights: ``Controller.tick_folded``); this reference does every step as the
textbook says (scipy's causal filter from the first sample's steady state, RMS of the last
``window`` samples, min-max, ``sqrt(2/M) cos(z Omega + phase)``, ``z W`` with the bias row,
``-inf`` for labels never trained), at other rates, channel counts and models, before and
after the device's own calibrate + update.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import torch

from deltacl.export.controller import Controller
from deltacl.learners import RFRLSC, RLSC
from deltacl.signal.chain import SignalChain


def reference_scores(raw, sos, window, hop, lo, hi, omega, phase, weights, seen) -> np.ndarray:
    """``(ticks with a full window, n_labels)`` scores of ``raw: (n, channels)``."""
    zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * raw[0][None, None, :]
    y, _ = scipy.signal.sosfilt(sos, raw, axis=0, zi=zi)
    span = np.where(hi > lo, hi - lo, 1.0)
    rows = []
    for end in range(window, raw.shape[0] + 1, hop):
        z = (np.sqrt(np.mean(y[end - window : end] ** 2, axis=0)) - lo) / span
        if omega is not None:
            z = np.sqrt(2.0 / omega.shape[1]) * np.cos(z @ omega + phase)
        if weights.shape[0] == z.shape[0] + 1:
            z = np.append(z, 1.0)
        s = z @ weights
        s[~seen] = -np.inf
        rows.append(s)
    return np.array(rows)


def stream(controller, raw: np.ndarray, hop: int) -> np.ndarray:
    out = []
    for k in range(raw.shape[0] // hop):
        _, _, scores = controller.step(torch.from_numpy(raw[k * hop : (k + 1) * hop]))
        if scores.numel():
            out.append(scores.double().numpy())
    return np.array(out)


def assert_close(got: np.ndarray, want: np.ndarray, tol: float) -> None:
    finite = np.isfinite(want)
    assert got.shape == want.shape and np.array_equal(np.isfinite(got), finite)
    assert np.abs(got[finite] - want[finite]).max() <= tol * max(1.0, np.abs(want[finite]).max())


@pytest.mark.parametrize(
    ("fs", "channels", "rff", "intercept"),
    [(2000.0, 16, True, False), (512.0, 8, True, True), (1000.0, 3, False, True), (250.0, 5, False, False)],
)
def test_the_tick_equals_a_separately_written_pipeline(fs: float, channels: int, rff: bool, intercept: bool) -> None:
    chain = SignalChain(mode="causal")
    window, hop = chain.window_samples(fs)
    rng = np.random.default_rng(int(fs) + channels)
    x, y = torch.from_numpy(rng.random((300, channels))), torch.from_numpy(np.arange(300) % 4)  # 4 of 6 labels trained
    model = RFRLSC(lam=0.05, gamma=0.7, n_features=40, seed=1, fit_intercept=intercept) if rff else RLSC(lam=0.05, fit_intercept=intercept)
    state = model.fit(x, y).state_dict()
    lo = torch.from_numpy(rng.random(channels) * 2)
    hi = lo + torch.from_numpy(rng.random(channels) * 30 + 1)
    sos = chain.sos(fs, 50.0)
    raw = rng.standard_normal((hop * 30, channels)) * 20.0
    omega = state["omega"].numpy() if rff else None
    phase = state["phase"].numpy() if rff else None
    for dtype, tol in ((torch.float64, 1e-10), (torch.float32, 1e-4)):
        controller = torch.jit.script(Controller(
            sos, fs, channels, window, hop, lo, hi, state.get("omega"), state.get("phase"), state["factor"], state["targets"],
            state["classes"], [f"g{i}" for i in range(6)], n_vote=3, dtype=dtype, fit_intercept=intercept,
        ))
        want = reference_scores(raw, sos.numpy(), window, hop, lo.numpy(), hi.numpy(), omega, phase, controller.weights64.numpy(), controller.seen.numpy())
        assert_close(stream(controller, raw, hop), want, tol)
        # the device's own daily steps: the folded maps follow the new statistics and weights
        feats = controller.features(torch.from_numpy(raw[: window + 20 * hop]))
        f = feats.numpy()
        controller.calibrate(feats)  # new statistics, the same weights
        controller.reset()
        want = reference_scores(raw, sos.numpy(), window, hop, f.min(0), f.max(0), omega, phase, controller.weights64.numpy(), controller.seen.numpy())
        assert_close(stream(controller, raw, hop), want, tol)
        controller.update(feats, torch.arange(feats.shape[0]) % 6)  # new weights: now all 6 labels are trained
        controller.reset()
        want = reference_scores(raw, sos.numpy(), window, hop, f.min(0), f.max(0), omega, phase, controller.weights64.numpy(), controller.seen.numpy())
        assert np.isfinite(want).all()
        assert_close(stream(controller, raw, hop), want, tol)
