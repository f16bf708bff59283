"""``scenario.memory_days``: the model keeps only the last ``N`` days of the order.

``memory_days = None`` (the paper, the default) keeps every day. With ``N``:

* ``incremental``: on day ``t`` (step ``t`` of the order) the learner first ``update``s with day
  ``t``, then ``forget``s day ``t - N`` (added ``N`` updates ago, so ``age = N``: a learner with a
  forgetting factor ``beta`` removes the ``beta^N`` its contribution still carries, exactly).
  After step ``t`` the model holds the days ``t - N + 1 .. t``. The RLSC family removes a day
  exactly by a rank-``k`` Cholesky downdate (:meth:`deltacl.learners.RLSC.forget`); a learner
  without :meth:`~deltacl.learners.base.Learner.forget` re-fits on the kept days at every step
  instead, and its rows say so: ``update_rule = "window_retrain"``.
* ``joint``: re-fit on the kept days' calibration splits: the batch reference of the window.
* ``batch``: the day-1 model, never updated: the window does not apply.
* ``renormalize`` / ``self_training`` (label-free) and ``prequential`` (within-day learning of
  the test windows, which no block downdate could remove): not windowed; their rows record 0.
* A later calibration budget of 0 (days without a recording) is refused with a window
  (:meth:`check_budget`): the window could hold no labelled day.

Classes seen only on removed days stay in the model (see ``Learner.forget``); in the days
scenario every day holds every class.

The ``memory_days`` row column (:class:`~deltacl.scenarios.store.ResultRow`) records ``N``
for the incremental and joint rows, ``0`` (= all days) without a window and for ``batch``.

Example:
    >>> window = MemoryWindow(2)
    >>> window.kept((3, 1, 0, 2)), window.removed((3, 1, 0)), MemoryWindow(None).kept((3, 1, 0))
    ((0, 2), 3, (3, 1, 0))
    >>> MemoryWindow(0)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: scenario.memory_days: expected null (keep every day) or an integer >= 1 (the days the model keeps), got 0
"""

from __future__ import annotations

from typing import Mapping

import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.scenarios.experiences import Experience

#: the settings the window applies to: those that learn from labels (``batch`` never updates; the
#: label-free settings and ``prequential`` keep every day, their rows say ``memory_days = 0``)
WINDOWED = ("incremental", "joint")

#: ``update_rule`` of incremental rows whose learner has no ``forget``: a re-fit on the kept days
WINDOW_RETRAIN = "window_retrain"


def check_memory_days(value: object) -> int | None:
    """``scenario.memory_days``: ``None`` or an integer ``>= 1`` (the one check of the key)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError("scenario.memory_days", "null (keep every day) or an integer >= 1 (the days the model keeps)", value)
    return int(value)


class MemoryWindow:
    """The last ``days`` days of an order (``None``: all), and how each setting keeps them."""

    def __init__(self, days: int | None) -> None:
        self.days = check_memory_days(days)

    def check_budget(self, later: tuple[int, ...]) -> None:
        """Refuse a window over days without a recording (``later`` budget 0)."""
        if self.days is not None and 0 in later:
            raise ConfigError(
                "scenario.memory_days", "null with a later calibration budget of 0 (a window of the last N days would hold days without labels)",
                f"{self.days} with later {list(later)}",
            )

    def kept(self, prefix: tuple[int, ...]) -> tuple[int, ...]:
        """The days the model holds after training through ``prefix``."""
        return prefix if self.days is None else prefix[-self.days :]

    def removed(self, prefix: tuple[int, ...]) -> int | None:
        """The day that leaves the window at the last step of ``prefix`` (``None``: none)."""
        if self.days is None or len(prefix) <= self.days:
            return None
        return prefix[-self.days - 1]

    def column(self, setting: str) -> int:
        """The ``memory_days`` row value: ``N``, or 0 (all days) without a window and for batch."""
        return self.days if self.days is not None and setting in WINDOWED else 0

    def update_rule(self, setting: str, learner: Learner) -> str:
        """The rule the rows record: the learner's own, or :data:`WINDOW_RETRAIN` (no ``forget``)."""
        if setting == "incremental" and self.days is not None and not learner.can_forget():
            return WINDOW_RETRAIN
        return {"batch": "none", "renormalize": "none", "self_training": learner.update_rule, "incremental": learner.update_rule, "joint": "joint_retrain", "prequential": learner.update_rule}[setting]

    def incremental_step(self, learner: Learner, prefix: tuple[int, ...], experiences: Mapping[int, Experience]) -> None:
        """Day ``prefix[-1]`` arrives (not the first): update, then drop the day leaving the window."""
        today = experiences[prefix[-1]].calibration
        if self.days is None:
            if today.y.numel():  # a day without a recording (later budget 0): nothing to update with
                learner.update(today.x, today.y)
        elif learner.can_forget():
            learner.update(today.x, today.y)
            gone = self.removed(prefix)
            if gone is not None:
                old = experiences[gone].calibration
                learner.forget(old.x, old.y, age=self.days)
        else:
            self.refit(learner, prefix, experiences)

    def refit(self, learner: Learner, prefix: tuple[int, ...], experiences: Mapping[int, Experience]) -> None:
        """``fit`` on the calibration splits of the kept days (``joint``, and the fallback)."""
        days = self.kept(prefix)
        learner.fit(torch.cat([experiences[d].calibration.x for d in days]), torch.cat([experiences[d].calibration.y for d in days]))
