"""Filter design: the powerline notch and the Butterworth band-pass (or high-pass), as SOS arrays.

Coefficients come from ``scipy.signal`` (the reference implementation); filtering itself
runs in torch (:mod:`deltacl.signal.sos`). Impossible settings raise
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
    ``check_only``: only raise what the design would (``None``, no scipy import)."""
    if not 0 < freq < fs / 2:
        raise ConfigError(freq_key, f"a notch (mains) frequency in (0, fs/2 = {fs / 2} Hz), or no notch ({quality_key}=null)", freq)
    if isinstance(quality, bool) or not 0 < quality < float("inf"):
        raise ConfigError(quality_key, "a finite quality factor > 0 (null disables the notch)", quality)
    if check_only:
        return None
    import scipy.signal  # here, not at import: a run whose windows come from the feature cache designs no filter

    b, a = scipy.signal.iirnotch(freq, quality, fs=fs)
    return scipy.signal.tf2sos(b, a)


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
    import scipy.signal

    if high is None:
        return scipy.signal.butter(int(order), low, btype="highpass", fs=fs, output="sos")
    return scipy.signal.butter(int(order), [low, high], btype="bandpass", fs=fs, output="sos")
