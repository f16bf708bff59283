"""One recording day as one experience: calibration and test splits, normalized.

Split rule (SPEC §6), the same for every dataset: for each class, its first
``calibration_repetitions`` repetitions (by repetition index) form the calibration split
(train on the first day, update on later days); all other repetitions are the test split.
Both settings (batch and incremental) are tested on the same test repetitions.

Normalization statistics (SPEC §3.4) come from one of:

* ``calibration``: the day's own calibration split (what a device can do);
* ``day``: the whole day, test repetitions included (the paper's offline choice);
* ``frozen``: the first day of the order's calibration split, reused on every later day
  (no adaptation hidden in the preprocessing).

The source is a :class:`NormSource`, checked once where the config is read
(:func:`deltacl.scenarios.study.build_study`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import torch

from deltacl.errors import ConfigError, DataFormatError
from deltacl.signal.chain import WindowFeatures
from deltacl.signal.normalize import NORM_SOURCES, MinMaxStats


class NormSource(StrEnum):
    """Where the min-max statistics of a day come from (its value is the config's and the rows' text).

    >>> NormSource.parse("frozen") is NormSource.FROZEN, str(NormSource.DAY)
    (True, 'day')
    >>> NormSource.parse("weekly")
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: preprocessing.normalization: expected one of ['calibration', 'day', 'frozen'], got 'weekly'
    """

    CALIBRATION = "calibration"
    DAY = "day"
    FROZEN = "frozen"

    @classmethod
    def parse(cls, value: object, key: str = "preprocessing.normalization") -> "NormSource":
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(key, f"one of {list(NORM_SOURCES)}", value) from None


@dataclass(frozen=True)
class Split:
    """``x: (n, d)`` normalized features, ``y: (n,)`` labels, ``repetitions: (n,)``."""

    x: torch.Tensor
    y: torch.Tensor
    repetitions: torch.Tensor


@dataclass(frozen=True)
class Experience:
    """One day of one subject, ready for a learner."""

    subject: str
    day: int
    calibration: Split
    test: Split
    stats: MinMaxStats
    norm_source: NormSource


@dataclass(frozen=True)
class DaySplits:
    """Raw (un-normalized) windows of one day with the calibration mask."""

    windows: WindowFeatures
    calibration_mask: torch.Tensor  # (n,) bool

    @classmethod
    def from_windows(cls, windows: WindowFeatures, calibration_repetitions: int, n_classes: int) -> "DaySplits":
        if calibration_repetitions < 1:
            raise ConfigError("scenario.calibration_repetitions", "an integer >= 1", calibration_repetitions)
        mask = torch.zeros(len(windows), dtype=torch.bool)
        for label in range(n_classes):
            of_class = windows.labels == label
            reps = torch.unique(windows.repetitions[of_class])
            if reps.numel() == 0:
                raise DataFormatError(windows.source, "labels", f"every class 0..{n_classes - 1} present on every day", f"class {label} missing")
            if reps.numel() <= calibration_repetitions:
                raise DataFormatError(
                    windows.source, "repetitions",
                    f"more than {calibration_repetitions} repetitions of class {label} (calibration + at least one test repetition)",
                    f"{reps.numel()} repetitions",
                )
            chosen = reps[:calibration_repetitions]
            mask |= of_class & torch.isin(windows.repetitions, chosen)
        return cls(windows, mask)

    def stats(self, source: NormSource | str = NormSource.CALIBRATION) -> MinMaxStats:
        """Min-max statistics of this day's calibration split or whole day (``frozen`` is
        another day's calibration statistics: see :func:`experiences_for_order`)."""
        feats, source = self.windows.features, NormSource(source)
        if source is NormSource.CALIBRATION:
            return MinMaxStats.fit(feats[self.calibration_mask], f"{self.windows.source} (calibration split)")
        if source is NormSource.DAY:
            return MinMaxStats.fit(feats, f"{self.windows.source} (whole day)")
        raise ValueError("DaySplits.stats: 'frozen' statistics belong to the order's first day (experiences_for_order)")

    def experience(self, stats: MinMaxStats, norm_source: NormSource) -> Experience:
        w = self.windows
        normalized = stats.apply(w.features)
        cal, test = self.calibration_mask, ~self.calibration_mask
        return Experience(
            subject=w.subject,
            day=w.day,
            calibration=Split(normalized[cal], w.labels[cal], w.repetitions[cal]),
            test=Split(normalized[test], w.labels[test], w.repetitions[test]),
            stats=stats,
            norm_source=norm_source,
        )


def experiences_for_order(days: list[DaySplits], order: tuple[int, ...], norm_source: NormSource) -> list[Experience]:
    """The experiences of one day order (indices into ``days``), normalized as configured."""
    source = NormSource(norm_source)  # a plain "day" works too; the config's value was checked by build_study
    if source is NormSource.FROZEN:
        frozen = days[order[0]].stats(NormSource.CALIBRATION)
        return [days[i].experience(frozen, source) for i in order]
    return [days[i].experience(days[i].stats(source), source) for i in order]
