"""Who is recorded, and how the electrodes sit each day: the subject model and the day shift.

A subject (:func:`subject_model`) is 8 forearm muscles at jittered positions, depths and
spreads, with subject-specific gesture activations and electrode baselines, the same on every
day. A day (:func:`day_shift`) re-dons the electrode grid (rotation around the forearm, shift
along it), changes the contacts, may lose or add noise to one electrode, and drifts the
amplitude, the spectra and the motor strategy; every deviation scales with ``cfg.shift`` and
day 0 has none. The numbers are listed in :mod:`deltacl.data.synthetic`.

Example:
    >>> from deltacl.data.synthetic.config import SyntheticConfig
    >>> cfg = SyntheticConfig(fs=1000.0, repetition_s=0.5)
    >>> subject_model(cfg, 1).activation.shape, MUSCLE_NAMES[:2]
    ((7, 8), ('FCR', 'FDS'))
    >>> day0 = day_shift(cfg, 1, 0, len(MUSCLE_NAMES))  # day 0: no shift
    >>> abs(day0.rotation_cm), day0.dead, float(day0.mix_gain.max())
    (0.0, None, 1.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deltacl.data.synthetic.config import STREAM_EXTRA_CLASSES, STREAM_SHIFT, STREAM_SUBJECT, SyntheticConfig, day_rng

#: Muscles: name, row position (in pitch units on an 8-row grid), column position (pitch units
#: on an 8-column grid, 0 = proximal), depth (cm), spread d0 (cm), amplitude at full
#: contraction right above the muscle (uV RMS).
_MUSCLES: tuple[tuple[str, float, float, float, float, float], ...] = (
    ("FCR", 0.5, 2.5, 0.8, 2.2, 300.0),  # flexor carpi radialis
    ("FDS", 1.8, 5.0, 1.0, 2.5, 350.0),  # flexor digitorum superficialis (finger flexor, distal)
    ("FCU", 3.3, 3.0, 0.8, 2.2, 300.0),  # flexor carpi ulnaris
    ("PT", 0.9, 0.5, 1.2, 2.5, 250.0),  # pronator teres (proximal)
    ("ECU", 4.6, 3.0, 0.8, 2.2, 300.0),  # extensor carpi ulnaris
    ("EDC", 5.7, 5.0, 0.8, 2.5, 350.0),  # extensor digitorum communis (finger extensor, distal)
    ("ECR", 6.6, 2.5, 0.8, 2.2, 300.0),  # extensor carpi radialis longus/brevis
    ("SUP", 7.5, 0.5, 1.3, 2.5, 250.0),  # supinator / brachioradialis (proximal)
)
MUSCLE_NAMES: tuple[str, ...] = tuple(m[0] for m in _MUSCLES)

TONIC = 0.02
#: Activation (fraction of max contraction) per DELTA class (rows) and muscle (columns, as _MUSCLES).
_ACTIVATION = np.array(
    [
        # FCR   FDS   FCU   PT    ECU   EDC   ECR   SUP
        [TONIC] * 8,  # rest
        [0.20, 0.70, 0.25, 0.05, 0.05, 0.15, 0.05, 0.03],  # hand closing
        [0.03, 0.10, 0.03, 0.03, 0.20, 0.70, 0.25, 0.05],  # hand opening
        [0.30, 0.10, 0.03, 0.60, 0.03, 0.03, 0.10, 0.03],  # wrist pronation
        [0.03, 0.03, 0.03, 0.03, 0.10, 0.10, 0.25, 0.60],  # wrist supination
        [0.60, 0.25, 0.60, 0.05, 0.03, 0.03, 0.03, 0.03],  # wrist flexion
        [0.03, 0.03, 0.03, 0.03, 0.60, 0.30, 0.60, 0.05],  # wrist extension
    ],
    dtype=np.float64,
)


# Day-to-day shift at cfg.shift = 1.
_ROTATION_PITCH = 1.0  # max |rotation| around the forearm, in pitches (uniform)
_AXIAL_PITCH = 0.4  # max |shift| along the forearm, in pitches (uniform)
_CONTACT_SD = 0.3  # per-channel contact gain
_NOISE_SD = 0.3  # per-channel electrode noise level
_HUM_SD = 0.5  # powerline amplitude
_AMPLITUDE_SD = 0.15  # global EMG amplitude (fatigue, sweat)
_COMPRESSION_MAX = 0.08  # max relative drop of the spectral corner frequencies (uniform)
_MIX_DRIFT_SD = 0.35  # per (gesture, muscle) activation


@dataclass(frozen=True)
class Subject:
    """Subject-level (day-independent) parameters; M muscles, S = M * sources_per_muscle."""

    rows: np.ndarray  # (S,) sub-source position around the forearm, in cm
    cols: np.ndarray  # (S,) sub-source position along the forearm, in cm
    depth: np.ndarray  # (S,) cm
    spread: np.ndarray  # (S,) d0 in cm
    amplitude: np.ndarray  # (S,) uV RMS at full contraction (sub-sources of a muscle share it)
    fl: np.ndarray  # (M,) low corner of the EMG spectrum, Hz
    fh: np.ndarray  # (M,) high corner, Hz
    activation: np.ndarray  # (c, M) fraction of max contraction per class
    noise_uv: np.ndarray  # (channels,) electrode noise RMS
    hum_uv: np.ndarray  # (channels,) powerline amplitude
    drift_uv: np.ndarray  # (channels,) drift amplitude
    offset_uv: np.ndarray  # (channels,) DC offset


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float], size: int) -> np.ndarray:
    lo, hi = bounds
    return np.exp(rng.uniform(np.log(lo), np.log(hi), size))


def subject_model(cfg: SyntheticConfig, subject: int) -> Subject:
    """The subject's anatomy, muscle recruitment and electrode baseline (same on every day)."""
    rng = day_rng(cfg, subject, 0, STREAM_SUBJECT)
    n_rows, n_cols = cfg.grid
    k = cfg.sources_per_muscle
    table = np.array([m[1:] for m in _MUSCLES])  # (M, 5)
    n_m = len(table)
    # Positions scale with the grid so that any grid keeps flexors on the first half of the rows.
    row = (table[:, 0] * n_rows / 8 + rng.normal(0, 0.3, n_m)) * cfg.pitch_cm
    col = (table[:, 1] * n_cols / 8 + rng.normal(0, 0.3, n_m)) * cfg.pitch_cm
    depth = table[:, 2] * np.exp(rng.normal(0, 0.15, n_m))
    spread = table[:, 3] * np.exp(rng.normal(0, 0.15, n_m))
    amplitude = table[:, 4] * np.exp(rng.normal(0, 0.25, n_m)) * cfg.emg_scale
    fl = rng.uniform(75.0, 110.0, n_m)
    fh = 2.0 * fl * rng.uniform(0.9, 1.1, n_m)
    # Sub-sources: spread along the muscle's length (the axis), a little around it.
    along = np.linspace(-1.0, 1.0, k) * cfg.pitch_cm if k > 1 else np.zeros(1)
    sub_col = col[:, None] + along[None, :] + rng.normal(0, 0.25 * cfg.pitch_cm, (n_m, k))
    sub_row = row[:, None] + rng.normal(0, 0.25 * cfg.pitch_cm, (n_m, k))
    activation = _ACTIVATION * np.exp(rng.normal(0, 0.3, _ACTIVATION.shape))
    activation[0] = TONIC  # rest stays tonic
    activation = np.clip(activation, 0.0, 1.0)
    if cfg.n_classes > len(activation):
        activation = np.vstack([activation, _extra_activation(cfg, subject, cfg.n_classes - len(activation), n_m)])
    n_ch = cfg.n_channels
    return Subject(
        rows=sub_row.ravel(),
        cols=sub_col.ravel(),
        depth=np.repeat(depth, k),
        spread=np.repeat(spread, k),
        amplitude=np.repeat(amplitude / np.sqrt(k), k),  # the k sub-sources add up to the muscle's power
        fl=fl,
        fh=fh,
        activation=activation[: cfg.n_classes],
        noise_uv=_log_uniform(rng, cfg.noise_uv, n_ch),
        hum_uv=_log_uniform(rng, cfg.powerline_uv, n_ch),
        drift_uv=_log_uniform(rng, cfg.drift_uv, n_ch),
        offset_uv=rng.normal(0, 200.0, n_ch),
    )


