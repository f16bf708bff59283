"""Fast cross-validation for the RLSC family: every lambda of a fold from one eigendecomposition.

For a fixed feature map ``Phi (n, m)`` (the raw features for RLSC; the seeded random
Fourier features for RF-RLSC) and a fold with training rows ``tr`` and validation rows
``va``, the ridge solution for any ``lambda`` follows from one symmetric eigendecomposition:

* primal (``m <= n_tr``): ``Phi_tr^T Phi_tr = V diag(s) V^T`` and
  ``W(lambda) = V diag(1 / (s + lambda)) V^T Phi_tr^T Y``, so the validation scores are
  ``Phi_va W(lambda) = (Phi_va V) diag(1 / (s + lambda)) (V^T Phi_tr^T Y)``;
* dual (``n_tr < m``): ``K = Phi_tr Phi_tr^T = U diag(s) U^T`` and, by
  ``(Phi^T Phi + lambda I)^{-1} Phi^T = Phi^T (Phi Phi^T + lambda I)^{-1}``, the scores are
  ``(Phi_va Phi_tr^T U) diag(1 / (s + lambda)) (U^T Y)``.

Either way the scores of all ``L`` lambdas are ``left @ (d_lambda * right)``: one batched
matmul ``(n_va, r) x (L, r, c)``, then argmax and a batched balanced accuracy. The cheaper
side (``r = min(m, n_tr)``) is used. Per feature-map setting (gamma, M, seed) the features
of all windows are computed once by the learner class itself
(:meth:`~deltacl.learners.base.Learner.fast_cv_features`, the map ``fit`` builds, same seed,
so the chosen setting reproduces e.g. ``RFRLSC(lam, gamma, n_features, seed)`` exactly), and
each fold slices them; in the dual case the ``(n, n)`` Gram ``Phi Phi^T`` is formed once and
sliced. Which grid keys a class can search this way is its
:attr:`~deltacl.learners.base.Learner.fast_cv_keys`.

The exact Gaussian-kernel RLSC (kernel ridge with ``exp(-gamma ||x - x'||^2)``) is the
same dual computation with the exact kernel, and gives the upper bound of the
accuracy-vs-M study (:func:`feature_count_study`).

Example:
    >>> from deltacl.selection.folds import segment_block_folds
    >>> y = torch.arange(3).repeat_interleave(16); reps = torch.arange(2).repeat_interleave(8).repeat(3)
    >>> x = torch.rand(48, 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64) + y[:, None]
    >>> folds = segment_block_folds(y, reps, 4, gap=1)
    >>> from deltacl.learners import RFRLSC
    >>> res = rlsc_grid_search(RFRLSC, {"n_features": 20}, {"lam": [0.01, 1.0], "gamma": [0.1, 1.0]}, x, y, folds)
    >>> res.method, len(res.rows)
    ('fast', 4)
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner, one_hot
from deltacl.selection.folds import Fold
from deltacl.selection.grids import grid_points
from deltacl.selection.search import PENALTY, TIE_TOL, Row, SearchResult, choose, no_search
from deltacl.threads import torch_threads

_F64 = torch.float64
SIDES = ("auto", "primal", "dual")


def supports_fast_path(learner_cls: type[Learner], grid: Mapping[str, Any]) -> bool:
    """Whether :func:`rlsc_grid_search` can search ``grid`` for ``learner_cls`` (its
    :attr:`~deltacl.learners.base.Learner.fast_cv_keys` hold every grid key)."""
    keys = set(learner_cls.fast_cv_keys)
    return bool(keys) and set(grid) <= keys


# -- one fold, all lambdas --------------------------------------------------------------
@dataclass(frozen=True)
class FoldSpectrum:
    """Validation scores of one fold for any lambda: ``left diag(1 / (s + lambda)) right``.

    Attributes:
        left: ``(n_va, r)``; eigenvalues: ``(r,)``; right: ``(r, c)``; classes: ``(c,)``
        labels of the score columns; side: ``"primal"`` or ``"dual"``.
    """

    left: torch.Tensor
    eigenvalues: torch.Tensor
    right: torch.Tensor
    classes: torch.Tensor
    side: str

    def scores(self, lams: torch.Tensor) -> torch.Tensor:
        """``(L, n_va, c)`` validation scores for ``lams: (L,)``."""
        inverse = 1.0 / (self.eigenvalues[None, :] + lams[:, None])  # (L, r)
        return self.left @ (inverse[:, :, None] * self.right[None])

    def predictions(self, lams: torch.Tensor) -> torch.Tensor:
        """``(L, n_va)`` predicted labels (argmax, first column on ties, as ``Learner.predict``)."""
        return self.classes[self.scores(lams).argmax(dim=2)]


def primal_spectrum(phi_tr: torch.Tensor, phi_va: torch.Tensor, y_tr: torch.Tensor) -> FoldSpectrum:
    """From ``phi_tr: (n_tr, m)``, ``phi_va: (n_va, m)``, ``y_tr: (n_tr,)``; one ``(m, m)`` eigh."""
    classes = torch.unique(y_tr)
    s, v = torch.linalg.eigh(phi_tr.T @ phi_tr)
    right = v.T @ (phi_tr.T @ one_hot(y_tr, classes))
    return FoldSpectrum(phi_va @ v, s.clamp_min(0.0), right, classes, "primal")


def dual_spectrum(k_tr: torch.Tensor, k_va: torch.Tensor, y_tr: torch.Tensor) -> FoldSpectrum:
    """From the kernel ``k_tr: (n_tr, n_tr)``, ``k_va: (n_va, n_tr)``, ``y_tr: (n_tr,)``; one ``(n_tr, n_tr)`` eigh."""
    classes = torch.unique(y_tr)
    s, u = torch.linalg.eigh(k_tr)
    return FoldSpectrum(k_va @ u, s.clamp_min(0.0), u.T @ one_hot(y_tr, classes), classes, "dual")


def balanced_accuracies(preds: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``(L,)`` balanced accuracy of each row of ``preds: (L, n)`` against ``target: (n,)``.

    Mean recall over the classes present in ``target``, as :func:`deltacl.metrics.balanced_accuracy`.
    """
    present, column = torch.unique(target, return_inverse=True)
    members = torch.zeros(target.shape[0], present.shape[0], dtype=_F64)
    members[torch.arange(target.shape[0]), column] = 1.0
    hits = (preds == target[None]).to(_F64) @ members  # (L, p)
    return (hits / members.sum(0)).mean(dim=1)


