"""Regularized least-squares classification with exact incremental updates.

Batch RLSC solves ``W = (Phi^T Phi + lambda I)^{-1} Phi^T Y`` for one-hot targets ``Y`` and
predicts ``argmax(phi(x)^T W)``. The incremental form (the paper's Algorithm 1) keeps the
upper Cholesky factor ``R`` of ``A = Phi^T Phi + lambda I`` and ``b = Phi^T Y``, starting
from ``R0 = sqrt(lambda) I``, ``b0 = 0``; each update folds new samples into ``R`` and ``b``
(with an optional forgetting factor ``beta``: ``A <- beta A + X^T X``, ``b <- beta b + X^T Y``)
and ``W = R^{-1} R^{-T} b``. After any sequence of updates the model equals batch RLSC on
everything seen (for ``beta = 1``). State is float64 whatever the input dtype.

Example:
    >>> x = torch.randn(40, 5, dtype=torch.float64); y = (x[:, 0] > 0).long()
    >>> inc = RLSC(lam=0.1).fit(x[:20], y[:20]).update(x[20:], y[20:])
    >>> bat = RLSC(lam=0.1).fit(x, y)
    >>> bool(torch.allclose(inc.weights, bat.weights, atol=1e-10))
    True
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from deltacl.learners.base import Learner, merge_classes, one_hot
from deltacl.learners.cholesky import cholesky_upper, rank_k_update, rank_one_update, solve

_F64 = torch.float64


class LinearScorer(nn.Module):
    """TorchScript-able ``features (n, d) -> scores (n, c)``: a feature map, then ``phi W``."""

    def __init__(self, feature_map: nn.Module, weights: torch.Tensor, classes: torch.Tensor) -> None:
        super().__init__()
        self.feature_map = feature_map
        self.register_buffer("weights", weights.clone())
        self.register_buffer("classes", classes.clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.feature_map(x.to(self.weights.dtype)) @ self.weights


class RLSC(Learner):
    """Linear RLSC on the raw features.

    Args:
        lam: ridge parameter ``lambda > 0``.
        forgetting: ``beta`` in (0, 1]; 1.0 = no forgetting (the paper). Applied once per
            ``update`` call (per day in the days scenario) and once per ``learn_one`` sample.
        rank_one_below: updates with fewer samples than this use rank-one updates; larger
            blocks re-factor ``beta R^T R + X^T X`` (cheaper for large blocks, same result).
    """

    name = "rlsc"
    update_rule = "exact"

    def __init__(self, lam: float = 1.0, forgetting: float = 1.0, rank_one_below: int = 8) -> None:
        super().__init__()
        if not lam > 0:
            raise ValueError(f"{type(self).__name__}: lam (lambda) must be > 0, got {lam}")
        if not 0 < forgetting <= 1:
            raise ValueError(f"{type(self).__name__}: forgetting must be in (0, 1], got {forgetting}")
        self.lam = float(lam)
        self.forgetting = float(forgetting)
        self.rank_one_below = int(rank_one_below)
        self.factor: torch.Tensor | None = None  # R (m, m), upper
        self.targets: torch.Tensor | None = None  # b (m, c)
        self.weights: torch.Tensor | None = None  # W (m, c)
        self.n_seen = 0
        self._buffers: tuple[torch.Tensor, torch.Tensor] | None = None

    # -- feature map (identity here; random features in RF-RLSC) -------------------------
    def _build_feature_map(self, n_inputs: int) -> None:
        self.n_features = n_inputs

    def transform(self, x: torch.Tensor) -> torch.Tensor:
        """Features the linear model sees: ``(n, d) -> (n, m)`` float64."""
        return x.to(_F64)

    @property
    def n_outputs(self) -> int:
        """``m``, the dimension of the linear model."""
        assert self.n_features is not None
        return self.n_features

    # -- training ---------------------------------------------------------------------
    def reset(self, n_inputs: int) -> None:
        """Empty model: ``R0 = sqrt(lambda) I``, no classes."""
        self._build_feature_map(n_inputs)
        m = self.n_outputs
        self.factor = torch.eye(m, dtype=_F64) * self.lam**0.5
        self.targets = torch.zeros(m, 0, dtype=_F64)
        self.weights = torch.zeros(m, 0, dtype=_F64)
        self.classes = torch.zeros(0, dtype=torch.int64)
        self.n_seen = 0
        self._buffers = None

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "RLSC":
        x, y = self._check_xy(x, y) if self.n_features is None else self._refit_checks(x, y)
        self.reset(x.shape[1])
        phi = self.transform(x)
        self._add_classes(y)
        gram = phi.T @ phi
        gram.diagonal().add_(self.lam)
        self.factor = cholesky_upper(gram)
        self.targets = phi.T @ one_hot(y, self.classes)
        self.weights = solve(self.factor, self.targets)
        self.n_seen = int(x.shape[0])
        return self

    def _refit_checks(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        saved, self.n_features = self.n_features, None  # fit() may change the input width
        try:
            return self._check_xy(x, y)
        finally:
            self.n_features = saved

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "RLSC":
        """Exact update with a block ``x: (k, d)``; before any fit it starts from ``R0``."""
        x, y = self._check_xy(x, y)
        if self.factor is None:
            self.reset(x.shape[1])
        if x.shape[0] < self.rank_one_below:
            for xi, yi in zip(x, y):
                self._learn_one(self.transform(xi[None])[0], int(yi))
            return self
        phi = self.transform(x)
        self._add_classes(y)
        beta = self.forgetting
        self.factor = rank_k_update(self.factor, phi, beta)
        self.targets = torch.addmm(self.targets, phi.T, one_hot(y, self.classes), beta=beta)
        self.weights = solve(self.factor, self.targets)
        self.n_seen += int(x.shape[0])
        self._buffers = None
        return self

    def learn_one(self, x: torch.Tensor, y: int) -> "RLSC":
        """Rank-one update with one sample ``x: (d,)`` of label ``y``; ``O(m^2)``."""
        xx, yy = self._check_xy(x[None], torch.tensor([int(y)]))
        if self.factor is None:
            self.reset(xx.shape[1])
        self._learn_one(self.transform(xx)[0], int(yy[0]))
        return self

    def _learn_one(self, phi: torch.Tensor, y: int) -> None:
        self._add_classes(torch.tensor([y]))
        if self._buffers is None:
            self._buffers = (torch.empty_like(self.factor), torch.empty_like(self.factor))
        old = self.factor
        self.factor, gain = rank_one_update(old, phi, self.forgetting, self._buffers)
        self._buffers = (old, self._buffers[1])
        column = int(torch.searchsorted(self.classes, torch.tensor(y)))
        if self.forgetting != 1.0:
            self.targets.mul_(self.forgetting)
        self.targets[:, column].add_(phi)
        residual = -(phi @ self.weights)
        residual[column] += 1.0
        self.weights.add_(torch.outer(gain, residual))
        self.n_seen += 1

    def _add_classes(self, y: torch.Tensor) -> None:
        classes, moved = merge_classes(self.classes if self.classes is not None and self.classes.numel() else None, y)
        if self.classes is not None and classes.shape[0] == self.classes.shape[0]:
            return
        m = self.n_outputs
        for name in ("targets", "weights"):
            old = getattr(self, name)
            grown = torch.zeros(m, classes.shape[0], dtype=_F64)
            if old is not None and old.shape[1]:
                grown[:, moved] = old
            setattr(self, name, grown)
        self.classes = classes

    # -- prediction -------------------------------------------------------------------
    def scores(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        return self.transform(self._check_x(x)) @ self.weights

    def refresh_weights(self) -> None:
        """Recompute ``W = R^{-1} R^{-T} b`` (drops rounding accumulated by rank-one steps)."""
        self.weights = solve(self.factor, self.targets)

    # -- state ------------------------------------------------------------------------
    def hyperparameters(self) -> dict[str, Any]:
        return {"lam": self.lam, "forgetting": self.forgetting}

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"lam": np.logspace(-4, 3, 50).tolist()}

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        return {
            "lam": torch.tensor(self.lam, dtype=_F64),
            "forgetting": torch.tensor(self.forgetting, dtype=_F64),
            "n_inputs": torch.tensor(self.n_features),
            "n_seen": torch.tensor(self.n_seen),
            "classes": self.classes.clone(),
            "factor": torch.triu(self.factor),
            "targets": self.targets.clone(),
            "weights": self.weights.clone(),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "RLSC":
        missing = {"lam", "forgetting", "n_inputs", "n_seen", "classes", "factor", "targets", "weights"} - set(state)
        if missing:
            raise KeyError(f"{type(self).__name__}.load_state_dict: missing entries {sorted(missing)}")
        self.lam = float(state["lam"])
        self.forgetting = float(state["forgetting"])
        self._load_feature_map(state)
        self.n_seen = int(state["n_seen"])
        self.classes = state["classes"].to(torch.int64).clone()
        self.factor = state["factor"].to(_F64).clone()
        self.targets = state["targets"].to(_F64).clone()
        self.weights = state["weights"].to(_F64).clone()
        self._buffers = None
        return self

    def _load_feature_map(self, state: dict[str, torch.Tensor]) -> None:
        self.n_features = int(state["n_inputs"])

    def _feature_module(self) -> nn.Module:
        return nn.Identity()

    def as_module(self) -> nn.Module:
        self._check_fitted()
        return LinearScorer(self._feature_module(), self.weights, self.classes)
