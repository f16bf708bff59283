"""The days scenario: domain-incremental learning, each recording day one experience.

For one subject and one order of its days, each *setting* is a stream:

* ``batch``: fit on the first day's calibration split, never update;
* ``incremental``: fit on the first day's calibration split; on each following day first
  ``update`` on that day's calibration split, then test;
* ``joint``: the upper bound: on each day re-``fit`` from scratch on the calibration splits
  of every day seen so far (what unlimited memory and compute would give).

After every experience the model is tested on the test split of every day of the order,
which fills the accuracy matrix (:class:`~deltacl.metrics.AccuracyMatrix`); the result
rows hold the balanced accuracy of each test repetition.

Example:
    >>> DaysScenario(orders="chronological").orders_for(3)
    [(0, 1, 2)]
    >>> len(DaysScenario(orders="all").orders_for(3))
    6
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.metrics import AccuracyMatrix, balanced_accuracy
from deltacl.scenarios.experiences import Experience

SETTINGS = ("batch", "incremental", "joint")


def order_name(order: Sequence[int]) -> str:
    """``(0, 2, 1) -> "0-2-1"`` (day indices, 0-based)."""
    return "-".join(str(d) for d in order)


@dataclass
class StreamResult:
    """What one stream produced: tidy rows, the accuracy matrix, the final model, timings."""

    rows: list[dict]
    matrix: AccuracyMatrix
    learner: Learner
    timings: dict[str, float] = field(default_factory=dict)


class DaysScenario:
    """Configuration and execution of the days scenario.

    Args:
        calibration_repetitions: repetitions per class in the calibration split (2 in the paper).
        settings: which of ``("batch", "incremental", "joint")`` to run, side by side.
        orders: ``"chronological"``, ``"reverse"``, ``"all"`` (every permutation), or an
            explicit list of day orders such as ``[[0, 1, 2], [2, 0, 1]]``.
    """

    def __init__(self, calibration_repetitions: int = 2, settings: Sequence[str] = SETTINGS, orders: str | Sequence[Sequence[int]] = "chronological") -> None:
        if int(calibration_repetitions) != calibration_repetitions or calibration_repetitions < 1:
            raise ConfigError("scenario.calibration_repetitions", "an integer >= 1", calibration_repetitions)
        bad = [s for s in settings if s not in SETTINGS]
        if bad or not settings:
            raise ConfigError("scenario.settings", f"a non-empty list drawn from {list(SETTINGS)}", list(settings))
        if isinstance(orders, str) and orders not in ("chronological", "reverse", "all"):
            raise ConfigError("scenario.orders", "'chronological', 'reverse', 'all' or a list of day orders", orders)
        self.calibration_repetitions = int(calibration_repetitions)
        self.settings = tuple(settings)
        self.orders = orders if isinstance(orders, str) else [tuple(int(d) for d in o) for o in orders]

    def orders_for(self, n_days: int) -> list[tuple[int, ...]]:
        days = tuple(range(n_days))
        if self.orders == "chronological":
            return [days]
        if self.orders == "reverse":
            return [days[::-1]]
        if self.orders == "all":
            return list(itertools.permutations(days))
        for order in self.orders:
            if sorted(order) != list(days):
                raise ConfigError("scenario.orders", f"permutations of the days {list(days)}", list(order))
        return list(self.orders)

    def run_stream(self, experiences: list[Experience], setting: str, make_learner: Callable[[], Learner], order: str, meta: dict) -> StreamResult:
        """Train and test one setting along one order of experiences."""
        if setting not in SETTINGS:
            raise ConfigError("scenario.settings", f"one of {SETTINGS}", setting)
        learner = make_learner()
        n = len(experiences)
        n_classes = int(meta["n_classes"])
        values = np.zeros((n, n))
        rows: list[dict] = []
        timings = {"fit_s": 0.0, "update_s": 0.0, "predict_s": 0.0, "predicted_windows": 0}
        cached: list[list[tuple[int, float, int]]] | None = None
        rule = {"batch": "none", "incremental": learner.update_rule, "joint": "joint_retrain"}[setting]
        for step, exp in enumerate(experiences):
            changed = step == 0 or setting != "batch"
            start = time.perf_counter()
            if step == 0:
                learner.fit(exp.calibration.x, exp.calibration.y)
                timings["fit_s"] += time.perf_counter() - start
            elif setting == "incremental":
                learner.update(exp.calibration.x, exp.calibration.y)
                timings["update_s"] += time.perf_counter() - start
            elif setting == "joint":
                seen = experiences[: step + 1]
                learner.fit(torch.cat([e.calibration.x for e in seen]), torch.cat([e.calibration.y for e in seen]))
                timings["fit_s"] += time.perf_counter() - start
            if changed or cached is None:
                cached = [self._test(learner, ev, n_classes, timings) for ev in experiences]
            for position, (ev, per_rep) in enumerate(zip(experiences, cached)):
                values[step, position] = np.mean([acc for _, acc, _ in per_rep])
                for rep, acc, count in per_rep:
                    rows.append(
                        {
                            **meta["row"],
                            "order": order,
                            "setting": setting,
                            "update_rule": rule,
                            "step": step,
                            "trained_day": exp.day,
                            "day": ev.day,
                            "day_position": position,
                            "test_repetition": rep,
                            "accuracy": acc,
                            "n_windows": count,
                            "norm_source": ev.norm_source,
                        }
                    )
        matrix = AccuracyMatrix.from_array(values, chance=1.0 / n_classes)
        return StreamResult(rows, matrix, learner, timings)

    @staticmethod
    def _test(learner: Learner, exp: Experience, n_classes: int, timings: dict) -> list[tuple[int, float, int]]:
        """Balanced accuracy of each test repetition: ``[(repetition, accuracy, n_windows)]``."""
        start = time.perf_counter()
        preds = learner.predict(exp.test.x)
        timings["predict_s"] += time.perf_counter() - start
        timings["predicted_windows"] += int(preds.shape[0])
        out = []
        for rep in torch.unique(exp.test.repetitions).tolist():
            mask = exp.test.repetitions == rep
            out.append((int(rep), balanced_accuracy(preds[mask], exp.test.y[mask], n_classes), int(mask.sum())))
        return out
