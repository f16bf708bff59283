"""Within-day learning: the ``prequential`` setting (test-then-train on the day's test windows).

On each day of an order the model first adapts as ``incremental`` does (``fit`` on the first
day's calibration split, ``update`` on each later day's), then *streams* the day's test
windows in recording order (the order of the day's :class:`~deltacl.scenarios.experiences.Split`,
which keeps the recording's sample order: class blocks and repetitions as the wearer produced
them). For each window ``i``:

1. predict it: this prediction counts (the row's accuracy, the curve's 0/1);
2. when its label arrives, learn it with ``learn_one``: a label arrives ``delay`` windows late
   (window ``i`` is learned right after window ``i + delay`` is predicted; the labels still
   pending when the day's windows end arrive before the next day, and are learned then), and
   only windows drawn labelled get one: a Bernoulli draw per window with probability
   ``fraction``, seeded by the run's seed, the subject and the day (:meth:`Prequential.labelled`),
   so every learner, order and delay sees the same draw, and the labelled windows of a smaller
   fraction are a subset of a larger one's (one uniform per window, ``u < fraction``).

The model carries what it learned within a day into the next. ``fraction = 0`` is test-only:
its predictions are exactly ``incremental``'s (tested). The rows of the setting hold the
prequential accuracy of each streamed day per test repetition, ``R[j, j]`` (the predictions
made before learning); a model that has learned a day's test windows is not tested on that day
again (the cells ``R[i, j]``, ``j`` before ``i`` in the order, are left out: they would leak),
so a prequential stream has its diagonal and the days after each step (``R[j-1, j]``, FWT;
``evaluate=matrix``: every later day), and its ACC and BWT (which need the last row) are NaN.

Between two labels the model does not change, so the windows predicted with one model are
predicted in one call (the same predictions as one call per window).

Example:
    >>> from deltacl.learners import RLSC
    >>> x = torch.rand(40, 3, dtype=torch.float64); y = (x[:, 0] > 0.5).long()
    >>> model = RLSC(lam=0.1).fit(x[:10], y[:10])
    >>> preds = stream(model, x[10:], y[10:], np.ones(30, dtype=bool), delay=0)
    >>> preds.shape, model.n_seen
    (torch.Size([30]), 40)
    >>> Prequential.from_config({"delay": 2, "fraction": 0.5, "smoothing": 20}).row_columns()
    {'label_delay': 2, 'label_fraction': 0.5}
"""

from __future__ import annotations

import csv
import io
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.metrics import balanced_accuracy

KEY = "scenario.prequential"

#: Columns of a ``prequential/<unit>.csv`` curve file: one line per streamed test window, in
#: stream order; ``prefix`` is the day order up to the streamed day (``0-2``: day 2 streamed
#: after day 0), ``step`` its position in the order, ``window`` the window's index in the day's stream.
CURVE_COLUMNS = (
    "subject", "learner", "label_fraction", "label_delay", "prefix", "step", "day", "window",
    "test_repetition", "label", "labelled", "correct",
)


@dataclass(frozen=True)
class Prequential:
    """``scenario.prequential``: ``delay`` (windows, int >= 0), ``fraction`` (in [0, 1]) and the
    report's moving-mean window ``smoothing`` (windows, int >= 1)."""

    delay: int = 0
    fraction: float = 1.0
    smoothing: int = 50

    @classmethod
    def from_config(cls, node: Mapping[str, Any] | None) -> "Prequential":
        """The one check of ``scenario.prequential`` (``None``: the defaults).

        >>> Prequential.from_config({"delay": -1})
        Traceback (most recent call last):
        ...
        deltacl.errors.ConfigError: scenario.prequential.delay: expected an integer >= 0 (windows between a prediction and its label), got -1
        """
        if node is None:
            return cls()
        try:
            values = dict(node)
        except (TypeError, ValueError):
            raise ConfigError("scenario.prequential", "a mapping {delay, fraction, smoothing}", node) from None
        unknown = sorted(set(values) - {"delay", "fraction", "smoothing"})
        if unknown:
            raise ConfigError("scenario.prequential", "only the keys delay, fraction, smoothing", unknown)
        delay, fraction, smoothing = values.get("delay", 0), values.get("fraction", 1.0), values.get("smoothing", 50)
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
            raise ConfigError("scenario.prequential.delay", "an integer >= 0 (windows between a prediction and its label)", delay)
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float, np.floating, np.integer)) or not 0.0 <= float(fraction) <= 1.0:
            raise ConfigError("scenario.prequential.fraction", "a number in [0, 1] (the share of test windows that get a label)", fraction)
        if isinstance(smoothing, bool) or not isinstance(smoothing, (int, np.integer)) or smoothing < 1:
            raise ConfigError("scenario.prequential.smoothing", "an integer >= 1 (windows of the report's moving mean)", smoothing)
        return cls(int(delay), float(fraction), int(smoothing))

    def row_columns(self) -> dict[str, Any]:
        """The row columns of the setting (other settings keep the neutral defaults 0 and 0.0)."""
        return {"label_delay": self.delay, "label_fraction": self.fraction}

    def labelled(self, seed: int, subject: str, day: int, n: int) -> np.ndarray:
        """``(n,)`` bool: which of the day's ``n`` test windows get a label (seeded by the run's
        seed, the subject and the day only; nested in ``fraction``).

        >>> p = Prequential(fraction=0.5)
        >>> bool((p.labelled(0, "S1", 2, 100) == p.labelled(0, "S1", 2, 100)).all()), int(p.labelled(0, "S1", 2, 100).sum())
        (True, 56)
        >>> bool((Prequential(fraction=0.1).labelled(0, "S1", 2, 100) <= p.labelled(0, "S1", 2, 100)).all())
        True
        """
        draws = np.random.default_rng([int(seed), zlib.crc32(subject.encode("utf-8")), int(day)]).random(n)
        return draws < self.fraction


