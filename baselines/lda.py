"""Linear discriminant analysis with exact updates of its sufficient statistics (float64).

Matches scikit-learn's default ``LinearDiscriminantAnalysis(solver="lsqr")``: empirical
priors ``p_k = n_k / n``; pooled within-class covariance ``S = sum_k p_k S_k = scatter / n``
(biased class covariances ``S_k``); with ``shrinkage = s > 0`` each class covariance is
shrunk as scikit-learn's ``shrunk_covariance`` does, ``(1 - s) S_k + s tr(S_k)/d I``, which
pooled is ``(1 - s) S + s tr(S)/d I``. Then ``coef = lstsq(S, means^T)^T`` (minimum-norm
when ``S`` is singular), ``intercept_k = -mu_k . coef_k / 2 + log p_k`` and
``scores(x) = x coef^T + intercept``.

The state is the sufficient statistics: per-class counts ``n_k``, running means ``mu_k`` and
the pooled scatter around the class means ``sum_k sum_i (x_i - mu_k)(x_i - mu_k)^T``.
``update`` merges a batch into them with the pairwise (Chan et al.) formula
``M = M_a + M_b + sum_k n_a n_b / (n_a + n_b) (mu_b - mu_a)(mu_b - mu_a)^T``, so an update
equals fitting on the union (``update_rule = "exact"``); an unseen class starts from the
batch's own mean.

Example:
    >>> g = torch.Generator().manual_seed(0)
    >>> x = torch.randn(60, 3, generator=g, dtype=torch.float64); y = torch.arange(60) % 3; x[:, 0] += 3 * y
    >>> inc = LDA().fit(x[:30], y[:30]).update(x[30:], y[30:])
    >>> bool(torch.allclose(inc.scores(x), LDA().fit(x, y).scores(x), atol=1e-10))
    True
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from deltacl.baselines._common import F64, AffineScorer, check_state, columns, decode_json, encode_json, grow_rows
from deltacl.learners.base import Learner, merge_classes
from deltacl.learners.hyperparameters import in_interval

Stats = tuple[torch.Tensor, torch.Tensor, torch.Tensor]  # counts (c,), means (c, d), scatter (d, d)


def batch_stats(x: torch.Tensor, cols: torch.Tensor, n_classes: int) -> Stats:
    """Counts ``(c,)``, class means ``(c, d)`` (0 for absent classes), pooled scatter ``(d, d)`` of ``x: (n, d)``."""
    counts = torch.bincount(cols, minlength=n_classes).to(F64)
    means = torch.zeros(n_classes, x.shape[1], dtype=F64).index_add_(0, cols, x) / counts.clamp(min=1)[:, None]
    centered = x - means[cols]
    return counts, means, centered.T @ centered


def merge_stats(a: Stats, b: Stats) -> Stats:
    """Statistics of the union of two sets of windows over the same classes (every class in one)."""
    (n_a, mu_a, m_a), (n_b, mu_b, m_b) = a, b
    n = n_a + n_b
    delta = mu_b - mu_a  # a class absent from b has n_b = 0, so its delta gets no weight
    means = mu_a + delta * (n_b / n)[:, None]
    return n, means, m_a + m_b + (delta * (n_a * n_b / n)[:, None]).T @ delta


class LDA(Learner):
    """LDA (scikit-learn's ``lsqr`` solver, empirical priors).

    Args:
        shrinkage: ``s`` in [0, 1]; 0 = no shrinkage. scikit-learn's float-shrinkage convention.

    Shapes: ``fit(x: (n, d), y: (n,))``, ``scores(x: (m, d)) -> (m, c)`` float64 discriminants.
    """

    name = "lda"
    update_rule = "exact"
    test_params = {"shrinkage": 0.0}

    def __init__(self, shrinkage: float = 0.0) -> None:
        super().__init__()
        self.shrinkage = in_interval("LDA", "shrinkage", shrinkage, 0.0, 1.0)
        self.stats: Stats | None = None
        self._module: AffineScorer | None = None

    def estimated_memory_bytes(self, n_inputs: int, n_train: int) -> int:
        """A float64 copy of the data and a few ``(d, d)`` scatter matrices."""
        return 8 * (2 * n_train * n_inputs + 4 * n_inputs * n_inputs)

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "LDA":
        x, y = self._check_fit_xy(x, y)
        self.classes, _ = merge_classes(None, y)
        self.n_features = int(x.shape[1])
        self._set_stats(batch_stats(x.to(F64), columns(self.classes, y), self.classes.shape[0]))
        return self

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "LDA":
        """Fold ``x: (k, d)``, ``y: (k,)`` into the statistics; exact (before any fit: a fit)."""
        if self.stats is None:
            return self.fit(x, y)
        x, y = self._check_xy(x, y)
        classes, moved = merge_classes(self.classes, y)
        counts, means, scatter = self.stats
        old = (grow_rows(counts, moved, classes.shape[0]), grow_rows(means, moved, classes.shape[0]), scatter)
        self.classes = classes
        self._set_stats(merge_stats(old, batch_stats(x.to(F64), columns(classes, y), classes.shape[0])))
        return self

    def covariance(self) -> torch.Tensor:
        """Pooled, optionally shrunk within-class covariance ``(d, d)``."""
        counts, _, scatter = self.stats
        cov = scatter / counts.sum()
        if self.shrinkage > 0:
            mu = torch.trace(cov) / cov.shape[0]
            cov = (1.0 - self.shrinkage) * cov + self.shrinkage * mu * torch.eye(cov.shape[0], dtype=F64)
        return cov

    def _set_stats(self, stats: Stats) -> None:
        self.stats = stats
        counts, means, _ = stats
        coef = torch.linalg.lstsq(self.covariance(), means.T, driver="gelsd").solution.T  # (c, d)
        intercept = -0.5 * (means * coef).sum(dim=1) + torch.log(counts / counts.sum())
        self._module = AffineScorer(nn.Identity(), coef.T.contiguous(), intercept, self.classes)

    @property
    def coef(self) -> torch.Tensor:
        """``(c, d)``, scikit-learn's ``coef_`` (multiclass form)."""
        return self._module.weight.T

    @property
    def intercept(self) -> torch.Tensor:
        """``(c,)``, scikit-learn's ``intercept_``."""
        return self._module.bias

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        return self._module(self._check_x(x))

    def hyperparameters(self) -> dict[str, Any]:
        return {"shrinkage": self.shrinkage}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """More shrinkage toward the scaled identity is the stronger regularization (no grid
        ships: SPEC §5 selects nothing for LDA; this orders one a user configures)."""
        return (-cls.grid_value(params, "shrinkage"),)

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        counts, means, scatter = self.stats
        return {"hyperparameters": encode_json(self.hyperparameters()), "classes": self.classes.clone(), "counts": counts.clone(), "means": means.clone(), "scatter": scatter.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "LDA":
        check_state(self, state, {"hyperparameters", "classes", "counts", "means", "scatter"})
        self.__init__(**decode_json(state["hyperparameters"]))
        self.classes = state["classes"].to(torch.int64).clone()
        self.n_features = int(state["means"].shape[1])
        self._set_stats(tuple(state[k].to(F64).clone() for k in ("counts", "means", "scatter")))
        return self

    def as_module(self) -> nn.Module:
        self._check_fitted()
        return AffineScorer(nn.Identity(), self._module.weight, self._module.bias, self.classes)
