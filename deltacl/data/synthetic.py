"""Deterministic synthetic DELTA-like HD-sEMG recordings: the framework's embedded dataset.

The generator writes files in exactly the DELTA layout (``<root>/P01/0/P01_00.h5`` ...,
see :mod:`deltacl.data.delta`), so the default run goes through the real loader
:class:`~deltacl.data.delta.DeltaDataset` and needs no download.

Signal model (one line each; numbers are the defaults of :class:`SyntheticConfig`):

- Geometry: an 8x8 grid, 2 cm pitch; rows go around the forearm (circular, circumference =
  rows x pitch), columns along it; channel = row * cols + col, rows 0-3 (ch 0-31) flexors,
  rows 4-7 (ch 32-63) extensors.
- Sources: 8 muscles (FCR, FDS, FCU, PT | ECU, EDC, ECR, SUP) at fixed, subject-jittered
  surface positions and depths, each made of 3 independent sub-sources spread along the axis.
- Volume conduction: a channel sees a sub-source with gain ``((1 + (h/d0)^2) / (1 + (d/d0)^2))^1.5``,
  ``d`` = 3-D distance (circular around the forearm, ``h`` = depth, ``d0`` ~ 2.2-2.5 cm = muscle
  spread): neighbouring channels correlate (~0.9), the far side of the arm much less (~0.5).
- Subjects: muscle positions jittered by 0.3 pitch, depth and spread log-normal (sigma 0.15),
  amplitude log-normal (sigma 0.25), each (gesture, muscle) activation log-normal (sigma 0.3).
- Gestures: class c drives a subject-specific activation (fraction of max contraction) of
  each muscle: closing/flexion -> flexors, opening/extension -> extensors, pro/supination ->
  PT/SUP plus radial muscles; rest = tonic 2 % of every muscle.
- Muscle signal: white noise shaped by the Shwedyk/Lowery EMG spectrum
  ``f^2 / ((f^2 + fl^2)(f^2 + fh^2)^2)`` (fl 75-110 Hz, fh ~2 fl: peak ~80-120 Hz), then 20 Hz high-pass and a
  0.45 fs (<= 450 Hz) anti-alias low-pass; scaled to unit RMS.
- Envelope: each repetition starts at movement onset: raised-cosine rise over 100-300 ms from
  the tonic level, then a sustained level wandering by ~15 % (two 0.2-1.5 Hz sinusoids).
- Repetition variability: per-repetition intensity log-normal (sigma 0.2), per-repetition,
  per-muscle mix log-normal (sigma 0.2).
- Amplitude: full contraction of a superficial muscle gives ~200-450 uV RMS right above it, so
  gestures reach tens to a few hundred uV RMS after a 20-450 Hz band-pass.
- Electrode noise: white, 1.5-4 uV RMS per channel.
- Powerline: ``cfg.powerline`` hum, 3-20 uV amplitude with random phase per channel, plus a
  15 % third harmonic when it lies below Nyquist.
- Baseline: per-channel DC offset (sigma 200 uV) and drift below 1 Hz (three 0.05-0.8 Hz
  sinusoids, 20-150 uV per channel).
- ADC: 16 bits over +-16.384 mV, LSB = 0.5 uV (:func:`lsb_uv`); values are rounded to whole
  LSBs and stored as float32 microvolts; generation raises :class:`ConfigError` instead of
  clipping if any sample would reach the ADC's range.

Day-to-day shift (day k relative to day 0 of the same subject, every term scaled by
``cfg.shift``; day 0 and ``shift=0`` have none):

- Re-donning: the sources rotate around the forearm by U(-1, 1) pitch and move along it by
  U(-0.4, 0.4) pitch.
- Contact: per-channel gain log-normal (sigma 0.3), per-channel noise level log-normal
  (sigma 0.3), hum amplitude log-normal (sigma 0.5).
- Faulty electrode: with probability ``fault_probability`` (0.25) one dead channel (its signal
  x 0.01, flat near zero) and, independently, one noisy channel (+20-60 uV RMS broadband noise).
- Fatigue / sweat: global EMG amplitude log-normal (sigma 0.15) and a spectral compression
  (``fl``, ``fh`` times 1 - U(0, 0.08)).
- Motor strategy: each (gesture, muscle) activation drifts log-normally (sigma 0.35).
- Calibration (seed 0, DELTA size, notch + 20-500 Hz, 200 ms RMS windows, per-day min-max):
  1-NN trained on day-0 reps 1-2 scores 0.97 on day-0 reps 3-10 and 0.81-0.95 on days 1-5
  (0.97-0.99 with shift=0); ridge (RLSC, lambda 0.1) 0.62-0.84; retrained with each day's reps
  1-2 (plus day 0's) it is back at 0.92-1.0.

Determinism: every draw comes from ``np.random.default_rng(SeedSequence((seed, subject, day,
purpose)))``, so one day generated alone equals that day of a full run, and the same config
gives bit-identical files. The standard variates are drawn whatever ``shift`` is and only
scaled by it, so ``shift`` changes the shift and nothing else.

Example:
    >>> import tempfile
    >>> tmp = tempfile.TemporaryDirectory()
    >>> ds = SyntheticDelta(cache_dir=tmp.name, n_days=2, fs=1000.0, repetition_s=0.5, n_repetitions=2)
    >>> ds.subjects()
    ['P01']
    >>> recs = ds.load_subject("P01")
    >>> len(recs), tuple(recs[0].emg.shape), recs[0].class_names[1]
    (2, (7000, 64), 'hand_closing')
    >>> tmp.cleanup()
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy import signal

from deltacl.data.delta import DELTA_CLASSES, DeltaDataset, delta_path, write_delta_file
from deltacl.data.recording import Recording
from deltacl.errors import ConfigError

#: Bumped whenever the generated signals change; part of the cache key and the manifest.
GENERATOR_VERSION = 2

MANIFEST = "manifest.json"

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

_TONIC = 0.02
#: Activation (fraction of max contraction) per DELTA class (rows) and muscle (columns, as _MUSCLES).
_ACTIVATION = np.array(
    [
        # FCR   FDS   FCU   PT    ECU   EDC   ECR   SUP
        [_TONIC] * 8,  # rest
        [0.20, 0.70, 0.25, 0.05, 0.05, 0.15, 0.05, 0.03],  # hand closing
        [0.03, 0.10, 0.03, 0.03, 0.20, 0.70, 0.25, 0.05],  # hand opening
        [0.30, 0.10, 0.03, 0.60, 0.03, 0.03, 0.10, 0.03],  # wrist pronation
        [0.03, 0.03, 0.03, 0.03, 0.10, 0.10, 0.25, 0.60],  # wrist supination
        [0.60, 0.25, 0.60, 0.05, 0.03, 0.03, 0.03, 0.03],  # wrist flexion
        [0.03, 0.03, 0.03, 0.03, 0.60, 0.30, 0.60, 0.05],  # wrist extension
    ],
    dtype=np.float64,
)

# Variability (standard deviations of log-normal factors unless said otherwise).
_REP_INTENSITY_SD = 0.20  # repetition-to-repetition contraction intensity
_REP_MIX_SD = 0.20  # repetition-to-repetition muscle mix
_WANDER = 0.15  # RMS wander of the sustained level within a repetition
# Day-to-day shift at cfg.shift = 1.
_ROTATION_PITCH = 1.0  # max |rotation| around the forearm, in pitches (uniform)
_AXIAL_PITCH = 0.4  # max |shift| along the forearm, in pitches (uniform)
_CONTACT_SD = 0.3  # per-channel contact gain
_NOISE_SD = 0.3  # per-channel electrode noise level
_HUM_SD = 0.5  # powerline amplitude
_AMPLITUDE_SD = 0.15  # global EMG amplitude (fatigue, sweat)
_COMPRESSION_MAX = 0.08  # max relative drop of the spectral corner frequencies (uniform)
_MIX_DRIFT_SD = 0.35  # per (gesture, muscle) activation

# Purposes of the independent random streams (the last word of each SeedSequence).
_SUBJECT, _EXTRA_CLASSES, _SHIFT, _SOURCES, _ENVELOPE, _MEASUREMENT = range(1, 7)


@dataclass(frozen=True)
class SyntheticConfig:
    """Everything the generated data depends on (and nothing else: it is the cache key).

    Attributes:
        n_subjects: subjects ``P01 .. P{n_subjects}`` (at most 99).
        n_days: days ``0 .. n_days - 1`` per subject.
        n_classes: classes; 0 = rest, 1..6 the DELTA gestures, more = random muscle mixes.
        n_repetitions: repetitions per class.
        repetition_s: length of one repetition in seconds.
        fs: sampling rate in Hz.
        powerline: mains frequency in Hz (must be below fs / 2).
        grid: (rows, cols); rows go around the forearm, first half over the flexors.
        seed: root seed (>= 0).
        shift: scale of the whole day-to-day shift; 0.0 = no day-to-day shift at all.
        pitch_cm: inter-electrode distance.
        sources_per_muscle: independent sub-sources per muscle (spatial decorrelation).
        emg_scale: multiplies every muscle amplitude.
        noise_uv: (low, high) electrode-noise RMS range in uV, log-uniform per channel.
        powerline_uv: (low, high) hum amplitude range in uV, log-uniform per channel.
        drift_uv: (low, high) baseline-drift amplitude range in uV, log-uniform per channel.
        fault_probability: per shifted day, chance of one dead and (independently) of one noisy
            channel, times ``shift`` (capped at 1).
        adc_bits: ADC resolution.
        adc_range_uv: ADC half range in uV (input range +-adc_range_uv).

    Example:
        >>> cfg = SyntheticConfig(fs=1000.0, repetition_s=0.5)
        >>> cfg.n_channels, cfg.repetition_samples, cfg.n_samples
        (64, 500, 35000)
    """

    n_subjects: int = 1
    n_days: int = 6
    n_classes: int = 7
    n_repetitions: int = 10
    repetition_s: float = 2.0
    fs: float = 2000.0
    powerline: float = 50.0
    grid: tuple[int, int] = (8, 8)
    seed: int = 0
    shift: float = 1.0
    pitch_cm: float = 2.0
    sources_per_muscle: int = 3
    emg_scale: float = 1.0
    noise_uv: tuple[float, float] = (1.5, 4.0)
    powerline_uv: tuple[float, float] = (3.0, 20.0)
    drift_uv: tuple[float, float] = (20.0, 150.0)
    fault_probability: float = 0.25
    adc_bits: int = 16
    adc_range_uv: float = 16384.0

    def __post_init__(self) -> None:
        # Hydra/YAML hand lists, not tuples: normalize so equality and hashing are stable.
        for name in ("grid", "noise_uv", "powerline_uv", "drift_uv"):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or len(value) != 2:
                raise ConfigError(f"dataset.{name}", "a pair of numbers", value)
            cast = int if name == "grid" else float
            object.__setattr__(self, name, tuple(cast(v) for v in value))
        for name in ("n_subjects", "n_days", "n_classes", "n_repetitions", "seed", "sources_per_muscle", "adc_bits"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("repetition_s", "fs", "powerline", "shift", "pitch_cm", "emg_scale", "fault_probability", "adc_range_uv"):
            object.__setattr__(self, name, float(getattr(self, name)))
        self._validate()

    def _validate(self) -> None:
        checks = [
            ("n_subjects", 1 <= self.n_subjects <= 99, "an integer in [1, 99] (folders P01..P99)"),
            ("n_days", self.n_days >= 1, "at least 1 day"),
            ("n_classes", self.n_classes >= 2, "at least 2 classes (rest + one gesture)"),
            ("n_repetitions", self.n_repetitions >= 1, "at least 1 repetition"),
            ("fs", self.fs > 0, "a sampling rate > 0 Hz"),
            ("repetition_s", self.repetition_samples >= 1, "a repetition of at least one sample (repetition_s * fs >= 1)"),
            ("powerline", 0 < self.powerline < self.fs / 2, f"a mains frequency in (0, fs/2 = {self.fs / 2})"),
            ("fs", self.fs >= 500.0, "fs >= 500 Hz (the simulated EMG spectrum peaks near 100 Hz and reaches 200 Hz and more)"),
            ("grid", self.grid[0] >= 2 and self.grid[1] >= 1, "(rows >= 2, cols >= 1)"),
            ("seed", self.seed >= 0, "a seed >= 0"),
            ("shift", self.shift >= 0, "a shift scale >= 0"),
            ("pitch_cm", self.pitch_cm > 0, "a pitch > 0 cm"),
            ("sources_per_muscle", self.sources_per_muscle >= 1, "at least 1 sub-source per muscle"),
            ("emg_scale", self.emg_scale >= 0, "an EMG scale >= 0"),
            ("fault_probability", 0 <= self.fault_probability <= 1, "a probability in [0, 1]"),
            ("adc_bits", 2 <= self.adc_bits <= 24, "between 2 and 24 bits (float32 must hold every level exactly)"),
            ("adc_range_uv", self.adc_range_uv > 0, "an ADC half range > 0 uV"),
        ]
        for name in ("noise_uv", "powerline_uv", "drift_uv"):
            lo, hi = getattr(self, name)
            checks.append((name, 0 < lo <= hi, "(low, high) with 0 < low <= high"))
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(f"dataset.{name}", expected, getattr(self, name))

    @property
    def n_channels(self) -> int:
        return self.grid[0] * self.grid[1]

    @property
    def repetition_samples(self) -> int:
        return int(round(self.repetition_s * self.fs))

    @property
    def n_samples(self) -> int:
        """Rows of one day's matrix."""
        return self.n_classes * self.n_repetitions * self.repetition_samples

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of the fields (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def digest(self) -> str:
        """Short stable hash (12 hex) of the config and the generator version."""
        text = json.dumps({"config": self.to_dict(), "generator_version": GENERATOR_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def lsb_uv(cfg: SyntheticConfig) -> float:
    """The ADC step in uV: ``2 * adc_range_uv / 2**adc_bits`` (0.5 uV by default)."""
    return 2.0 * cfg.adc_range_uv / 2**cfg.adc_bits


def class_names(n_classes: int) -> tuple[str, ...]:
    """DELTA names for the first 7 classes, then ``gesture_7``, ``gesture_8``, ..."""
    return tuple(DELTA_CLASSES[:n_classes]) + tuple(f"gesture_{k}" for k in range(len(DELTA_CLASSES), n_classes))


def _rng(cfg: SyntheticConfig, subject: int, day: int, purpose: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([cfg.seed, subject, day, purpose]))


# --------------------------------------------------------------------------- subject model


@dataclass(frozen=True)
class _Subject:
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


def _subject_model(cfg: SyntheticConfig, subject: int) -> _Subject:
    """The subject's anatomy, muscle recruitment and electrode baseline (same on every day)."""
    rng = _rng(cfg, subject, 0, _SUBJECT)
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
    activation[0] = _TONIC  # rest stays tonic
    activation = np.clip(activation, 0.0, 1.0)
    if cfg.n_classes > len(activation):
        activation = np.vstack([activation, _extra_activation(cfg, subject, cfg.n_classes - len(activation), n_m)])
    n_ch = cfg.n_channels
    return _Subject(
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
    rng = _rng(cfg, subject, 0, _EXTRA_CLASSES)
    out = np.full((n_extra, n_muscles), 0.03)
    for row in out:
        chosen = rng.choice(n_muscles, size=rng.integers(2, 4), replace=False)
        row[chosen] = rng.uniform(0.3, 0.7, len(chosen))
    return out


# --------------------------------------------------------------------------- day shift


@dataclass(frozen=True)
class _Shift:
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


def _day_shift(cfg: SyntheticConfig, subject: int, day: int, n_muscles: int) -> _Shift:
    """How ``day`` differs from day 0 of ``subject``; every deviation scales with ``cfg.shift``."""
    rng = _rng(cfg, subject, day, _SHIFT)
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
    return _Shift(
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


def _gain_matrix(cfg: SyntheticConfig, subj: _Subject, shift: _Shift) -> np.ndarray:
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

    def warp(f: float) -> float:  # pre-warp so the digital corners land at f
        return 2 * fs * np.tan(np.pi * f / fs)

    wl, wh = warp(fl), warp(fh)
    z, p, k = signal.bilinear_zpk([0.0], [-wl, -wh, -wh], wh**2, fs)
    shape = signal.zpk2sos(z, p, k)
    high = signal.butter(2, 20.0, "highpass", fs=fs, output="sos")
    low = signal.butter(4, min(450.0, 0.45 * fs), "lowpass", fs=fs, output="sos")
    return np.vstack([shape, high, low])


def _sources(cfg: SyntheticConfig, subj: _Subject, shift: _Shift, subject: int, day: int) -> np.ndarray:
    """(S, n) float32 unit-RMS EMG-spectrum noise, one row per sub-source."""
    rng = _rng(cfg, subject, day, _SOURCES)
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


def _envelope(cfg: SyntheticConfig, subj: _Subject, shift: _Shift, subject: int, day: int) -> np.ndarray:
    """(n, M) float32 activation of every muscle, rows in the file's order (class, repetition, time)."""
    rng = _rng(cfg, subject, day, _ENVELOPE)
    c, r, n_len = cfg.n_classes, cfg.n_repetitions, cfg.repetition_samples
    n_m = subj.activation.shape[1]
    t = np.arange(n_len) / cfg.fs  # (L,)
    intensity = np.exp(_REP_INTENSITY_SD * rng.standard_normal((c, r, 1)))
    mix = np.exp(_REP_MIX_SD * rng.standard_normal((c, r, n_m)))
    rise = rng.uniform(0.1, 0.3, (c, r, 1))
    freq = rng.uniform(0.2, 1.5, (c, r, n_m, 2))
    phase = rng.uniform(0, 2 * np.pi, (c, r, n_m, 2))
    level = (subj.activation * shift.mix_gain)[:, None, :] * intensity * mix  # (c, r, M)
    level[0] = _TONIC * mix[0]  # rest: tonic only, no contraction
    base = _TONIC * mix  # the contraction starts from the tonic level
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


def _measurement_weights(cfg: SyntheticConfig, subj: _Subject, shift: _Shift, rng: np.random.Generator, n_basis: int) -> np.ndarray:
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
    subj = _subject_model(cfg, subject)
    shift = _day_shift(cfg, subject, day, len(subj.fl))
    k = cfg.sources_per_muscle
    n, n_ch = cfg.n_samples, cfg.n_channels

    src = _sources(cfg, subj, shift, subject, day)  # (S, n)
    env = _envelope(cfg, subj, shift, subject, day)  # (n, M)
    np.multiply(src, np.repeat(env.T, k, axis=0), out=src)
    # Gain: volume conduction x source amplitude x day amplitude, then per-channel contact gain.
    gain = _gain_matrix(cfg, subj, shift) * (subj.amplitude * shift.amplitude_gain)[None, :]
    gain *= shift.contact_gain[:, None]

    rng = _rng(cfg, subject, day, _MEASUREMENT)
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


def _file_ok(path: Path, cfg: SyntheticConfig) -> bool:
    """Whether ``path`` holds a readable dataset of the expected name and shape."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            node = f.get(path.stem)
            return isinstance(node, h5py.Dataset) and node.shape == (cfg.n_samples, cfg.n_channels + 1)
    except OSError:
        return False


def _manifest(cfg: SyntheticConfig) -> dict[str, Any]:
    return {**cfg.to_dict(), "generator_version": GENERATOR_VERSION, "lsb_uv": lsb_uv(cfg)}


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")  # unique: safe with concurrent writers
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes it owner-only; the cache may be shared
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_dataset(root: str | os.PathLike, cfg: SyntheticConfig) -> Path:
    """Write every subject and day of ``cfg`` into ``root`` in the DELTA layout.

    Subjects 1..n_subjects, days 0..n_days-1. Files already present (readable, right shape)
    are kept; ``manifest.json`` (the config as a dict, plus ``generator_version`` and
    ``lsb_uv``) is written last and atomically, so its presence means the set is complete.

    Returns:
        ``root`` as a Path.

    Example:
        >>> import tempfile
        >>> cfg = SyntheticConfig(n_days=1, fs=1000.0, repetition_s=0.25, n_repetitions=1)
        >>> tmp = tempfile.TemporaryDirectory()
        >>> root = write_dataset(tmp.name, cfg)
        >>> sorted(p.name for p in root.rglob("*") if p.is_file())
        ['P01_00.h5', 'manifest.json']
        >>> tmp.cleanup()
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for subject in range(1, cfg.n_subjects + 1):
        for day in range(cfg.n_days):
            path = delta_path(root, subject, day)
            if not (path.is_file() and _file_ok(path, cfg)):
                write_delta_file(path, generate_day(cfg, subject, day))
    _write_json_atomic(root / MANIFEST, _manifest(cfg))
    return root


def default_cache_dir() -> Path:
    """``$DELTACL_CACHE`` if set, else ``~/.cache/deltacl``."""
    env = os.environ.get("DELTACL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "deltacl"


def is_complete(root: str | os.PathLike, cfg: SyntheticConfig) -> bool:
    """Whether ``root`` holds a finished dataset of exactly ``cfg`` (manifest matches, files exist)."""
    root = Path(root)
    try:
        manifest = json.loads((root / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    if manifest != _manifest(cfg):
        return False
    return all(delta_path(root, s, d).is_file() for s in range(1, cfg.n_subjects + 1) for d in range(cfg.n_days))


class SyntheticDelta:
    """The synthetic DELTA-like dataset, generated on first use and cached.

    ``SyntheticDelta(cache_dir=None, subjects=None, days=None, **fields)`` where ``fields`` are
    :class:`SyntheticConfig` fields. Data live in ``<cache_dir>/synthetic-<12 hex>`` (a hash
    of the config); ``cache_dir`` defaults to :func:`default_cache_dir`. A folder whose
    manifest matches the config is reused untouched; otherwise missing files are generated
    and the manifest is (re)written. Loading is delegated to
    :class:`~deltacl.data.delta.DeltaDataset`.

    Attributes:
        config: the :class:`SyntheticConfig`.
        root: the dataset folder (DELTA layout).
        fs, powerline, class_names, n_channels, n_repetitions: as :class:`DeltaDataset`.

    Example:
        >>> import tempfile
        >>> tmp = tempfile.TemporaryDirectory()
        >>> ds = SyntheticDelta(tmp.name, n_days=1, fs=1000.0, repetition_s=0.25, n_repetitions=2)
        >>> rec = ds.load_subject("P01")[0]
        >>> rec.repetitions_of(1), rec.fs, ds.n_channels
        ([0, 1], 1000.0, 64)
        >>> tmp.cleanup()
    """

    def __init__(
        self,
        cache_dir: str | os.PathLike | None = None,
        subjects: Sequence[str] | None = None,
        days: Sequence[int] | None = None,
        **fields: Any,
    ) -> None:
        known = {f.name for f in dataclasses.fields(SyntheticConfig)}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ConfigError(f"dataset.{unknown[0]}", f"one of the SyntheticConfig fields {sorted(known)}", unknown[0])
        self.config = SyntheticConfig(**fields)
        base = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.root = base / f"synthetic-{self.config.digest()}"
        if not is_complete(self.root, self.config):
            write_dataset(self.root, self.config)
        cfg = self.config
        self.fs = cfg.fs
        self.powerline = cfg.powerline
        self.class_names = class_names(cfg.n_classes)
        self.n_channels = cfg.n_channels
        self.n_repetitions = cfg.n_repetitions
        self.dataset = DeltaDataset(
            self.root,
            n_channels=cfg.n_channels,
            n_repetitions=cfg.n_repetitions,
            fs=cfg.fs,
            powerline=cfg.powerline,
            class_names=self.class_names,
            subjects=subjects,
            days=days,
        )

    def subjects(self) -> list[str]:
        """Subject names, e.g. ``['P01']``."""
        return self.dataset.subjects()

    def day_files(self, subject: str) -> list[Path]:
        """The day files of one subject, in day order."""
        return self.dataset.day_files(subject)

    def load_subject(self, subject: str) -> list[Recording]:
        """All days of one subject, in day order."""
        return self.dataset.load_subject(subject)

    def __repr__(self) -> str:
        return f"SyntheticDelta(root={str(self.root)!r}, config={self.config})"


__all__ = [
    "GENERATOR_VERSION",
    "MUSCLE_NAMES",
    "SyntheticConfig",
    "SyntheticDelta",
    "class_names",
    "default_cache_dir",
    "generate_day",
    "is_complete",
    "lsb_uv",
    "write_dataset",
]