def fold_accuracies(phi: torch.Tensor | None, y: torch.Tensor, folds: Sequence[Fold], lams: torch.Tensor, side: str = "auto", gram: torch.Tensor | None = None) -> np.ndarray:
    """``(L, K)`` balanced accuracy of ridge on features ``phi: (n, m)`` for every lambda and fold.

    ``gram``: an ``(n, n)`` kernel to use instead of features (the exact Gaussian kernel for
    kernel RLSC; ``phi`` is then ``None`` and every fold is solved on the dual side).
    """
    return fold_evaluations(phi, y, folds, lams, side, gram)[0]


def fold_evaluations(
    phi: torch.Tensor | None, y: torch.Tensor, folds: Sequence[Fold], lams: torch.Tensor, side: str = "auto", gram: torch.Tensor | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(accuracy, squared error, margin)``, each ``(L, K)``, as :func:`fold_accuracies`; the
    last two as :func:`~deltacl.selection.search.score_statistics` computes them."""
    if side not in SIDES:
        raise ValueError(f"rlsc_fast: side must be one of {SIDES}, got {side!r}")
    if (phi is None) == (gram is None):
        raise ValueError("rlsc_fast: pass exactly one of phi (features) and gram (a kernel)")
    out = np.empty((lams.shape[0], len(folds)))
    sq_errors, margins = np.empty_like(out), np.empty_like(out)
    for k, (train, val) in enumerate(folds):
        dual = phi is None or side == "dual" or (side == "auto" and train.shape[0] < phi.shape[1])
        if dual:
            if gram is None:
                gram = phi @ phi.T  # once, then sliced by every fold
            spectrum = dual_spectrum(gram[train][:, train], gram[val][:, train], y[train])
        else:
            spectrum = primal_spectrum(phi[train], phi[val], y[train])
        scores = spectrum.scores(lams)  # (L, n_va, c)
        out[:, k] = balanced_accuracies(spectrum.classes[scores.argmax(dim=2)], y[val]).numpy()
        onehot = (y[val][:, None] == spectrum.classes[None, :]).to(_F64)
        sq_errors[:, k] = ((scores - onehot) ** 2).sum(2).mean(1).numpy()
        true = (scores * onehot).sum(2)
        other = scores.masked_fill(onehot.bool()[None], float("-inf")).max(2).values if scores.shape[2] > 1 else torch.zeros_like(true)
        margins[:, k] = (true - other).mean(1).numpy()
    return out, sq_errors, margins


# -- the search -------------------------------------------------------------------------
def rlsc_grid_search(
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
    side: str = "auto",
    num_threads: int | None = None,
    tie_break: str = "simplicity",
) -> SearchResult:
    """The fast path of :func:`~deltacl.selection.search.grid_search` for a ridge learner class.

    Same arguments and result (rows in grid order, same scoring and tie-break), computed
    with one eigendecomposition per (feature-map setting, fold). ``side``: ``"auto"``
    (the smaller of ``m`` and ``n_tr``), ``"primal"`` or ``"dual"``. ``num_threads``: torch
    threads during the search (restored after; ``None`` = unchanged; see :mod:`deltacl.threads`:
    ``python -m bench threads`` measured ``selection=fast`` 5x slower with 2 threads than with
    1 on a shared 2-core machine).
    """
    name = learner_cls.name
    if not supports_fast_path(learner_cls, grid):
        raise ValueError(f"rlsc_fast: no fast path for {learner_cls.__name__} over {sorted(grid)}; it varies only {learner_cls.fast_cv_keys}")
    if not grid:
        return no_search(learner_cls, base_params, len(folds))
    start = time.perf_counter()
    base = dict(base_params)
    lams = [float(v) for v in grid["lam"]] if "lam" in grid else [learner_cls.grid_value(base, "lam")]
    bad = [v for v in lams if not 0 < v < float("inf")]
    if bad:
        raise ConfigError(f"selection.grids.{name}.lam", "finite lambdas > 0", bad)
    lam_t = torch.tensor(lams, dtype=_F64)
    others = {k: v for k, v in grid.items() if k != "lam"}
    accuracies: dict[tuple, np.ndarray] = {}
    with torch_threads(num_threads):
        for combo in grid_points(others):
            phi = learner_cls.fast_cv_features({**base, **combo, "lam": lams[0]}, x)
            accuracies[tuple(combo.values())] = fold_evaluations(phi, y, folds, lam_t, side)
    rows = []
    for point in grid_points(grid):
        lam_index = lams.index(float(point["lam"])) if "lam" in point else 0
        acc, sq, margin = (a[lam_index] for a in accuracies[tuple(point[k] for k in others)])
        rows.append(Row(point, tuple(float(a) for a in acc), penalty, ddof, tuple(float(v) for v in sq), tuple(float(v) for v in margin)))
    index = choose(learner_cls, rows, tol, tie_break=tie_break)
    return SearchResult(name, base, {k: list(v) for k, v in grid.items()}, rows, index, time.perf_counter() - start, "fast", len(folds))


# -- exact kernel RLSC and the accuracy-vs-M study --------------------------------------
def gaussian_kernel(a: torch.Tensor, b: torch.Tensor, gamma: float) -> torch.Tensor:
    """``(n, p)`` kernel ``exp(-gamma ||a_i - b_j||^2)`` of ``a: (n, d)``, ``b: (p, d)`` (float64, exact distances)."""
    dist = torch.cdist(a.to(_F64), b.to(_F64), compute_mode="donot_use_mm_for_euclid_dist")
    return torch.exp(-gamma * dist.square())


def kernel_rlsc_cv(x: torch.Tensor, y: torch.Tensor, folds: Sequence[Fold], lam: float, gamma: float, *, penalty: float = PENALTY, ddof: int = 0) -> Row:
    """CV row of exact Gaussian-kernel RLSC: scores ``K_va,tr (K_tr + lambda I)^{-1} Y``."""
    gram = gaussian_kernel(x, x, float(gamma))
    acc = fold_accuracies(None, y, folds, torch.tensor([float(lam)], dtype=_F64), "dual", gram=gram)[0]
    return Row({"lam": float(lam), "gamma": float(gamma)}, tuple(float(a) for a in acc), penalty, ddof)


@dataclass
class FeatureCountStudy:
    """CV score vs M for a random-feature ridge learner (RF-RLSC) at fixed (lambda, gamma),
    with the exact kernel as upper bound.

    Attributes:
        curve: the search over ``{"n_features": [...]}`` (``curve.curve("n_features")``).
        kernel: the exact Gaussian-kernel RLSC row (same lambda and gamma).
    """

    curve: SearchResult
    kernel: Row
    lam: float
    gamma: float

    def to_rows(self) -> list[dict[str, Any]]:
        """One row per M (``model`` = the learner's name, e.g. ``rf_rlsc``) and one for the kernel
        (``model = "kernel_rlsc"``, ``n_features = None``)."""
        out = []
        for r in self.curve.rows:
            out.append(self._row(self.curve.learner, r.params["n_features"], r))
        out.append(self._row("kernel_rlsc", None, self.kernel))
        return out

    def _row(self, model: str, m: int | None, r: Row) -> dict[str, Any]:
        row = {"model": model, "n_features": m, "lam": self.lam, "gamma": self.gamma, "mean": r.mean, "std": r.std, "score": r.score}
        row.update({f"fold_{k}": v for k, v in enumerate(r.fold_scores)})
        return row


def feature_count_study(
    learner_cls: type[Learner],
    x: torch.Tensor,
    y: torch.Tensor,
    folds: Sequence[Fold],
    n_features: Sequence[int],
    lam: float,
    gamma: float,
    *,
    base_params: Mapping[str, Any] | None = None,
    penalty: float = PENALTY,
    ddof: int = 0,
) -> FeatureCountStudy:
    """Accuracy vs M (SPEC §5: M in 10..1000) at fixed ``lam``, ``gamma``; ``x: (n, d)``, ``y: (n,)``.

    ``learner_cls``: a class with :attr:`~deltacl.learners.base.Learner.supports_m_study`
    (ridge on ``n_features`` random Fourier features of the Gaussian kernel ``gamma``).
    """
    if not learner_cls.supports_m_study:
        raise ValueError(f"feature_count_study: {learner_cls.__name__} is not ridge on random Fourier features (supports_m_study is False)")
    base = {**(base_params or {}), "lam": float(lam), "gamma": float(gamma)}
    curve = rlsc_grid_search(learner_cls, base, {"n_features": [int(m) for m in n_features]}, x, y, folds, penalty=penalty, ddof=ddof)
    kernel = kernel_rlsc_cv(x, y, folds, lam, gamma, penalty=penalty, ddof=ddof)
    return FeatureCountStudy(curve, kernel, float(lam), float(gamma))


__all__ = [
    "FeatureCountStudy", "FoldSpectrum", "balanced_accuracies", "dual_spectrum", "feature_count_study",
    "fold_accuracies", "fold_evaluations", "gaussian_kernel", "kernel_rlsc_cv", "primal_spectrum", "rlsc_grid_search",
    "supports_fast_path",
]
