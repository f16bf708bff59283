"""The days scenario: domain-incremental learning, each recording day one experience.

For one subject and one order of its days, each *setting* is a stream:

* ``batch``: fit on the first day's calibration split, never update;
* ``incremental``: fit on the first day's calibration split; on each following day first
  ``update`` on that day's calibration split, then test;
* ``joint``: the upper bound: on each day re-``fit`` from scratch on the calibration splits
  of every day seen so far (what unlimited memory and compute would give);
* ``prequential``: as ``incremental``, then each day's test windows are streamed
  test-then-train (:mod:`deltacl.scenarios.prequential`: predict, then learn the labelled
  ones with ``learn_one``); its rows hold the streamed predictions' accuracy.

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

import copy
import itertools
import json
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.metrics import AccuracyMatrix, balanced_accuracy
from deltacl.scenarios.experiences import Experience
from deltacl.scenarios.prequential import Prequential, StreamedDay, check_learner, stream_day
from deltacl.scenarios.store import ResultRow, StreamFacts

SETTINGS = ("batch", "incremental", "joint", "prequential")
#: what runs when no settings are given (``prequential`` is asked for by name)
DEFAULT_SETTINGS = SETTINGS[:3]


def order_name(order: Sequence[int]) -> str:
    """``(0, 2, 1) -> "0-2-1"`` (day indices, 0-based)."""
    return "-".join(str(d) for d in order)


@dataclass
class StreamResult:
    """What one stream produced: tidy rows, the accuracy matrix, the final model, timings."""

    rows: list[ResultRow]
    matrix: AccuracyMatrix
    learner: Learner
    timings: dict[str, float] = field(default_factory=dict)
    #: ``prequential``: every streamed day of the orders run together (in the first result only)
    streamed: list[StreamedDay] = field(default_factory=list)


def explicit_orders(orders: object) -> list[tuple[int, ...]]:
    """``scenario.orders`` given as a list: non-empty, distinct orders of one length, each a
    permutation of the days ``0 .. n-1`` (checked here, before any data; the number of days of
    each subject is checked again in :meth:`DaysScenario.orders_for`).

    >>> explicit_orders([[0, 1, 2], [2, 0, 1]])
    [(0, 1, 2), (2, 0, 1)]
    >>> explicit_orders([[0, 1, 2], [0, 1, 2]])
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: scenario.orders: expected distinct day orders (each stream once), got [[0, 1, 2], [0, 1, 2]]
    """
    key = "scenario.orders"
    try:
        parsed = [list(o) for o in orders]  # type: ignore[union-attr]
    except TypeError:
        raise ConfigError(key, "'chronological', 'reverse', 'all' or a list of day orders such as [[0,1,2],[2,1,0]]", _plain(orders)) from None
    if not parsed:
        raise ConfigError(key, "at least one day order ('chronological', 'reverse', 'all' or e.g. [[0,1,2]]); an empty list runs nothing", [])
    out = []
    for order in parsed:
        if not order or not all(isinstance(d, int) and not isinstance(d, bool) for d in order):
            raise ConfigError(key, "day orders of integer day indices, e.g. [[0,1,2],[2,1,0]]", _plain(orders))
        if sorted(order) != list(range(len(order))):
            raise ConfigError(key, f"permutations of the days 0..{len(order) - 1} (every day once in each order)", order)
        out.append(tuple(order))
    if len({len(o) for o in out}) > 1:
        raise ConfigError(key, "orders of one length (the number of days)", _plain(orders))
    if len(set(out)) != len(out):
        raise ConfigError(key, "distinct day orders (each stream once)", _plain(orders))
    return out


def _plain(value: object) -> object:
    """A ListConfig (or any nested sequence) as plain lists, for messages."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        return value
    return [_plain(v) for v in value]  # type: ignore[union-attr]


