"""The filter design and the filter's one-step maps, written in numpy, against scipy.signal."""

import subprocess
import sys

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.signal.design import design_bandpass, design_notch
from deltacl.signal.sos import SOSFilter, _state_space, _steady_state


def response(sos: np.ndarray, n: int = 4096) -> np.ndarray:
    """``H(e^{iw})`` on ``n`` frequencies in [0, pi), written here (not scipy's sosfreqz)."""
    z = np.exp(-1j * np.linspace(0.0, np.pi, n, endpoint=False))[:, None]  # z^-1
    num = sos[:, 0] + sos[:, 1] * z + sos[:, 2] * z**2
    den = sos[:, 3] + sos[:, 4] * z + sos[:, 5] * z**2
    return np.prod(num / den, axis=1)


def butter(order: int, low: float, high: float | None, fs: float) -> np.ndarray:
    if high is None:
        return scipy.signal.butter(order, low, btype="highpass", fs=fs, output="sos")
    return scipy.signal.butter(order, [low, high], btype="bandpass", fs=fs, output="sos")


def rows(sos: np.ndarray) -> np.ndarray:
    return sos[np.lexsort(sos.T[::-1])]


@settings(max_examples=150, deadline=None)
@given(
    fs=st.sampled_from([250.0, 512.0, 1000.0, 1024.0, 2000.0, 4000.0]),
    order=st.integers(1, 8),
    low_frac=st.floats(0.002, 0.4),
    width_frac=st.one_of(st.none(), st.floats(0.05, 0.95)),
)
def test_butterworth_is_scipys_filter(fs, order, low_frac, width_frac):
    low = low_frac * fs
    high = None if width_frac is None else low + width_frac * (0.4999 * fs - low)
    ours, ref = design_bandpass(low, high, order, fs), butter(order, low, high, fs)
    assert ours.shape == ref.shape
    # the same poles, section by section (the denominators), and the same transfer function;
    # the pairing of zeros may differ (odd-order high-pass), each a factorization of it
    np.testing.assert_allclose(rows(ours[:, 3:]), rows(ref[:, 3:]), rtol=1e-9, atol=1e-12)
    h, h_ref = response(ours), response(ref)
    np.testing.assert_allclose(h, h_ref, rtol=0, atol=1e-9 * np.abs(h_ref).max())
    if width_frac is not None or order % 2 == 0:  # then the sections are scipy's, one for one
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("fs", [250.0, 1000.0, 2000.0])
@pytest.mark.parametrize("freq", [50.0, 60.0])
@pytest.mark.parametrize("quality", [0.7, 5.0, 30.0, 200.0])
def test_notch_is_scipys_iirnotch(fs, freq, quality):
    ref = scipy.signal.tf2sos(*scipy.signal.iirnotch(freq, quality, fs=fs))
    np.testing.assert_allclose(design_notch(freq, quality, fs), ref, rtol=1e-12, atol=1e-14)


def test_the_paper_filters_are_scipys_coefficients():
    fs = 2000.0
    np.testing.assert_allclose(design_bandpass(20.0, 500.0, 4, fs), butter(4, 20.0, 500.0, fs), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(design_notch(50.0, 30.0, fs), scipy.signal.tf2sos(*scipy.signal.iirnotch(50.0, 30.0, fs=fs)), rtol=1e-12, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(order=st.integers(1, 6), seed=st.integers(0, 10**6), notch=st.booleans())
def test_one_step_maps_and_steady_state_are_scipys(order, seed, notch):
    rng = np.random.default_rng(seed)
    fs = 1000.0
    low = rng.uniform(1.0, 100.0)
    sos = design_bandpass(low, rng.uniform(low + 20.0, 480.0), order, fs)
    if notch:
        sos = np.concatenate([design_notch(50.0, rng.uniform(2.0, 50.0), fs), sos])
    n = sos.shape[0]
    a, b, c, d = _state_space(sos)
    for j in range(2 * n):
        zi = np.zeros(2 * n)
        zi[j] = 1.0
        y, zf = scipy.signal.sosfilt(sos, np.zeros(1), zi=zi.reshape(n, 2))
        np.testing.assert_allclose(a[:, j], zf.reshape(-1), rtol=1e-13, atol=1e-15)
        assert c[j] == pytest.approx(y[0], rel=1e-13, abs=1e-15)
    y, zf = scipy.signal.sosfilt(sos, np.ones(1), zi=np.zeros((n, 2)))
    np.testing.assert_allclose(b, zf.reshape(-1), rtol=1e-13, atol=1e-15)
    assert d == pytest.approx(y[0], rel=1e-13)
    np.testing.assert_allclose(_steady_state(a, b), scipy.signal.sosfilt_zi(sos).reshape(-1), rtol=1e-9, atol=1e-12)


def test_a_section_with_a0_other_than_one_is_refused():
    sos = design_bandpass(20.0, 400.0, 2, 1000.0)
    sos[1] *= 2.0
    with pytest.raises(ValueError, match=r"a0\) must be 1"):
        SOSFilter(sos)


def test_a_cold_run_of_the_chain_does_not_import_scipy_signal():
    # the reason the design is written here: importing scipy.signal costs 0.6-1.6 s of start-up
    code = (
        "import sys; sys.path.insert(0, 'tests')\n"
        "from conftest import make_recording\n"
        "from deltacl.signal.chain import SignalChain\n"
        "f = SignalChain().features(make_recording(fs=2000.0))\n"
        "assert f.features.shape[0] > 0\n"
        "print('scipy.signal' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr
