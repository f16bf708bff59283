"""The days scenario: domain-incremental learning, each recording day one experience.

For one subject and one order of its days, each *setting* is a stream:

* ``batch``: fit on the first day's calibration split, never update;
* ``incremental``: fit on the first day's calibration split; on each following day first
  ``update`` on that day's calibration split, then test (a day without a recording, a later
  calibration budget of 0, has nothing to update with: the model is tested as it is);
* ``joint``: the upper bound: on each day re-``fit`` from scratch on the calibration splits
  of every day seen so far (what unlimited memory and compute would give);
* ``renormalize`` and ``self_training``: label-free daily adaptation (the day's own
  normalization statistics; plus pseudo-labels of the day's calibration windows), see
  :mod:`deltacl.scenarios.adaptation`.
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
from deltacl.scenarios.adaptation import PseudoLabels, SelfTraining, self_train_day
from deltacl.scenarios.budget import CalibrationBudget
from deltacl.scenarios.experiences import Experience
from deltacl.scenarios.memory import MemoryWindow
from deltacl.scenarios.prequential import Prequential, StreamedDay, check_learner, stream_day
from deltacl.scenarios.store import ResultRow, StreamFacts

SETTINGS = ("batch", "renormalize", "self_training", "incremental", "joint", "prequential")
#: what runs when ``settings`` is not given (the paper's settings and the joint upper bound; the others are asked for by name)
DEFAULT_SETTINGS = ("batch", "incremental", "joint")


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
        calibration_repetitions: repetitions per class in the calibration split (2 in the paper),
            or ``{first: k, later: j | [j, ...]}``: a budget for the first day and later days
            (:mod:`deltacl.scenarios.budget`, parsed into :attr:`budget`;
            :attr:`calibration_repetitions` is then ``first``).
        settings: which of :data:`SETTINGS` to run, side by side.
        orders: ``"chronological"``, ``"reverse"``, ``"all"`` (every permutation), or an
            explicit list of day orders such as ``[[0, 1, 2], [2, 0, 1]]``.
        evaluate: ``"matrix"`` tests every day after every experience (the full accuracy
            matrix); ``"summary"`` tests only what per-day accuracy, ACC, BWT and FWT need
            (``R[j, j]``, ``R[j-1, j]`` and the last row) — far fewer rows for ``orders=all``.
        self_training: ``{threshold, class_cap}`` of the ``self_training`` setting
            (:class:`~deltacl.scenarios.adaptation.SelfTraining`).
        memory_days: ``None`` keeps every day (the paper); ``N >= 1``: the model keeps only the
            last ``N`` days (:mod:`deltacl.scenarios.memory`).
        prequential: ``{delay, fraction, smoothing}`` of the ``prequential`` setting
            (:class:`~deltacl.scenarios.prequential.Prequential`, checked there).
    """

    def __init__(
        self,
        calibration_repetitions: int | dict = 2,
        settings: Sequence[str] = DEFAULT_SETTINGS,
        orders: str | Sequence[Sequence[int]] = "chronological",
        evaluate: str = "matrix",
        self_training: object = None,
        memory_days: int | None = None,
        prequential: dict | None = None,
    ) -> None:
        self.memory = MemoryWindow(memory_days)
        self.prequential = Prequential.from_config(prequential)
        if evaluate not in ("matrix", "summary"):
            raise ConfigError("scenario.evaluate", "'matrix' or 'summary'", evaluate)
        self.evaluate = evaluate
        self.budget = CalibrationBudget.parse(calibration_repetitions)
        self.memory.check_budget(self.budget.later)
        bad = [s for s in settings if s not in SETTINGS]
        if bad or not settings:
            raise ConfigError("scenario.settings", f"a non-empty list drawn from {list(SETTINGS)}", list(settings))
        if isinstance(orders, str) and orders not in ("chronological", "reverse", "all"):
            raise ConfigError("scenario.orders", "'chronological', 'reverse', 'all' or a list of day orders", orders)
        self.calibration_repetitions = self.budget.first
        self.settings = tuple(settings)
        self.orders = orders if isinstance(orders, str) else explicit_orders(orders)
        self.self_training = SelfTraining.from_config(self_training)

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
        self, experiences: dict[int, Experience], orders: Sequence[tuple[int, ...]], setting: str, make_learner: Callable[[], Learner], facts: StreamFacts,
        features: "TestFeatures | None" = None,
    ) -> list[StreamResult]:
        """Run one setting along several orders, sharing the work of common prefixes.

        Orders that share a prefix share the model after it: the prefixes form a tree, each
        node is trained and tested once, and the learner is copied where the tree branches.
        The rows equal those of running every order from scratch (tested).

        Args:
            experiences: day index -> experience, normalized for these orders (the ``frozen``
                source depends on the first day, so all orders given share their first day when
                it is used); for a label-free setting with each day's own calibration
                statistics (:func:`deltacl.scenarios.adaptation.norm_source_for`).
            orders: day orders (tuples of day indices).
            facts: the columns every row shares (subject, learner, classes, ...).
            features: the test features already computed for these experiences (e.g. by another
                setting of the same unit group); a new cache when None.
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
        features = features if features is not None else TestFeatures()
        pseudo: dict[tuple[int, ...], PseudoLabels] = {}  # self_training: what each step added
        rule = ""

        def visit(prefix: tuple[int, ...], learner: Learner) -> None:
            nonlocal rule
            step = len(prefix) - 1
            exp = experiences[prefix[-1]]
            start = time.perf_counter()
            if step == 0:
                learner.fit(exp.calibration.x, exp.calibration.y)
                timings["fit_s"] += time.perf_counter() - start
            elif setting == "incremental":
                self.memory.incremental_step(learner, prefix, experiences)
                timings["update_s"] += time.perf_counter() - start
            elif setting == "prequential":
                if exp.calibration.y.numel():  # no recording (later budget 0): the day is learned from its stream only
                    learner.update(exp.calibration.x, exp.calibration.y)
                timings["update_s"] += time.perf_counter() - start
            elif setting == "joint":
                self.memory.refit(learner, prefix, experiences)
                timings["fit_s"] += time.perf_counter() - start
            elif setting == "self_training":
                pseudo[prefix] = self_train_day(learner, exp.calibration, self.self_training)
                timings["update_s"] += time.perf_counter() - start
            rule = self.memory.update_rule(setting, learner)
            kids = children[prefix]
            wanted = all_days if self.evaluate == "matrix" or not kids else sorted({prefix[-1], *kids})
            if setting == "prequential":  # the day streamed, then only days not learned yet (no leak)
                per_rep, day = stream_day(self.prequential, learner, prefix, exp, facts, timings)
                streamed.append(day)
                evaluations[prefix] = {prefix[-1]: per_rep, **{d: self._test(learner, experiences[d], n_classes, timings, features) for d in wanted if d not in prefix}}
            elif setting in ("batch", "renormalize") and step > 0:  # the day-1 model (each day's own normalization does not depend on the prefix): reuse its scores
                root = evaluations[prefix[:1]]
                missing = [d for d in wanted if d not in root]
                root.update({d: self._test(learner, experiences[d], n_classes, timings, features) for d in missing})
                evaluations[prefix] = {d: root[d] for d in wanted}
            else:
                evaluations[prefix] = {d: self._test(learner, experiences[d], n_classes, timings, features) for d in wanted}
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
            results.append(self._collect(order, evaluations, final[order], rule, setting, facts, timings if not results else {}, pseudo))
        results[0].streamed.extend(streamed)
        return results

    def _collect(self, order, evaluations, learner, rule, setting, facts: StreamFacts, timings, pseudo) -> StreamResult:
        n = len(order)
        values = np.full((n, n), np.nan)
        rows: list[ResultRow] = []
        name = order_name(order)
        hyperparameters = json.dumps(learner.hyperparameters(), sort_keys=True)
        position_of = {day: i for i, day in enumerate(order)}
        extra = self.prequential.row_columns() if setting == "prequential" else {}  # other settings: the columns' neutral defaults
        for step in range(n):
            node = evaluations[order[: step + 1]]
            added = pseudo.get(order[: step + 1], PseudoLabels())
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
                        pseudo_labelled=added.count, pseudo_label_accuracy=added.accuracy,
                        memory_days=self.memory.column(setting),
                    ))
        return StreamResult(rows, AccuracyMatrix.from_array(values, chance=1.0 / facts.n_classes), learner, dict(timings))

    @staticmethod
    def _test(learner: Learner, exp: Experience, n_classes: int, timings: dict, features: "TestFeatures") -> list[tuple[int, float, int]]:
        """Balanced accuracy of each test repetition: ``[(repetition, accuracy, n_windows)]``."""
        start = time.perf_counter()
        preds = learner.predict_features(features.of(learner, exp.test.x))
        timings["predict_s"] += time.perf_counter() - start
        timings["predicted_windows"] += int(preds.shape[0])
        out = []
        for rep in torch.unique(exp.test.repetitions).tolist():
            mask = exp.test.repetitions == rep
            out.append((int(rep), balanced_accuracy(preds[mask], exp.test.y[mask], n_classes), int(mask.sum())))
        return out


class TestFeatures:
    """The :meth:`Learner.test_features` of each test split, computed once and reused by every
    model that scores it (all models of one setting along the orders, and the other settings of
    the same experiences; the feature map of the RLSC family depends only on the constructor
    arguments). Keyed by the split's tensor (held, so the key stays unique) and the learner's
    class and hyperparameters. At most ``max_bytes`` are kept; beyond that features are recomputed.

    >>> from deltacl.learners import RFRLSC
    >>> x = torch.rand(20, 3, dtype=torch.float64); model = RFRLSC(n_features=8).fit(x, (x[:, 0] > 0.5).long())
    >>> cache = TestFeatures(); z = cache.of(model, x)
    >>> cache.of(model, x) is z, cache.of(model, x.clone()) is z, torch.equal(model.predict_features(z), model.predict(x))
    (True, False, True)
    """

    def __init__(self, max_bytes: int = 1 << 30) -> None:
        self.max_bytes, self.stored = max_bytes, 0
        self.entries: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}

    def of(self, learner: Learner, x: torch.Tensor) -> torch.Tensor:
        key = (id(x), type(learner), json.dumps(learner.hyperparameters(), sort_keys=True, default=str))
        entry = self.entries.get(key)
        if entry is not None and entry[0] is x:
            return entry[1]
        z = learner.test_features(x)
        size = z.numel() * z.element_size()
        if self.stored + size <= self.max_bytes:
            self.entries[key], self.stored = (x, z), self.stored + size
        return z