class DaysScenario:
    """Configuration and execution of the days scenario.

    Args:
        calibration_repetitions: repetitions per class in the calibration split (2 in the paper).
        settings: which of :data:`SETTINGS` to run, side by side (default: batch, incremental, joint).
        orders: ``"chronological"``, ``"reverse"``, ``"all"`` (every permutation), or an
            explicit list of day orders such as ``[[0, 1, 2], [2, 0, 1]]``.
        evaluate: ``"matrix"`` tests every day after every experience (the full accuracy
            matrix); ``"summary"`` tests only what per-day accuracy, ACC, BWT and FWT need
            (``R[j, j]``, ``R[j-1, j]`` and the last row) — far fewer rows for ``orders=all``.
        prequential: ``{delay, fraction, smoothing}`` of the ``prequential`` setting
            (:class:`~deltacl.scenarios.prequential.Prequential`, checked there).
    """

    def __init__(
        self,
        calibration_repetitions: int = 2,
        settings: Sequence[str] = DEFAULT_SETTINGS,
        orders: str | Sequence[Sequence[int]] = "chronological",
        evaluate: str = "matrix",
        prequential: dict | None = None,
    ) -> None:
        self.prequential = Prequential.from_config(prequential)
        if evaluate not in ("matrix", "summary"):
            raise ConfigError("scenario.evaluate", "'matrix' or 'summary'", evaluate)
        self.evaluate = evaluate
        if int(calibration_repetitions) != calibration_repetitions or calibration_repetitions < 1:
            raise ConfigError("scenario.calibration_repetitions", "an integer >= 1", calibration_repetitions)
        bad = [s for s in settings if s not in SETTINGS]
        if bad or not settings:
            raise ConfigError("scenario.settings", f"a non-empty list drawn from {list(SETTINGS)}", list(settings))
        if isinstance(orders, str) and orders not in ("chronological", "reverse", "all"):
            raise ConfigError("scenario.orders", "'chronological', 'reverse', 'all' or a list of day orders", orders)
        self.calibration_repetitions = int(calibration_repetitions)
        self.settings = tuple(settings)
        self.orders = orders if isinstance(orders, str) else explicit_orders(orders)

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

    def run_stream(self, experiences: list[Experience], setting: str, make_learner: Callable[[], Learner], facts: StreamFacts) -> StreamResult:
        """Train and test one setting along one order of experiences."""
        by_day = {exp.day: exp for exp in experiences}
        return self.run_orders(by_day, [tuple(exp.day for exp in experiences)], setting, make_learner, facts)[0]

    def run_orders(
        self, experiences: dict[int, Experience], orders: Sequence[tuple[int, ...]], setting: str, make_learner: Callable[[], Learner], facts: StreamFacts
    ) -> list[StreamResult]:
        """Run one setting along several orders, sharing the work of common prefixes.

        Orders that share a prefix share the model after it: the prefixes form a tree, each
        node is trained and tested once, and the learner is copied where the tree branches.
        The rows equal those of running every order from scratch (tested).

        Args:
            experiences: day index -> experience, normalized for these orders (the ``frozen``
                source depends on the first day, so all orders given share their first day when
                it is used).
            orders: day orders (tuples of day indices).
            facts: the columns every row shares (subject, learner, classes, ...).
        """
        if setting not in SETTINGS:
            raise ConfigError("scenario.settings", f"one of {SETTINGS}", setting)
        n_classes = facts.n_classes
        children: dict[tuple[int, ...], list[int]] = {}
        for order in orders:
            for i in range(len(order)):
                kids = children.setdefault(order[:i], [])
                if order[i] not in kids:
                    kids.append(order[i])
            children.setdefault(tuple(order), [])
        all_days = sorted(experiences)
        timings = {"fit_s": 0.0, "update_s": 0.0, "predict_s": 0.0, "predicted_windows": 0}
        streamed: list[StreamedDay] = []
        evaluations: dict[tuple[int, ...], dict[int, list[tuple[int, float, int]]]] = {}
        final: dict[tuple[int, ...], Learner] = {}
        rule = ""

        def visit(prefix: tuple[int, ...], learner: Learner) -> None:
            nonlocal rule
            step = len(prefix) - 1
            exp = experiences[prefix[-1]]
            start = time.perf_counter()
            if step == 0:
                learner.fit(exp.calibration.x, exp.calibration.y)
                timings["fit_s"] += time.perf_counter() - start
            elif setting in ("incremental", "prequential"):
                learner.update(exp.calibration.x, exp.calibration.y)
                timings["update_s"] += time.perf_counter() - start
            elif setting == "joint":
                learner.fit(torch.cat([experiences[d].calibration.x for d in prefix]), torch.cat([experiences[d].calibration.y for d in prefix]))
                timings["fit_s"] += time.perf_counter() - start
            rule = {"batch": "none", "incremental": learner.update_rule, "joint": "joint_retrain", "prequential": learner.update_rule}[setting]
            kids = children[prefix]
            wanted = all_days if self.evaluate == "matrix" or not kids else sorted({prefix[-1], *kids})
            if setting == "prequential":  # the day streamed, then only days not learned yet (no leak)
                per_rep, day = stream_day(self.prequential, learner, prefix, exp, facts, timings)
                streamed.append(day)
                evaluations[prefix] = {prefix[-1]: per_rep, **{d: self._test(learner, experiences[d], n_classes, timings) for d in wanted if d not in prefix}}
            elif setting == "batch" and step > 0:  # the day-1 model: reuse its scores
                root = evaluations[prefix[:1]]
                missing = [d for d in wanted if d not in root]
                root.update({d: self._test(learner, experiences[d], n_classes, timings) for d in missing})
                evaluations[prefix] = {d: root[d] for d in wanted}
            else:
                evaluations[prefix] = {d: self._test(learner, experiences[d], n_classes, timings) for d in wanted}
            if not kids:
                final[prefix] = learner
            for index, day in enumerate(kids):
                visit((*prefix, day), learner if index == len(kids) - 1 else copy.deepcopy(learner))

        roots = children[()]
        for index, day in enumerate(roots):
            learner = make_learner()
            if setting == "prequential":
                check_learner(type(learner), [setting])
            visit((day,), learner)
        results = []
        for order in orders:
            order = tuple(order)
            results.append(self._collect(order, evaluations, final[order], rule, setting, facts, timings if not results else {}))
        results[0].streamed.extend(streamed)
        return results

    def _collect(self, order, evaluations, learner, rule, setting, facts: StreamFacts, timings) -> StreamResult:
        n = len(order)
        values = np.full((n, n), np.nan)
        rows: list[ResultRow] = []
        name = order_name(order)
        hyperparameters = json.dumps(learner.hyperparameters(), sort_keys=True)
        position_of = {day: i for i, day in enumerate(order)}
        extra = self.prequential.row_columns() if setting == "prequential" else {}  # other settings: the columns' neutral defaults
        for step in range(n):
            node = evaluations[order[: step + 1]]
            if self.evaluate == "summary" and step < n - 1:  # this order's cells only (the node may hold more)
                node = {d: node[d] for d in order[step : step + 2]}
            elif self.evaluate == "matrix" and setting == "prequential":  # the days of this order not learned yet
                node = {d: node[d] for d in order[step:]}
            for day in sorted(node, key=position_of.__getitem__):
                per_rep = node[day]
                position = position_of[day]
                values[step, position] = np.mean([acc for _, acc, _ in per_rep])
                for rep, acc, count in per_rep:
                    rows.append(facts.row(
                        order=name, setting=setting, update_rule=rule, step=step, trained_day=order[step], day=day,
                        day_position=position, test_repetition=rep, accuracy=acc, n_windows=count, hyperparameters=hyperparameters, **extra,
                    ))
        return StreamResult(rows, AccuracyMatrix.from_array(values, chance=1.0 / facts.n_classes), learner, dict(timings))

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
