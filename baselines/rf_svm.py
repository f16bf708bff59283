"""RF-SVM: a one-vs-rest linear SVM on random Fourier features, trained in torch float64.

Features ``z = [phi_M(x), s]`` (random Fourier features of the Gaussian kernel
``exp(-gamma ||x - x'||^2)``, :class:`~deltacl.learners.random_features.RandomFourierFeatures`,
the same seeded draw as RF-RLSC, then the constant ``s = intercept_scaling``). For each class
``k`` with targets ``t_i = +1`` (class ``k``) or ``-1`` (the rest) the weights ``w_k`` minimize
scikit-learn ``LinearSVC``'s primal objective (``loss="squared_hinge"``, ``penalty="l2"``)

    f(w) = 1/2 ||w - a||^2 + C sum_i max(0, 1 - t_i z_i . w)^2,      a = 0 for fit,

so the intercept ``s w_k[-1]`` is regularized like the other weights, as liblinear does.
The solver is a full-batch Newton method on the generalized Hessian
``I + 2C Z_A^T Z_A`` (``A`` = samples inside the margin; Keerthi & DeCoste 2005) with an
Armijo backtracking line search, all classes at once; it stops when every class's gradient
norm is below ``tol`` times its norm at ``w = 0`` (default ``1e-10``; a ``RuntimeWarning``
if it stops short). Small ``C`` takes 1-2 iterations, moderate ``C`` 5-10, ``C = 1e4`` 15-25
on 400 windows (up to ~100 on harder data, as the margin set settles). The Newton system is
``(M+1) x (M+1)``, or, with fewer samples than features, ``n x n`` through the Woodbury
identity. Deterministic; no random state besides the feature draw.

``update`` is a warm start (``update_rule = "warm_start"``): it continues the optimization
from the current weights on the new data only (a new class starts from a zero column).
This is NOT equal to fitting on everything seen. With ``anchor="zero"`` the objective is
the new data's own, strictly convex, so a converged update equals fitting on the new data
alone: the old weights only decide where the solver starts (and how many steps it takes) —
the model forgets. The default, ``anchor="previous"``, regularizes the update toward the
old weights instead (``a = W_old``: biased regularization, as in adaptive SVMs, Yang et al.
2007), so the old days are remembered through the anchor; ``update_max_iter`` truncates the
update's optimization.

Example:
    >>> x = torch.rand(60, 4, dtype=torch.float64); y = (x.sum(1) > 2).long()
    >>> model = RFSVM(C=10.0, gamma=1.0, n_features=50, seed=0).fit(x, y)
    >>> model.n_iter <= 20 and model.predict(x[:3]).shape == (3,)
    True
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from deltacl.baselines._common import F64, AffineScorer, check_state, columns, decode_json, encode_json, grow_rows
from deltacl.errors import ConfigError
from deltacl.learners.base import Learner, merge_classes
from deltacl.learners.hyperparameters import integer, optional_integer, positive
from deltacl.learners.random_features import RandomFourierFeatures

ARMIJO, HALVINGS = 1e-4, 50


def objective(z: torch.Tensor, t: torch.Tensor, w: torch.Tensor, anchor: torch.Tensor, c: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-class objective ``(k,)``, gradient ``(p, k)`` and active mask ``(n, k)``.

    ``z: (n, p)`` features, ``t: (n, k)`` +-1 targets, ``w, anchor: (p, k)``.
    """
    slack = (1.0 - t * (z @ w)).clamp(min=0.0)
    value = 0.5 * ((w - anchor) ** 2).sum(dim=0) + c * (slack**2).sum(dim=0)
    grad = (w - anchor) - 2.0 * c * (z.T @ (t * slack))
    return value, grad, slack > 0


def newton_direction(z: torch.Tensor, grad: torch.Tensor, active: torch.Tensor, c: float) -> torch.Tensor:
    """``-H_k^{-1} g_k`` for every class, ``H_k = I + 2C Z_A^T Z_A``: ``(p, k)``."""
    n, p = z.shape
    mask = active.T.to(z.dtype)  # (k, n)
    if p <= n:
        za = z[None] * mask[:, :, None]  # (k, n, p)
        hessian = 2.0 * c * (za.transpose(1, 2) @ za) + torch.eye(p, dtype=z.dtype)
        return -torch.cholesky_solve(grad.T[:, :, None], torch.linalg.cholesky(hessian))[:, :, 0].T
    # Woodbury: H^{-1} g = g - Z_A^T (I / 2C + Z_A Z_A^T)^{-1} Z_A g; inactive rows decouple
    system = mask[:, :, None] * (z @ z.T)[None] * mask[:, None, :] + torch.eye(n, dtype=z.dtype) / (2.0 * c)
    rhs = (mask * (z @ grad).T)[:, :, None]
    u = torch.cholesky_solve(rhs, torch.linalg.cholesky(system))[:, :, 0]  # (k, n)
    return -(grad - z.T @ u.T)


