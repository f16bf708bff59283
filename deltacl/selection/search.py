"""Grid search by cross-validated balanced accuracy, with one tie-break rule for every learner.

Scoring (SPEC §5): a grid point's fold scores are the balanced accuracies
(:func:`deltacl.metrics.balanced_accuracy`) of a model trained on each fold's training set
and tested on its validation set; its *score* is ``mean - penalty * std`` over the folds
(``penalty = 2``, the paper's robust choice; ``std`` with ``ddof = 0`` by default).

Choice: the highest score wins; grid points within ``tol = 1e-12`` of the best score are
tied, and the tie rule (``selection.tie_break``, :data:`TIE_BREAKS`) decides among them:

* ``margin`` (the default): the highest mean validation margin (true-class score minus the
  best other class's score), a continuous value that rarely ties and rewards the confident,
  well-separated models that held up best on later days;
* ``squared_error``: the lowest mean validation squared error of the class scores against
  one-hot targets (the loss RLSC minimizes; a Brier score for probability scores);
* ``simplicity``: the smallest :func:`simplicity_key`, the learner class's own order
  (strongest regularization / smallest model, the rule of deltacl 0.1);
* ``least_regularized``: the largest :func:`simplicity_key`.

Remaining ties go to the simplest model, then to the earliest grid point. CV scores often
saturate at 1.0 on real data, so the tie rule decides many choices; the default was chosen by
``python -m bench selection_study`` (README "Model selection that generalizes").

Example:
    >>> rows = [Row({"lam": 0.1}, (1.0, 1.0), sq_errors=(0.2, 0.2)), Row({"lam": 10.0}, (1.0, 1.0), sq_errors=(0.5, 0.5)),
    ...         Row({"lam": 1.0}, (0.9, 1.0))]
    >>> round(rows[2].mean, 6), round(rows[2].std, 6), round(rows[2].score, 6)
    (0.95, 0.05, 0.85)
    >>> from deltacl.learners import RLSC
    >>> rows[choose(RLSC, rows, tie_break="simplicity")].params  # tie at 1.0: the strongest regularization
    {'lam': 10.0}
    >>> rows[choose(RLSC, rows, tie_break="squared_error")].params  # tie at 1.0: the smaller validation error
    {'lam': 0.1}
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from deltacl.errors import UnsupportedSetting
from deltacl.learners.base import Learner
from deltacl.metrics import balanced_accuracy
from deltacl.selection.folds import Fold
from deltacl.selection.grids import grid_points

PENALTY = 2.0
TIE_TOL = 1e-12
TIE_BREAKS = ("margin", "squared_error", "simplicity", "least_regularized")


# -- the tie-break rule -----------------------------------------------------------------
def simplicity_key(learner_cls: type[Learner], params: Mapping[str, Any]) -> tuple:
    """Sort key of a grid point's ``params``: smaller = simpler; the tie-break of every search.

    The learner class defines it (:meth:`~deltacl.learners.base.Learner.simplicity`, e.g.
    RLSC: larger lambda; RF-RLSC: larger lambda, then smaller gamma, then fewer features;
    kNN: larger k; MLP: fewer layers, then fewer units; random forest: fewer trees;
    RF-SVM: smaller C, then smaller gamma, then fewer features); ``()`` lets the grid order
    decide. Remaining ties: the earliest grid point.

    Example:
        >>> from deltacl.baselines.mlp import MLP
        >>> from deltacl.learners import RFRLSC
        >>> simplicity_key(RFRLSC, {"lam": 1.0, "gamma": 0.1}) < simplicity_key(RFRLSC, {"lam": 1.0, "gamma": 1.0})
        True
        >>> simplicity_key(MLP, {"hidden_layers": 1, "units": 100}) < simplicity_key(MLP, {"hidden_layers": 2, "units": 25})
        True
    """
    return tuple(learner_cls.simplicity(dict(params)))


# -- scoring ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    """One grid point: its ``params`` and the ``fold_scores`` (balanced accuracy per fold).

    ``sq_errors`` / ``margins``: per fold, the mean validation squared error of the class scores
    against one-hot targets and the mean margin (the tie rules' values; empty when not
    computed). ``note``: why the point was not scored (its fold scores are then NaN).
    """

    params: dict[str, Any]
    fold_scores: tuple[float, ...]
    penalty: float = PENALTY
    ddof: int = 0
    sq_errors: tuple[float, ...] = ()
    margins: tuple[float, ...] = ()
    note: str = ""

    @property
    def sq_error(self) -> float:
        return float(np.mean(self.sq_errors)) if self.sq_errors else float("nan")

    @property
    def margin(self) -> float:
        return float(np.mean(self.margins)) if self.margins else float("nan")

    @property
    def mean(self) -> float:
        return float(np.mean(self.fold_scores))

    @property
    def std(self) -> float:
        return float(np.std(self.fold_scores, ddof=self.ddof)) if len(self.fold_scores) > self.ddof else 0.0

    @property
    def score(self) -> float:
        """``mean - penalty * std`` over the folds."""
        return self.mean - self.penalty * self.std


def choose(learner_cls: type[Learner], rows: Sequence[Row], tol: float = TIE_TOL, tie_break: str = "simplicity") -> int:
    """Index of the chosen row: best score; ties within ``tol`` by ``tie_break`` (module
    docstring), then to the simplest, then the first. NaN rows (unscored points) never win."""
    if tie_break not in TIE_BREAKS:
        raise ValueError(f"choose: tie_break must be one of {TIE_BREAKS}, got {tie_break!r}")
    if not rows:
        raise ValueError("choose: no grid points")
    scores = np.array([r.score for r in rows])
    if np.isnan(scores).all():
        raise UnsupportedSetting(
            f"selection.grids.{learner_cls.name}: no grid point could be scored on this calibration split"
            + (f" (e.g. {rows[0].note.removeprefix('skipped: ')})" if rows[0].note else "")
        )
    best = np.nanmax(scores)
    tied = [i for i, s in enumerate(scores) if s >= best - tol]

    def simple(i: int) -> tuple:
        return simplicity_key(learner_cls, rows[i].params)

    def secondary(i: int) -> tuple:
        if tie_break == "squared_error":
            value = rows[i].sq_error
            return (value if np.isfinite(value) else np.inf,)
        if tie_break == "margin":
            value = rows[i].margin
            return (-value if np.isfinite(value) else np.inf,)
        if tie_break == "least_regularized":
            return tuple(-float(v) for v in _flat(simple(i)))
        return ()

    return min(tied, key=lambda i: (secondary(i), simple(i), i))


def _flat(key: tuple) -> list[float]:
    out: list[float] = []
    for v in key:
        out.extend(_flat(v) if isinstance(v, tuple) else [float(v)])
    return out


def score_statistics(scores: torch.Tensor, target: torch.Tensor, classes: torch.Tensor) -> tuple[float, float]:
    """``(squared error, margin)`` of class ``scores: (n, c)`` (columns in ``classes`` order)
    against labels ``target: (n,)``: means over the windows of ``||s - onehot||^2`` and of
    ``s_true - max_other``. A label absent from ``classes`` counts as a zero true score."""
    scores = scores.to(torch.float64)
    onehot = (target[:, None] == classes[None, :]).to(torch.float64)
    sq_error = float(((scores - onehot) ** 2).sum(1).mean())
    true = (scores * onehot).sum(1)
    other = scores.masked_fill(onehot.bool(), float("-inf")).max(1).values if scores.shape[1] > 1 else torch.zeros_like(true)
    return sq_error, float((true - other).mean())


# -- the result -------------------------------------------------------------------------
@dataclass
class SearchResult:
    """Outcome of one search.

    Attributes:
        learner: the learner class's ``name`` (for rows and file names). ``base_params``: the
            parameters every grid point starts from.
        grid: ``{parameter: values}`` searched (``{}``: no search). ``rows``: one
            :class:`Row` per grid point, in grid order. ``chosen_index``: the winner's row
            (``None`` without a search). ``elapsed_s``: wall time of the search.
        method: ``"fast"`` (one eigendecomposition per fold, :mod:`~deltacl.selection.rlsc_fast`),
            ``"generic"`` (a fit per grid point and fold) or ``"none"``.
    """

    learner: str
    base_params: dict[str, Any]
    grid: dict[str, list[Any]]
    rows: list[Row]
    chosen_index: int | None
    elapsed_s: float
    method: str
    n_folds: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def chosen(self) -> dict[str, Any]:
        """The chosen grid values (``{}`` without a search)."""
        return {} if self.chosen_index is None else dict(self.rows[self.chosen_index].params)

    @property
    def params(self) -> dict[str, Any]:
        """Everything to build the chosen learner: ``{**base_params, **chosen}``."""
        return {**self.base_params, **self.chosen}

    @property
    def best(self) -> Row | None:
        return None if self.chosen_index is None else self.rows[self.chosen_index]

    def to_rows(self) -> list[dict[str, Any]]:
        """Flat dicts for CSV: learner, method, the grid values, mean, std, score, chosen, fold_<k>."""
        out = []
        for i, r in enumerate(self.rows):
            row: dict[str, Any] = {
                "learner": self.learner, "method": self.method, **r.params, "mean": r.mean, "std": r.std, "score": r.score,
                "sq_error": r.sq_error, "margin": r.margin, "chosen": i == self.chosen_index, "note": r.note,
            }
            row.update({f"fold_{k}": v for k, v in enumerate(r.fold_scores)})
            out.append(row)
        return out

    @property
    def n_tied(self) -> int:
        """Grid points whose score ties the chosen one's (within the search's ``tie_tol``)."""
        if self.best is None:
            return 0
        tol = float(self.extra.get("tie_tol", TIE_TOL))
        return int(sum(1 for r in self.rows if r.score >= self.best.score - tol))

    def to_csv(self, path: str | os.PathLike) -> None:
        rows = self.to_rows()
        if not rows:
            return
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    def values(self, value: str = "score") -> np.ndarray:
        """``(n_points,)`` of ``"score"``, ``"mean"`` or ``"std"``, in grid order."""
        if value not in ("score", "mean", "std"):
            raise ValueError(f"SearchResult: value must be 'score', 'mean' or 'std', got {value!r}")
        return np.array([getattr(r, value) for r in self.rows], dtype=np.float64)

    def array(self, keys: Sequence[str], value: str = "score") -> tuple[list[list[Any]], np.ndarray]:
        """The grid reshaped over ``keys``: ``(axes, array of shape [len(a) for a in axes])``.

        Every other grid parameter must have a single value.
        """
        varying = [k for k, v in self.grid.items() if len(v) > 1 and k not in keys]
        missing = [k for k in keys if k not in self.grid]
        if missing or varying:
            raise ValueError(f"SearchResult.array({list(keys)}): grid has {list(self.grid)}; missing {missing}, other varying parameters {varying}")
        axes = [list(self.grid[k]) for k in keys]
        out = np.full([len(a) for a in axes], np.nan)
        vals = self.values(value)
        for r, v in zip(self.rows, vals):
            out[tuple(a.index(r.params[k]) for a, k in zip(axes, keys))] = v
        return axes, out

    def heatmap(self, row_key: str = "lam", col_key: str = "gamma", value: str = "score") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row_values (R,), col_values (C,), values (R, C))``, e.g. lambda x gamma or C x gamma."""
        (rows, cols), arr = self.array([row_key, col_key], value)
        return np.asarray(rows), np.asarray(cols), arr

    def curve(self, key: str, value: str = "score") -> tuple[np.ndarray, np.ndarray]:
        """``(values (P,), scores (P,))`` along one parameter, e.g. lambda, k, T or M."""
        (axis,), arr = self.array([key], value)
        return np.asarray(axis), arr


