"""The signals of one day: volume conduction, muscle spectra, envelopes, noise, hum, drift, ADC.

:func:`generate_day` mixes every muscle's sub-sources (unit-RMS noise shaped by the EMG
spectrum, times the repetition's activation envelope) into the electrode grid through the
volume-conduction gains of the day's electrode positions, adds electrode noise, powerline hum,
baseline drift and DC offsets, and rounds to whole ADC steps (refusing to clip). The model and
its numbers are listed in :mod:`deltacl.data.synthetic`.
"""

from __future__ import annotations

import numpy as np

from deltacl.data.synthetic.anatomy import TONIC, Shift, Subject, day_shift, subject_model
from deltacl.data.synthetic.config import STREAM_ENVELOPE, STREAM_MEASUREMENT, STREAM_SOURCES, SyntheticConfig, day_rng, lsb_uv
from deltacl.errors import ConfigError

# Variability (standard deviations of log-normal factors unless said otherwise).
_REP_INTENSITY_SD = 0.20  # repetition-to-repetition contraction intensity
_REP_MIX_SD = 0.20  # repetition-to-repetition muscle mix
_WANDER = 0.15  # RMS wander of the sustained level within a repetition


def _gain_matrix(cfg: SyntheticConfig, subj: Subject, shift: Shift) -> np.ndarray:
    """(channels, S) volume-conduction gain of every sub-source at every electrode."""
    n_rows, n_cols = cfg.grid
    circumference = n_rows * cfg.pitch_cm
    ch_row = np.repeat(np.arange(n_rows), n_cols) * cfg.pitch_cm  # channel = row * cols + col
    ch_col = np.tile(np.arange(n_cols), n_rows) * cfg.pitch_cm
    d_row = ch_row[:, None] - (subj.rows + shift.rotation_cm)[None, :]
    d_row = (d_row + circumference / 2) % circumference - circumference / 2  # circular around the arm
    d_col = ch_col[:, None] - (subj.cols + shift.axial_cm)[None, :]
    d2 = d_row**2 + d_col**2 + subj.depth**2
    d0 = subj.spread**2
    # Exponent 1.5: far-field decay ~ d^-3, so the opposite side of the forearm sees little crosstalk.
    return ((1.0 + subj.depth**2 / d0) / (1.0 + d2 / d0)) ** 1.5


def _emg_sos(fl: float, fh: float, fs: float) -> np.ndarray:
    """Shwedyk EMG shaping filter + 20 Hz high-pass + anti-alias low-pass, as SOS sections."""
    from scipy import signal  # only when generating: scipy.signal costs a run ~1 s of start-up

    def warp(f: float) -> float:  # pre-warp so the digital corners land at f
        return 2 * fs * np.tan(np.pi * f / fs)

    wl, wh = warp(fl), warp(fh)
    z, p, k = signal.bilinear_zpk([0.0], [-wl, -wh, -wh], wh**2, fs)
    shape = signal.zpk2sos(z, p, k)
    high = signal.butter(2, 20.0, "highpass", fs=fs, output="sos")
    low = signal.butter(4, min(450.0, 0.45 * fs), "lowpass", fs=fs, output="sos")
    return np.vstack([shape, high, low])


def _sources(cfg: SyntheticConfig, subj: Subject, shift: Shift, subject: int, day: int) -> np.ndarray:
    """(S, n) float32 unit-RMS EMG-spectrum noise, one row per sub-source."""
    from scipy import signal
    rng = day_rng(cfg, subject, day, STREAM_SOURCES)
    k = cfg.sources_per_muscle
    warm = int(0.2 * cfg.fs)  # filter settling, discarded
    white = rng.standard_normal((len(subj.fl) * k, warm + cfg.n_samples), dtype=np.float32)
    out = np.empty((len(white), cfg.n_samples), np.float32)
    for m in range(len(subj.fl)):
        f_scale = shift.spectral_factor
        sos = _emg_sos(subj.fl[m] * f_scale, min(subj.fh[m] * f_scale, 0.4 * cfg.fs), cfg.fs)
        y = signal.sosfilt(sos.astype(np.float32), white[m * k : (m + 1) * k], axis=-1)[:, warm:]
        out[m * k : (m + 1) * k] = y / np.sqrt(np.mean(y.astype(np.float64) ** 2, axis=-1, keepdims=True))
    return out