class Solution(NamedTuple):
    """What :func:`train_squared_hinge` returns."""

    weights: torch.Tensor  # (p, k)
    n_iter: int
    converged: bool  # every class reached tol
    residual: float  # largest gradient norm relative to its norm at w = 0


def train_squared_hinge(z: torch.Tensor, t: torch.Tensor, w: torch.Tensor, anchor: torch.Tensor, c: float, max_iter: int, tol: float) -> Solution:
    """Newton iterations from ``w: (p, k)`` until every class's relative gradient norm is ``<= tol``."""
    scale = objective(z, t, torch.zeros_like(w), anchor, c)[1].norm(dim=0).clamp(min=1e-300)
    value, grad, active = objective(z, t, w, anchor, c)
    it = 0
    while True:
        relative = grad.norm(dim=0) / scale
        todo = relative > tol
        if not bool(todo.any()) or it == max_iter:
            break
        step = newton_direction(z, grad, active, c) * todo.to(w.dtype)
        slope = (grad * step).sum(dim=0)
        alpha = torch.ones_like(value)
        for _ in range(HALVINGS):
            new_value, new_grad, new_active = objective(z, t, w + alpha * step, anchor, c)
            accepted = new_value <= value + ARMIJO * alpha * slope
            if bool(accepted.all()):
                break
            alpha = torch.where(accepted, alpha, alpha / 2)
        else:  # no decrease left at rounding level: stop where we are
            break
        w, value, grad, active = w + alpha * step, new_value, new_grad, new_active
        it += 1
    return Solution(w, it, not bool(todo.any()), float(relative.max()))


