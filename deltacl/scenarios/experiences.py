"""One recording day as one experience: calibration and test splits, normalized.

Split rule (SPEC §6), the same for every dataset: for each class, its first
``calibration_repetitions`` repetitions (by repetition index) form the calibration split
(train on the first day, update on later days); all other repetitions are the test split.
Both settings (batch and incremental) are tested on the same test repetitions.

With a calibration budget (:mod:`deltacl.scenarios.budget`: ``{first: k, later: [j, ...]}``)
the test split is fixed by the largest budget of the run, ``test_from = max(k, *later)``:
every day's test repetitions are those with index ``>= test_from`` (for an int budget,
``test_from = k``: the rule above), identical for every budget and setting, so the budgets
are comparable; repetitions ``j .. test_from - 1`` of a day with budget ``j`` are unused.
A later budget of 0 is a day without a recording: its calibration split is empty (0 rows,
the features' width and dtype), so a setting has nothing to update with.

Normalization statistics (SPEC §3.4) come from one of:

* ``calibration``: the day's own calibration split (what a device can do);
* ``day``: the whole day, test repetitions included (the paper's offline choice);
* ``frozen``: the first day of the order's calibration split, reused on every later day
  (no adaptation hidden in the preprocessing).

A day without a recording (budget 0) has no calibration statistics of its own: with the
``calibration`` source it uses those of the most recent day of the order that had a
recording (in one unit every later day has the same budget, so that is the order's first
day, shared by every order of a group); ``day`` (the whole day, offline) and ``frozen`` are
unchanged.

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
    #: (n,) bool; ``None``: every window outside the calibration split (an int budget)
    test_mask: torch.Tensor | None = None

    @classmethod
    def from_windows(cls, windows: WindowFeatures, calibration_repetitions: int, n_classes: int, test_from: int | None = None) -> "DaySplits":
        """Split one day: the first ``calibration_repetitions`` of each class calibrate (0: no
        recording, an empty split), those from index ``test_from`` on (default:
        ``calibration_repetitions``) test."""
        if calibration_repetitions < 0 or (test_from is None and calibration_repetitions < 1):
            raise ConfigError("scenario.calibration_repetitions", "an integer >= 1", calibration_repetitions)
        if test_from is not None and test_from < max(1, calibration_repetitions):
            raise ConfigError("scenario.calibration_repetitions", f"test repetitions from index >= {max(1, calibration_repetitions)}", test_from)
        split_at = calibration_repetitions if test_from is None else test_from
        mask = torch.zeros(len(windows), dtype=torch.bool)
        test = torch.zeros(len(windows), dtype=torch.bool)
        for label in range(n_classes):
            of_class = windows.labels == label
            reps = torch.unique(windows.repetitions[of_class])
            if reps.numel() == 0:
                raise DataFormatError(windows.source, "labels", f"every class 0..{n_classes - 1} present on every day", f"class {label} missing")
            if reps.numel() <= split_at:
                raise DataFormatError(
                    windows.source, "repetitions",
                    f"more than {split_at} repetitions of class {label} (calibration + at least one test repetition)",
                    f"{reps.numel()} repetitions",
                )
            chosen = reps[:calibration_repetitions]
            mask |= of_class & torch.isin(windows.repetitions, chosen)
            test |= of_class & torch.isin(windows.repetitions, reps[split_at:])
        return cls(windows, mask, None if test_from is None else test)

    @property
    def recorded(self) -> bool:
        """Whether the day has a calibration recording (budget >= 1)."""
        return bool(self.calibration_mask.any())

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
        cal = self.calibration_mask
        test = ~cal if self.test_mask is None else self.test_mask
        return Experience(
            subject=w.subject,
            day=w.day,
            calibration=Split(normalized[cal], w.labels[cal], w.repetitions[cal]),
            test=Split(normalized[test], w.labels[test], w.repetitions[test]),
            stats=stats,
            norm_source=norm_source,
        )


def experiences_for_order(
    days: list[DaySplits], order: tuple[int, ...], norm_source: NormSource, later_days: list[DaySplits] | None = None
) -> list[Experience]:
    """The experiences of one day order (indices into ``days``), normalized as configured.

    ``later_days``: the splits of the days at positions >= 1 (another calibration budget than
    the first day's; default ``days``). A day without a recording takes the ``calibration``
    statistics of the most recent day of the order that had one (module docstring).
    """
    source = NormSource(norm_source)  # a plain "day" works too; the config's value was checked by build_study
    later = days if later_days is None else later_days
    splits = [days[order[0]], *(later[i] for i in order[1:])]
    if source is NormSource.FROZEN:
        frozen = splits[0].stats(NormSource.CALIBRATION)
        return [s.experience(frozen, source) for s in splits]
    out, recent = [], None
    for s in splits:
        stats = recent if source is NormSource.CALIBRATION and not s.recorded else s.stats(source)
        recent = stats if source is NormSource.CALIBRATION and s.recorded else recent
        out.append(s.experience(stats, source))
    return out