def _envelope(cfg: SyntheticConfig, subj: Subject, shift: Shift, subject: int, day: int) -> np.ndarray:
    """(n, M) float32 activation of every muscle, rows in the file's order (class, repetition, time)."""
    rng = day_rng(cfg, subject, day, STREAM_ENVELOPE)
    c, r, n_len = cfg.n_classes, cfg.n_repetitions, cfg.repetition_samples
    n_m = subj.activation.shape[1]
    t = np.arange(n_len) / cfg.fs  # (L,)
    intensity = np.exp(_REP_INTENSITY_SD * rng.standard_normal((c, r, 1)))
    mix = np.exp(_REP_MIX_SD * rng.standard_normal((c, r, n_m)))
    rise = rng.uniform(0.1, 0.3, (c, r, 1))
    freq = rng.uniform(0.2, 1.5, (c, r, n_m, 2))
    phase = rng.uniform(0, 2 * np.pi, (c, r, n_m, 2))
    level = (subj.activation * shift.mix_gain)[:, None, :] * intensity * mix  # (c, r, M)
    level[0] = TONIC * mix[0]  # rest: tonic only, no contraction
    base = TONIC * mix  # the contraction starts from the tonic level
    f32 = np.float32  # the (c, r, L, M) arrays below are the bulk of the work: keep them single precision
    t32 = t.astype(f32)[:, None]  # (L, 1)
    onset = np.minimum(t32[None, None, :, 0] / rise.astype(f32), f32(1.0))  # (c, r, L)
    ramp = f32(0.5) - f32(0.5) * np.cos(f32(np.pi) * onset)
    ramp[0] = 1.0
    # Slow wander (~15 %) of the sustained level: two sinusoids per (class, repetition, muscle).
    omega, phase = (2 * np.pi * freq).astype(f32), phase.astype(f32)
    wander = np.sin(omega[:, :, None, :, 0] * t32 + phase[:, :, None, :, 0])  # (c, r, L, M)
    wander += np.sin(omega[:, :, None, :, 1] * t32 + phase[:, :, None, :, 1])
    wander *= f32(_WANDER / np.sqrt(2))
    wander += f32(1.0)
    env = wander
    env *= ramp[..., None]
    env *= (level - base).astype(f32)[:, :, None, :]
    env += base.astype(f32)[:, :, None, :]
    np.maximum(env, f32(0.0), out=env)
    return env.reshape(c * r * n_len, n_m)


def _measurement_basis(cfg: SyntheticConfig, rng: np.random.Generator) -> np.ndarray:
    """``(n, B)`` float32: hum (and its 3rd harmonic) and drift as a few shared waveforms.

    Channels differ only by their weights (:func:`_measurement_weights`), so adding hum and
    drift to 64 channels costs one ``(n, B) @ (B, channels)`` product instead of 64 cosines.
    """
    t = np.arange(cfg.n_samples) / cfg.fs
    harmonics = [1] + ([3] if 3 * cfg.powerline < cfg.fs / 2 else [])
    cols = []
    for h in harmonics:
        w = 2 * np.pi * h * cfg.powerline
        cols += [np.cos(w * t), np.sin(w * t)]
    drift_f = rng.uniform(0.05, 0.8, 3)
    for f in drift_f:
        cols += [np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)]
    return np.stack(cols, axis=1).astype(np.float32)


def _measurement_weights(cfg: SyntheticConfig, subj: Subject, shift: Shift, rng: np.random.Generator, n_basis: int) -> np.ndarray:
    """(B, channels) weights of the hum and drift waveforms on every channel."""
    n_ch = cfg.n_channels
    n_harm = (n_basis - 6) // 2
    weights = np.empty((n_basis, n_ch))
    hum = subj.hum_uv * shift.hum_gain
    for i, rel in enumerate([1.0, 0.15][:n_harm]):
        phase = rng.uniform(0, 2 * np.pi, n_ch)
        weights[2 * i], weights[2 * i + 1] = rel * hum * np.cos(phase), -rel * hum * np.sin(phase)
    drift = rng.normal(0, 1, (6, n_ch)) * (subj.drift_uv / np.sqrt(3))  # 3 sinusoids share the drift power
    weights[2 * n_harm :] = drift
    return weights