class RFSVM(Learner):
    """One-vs-rest squared-hinge linear SVM on ``M`` random Fourier features.

    Args:
        C: misclassification cost (SPEC §5 grid: 50 log values in [1e-3, 1e4]).
        gamma: kernel width (grid: 50 log values in [5e-4, 50]).
        n_features: ``M`` random features (500 in the paper).
        seed: seed of the random feature draw.
        intercept_scaling: the constant feature ``s`` (scikit-learn's ``intercept_scaling``).
        max_iter, tol: Newton iterations and relative gradient-norm tolerance of ``fit``.
        update_max_iter: Newton iterations of ``update``; ``None`` = ``max_iter`` (converged).
        anchor: ``"previous"`` (default: ``update`` regularizes toward the current weights)
            or ``"zero"`` (plain warm start, which forgets once converged).

    Shapes: ``fit(x: (n, d), y: (n,))``, ``scores(x: (m, d)) -> (m, c)`` float64 decision values.
    """

    name = "rf_svm"
    update_rule = "warm_start"
    test_params = {"C": 10.0, "gamma": 1.0, "n_features": 64, "seed": 1}

    def __init__(
        self,
        C: float = 10.0,
        gamma: float = 0.5,
        n_features: int = 500,
        seed: int = 0,
        intercept_scaling: float = 1.0,
        max_iter: int = 200,
        tol: float = 1e-10,
        update_max_iter: int | None = None,
        anchor: str = "previous",
    ) -> None:
        super().__init__()
        self.C, self.gamma = positive("RFSVM", "C", C), positive("RFSVM", "gamma", gamma)
        self.n_random, self.seed = integer("RFSVM", "n_features", n_features), integer("RFSVM", "seed", seed, minimum=0)
        self.intercept_scaling = positive("RFSVM", "intercept_scaling", intercept_scaling)
        self.max_iter, self.tol = integer("RFSVM", "max_iter", max_iter), positive("RFSVM", "tol", tol)
        self.update_max_iter = optional_integer("RFSVM", "update_max_iter", update_max_iter, minimum=0)
        if anchor not in ("zero", "previous"):
            raise ConfigError("learner.anchor", "'zero' or 'previous' (RFSVM)", anchor)
        self.anchor = anchor
        self.feature_map: RandomFourierFeatures | None = None
        self.weights: torch.Tensor | None = None  # (M + 1, c): the last row times s is the intercept
        self.n_iter = 0  # Newton iterations of the last fit / update
        self.converged = False  # whether they reached tol
        self._module: AffineScorer | None = None

    def transform(self, x: torch.Tensor) -> torch.Tensor:
        """``z = [phi(x), s]``: ``(n, d) -> (n, M + 1)`` float64."""
        phi = self.feature_map(x.to(F64))
        return torch.cat([phi, torch.full((phi.shape[0], 1), self.intercept_scaling, dtype=F64)], dim=1)

    memory_key = "n_features"

    def estimated_memory_bytes(self, n_inputs: int, n_train: int, n_classes: int = 7) -> int:
        """``Omega (d, M)``, ``Z (n, M + 1)`` and the per-class Newton systems of
        :func:`newton_direction`: ``c`` copies of ``Z_A`` plus ``(p, p)`` Hessians when
        ``p <= n``, else ``c`` ``(n, n)`` Woodbury systems; all float64."""
        p, n = self.n_random + 1, n_train
        newton = n_classes * (n * p + p * p) if p <= n else n_classes * n * n + n * n
        return 8 * (n_inputs * self.n_random + 2 * n * p + newton + 4 * p * n_classes)

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "RFSVM":
        x, y = self._check_fit_xy(x, y)
        self.feature_map = RandomFourierFeatures(x.shape[1], self.n_random, self.gamma, self.seed)
        self.n_features = int(x.shape[1])
        self.classes, _ = merge_classes(None, y)
        zero = torch.zeros(self.n_random + 1, self.classes.shape[0], dtype=F64)
        self._train(x, y, zero, zero, self.max_iter)
        return self

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "RFSVM":
        """Warm start on ``x: (k, d)``, ``y: (k,)`` only, from the current weights (before any fit: a fit)."""
        if self.weights is None:
            return self.fit(x, y)
        x, y = self._check_xy(x, y)
        classes, moved = merge_classes(self.classes, y)
        start = grow_rows(self.weights.T, moved, classes.shape[0]).T.contiguous()
        self.classes = classes
        anchor = start if self.anchor == "previous" else torch.zeros_like(start)
        self._train(x, y, start, anchor, self.max_iter if self.update_max_iter is None else self.update_max_iter)
        return self

    def _train(self, x: torch.Tensor, y: torch.Tensor, start: torch.Tensor, anchor: torch.Tensor, max_iter: int) -> None:
        cols = columns(self.classes, y)
        targets = -torch.ones(y.shape[0], self.classes.shape[0], dtype=F64)
        targets[torch.arange(y.shape[0]), cols] = 1.0
        solution = train_squared_hinge(self.transform(x), targets, start, anchor, self.C, max_iter, self.tol)
        self.n_iter, self.converged = solution.n_iter, solution.converged
        if not solution.converged and max_iter == self.max_iter:  # not a deliberately truncated update
            warnings.warn(
                f"RFSVM: Newton did not reach tol={self.tol:g} (relative gradient norm {solution.residual:.1e} after "
                f"{solution.n_iter} of max_iter={max_iter} iterations; C={self.C:g}, gamma={self.gamma:g})",
                RuntimeWarning,
                stacklevel=3,
            )
        self._set_weights(solution.weights)

    def _set_weights(self, weights: torch.Tensor) -> None:
        self.weights = weights
        rff = RandomFourierFeatures.from_buffers(self.feature_map.omega, self.feature_map.phase)
        self._module = AffineScorer(rff, weights[:-1].contiguous(), weights[-1] * self.intercept_scaling, self.classes)

    @property
    def coef(self) -> torch.Tensor:
        """``(c, M)``, scikit-learn's ``coef_`` on the features ``phi``."""
        return self.weights[:-1].T

    @property
    def intercept(self) -> torch.Tensor:
        """``(c,)``, scikit-learn's ``intercept_``."""
        return self.weights[-1] * self.intercept_scaling

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        return self._module(self._check_x(x))

    def hyperparameters(self) -> dict[str, Any]:
        return {
            "C": self.C,
            "gamma": self.gamma,
            "n_features": self.n_random,
            "seed": self.seed,
            "intercept_scaling": self.intercept_scaling,
            "max_iter": self.max_iter,
            "tol": self.tol,
            "update_max_iter": self.update_max_iter,
            "anchor": self.anchor,
        }

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"C": np.logspace(-3, 4, 50).tolist(), "gamma": np.logspace(np.log10(5e-4), np.log10(50), 50).tolist()}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """A smaller C (C = 1 / lambda: stronger regularization), then a smaller gamma (a
        wider kernel), then fewer features."""
        return (cls.grid_value(params, "C"), cls.grid_value(params, "gamma"), cls.grid_value(params, "n_features"))

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        return {
            "hyperparameters": encode_json(self.hyperparameters()),
            "classes": self.classes.clone(),
            "omega": self.feature_map.omega.clone(),
            "phase": self.feature_map.phase.clone(),
            "weights": self.weights.clone(),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "RFSVM":
        check_state(self, state, {"hyperparameters", "classes", "omega", "phase", "weights"})
        self.__init__(**decode_json(state["hyperparameters"]))
        self.feature_map = RandomFourierFeatures.from_buffers(state["omega"].to(F64), state["phase"].to(F64))
        self.n_features = int(state["omega"].shape[0])
        self.classes = state["classes"].to(torch.int64).clone()
        self._set_weights(state["weights"].to(F64).clone())
        return self

    def as_module(self) -> nn.Module:
        self._check_fitted()
        rff = RandomFourierFeatures.from_buffers(self.feature_map.omega, self.feature_map.phase)
        return AffineScorer(rff, self._module.weight, self._module.bias, self.classes)
