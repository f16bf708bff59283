"""Continual-learning summaries of tidy result rows: per-day accuracy, ACC, BWT, FWT per setting.

Rows are :class:`~deltacl.scenarios.store.ResultRow` (any object with the attributes
``subject, order, setting, learner, step, day_position, accuracy, n_classes``). Each
(subject, order, setting, learner) stream gives one accuracy matrix (the mean over its test
repetitions in each cell, :func:`matrices_from_rows`); a setting's summary averages its
streams (:func:`summarize`), position by position for per-day accuracy, since subjects may have
different numbers of days (:func:`ragged_mean`).

Example:
    >>> from types import SimpleNamespace as Row
    >>> rows = [Row(subject="S1", order="0-1", setting="batch", learner="rlsc", step=i, day_position=j,
    ...             accuracy=acc, n_classes=2) for (i, j), acc in {(0, 0): 0.9, (0, 1): 0.6, (1, 0): 0.9, (1, 1): 0.6}.items()]
    >>> summary = summarize(rows, ["batch"])["batch"]
    >>> summary["per_day"], round(summary["average_accuracy"], 3), round(summary["forward_transfer"], 3)
    ([0.9, 0.6], 0.75, 0.1)
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Iterable, Sequence

import numpy as np

from deltacl.metrics.matrix import AccuracyMatrix

#: a stream: (subject, order, setting, learner)
StreamKey = tuple[str, str, str, str]


def matrices_from_rows(rows: Iterable[Any]) -> dict[StreamKey, AccuracyMatrix]:
    """Accuracy matrix of each (subject, order, setting, learner) stream.

    ``R[step, day_position]`` is the mean accuracy over that cell's test repetitions; cells
    no row fills (``scenario.evaluate=summary``) are NaN. Chance is ``1 / n_classes``.
    """
    cells: dict[StreamKey, dict[tuple[int, int], list[float]]] = defaultdict(lambda: defaultdict(list))
    n_classes: dict[StreamKey, int] = {}
    for row in rows:
        key = (row.subject, row.order, row.setting, row.learner)
        cells[key][(int(row.step), int(row.day_position))].append(float(row.accuracy))
        n_classes[key] = int(row.n_classes)
    out = {}
    for key, grid in cells.items():
        t = 1 + max(i for i, _ in grid)
        values = np.full((t, t), np.nan)
        for (i, j), accs in grid.items():
            values[i, j] = float(np.mean(accs))
        out[key] = AccuracyMatrix.from_array(values, chance=1.0 / n_classes[key])
    return out


def ragged_mean(series: Sequence[Sequence[float]]) -> tuple[list[float], list[float], list[int]]:
    """Mean, std and count at each position over series of different lengths.

    Subjects may have different numbers of days: position ``i`` (the i-th day of an order)
    averages the streams that have an i-th day.

    >>> ragged_mean([np.array([1.0, 0.5]), np.array([0.5, 0.5, 0.25])])
    ([0.75, 0.5, 0.25], [0.25, 0.0, 0.0], [2, 2, 1])
    """
    n = max(len(s) for s in series)
    columns = [[float(s[i]) for s in series if len(s) > i] for i in range(n)]
    return [float(np.mean(c)) for c in columns], [float(np.std(c)) for c in columns], [len(c) for c in columns]


def summarize(rows: Iterable[Any], settings: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per setting (those with rows, in the given order): per-day accuracy (mean, std and
    number of streams per day position), and ACC, BWT, FWT averaged over the streams."""
    matrices = matrices_from_rows(rows)
    out: dict[str, dict[str, Any]] = {}
    for setting in settings:
        chosen = [m for (_, _, s, _), m in matrices.items() if s == setting]
        if not chosen:
            continue
        per_day, per_day_std, per_day_streams = ragged_mean([m.per_day for m in chosen])
        out[setting] = {
            "per_day": per_day,
            "per_day_std": per_day_std,
            "per_day_streams": per_day_streams,
            "average_accuracy": float(np.mean([m.average_accuracy for m in chosen])),
            "backward_transfer": float(np.mean([m.backward_transfer for m in chosen])),
            "forward_transfer": float(np.mean([m.forward_transfer for m in chosen])),
            "streams": len(chosen),
        }
    return out