def _quantize(x: np.ndarray, cfg: SyntheticConfig, where: str) -> None:
    """Round ``x`` (any shape, float32) in place to whole LSBs; raise if it would clip."""
    lsb = lsb_uv(cfg)
    np.multiply(x, np.float32(1.0 / lsb), out=x)
    np.rint(x, out=x)
    top = 2 ** (cfg.adc_bits - 1)
    lo, hi = float(x.min()), float(x.max())
    if lo <= -top or hi >= top - 1:
        peak = max(-lo, hi) * lsb
        raise ConfigError(
            "dataset.adc_range_uv",
            f"an ADC range above the signal's peak (|x| reached {peak:.0f} uV in {where}; the generator never clips)",
            cfg.adc_range_uv,
        )
    np.multiply(x, np.float32(lsb), out=x)


# --------------------------------------------------------------------------- public API


def generate_day(cfg: SyntheticConfig, subject: int, day: int) -> np.ndarray:
    """One subject's day as the DELTA ``(n, channels + 1)`` float32 matrix.

    EMG in microvolts (whole ADC steps, see :func:`lsb_uv`), then the label column. Rows are
    grouped by class in order 0..c-1; each class is ``n_repetitions`` consecutive repetitions
    of ``round(repetition_s * fs)`` rows.

    Args:
        cfg: the generator's configuration.
        subject: 1-based subject index (``1 <= subject <= cfg.n_subjects``).
        day: 0-based day index (``0 <= day < cfg.n_days``).
    Returns:
        ``(cfg.n_samples, cfg.n_channels + 1)`` float32.

    Example:
        >>> cfg = SyntheticConfig(fs=1000.0, repetition_s=0.5, n_repetitions=2)
        >>> m = generate_day(cfg, 1, 0)
        >>> m.shape, m.dtype.name, sorted(set(m[:, -1].tolist()))
        ((7000, 65), 'float32', [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    """
    if not 1 <= subject <= cfg.n_subjects:
        raise ValueError(f"generate_day: subject must be in [1, n_subjects = {cfg.n_subjects}], got {subject}")
    if not 0 <= day < cfg.n_days:
        raise ValueError(f"generate_day: day must be in [0, n_days = {cfg.n_days}), got {day}")
    subj = subject_model(cfg, subject)
    shift = day_shift(cfg, subject, day, len(subj.fl))
    k = cfg.sources_per_muscle
    n, n_ch = cfg.n_samples, cfg.n_channels

    src = _sources(cfg, subj, shift, subject, day)  # (S, n)
    env = _envelope(cfg, subj, shift, subject, day)  # (n, M)
    np.multiply(src, np.repeat(env.T, k, axis=0), out=src)
    # Gain: volume conduction x source amplitude x day amplitude, then per-channel contact gain.
    gain = _gain_matrix(cfg, subj, shift) * (subj.amplitude * shift.amplitude_gain)[None, :]
    gain *= shift.contact_gain[:, None]

    rng = day_rng(cfg, subject, day, STREAM_MEASUREMENT)
    basis = _measurement_basis(cfg, rng)
    weights = _measurement_weights(cfg, subj, shift, rng, basis.shape[1])
    noise_sd = subj.noise_uv * shift.noise_gain
    if shift.noisy is not None:
        noise_sd[shift.noisy] = np.hypot(noise_sd[shift.noisy], shift.noisy_uv)
    white = rng.standard_normal((n, n_ch), dtype=np.float32)

    out = np.empty((n, n_ch + 1), np.float32)
    emg = out[:, :n_ch]  # a view: everything below is written in place into the matrix
    np.matmul(src.T, gain.T.astype(np.float32), out=emg)  # one matmul mixes all sources
    del src
    emg += basis @ weights.astype(np.float32)
    white *= noise_sd.astype(np.float32)
    emg += white
    del white
    emg += subj.offset_uv.astype(np.float32)
    if shift.dead is not None:
        # A lifted electrode: the amplifier input sits near its reference, a few LSB of noise.
        emg[:, shift.dead] = (emg[:, shift.dead] - emg[:, shift.dead].mean()) * np.float32(0.01)
    _quantize(emg, cfg, f"subject {subject} day {day}")
    out[:, n_ch] = np.repeat(np.arange(cfg.n_classes, dtype=np.float32), cfg.n_repetitions * cfg.repetition_samples)
    return out
