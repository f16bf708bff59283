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

The code, one step each: :mod:`~deltacl.data.synthetic.config` (the configuration, the cache
key, the random streams), :mod:`~deltacl.data.synthetic.anatomy` (subject model, day shift),
:mod:`~deltacl.data.synthetic.emg` (the signals of one day), :mod:`~deltacl.data.synthetic.cache`
(the files), and :class:`SyntheticDelta` here (the data set).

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
import os
from pathlib import Path
from typing import Any, Sequence

from deltacl.data.delta import DeltaDataset
from deltacl.data.recording import Recording
from deltacl.data.synthetic.anatomy import MUSCLE_NAMES
from deltacl.data.synthetic.cache import MANIFEST, default_cache_dir, is_complete, write_dataset
from deltacl.data.synthetic.config import GENERATOR_VERSION, SyntheticConfig, class_names, lsb_uv
from deltacl.data.synthetic.emg import generate_day
from deltacl.errors import ConfigError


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
    "MANIFEST",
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
