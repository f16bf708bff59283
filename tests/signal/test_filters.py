"""Torch signal modules against scipy.signal (the reference)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.errors import ConfigError
from deltacl.signal.design import design_bandpass, design_notch
from deltacl.signal.sos import SOSFilter, cascade

FS = 2000.0


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.fixture(scope="module")
def emg() -> np.ndarray:
    rng = np.random.default_rng(1)
    t = np.arange(3000) / FS
    hum = 30 * np.sin(2 * np.pi * 50 * t)[:, None]
    return rng.standard_normal((3000, 5)) * 20 + hum + 9000.0  # DC offset like real ADC data


@pytest.mark.parametrize(
    "sos",
    [
        design_bandpass(20, 500, 4, FS),
        design_notch(50, 30, FS),
        cascade(design_notch(50, 30, FS), design_bandpass(20, 500, 4, FS)),
        design_bandpass(20, 450, 2, 1000.0),
    ],
    ids=["bandpass", "notch", "notch+bandpass", "bandpass-1kHz-order2"],
)
class TestAgainstScipy:
    def test_causal_equals_sosfilt(self, sos, emg):
        y, _ = SOSFilter(sos).causal(torch.from_numpy(emg))
        assert rel_err(y.numpy(), scipy.signal.sosfilt(sos, emg, axis=0)) < 1e-6

    def test_causal_with_initial_state_equals_sosfilt_zi(self, sos, emg):
        filt = SOSFilter(sos)
        x = torch.from_numpy(emg)
        y, zf = filt.causal(x, filt.initial_state(x[0]))
        zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * emg[0][None, None, :]
        ref, ref_zf = scipy.signal.sosfilt(sos, emg, axis=0, zi=zi)
        assert rel_err(y.numpy(), ref) < 1e-6
        assert rel_err(zf.numpy().reshape(ref_zf.shape), ref_zf) < 1e-6

    def test_zero_phase_equals_sosfiltfilt(self, sos, emg):
        y = SOSFilter(sos).zero_phase(torch.from_numpy(emg))
        assert rel_err(y.numpy(), scipy.signal.sosfiltfilt(sos, emg, axis=0)) < 1e-6


def test_designs_match_scipy():
    b, a = scipy.signal.iirnotch(50, 30, fs=FS)
    notch = design_notch(50, 30, FS)
    w, h_ref = scipy.signal.freqz(b, a, worN=512, fs=FS)
    _, h = scipy.signal.sosfreqz(notch, worN=512, fs=FS)
    assert np.allclose(h, h_ref, atol=1e-10)
    assert np.allclose(design_bandpass(20, 500, 4, FS), scipy.signal.butter(4, [20, 500], "bandpass", fs=FS, output="sos"))


@settings(max_examples=40, deadline=None)
@given(cuts=st.lists(st.integers(min_value=1, max_value=599), max_size=6, unique=True), block=st.sampled_from([1, 7, 32, 100]))
def test_causal_chunked_equals_one_pass(cuts, block):
    sos = cascade(design_notch(50, 30, FS), design_bandpass(20, 500, 4, FS))
    filt = SOSFilter(sos, block=block)
    x = torch.from_numpy(np.random.default_rng(0).standard_normal((600, 3)))
    whole, whole_state = filt.causal(x)
    state, pieces = None, []
    bounds = [0, *sorted(cuts), 600]
    for a, b in zip(bounds[:-1], bounds[1:]):
        y, state = filt.causal(x[a:b], state)
        pieces.append(y)
    assert torch.allclose(torch.cat(pieces), whole, rtol=0, atol=1e-10)
    assert torch.allclose(state, whole_state, rtol=0, atol=1e-10)


def test_block_length_does_not_change_the_result(emg):
    sos = design_bandpass(20, 500, 4, FS)
    x = torch.from_numpy(emg)
    ref, _ = SOSFilter(sos, block=1).causal(x)
    for block in (5, 64, 100, 333):
        y, _ = SOSFilter(sos, block=block).causal(x)
        assert torch.allclose(y, ref, rtol=0, atol=1e-9 * float(ref.abs().max()))


def test_steady_state_start_removes_dc_transient():
    filt = SOSFilter(design_bandpass(20, 500, 4, FS))
    x = torch.full((400, 2), 9000.0, dtype=torch.float64)
    y, _ = filt.causal(x, filt.initial_state(x[0]))
    assert float(y.abs().max()) < 1e-6
    y0, _ = filt.causal(x)
    assert float(y0.abs().max()) > 100  # from zero state the offset rings


@pytest.mark.parametrize(
    "call, key",
    [
        (lambda: design_bandpass(20, 500, 4, 1000.0), "preprocessing.chain.band_high"),
        (lambda: design_bandpass(20, 600, 4, 1000.0), "preprocessing.chain.band_high"),
        (lambda: design_bandpass(0, 400, 4, 1000.0), "preprocessing.chain.band_low"),
        (lambda: design_bandpass(300, 200, 4, 1000.0), "preprocessing.chain.band_low"),
        (lambda: design_bandpass(20, 400, 0, 1000.0), "preprocessing.chain.band_order"),
        (lambda: design_notch(60, 30, 100.0), "dataset.powerline"),
        (lambda: design_notch(50, 0, 1000.0), "preprocessing.chain.notch_quality"),
    ],
)
def test_impossible_designs_raise_with_the_key(call, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        call()


def test_zero_phase_refuses_too_short_input():
    filt = SOSFilter(design_bandpass(20, 500, 4, FS))
    with pytest.raises(ValueError, match="edge padding"):
        filt.zero_phase(torch.zeros(filt.padlen, 1, dtype=torch.float64))


@settings(max_examples=30, deadline=None)
@given(
    order=st.integers(min_value=1, max_value=4),
    block=st.sampled_from([1, 3, 32, 100]),
    n=st.integers(min_value=1, max_value=400),
    seed=st.integers(min_value=0, max_value=2**16),
)
def test_full_block_and_causal_equal_sosfilt_from_any_state(order, block, n, seed):
    """The fused block map ([y; s'] = [O; A^N] s + [T; K] x) equals scipy's recursion from a random state."""
    sos = cascade(design_notch(50, 30, FS), design_bandpass(20, 450, order, FS))
    filt = SOSFilter(sos, block=block)
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 2))
    zi = rng.standard_normal((filt.n_sections, 2, 2))
    ref, ref_zf = scipy.signal.sosfilt(sos, x, axis=0, zi=zi)
    state = torch.from_numpy(zi.reshape(filt.state_size, 2).copy())
    y, zf = filt.causal(torch.from_numpy(x), state)
    scale = max(1.0, float(np.abs(ref).max()))
    assert np.abs(y.numpy() - ref).max() < 1e-9 * scale
    assert np.abs(zf.numpy().reshape(ref_zf.shape) - ref_zf).max() < 1e-9 * scale
    if n >= block:  # one full block through full_block, as the controller's tick
        y1, s1 = filt.full_block(torch.from_numpy(x[:block]), state)
        ref1, ref1_zf = scipy.signal.sosfilt(sos, x[:block], axis=0, zi=zi)
        assert np.abs(y1.numpy() - ref1).max() < 1e-9 * scale
        assert np.abs(s1.numpy().reshape(ref1_zf.shape) - ref1_zf).max() < 1e-9 * scale
