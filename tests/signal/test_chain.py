"""RMS windows, min-max normalization and the whole offline chain."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import torch

from conftest import make_recording
from deltacl.errors import ConfigError
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats
from deltacl.signal.windows import RMSWindows, n_windows


def reference_rms(x: np.ndarray, window: int, hop: int) -> np.ndarray:
    starts = range(0, x.shape[0] - window + 1, hop)
    return np.stack([np.sqrt(np.mean(x[s : s + window] ** 2, axis=0)) for s in starts])


def test_rms_matches_a_direct_loop():
    x = np.random.default_rng(0).standard_normal((4000, 6))
    got = RMSWindows(400, 100)(torch.from_numpy(x)).numpy()
    assert got.shape == (37, 6)  # (2000 - 200) / 50 + 1 windows of a DELTA repetition
    assert np.allclose(got, reference_rms(x, 400, 100), rtol=1e-12)
    assert n_windows(4000, 400, 100) == 37 and n_windows(399, 400, 100) == 0


def test_rms_window_longer_than_signal_is_a_config_error():
    with pytest.raises(ConfigError, match="preprocessing.window"):
        RMSWindows(400, 100)(torch.zeros(300, 2))


def test_chain_matches_scipy_per_repetition():
    rec = make_recording(n_classes=2, n_repetitions=3, rep_samples=1000, fs=1000.0)
    chain = SignalChain(mode="zero_phase", band_high=450.0)
    feats = chain.features(rec)
    sos = chain.sos(rec.fs, rec.powerline).numpy()
    expected = []
    for seg, x in rec.iter_segments():
        filtered = scipy.signal.sosfiltfilt(sos, x.numpy().astype(np.float64), axis=0)
        expected.append(reference_rms(filtered, 200, 50))
    assert feats.features.shape == (2 * 3 * 17, 4)
    assert np.allclose(feats.features.numpy(), np.concatenate(expected), rtol=1e-6)
    assert feats.labels.tolist() == sum([[c] * 17 * 3 for c in range(2)], [])
    assert feats.repetitions.tolist() == sum([[r] * 17 for _ in range(2) for r in range(3)], [])


def test_causal_chain_filters_each_run_from_its_steady_state():
    rec = make_recording(n_classes=2, n_repetitions=2, rep_samples=800, fs=1000.0)
    chain = SignalChain(mode="causal", band_high=450.0)
    sos = chain.sos(rec.fs, rec.powerline).numpy()
    filtered = chain.filtered(rec).numpy()
    for start, stop in rec.runs():
        x = rec.emg[start:stop].numpy().astype(np.float64)
        zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
        ref, _ = scipy.signal.sosfilt(sos, x, axis=0, zi=zi)
        assert np.allclose(filtered[start:stop], ref, rtol=1e-6, atol=1e-9)


def test_windows_never_straddle_repetitions():
    # One continuous run holding two repetitions of 500 samples each: windows stay inside each.
    rec = make_recording(n_classes=1, n_repetitions=2, rep_samples=500, fs=1000.0)
    rec = type(rec)(**{**{f: getattr(rec, f) for f in ("subject", "day", "emg", "labels", "repetitions", "fs", "powerline", "class_names")}, "run_starts": (0,)})
    feats = SignalChain(band_high=450.0).features(rec)
    assert len(feats) == 2 * n_windows(500, 200, 50)


def test_window_longer_than_a_repetition_is_refused():
    rec = make_recording(rep_samples=150, fs=1000.0)
    with pytest.raises(ConfigError, match="window_ms"):
        SignalChain(band_high=450.0).features(rec)


def test_window_must_be_whole_samples():
    with pytest.raises(ConfigError, match="hop_ms"):
        SignalChain(hop_ms=50.3).window_samples(1000.0)


def test_unknown_mode_is_refused():
    with pytest.raises(ConfigError, match="preprocessing.mode"):
        SignalChain(mode="acausal")


def test_minmax_maps_fit_data_to_unit_range_and_keeps_outliers():
    x = torch.tensor([[1.0, 10.0], [3.0, 20.0], [2.0, 15.0]])
    stats = MinMaxStats.fit(x)
    y = stats.apply(x)
    assert torch.allclose(y.min(0).values, torch.zeros(2)) and torch.allclose(y.max(0).values, torch.ones(2))
    assert torch.allclose(stats.apply(torch.tensor([[5.0, 0.0]])), torch.tensor([[2.0, -1.0]]))  # not clipped


def test_minmax_dead_channel_warns_and_maps_to_zero():
    x = torch.tensor([[1.0, 7.0], [3.0, 7.0]])
    with pytest.warns(UserWarning, match=r"channels \[1\]"):
        stats = MinMaxStats.fit(x, "day 3")
    assert stats.dead_channels() == [1]
    assert torch.equal(stats.apply(x)[:, 1], torch.zeros(2))