# -- the generic search -----------------------------------------------------------------
def fold_accuracy(learner: Learner, x: torch.Tensor, y: torch.Tensor, fold: Fold) -> float:
    """Fit ``learner`` on the fold's training windows; balanced accuracy on its validation windows."""
    return fold_evaluation(learner, x, y, fold)[0]


def fold_evaluation(learner: Learner, x: torch.Tensor, y: torch.Tensor, fold: Fold) -> tuple[float, float, float]:
    """``(balanced accuracy, squared error, margin)`` of ``learner`` fitted on the fold's
    training windows, on its validation windows (see :func:`score_statistics`)."""
    train, val = fold
    learner.fit(x[train], y[train])
    scores = learner.scores(x[val])
    preds = learner.classes[scores.argmax(dim=1)]
    sq_error, margin = score_statistics(scores, y[val], learner.classes)
    return balanced_accuracy(preds, y[val], num_classes=int(y.max()) + 1), sq_error, margin


def grid_search(
    learner_cls: type[Learner],
    base_params: Mapping[str, Any],
    grid: Mapping[str, list[Any]],
    x: torch.Tensor,
    y: torch.Tensor,
    folds: Sequence[Fold],
    *,
    penalty: float = PENALTY,
    ddof: int = 0,
    tol: float = TIE_TOL,
    tie_break: str = "simplicity",
) -> SearchResult:
    """Score every grid point by a fit per fold (any learner).

    A point the data cannot support (the learner raises
    :class:`~deltacl.errors.UnsupportedSetting`, e.g. kNN's ``k`` above a fold's training
    windows) is kept with NaN scores and a ``note``; it never wins.

    Args:
        learner_cls: a :class:`Learner` class, built as ``learner_cls(**base_params, **point)``.
        base_params: fixed constructor arguments; grid values override them.
        grid: ``{parameter: values}`` (see :mod:`~deltacl.selection.grids`).
        x: ``(n, d)`` features, y: ``(n,)`` labels; folds: from
            :func:`~deltacl.selection.folds.segment_block_folds`.

    Example:
        >>> from deltacl.learners import RLSC
        >>> from deltacl.selection.folds import segment_block_folds
        >>> y = torch.arange(3).repeat_interleave(16); reps = torch.arange(2).repeat_interleave(8).repeat(3)
        >>> x = torch.randn(48, 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64) + y[:, None]
        >>> res = grid_search(RLSC, {}, {"lam": [0.1, 1.0]}, x, y, segment_block_folds(y, reps, 4, gap=1))
        >>> len(res.rows), sorted(res.chosen)
        (2, ['lam'])
    """
    if not grid:
        return no_search(learner_cls, base_params, len(folds))
    start = time.perf_counter()
    rows = []
    for point in grid_points(grid):
        try:
            results = [fold_evaluation(learner_cls(**{**base_params, **point}), x, y, fold) for fold in folds]
        except UnsupportedSetting as exc:
            nan = tuple(float("nan") for _ in folds)
            rows.append(Row(point, nan, penalty, ddof, note=f"skipped: {exc}"))
            continue
        acc, sq, margin = (tuple(float(r[i]) for r in results) for i in range(3))
        rows.append(Row(point, acc, penalty, ddof, sq, margin))
    index = choose(learner_cls, rows, tol, tie_break)
    return SearchResult(learner_cls.name, dict(base_params), {k: list(v) for k, v in grid.items()}, rows, index, time.perf_counter() - start, "generic", len(folds))


def no_search(learner_cls: type[Learner], base_params: Mapping[str, Any], n_folds: int = 0) -> SearchResult:
    """The result for a learner without hyperparameters: ``base_params``, nothing scored."""
    return SearchResult(learner_cls.name, dict(base_params), {}, [], None, 0.0, "none", n_folds)


__all__ = ["PENALTY", "TIE_BREAKS", "TIE_TOL", "fold_evaluation", "score_statistics", "Row", "SearchResult", "choose", "fold_accuracy", "grid_search", "no_search", "simplicity_key"]
