"""The calibration budget: labelled repetitions per class on the first day and on later days.

``scenario.calibration_repetitions`` is either

* an int ``k`` (the paper's protocol, 2): every day calibrates on its first ``k`` repetitions
  of each class; rows, part files and checkpoints are those of deltacl before the budget axis;
* a mapping ``{first: k, later: j}`` with ``later`` an int or a list of ints: the order's first
  day calibrates on ``k`` repetitions (``k >= 1``: a model needs data), every later day on ``j``
  (``j >= 0``; ``0`` = no recording that day, the "no calibration" end point). A list of later
  budgets is an axis inside one run: every (subject, order group, setting, learner) unit runs
  once per later budget. From the command line (Hydra's dict / list syntax)::

      python -m deltacl +scenario=days 'scenario.calibration_repetitions={first:2,later:[0,1,2]}'

**Test split** (:attr:`CalibrationBudget.test_from`): identical for every budget and setting
of a run, so the budgets are comparable: every day's test repetitions are those with index
``>= max(first, *later)`` (0-based, in the order of each class's repetition ids). With an int
budget that is today's rule (the repetitions after the first ``k``).

**Unit names** (:meth:`CalibrationBudget.unit_tag`): a unit computed exactly as the int form
``first`` would compute it (``later == first == test_from``) keeps its plain part-file and
checkpoint name, every other one gets ``later<j>`` in it (``P01__0-1-2__incremental__rlsc__later0.csv``),
so an old run folder resumes with nothing recomputed.

Example:
    >>> b = CalibrationBudget.parse({"first": 2, "later": [0, 1, 2]})
    >>> b.first, b.later, b.test_from, [b.unit_tag(j) for j in b.later]
    (2, (0, 1, 2), 2, ['later0', 'later1', ''])
    >>> CalibrationBudget.parse(2).describe(), b.describe()
    (2, {'first': 2, 'later': [0, 1, 2]})
    >>> CalibrationBudget.parse({"first": 0, "later": 1})
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: scenario.calibration_repetitions: expected first: an integer >= 1 (the first day trains the model), got 0
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch

from deltacl.errors import ConfigError

def _integer(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class CalibrationBudget:
    """Labelled repetitions per class: ``first`` on the order's first day, each of ``later`` on
    every later day (one value per unit); ``scalar``: configured as one int."""

    first: int
    later: tuple[int, ...]
    scalar: bool = False

    @classmethod
    def parse(cls, value: object) -> "CalibrationBudget":
        """An int or ``{first: k, later: j | [j, ...]}`` (a DictConfig / ListConfig too), checked once."""
        if _integer(value):
            if value < 1:
                raise ConfigError("scenario.calibration_repetitions", "an integer >= 1 or {first: k, later: j} (e.g. {first:2,later:[0,1,2]})", value)
            return cls(int(value), (int(value),), scalar=True)
        if not isinstance(value, Mapping) and not hasattr(value, "keys"):
            raise ConfigError("scenario.calibration_repetitions", "an integer >= 1 or {first: k, later: j | [j, ...]} (e.g. {first:2,later:[0,1,2]})", value)
        extra = sorted(set(value.keys()) - {"first", "later"})  # type: ignore[union-attr]
        if extra or "first" not in value or "later" not in value:  # type: ignore[operator]
            raise ConfigError("scenario.calibration_repetitions", "exactly the keys first and later, e.g. {first:2,later:[0,1,2]}", dict(value))  # type: ignore[arg-type]
        first, later = value["first"], value["later"]  # type: ignore[index]
        if not _integer(first) or first < 1:
            raise ConfigError("scenario.calibration_repetitions", "first: an integer >= 1 (the first day trains the model)", first)
        values = [later] if _integer(later) else (list(later) if hasattr(later, "__iter__") and not isinstance(later, (str, bytes)) else None)
        if not values or not all(_integer(j) and j >= 0 for j in values):
            raise ConfigError("scenario.calibration_repetitions", "later: an integer >= 0 or a non-empty list of them (0 = no recording on later days)", later if values is None else list(values))
        if len(set(values)) != len(values):
            raise ConfigError("scenario.calibration_repetitions", "later: distinct budgets (each unit once per budget)", list(values))
        return cls(int(first), tuple(int(j) for j in values))

    @property
    def test_from(self) -> int:
        """The first test repetition index of every day: the largest budget of the run."""
        return max(self.first, *self.later)

    @property
    def values(self) -> tuple[int, ...]:
        """Every repetition count a day is split with (first and later), sorted."""
        return tuple(sorted({self.first, *self.later}))

    def scalar_form(self, later: int) -> bool:
        """Whether the unit of ``later`` is computed exactly as the int budget ``first``."""
        return later == self.first == self.test_from

    def unit_tag(self, later: int) -> str:
        """``""`` for the int form's units (plain names), else ``"later<j>"``."""
        return "" if self.scalar_form(later) else tag(later)

    def describe(self) -> int | dict:
        """As configured, plain (``summary.json``): the int, or ``{"first": k, "later": [...]}``."""
        return self.first if self.scalar else {"first": self.first, "later": list(self.later)}

    def train_repetitions(self, n_days: int) -> int:
        """Repetitions per class ``joint`` refits on at most: ``first + (n_days - 1) * max(later)``."""
        return self.first + max(0, n_days - 1) * max(self.later)


def tag(later: int) -> str:
    """``0 -> "later0"``: the part-file / checkpoint component of a later budget."""
    return f"later{later}"


def repetition_seconds(labels: list[torch.Tensor], repetitions: list[torch.Tensor], window_ms: float, hop_ms: float) -> float:
    """Mean seconds one repetition lasts, measured from the windows: over every (day, class,
    repetition) with ``n`` windows, the span they cover, ``((n - 1) * hop + window) / 1000``.

    The windows are what the learner is calibrated on (a dataset's nominal repetition length
    may include trimmed or unlabelled parts), and every dataset has them.

    >>> labels, reps = [torch.tensor([0, 0, 0, 1, 1, 1])], [torch.tensor([0, 0, 1, 0, 0, 0])]
    >>> repetition_seconds(labels, reps, window_ms=200.0, hop_ms=50.0)  # spans 250, 200, 300 ms
    0.25
    """
    spans = []
    for y, r in zip(labels, repetitions):
        if y.shape != r.shape or y.ndim != 1:
            raise ValueError(f"repetition_seconds: labels and repetitions must be 1-D of one length, got {tuple(y.shape)} and {tuple(r.shape)}")
        if y.numel() == 0:
            continue
        y, r = y.long(), r.long()
        # one integer per (class, repetition), ordered as the pairs: a 1-D unique (a sort), where
        # torch.unique(dim=0) of the pairs took ~7 ms a DELTA day
        low = int(r.min())
        _, counts = torch.unique((y - int(y.min())) * (int(r.max()) - low + 1) + (r - low), return_counts=True)
        spans.append(((counts.double() - 1.0) * hop_ms + window_ms) / 1000.0)
    return float(torch.cat(spans).mean()) if spans else float("nan")