def check_learner(learner_cls: type[Learner], settings: Sequence[str]) -> None:
    """Refuse ``prequential`` for a class whose per-window learning is not affordable
    (:attr:`~deltacl.learners.base.Learner.learns_per_window` false, e.g. the random forest's
    cumulative retrain on everything seen, once per window)."""
    if "prequential" in settings and not learner_cls.learns_per_window:
        raise ConfigError(
            "scenario.settings", f"no 'prequential' for learner {learner_cls.name} (learns_per_window is false: {learner_cls.update_rule} once per test window)", list(settings)
        )


def stream(learner: Learner, x: torch.Tensor, y: torch.Tensor, labelled: np.ndarray, delay: int, timings: dict | None = None) -> torch.Tensor:
    """Test-then-train over ``x: (n, d)``, ``y: (n,)`` in order; returns the predictions ``(n,)``.

    Window ``j`` (``labelled[j]``) is learned right after window ``j + delay`` is predicted;
    labels still pending after the last window are learned at the end. Each run of windows
    between two labels is predicted in one call (the model is the same for all of them).
    """
    n = int(x.shape[0])
    arrivals = [j for j in np.flatnonzero(labelled).tolist()]  # learned after window j + delay is predicted
    preds = torch.empty(n, dtype=torch.int64)
    start, k = 0, 0
    clock = {"predict_s": 0.0, "learn_s": 0.0}
    while start < n:
        stop = n if k >= len(arrivals) else min(n, arrivals[k] + delay + 1)  # predict windows [start, stop)
        if stop > start:
            t = time.perf_counter()
            preds[start:stop] = learner.predict(x[start:stop])
            clock["predict_s"] += time.perf_counter() - t
        t = time.perf_counter()
        while k < len(arrivals) and arrivals[k] + delay < stop:
            j = arrivals[k]
            learner.learn_one(x[j], int(y[j]))
            k += 1
        clock["learn_s"] += time.perf_counter() - t
        start = stop
    t = time.perf_counter()
    for j in arrivals[k:]:  # labels that arrive after the day's last window
        learner.learn_one(x[j], int(y[j]))
    clock["learn_s"] += time.perf_counter() - t
    if timings is not None:
        timings["predict_s"] = timings.get("predict_s", 0.0) + clock["predict_s"]
        timings["predicted_windows"] = timings.get("predicted_windows", 0) + n
        timings["learn_one_s"] = timings.get("learn_one_s", 0.0) + clock["learn_s"]
        timings["learned_windows"] = timings.get("learned_windows", 0) + len(arrivals)
    return preds


@dataclass(frozen=True)
class StreamedDay:
    """One streamed day of one prefix: ``repetitions``/``labels`` ``(n,)`` of its test windows,
    ``labelled``/``correct`` ``(n,)`` bool, all in stream order."""

    prefix: tuple[int, ...]
    day: int
    repetitions: torch.Tensor
    labels: torch.Tensor
    labelled: np.ndarray
    correct: np.ndarray


def stream_day(config: Prequential, learner: Learner, prefix: tuple[int, ...], exp, facts, timings: dict) -> tuple[list[tuple[int, float, int]], StreamedDay]:
    """Stream the test split of ``exp`` (the last day of ``prefix``): the per-repetition balanced
    accuracy of the predictions ``[(repetition, accuracy, n_windows)]`` (as
    :meth:`DaysScenario._test` gives) and the day's curve."""
    test = exp.test
    labelled = config.labelled(facts.seed, facts.subject, exp.day, int(test.y.shape[0]))
    preds = stream(learner, test.x, test.y, labelled, config.delay, timings)
    per_rep = []
    for rep in torch.unique(test.repetitions).tolist():
        mask = test.repetitions == rep
        per_rep.append((int(rep), balanced_accuracy(preds[mask], test.y[mask], facts.n_classes), int(mask.sum())))
    return per_rep, StreamedDay(prefix, exp.day, test.repetitions, test.y, labelled, (preds == test.y).numpy())


def curves_csv(config: Prequential, days: Sequence[StreamedDay], subject: str, learner: str) -> str:
    """The curve file's text (:data:`CURVE_COLUMNS`), one line per streamed window."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CURVE_COLUMNS)
    for streamed in days:
        prefix = "-".join(map(str, streamed.prefix))
        columns = zip(streamed.repetitions.tolist(), streamed.labels.tolist(), streamed.labelled.tolist(), streamed.correct.tolist())
        for i, (rep, label, lab, ok) in enumerate(columns):
            writer.writerow((subject, learner, config.fraction, config.delay, prefix, len(streamed.prefix) - 1, streamed.day, i, rep, label, int(lab), int(ok)))
    return buf.getvalue()


def curve_path(run_dir: Path, part_name: str) -> Path:
    """``<run>/prequential/<part name>``: the curves of one unit, beside ``parts/``."""
    return Path(run_dir) / "prequential" / part_name
