"""Filter design: the powerline notch and the Butterworth band-pass, as SOS arrays.

Coefficients come from ``scipy.signal`` (the reference implementation); filtering itself
runs in torch (:mod:`deltacl.signal.sos`). Impossible settings raise
:class:`~deltacl.errors.ConfigError` naming the config key.

Example:
    >>> design_bandpass(20.0, 450.0, 4, fs=1000.0).shape
    (4, 6)
    >>> design_bandpass(20.0, 500.0, 4, fs=1000.0)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: preprocessing.bandpass.high: expected a band edge below Nyquist (fs/2 = 500.0 Hz), got 500.0
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from deltacl.errors import ConfigError


def design_notch(freq: float, quality: float, fs: float, key: str = "preprocessing.notch") -> np.ndarray:
    """``(1, 6)`` SOS of a second-order IIR notch at ``freq`` Hz (``scipy.signal.iirnotch``)."""
    if not 0 < freq < fs / 2:
        raise ConfigError(f"{key}.freq", f"a notch frequency in (0, fs/2 = {fs / 2} Hz)", freq)
    if not quality > 0:
        raise ConfigError(f"{key}.quality", "a quality factor > 0", quality)
    b, a = scipy.signal.iirnotch(freq, quality, fs=fs)
    return scipy.signal.tf2sos(b, a)


def design_bandpass(low: float, high: float, order: int, fs: float, key: str = "preprocessing.bandpass") -> np.ndarray:
    """``(order, 6)`` SOS of a Butterworth band-pass ``low``-``high`` Hz (``scipy.signal.butter``)."""
    if not low > 0:
        raise ConfigError(f"{key}.low", "a lower band edge > 0 Hz", low)
    if not high < fs / 2:
        raise ConfigError(f"{key}.high", f"a band edge below Nyquist (fs/2 = {fs / 2} Hz)", high)
    if not low < high:
        raise ConfigError(f"{key}.low", f"a lower edge below the upper edge ({high} Hz)", low)
    if int(order) != order or order < 1:
        raise ConfigError(f"{key}.order", "an integer filter order >= 1", order)
    return scipy.signal.butter(int(order), [low, high], btype="bandpass", fs=fs, output="sos")
