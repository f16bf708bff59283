"""Filter design: the powerline notch and the Butterworth band-pass (or high-pass), as SOS arrays.

The textbook designs of ``scipy.signal.iirnotch`` and ``scipy.signal.butter(..., output="sos")``
in a few lines of numpy, because importing ``scipy.signal`` costs a cold run 0.6-1.6 s (it pulls
in ``scipy.stats``), more than designing and filtering take together:

* notch: the second-order notch with a -3 dB width of ``freq / quality`` (``iirnotch``);
* Butterworth: the analog prototype's poles ``-exp(i pi (2j - N + 1) / 2N)``, the low-pass to
  band-pass (or high-pass) transform at the pre-warped edges ``4 tan(pi W / 2)`` (``W`` in
  units of Nyquist), the bilinear transform at ``fs = 2``, and second-order sections pairing
  each pole pair with its nearest zeros, the pole pair nearest the unit circle last
  (scipy's ``zpk2sos`` with its default ``pairing="nearest"``).

``tests/signal/test_design.py`` checks the coefficients against ``scipy.signal`` over orders,
bands and rates. Filtering runs in torch (:mod:`deltacl.signal.sos`). Impossible settings raise
:class:`~deltacl.errors.ConfigError` naming the config key (``preprocessing.chain.*``).

Example:
    >>> design_bandpass(20.0, 450.0, 4, fs=1000.0).shape
    (4, 6)
    >>> design_bandpass(20.0, None, 4, fs=1000.0).shape  # high-pass only
    (2, 6)
    >>> design_bandpass(20.0, 500.0, 4, fs=1000.0)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: preprocessing.chain.band_high: expected a band edge below Nyquist (fs/2 = 500.0 Hz), got 500.0
"""

from __future__ import annotations

import numpy as np

from deltacl.errors import ConfigError


#: the config keys of the chain's filter settings (``conf/preprocessing/*.yaml``)
CHAIN = "preprocessing.chain"


def design_notch(freq: float, quality: float, fs: float, freq_key: str = "dataset.powerline", quality_key: str = f"{CHAIN}.notch_quality", check_only: bool = False) -> np.ndarray | None:
    """``(1, 6)`` SOS of a second-order IIR notch at ``freq`` Hz (``scipy.signal.iirnotch``);
    ``check_only``: only raise what the design would (``None``)."""
    if not 0 < freq < fs / 2:
        raise ConfigError(freq_key, f"a notch (mains) frequency in (0, fs/2 = {fs / 2} Hz), or no notch ({quality_key}=null)", freq)
    if isinstance(quality, bool) or not 0 < quality < float("inf"):
        raise ConfigError(quality_key, "a finite quality factor > 0 (null disables the notch)", quality)
    if check_only:
        return None
    w0 = 2.0 * np.pi * freq / fs
    # the -3 dB band edges lie freq / quality apart: beta = tan(bandwidth / 2) (gain 1/sqrt 2)
    beta = np.tan(w0 / quality / 2.0)
    gain = 1.0 / (1.0 + beta)
    cos = np.cos(w0)
    return np.array([[gain, -2.0 * gain * cos, gain, 1.0, -2.0 * gain * cos, 2.0 * gain - 1.0]])


def design_bandpass(low: float, high: float | None, order: int, fs: float, key: str = f"{CHAIN}.band", check_only: bool = False) -> np.ndarray | None:
    """SOS of a Butterworth band-pass ``low``-``high`` Hz (``(order, 6)``), or of a high-pass at
    ``low`` Hz when ``high`` is ``None`` (``(ceil(order / 2), 6)``), by ``scipy.signal.butter``;
    ``check_only``: only raise what the design would (``None``)."""
    if isinstance(low, bool) or not 0 < low < fs / 2:
        raise ConfigError(f"{key}_low", f"a lower band edge in (0, fs/2 = {fs / 2} Hz)", low)
    if isinstance(order, bool) or int(order) != order or order < 1:
        raise ConfigError(f"{key}_order", "an integer filter order >= 1", order)
    if high is not None and (isinstance(high, bool) or not high < fs / 2):
        raise ConfigError(f"{key}_high", f"a band edge below Nyquist (fs/2 = {fs / 2} Hz)", high)
    if high is not None and not low < high:
        raise ConfigError(f"{key}_low", f"a lower edge below the upper edge ({high} Hz)", low)
    if check_only:
        return None
    order = int(order)
    prototype = -np.exp(1j * np.pi * np.arange(-order + 1, order, 2) / (2 * order))  # analog, cutoff 1 rad/s
    warped = [4.0 * np.tan(np.pi * edge / fs) for edge in ((low,) if high is None else (low, high))]  # at fs = 2
    if high is None:  # s -> w / s: N zeros at s = 0
        poles, zeros = warped[0] / prototype, np.zeros(order)
        gain = float(np.real(1.0 / np.prod(-prototype)))
    else:  # s -> (s^2 + w0^2) / (bw s): N zeros at s = 0, 2N poles
        width, center = warped[1] - warped[0], np.sqrt(warped[0] * warped[1])
        half = prototype * width / 2.0
        root = np.sqrt(half**2 - center**2)
        poles, zeros = np.concatenate([half + root, half - root]), np.zeros(order)
        gain = width**order
    # bilinear at fs = 2 (4 = 2 fs): s -> z = (4 + s) / (4 - s); the missing zeros go to z = -1
    digital_poles = (4.0 + poles) / (4.0 - poles)
    digital_zeros = np.concatenate([(4.0 + zeros) / (4.0 - zeros), -np.ones(len(poles) - len(zeros))])
    gain *= float(np.real(np.prod(4.0 - zeros) / np.prod(4.0 - poles)))
    return _sections(digital_zeros.real, digital_poles, gain)


def _sections(zeros: np.ndarray, poles: np.ndarray, gain: float) -> np.ndarray:
    """``(ceil(n / 2), 6)`` SOS of real ``zeros (n,)``, conjugate-paired ``poles (n,)`` and ``gain``.

    Each pole pair (a complex pole and its conjugate, or two real poles) is paired with the
    real zeros nearest its first pole; pairs are taken nearest the unit circle first and put
    last, with the gain in the first section.
    """
    poles = list(poles[poles.imag >= 0])  # one of each conjugate pair, and the real poles
    zeros = list(zeros)
    rows = []
    while poles:
        first = min(poles, key=lambda p: abs(1.0 - abs(p)))
        poles.remove(first)
        if abs(first.imag) > 0:
            a = [1.0, -2.0 * first.real, abs(first) ** 2]
            count = 2
        else:
            real = [p for p in poles if p.imag == 0]
            if real:
                second = min(real, key=lambda p: abs(1.0 - abs(p)))
                poles.remove(second)
                a, count = [1.0, -(first.real + second.real), first.real * second.real], 2
            else:
                a, count = [1.0, -first.real, 0.0], 1
        chosen = []
        for _ in range(count):
            if zeros:
                nearest = min(zeros, key=lambda z: abs(z - first))
                zeros.remove(nearest)
                chosen.append(nearest)
        b = np.poly(chosen) if chosen else np.ones(1)
        rows.append(np.concatenate([b, np.zeros(3 - len(b)), a]))
    sos = np.array(rows[::-1])
    sos[0, :3] *= gain
    return sos