def _extra_activation(cfg: SyntheticConfig, subject: int, n_extra: int, n_muscles: int) -> np.ndarray:
    """(n_extra, M): classes beyond DELTA's 7 drive 2-3 random muscles strongly."""
    rng = day_rng(cfg, subject, 0, STREAM_EXTRA_CLASSES)
    out = np.full((n_extra, n_muscles), 0.03)
    for row in out:
        chosen = rng.choice(n_muscles, size=rng.integers(2, 4), replace=False)
        row[chosen] = rng.uniform(0.3, 0.7, len(chosen))
    return out


# --------------------------------------------------------------------------- day shift


@dataclass(frozen=True)
class Shift:
    """Day-level deviations from day 0 (all neutral on day 0 or with shift = 0)."""

    rotation_cm: float
    axial_cm: float
    contact_gain: np.ndarray  # (channels,)
    noise_gain: np.ndarray  # (channels,)
    hum_gain: float
    dead: int | None  # channel index
    noisy: int | None
    noisy_uv: float
    amplitude_gain: float
    spectral_factor: float
    mix_gain: np.ndarray  # (c, M)


def day_shift(cfg: SyntheticConfig, subject: int, day: int, n_muscles: int) -> Shift:
    """How ``day`` differs from day 0 of ``subject``; every deviation scales with ``cfg.shift``."""
    rng = day_rng(cfg, subject, day, STREAM_SHIFT)
    s = cfg.shift if day > 0 else 0.0
    n_ch = cfg.n_channels
    # Draw everything first (fixed stream order), scale by s afterwards.
    rot, axial = _ROTATION_PITCH * rng.uniform(-1, 1), _AXIAL_PITCH * rng.uniform(-1, 1)
    z_contact, z_noise = _CONTACT_SD * rng.standard_normal(n_ch), _NOISE_SD * rng.standard_normal(n_ch)
    z_hum, z_amp = _HUM_SD * rng.standard_normal(), _AMPLITUDE_SD * rng.standard_normal()
    u_spec = _COMPRESSION_MAX * rng.uniform()
    u_dead, dead_ch, u_noisy, noisy_ch = rng.uniform(), rng.integers(n_ch), rng.uniform(), rng.integers(n_ch)
    noisy_uv = rng.uniform(20.0, 60.0)
    z_mix = _MIX_DRIFT_SD * rng.standard_normal((cfg.n_classes, n_muscles))  # last: its size depends on n_classes
    z_mix[0] = 0.0  # rest stays tonic
    p_fault = min(1.0, cfg.fault_probability * s)
    dead = int(dead_ch) if u_dead < p_fault else None
    if noisy_ch == dead_ch:  # two faults never hit the same electrode
        noisy_ch = (noisy_ch + 1) % n_ch
    noisy = int(noisy_ch) if u_noisy < p_fault else None
    return Shift(
        rotation_cm=s * rot * cfg.pitch_cm,
        axial_cm=s * axial * cfg.pitch_cm,
        contact_gain=np.exp(s * z_contact),
        noise_gain=np.exp(s * z_noise),
        hum_gain=float(np.exp(s * z_hum)),
        dead=dead,
        noisy=noisy,
        noisy_uv=noisy_uv,
        amplitude_gain=float(np.exp(s * z_amp)),
        spectral_factor=1.0 - s * u_spec,
        mix_gain=np.exp(s * z_mix),
    )


# --------------------------------------------------------------------------- signal parts

