"""The synthetic generator's configuration: everything the generated data depend on.

:class:`SyntheticConfig` is also the cache key (:meth:`SyntheticConfig.digest`); :func:`day_rng`
gives the independent random stream of one (subject, day, purpose), which makes one day
generated alone equal that day of a full run.

Example:
    >>> cfg = SyntheticConfig(fs=1000.0, repetition_s=0.5)
    >>> lsb_uv(cfg), class_names(8)[-2:]
    (0.5, ('wrist_extension', 'gesture_7'))
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltacl.data.delta import DELTA_CLASSES
from deltacl.errors import ConfigError

#: Bumped whenever the generated signals change; part of the cache key and the manifest.
GENERATOR_VERSION = 2

# Purposes of the independent random streams (the last word of each SeedSequence).
STREAM_SUBJECT, STREAM_EXTRA_CLASSES, STREAM_SHIFT, STREAM_SOURCES, STREAM_ENVELOPE, STREAM_MEASUREMENT = range(1, 7)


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


def day_rng(cfg: SyntheticConfig, subject: int, day: int, purpose: int) -> np.random.Generator:
    """The random stream of one ``purpose`` (a ``STREAM_*`` constant) of one subject's day."""
    return np.random.default_rng(np.random.SeedSequence([cfg.seed, subject, day, purpose]))


# --------------------------------------------------------------------------- subject model
