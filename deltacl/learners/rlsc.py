"""Regularized least-squares classification with exact incremental updates.

Batch RLSC solves ``W = (Phi^T Phi + lambda I)^{-1} Phi^T Y`` for one-hot targets ``Y`` and
predicts ``argmax(phi(x)^T W)``. With ``fit_intercept`` (the default for linear RLSC) the
feature vector is ``[phi(x), 1]``: the last row of ``W`` is a per-class bias, penalized by
the same ``lambda`` as the other weights (a bias *feature*, so every update path below stays
the same exact algebra; the paper's RLSC has none). The incremental form (the paper's Algorithm 1) keeps the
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

from collections.abc import Mapping
from typing import Any

import math
import numbers

import numpy as np
import torch
from torch import nn

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner, merge_classes, one_hot
from deltacl.learners.hyperparameters import in_interval, integer, positive
from deltacl.learners.numpy_views import viewable, views, without_views
from deltacl.learners.cholesky import DeferredFactor, EagerDeferredFactor, _scipy as _scipy_blas, add_gram_upper, cholesky_upper, downdate_targets, solve, update_targets

_F64 = torch.float64


#: the sample dtypes learn_one's numpy path reads (numpy has no bfloat16)
SAMPLE_ARRAY_DTYPES = (torch.float32, torch.float64)


class BiasFeature(nn.Module):
    """TorchScript-able ``(n, m) -> (n, m + 1)``: the features with a constant 1 appended.

    The one bias feature of the RLSC family: :meth:`RLSC.transform`, :meth:`RLSC.as_module`
    and the exported controller's update use it.
    """

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        return torch.cat([phi, torch.ones(phi.shape[0], 1, dtype=phi.dtype, device=phi.device)], dim=1)


_BIAS = BiasFeature()


class LinearScorer(nn.Module):
    """TorchScript-able ``features (n, d) -> scores (n, c)``: a feature map, then ``phi W``."""

    def __init__(self, feature_map: nn.Module, weights: torch.Tensor, classes: torch.Tensor) -> None:
        super().__init__()
        self.feature_map = feature_map
        self.register_buffer("weights", weights.clone())
        self.register_buffer("classes", classes.clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.feature_map(x.to(self.weights.dtype)) @ self.weights


def _rank_one_update(weights: np.ndarray, gain: np.ndarray, row: np.ndarray) -> None:
    """``weights -= outer(gain, row)`` in place for ``weights: (m, c)``: BLAS ``dger`` on the
    Fortran-order view (5 us at m = 500, c = 7, where ``np.outer`` and the subtraction take 23 us)."""
    dger = _scipy_blas("dger")
    if weights.flags.f_contiguous:
        dger(-1.0, gain, row, a=weights, overwrite_a=1)
    elif weights.flags.c_contiguous:
        dger(-1.0, row, gain, a=weights.T, overwrite_a=1)
    else:
        weights -= np.outer(gain, row)


class RLSC(Learner):
    """Linear RLSC on the raw features.

    Args:
        lam: ridge parameter ``lambda > 0`` (finite).
        fit_intercept: append a constant 1 to the features (a per-class bias, regularized
            with the rest). On [0, 1] min-max features linear RLSC needs it: without it every
            decision boundary passes through the origin (measured on flexemg and the synthetic
            default: README "Intercept").
        forgetting: ``beta`` in (0, 1]; 1.0 = no forgetting (the paper). Applied once per
            ``update`` call (per day in the days scenario) and once per ``learn_one`` sample.
        rank_one_below: updates with fewer samples than this use rank-one updates; larger
            blocks re-factor ``beta R^T R + X^T X`` (cheaper for large blocks, same result).
    """

    name = "rlsc"
    update_rule = "exact"
    test_params = {"lam": 0.1}
    fast_cv_keys = ("lam",)
    #: ``J``: samples from ``learn_one`` kept in the deferred buffer before a fold (see
    #: :class:`~deltacl.learners.cholesky.DeferredFactor`). At m = 500, 128 gave the lowest
    #: mean and median per sample of 32..256 (one fold + one inverse, ~1 ms each, per J).
    fold_every: int = 128
    _deferred: EagerDeferredFactor | None = None  # the state behind :attr:`factor`

    def __init__(self, lam: float = 1.0, forgetting: float = 1.0, rank_one_below: int = 8, fit_intercept: bool = True) -> None:
        super().__init__()
        name = type(self).__name__
        self.lam = positive(name, "lam", lam)
        self.forgetting = in_interval(name, "forgetting", forgetting, 0.0, 1.0, closed_low=False)
        self.rank_one_below = integer(name, "rank_one_below", rank_one_below, minimum=0)
        if not isinstance(fit_intercept, (bool, np.bool_)):
            raise ConfigError("learner.fit_intercept", f"true or false ({name})", fit_intercept)
        self.fit_intercept = bool(fit_intercept)
        self.factor: torch.Tensor | None = None  # R (m, m), upper
        self.targets: torch.Tensor | None = None  # b (m, c)
        self.weights: torch.Tensor | None = None  # W (m, c)
        self.n_seen = 0

    # -- feature map (identity here; random features in RF-RLSC), then the bias -----------
    def _build_feature_map(self, n_inputs: int) -> None:
        self.n_features = n_inputs

    def _map(self, x: torch.Tensor) -> torch.Tensor:
        """The feature map before the bias: ``(n, d) -> (n, m_map)`` float64."""
        return x.to(_F64)

    @property
    def _n_mapped(self) -> int:
        assert self.n_features is not None
        return self.n_features

    def transform(self, x: torch.Tensor) -> torch.Tensor:
        """Features the linear model sees: ``(n, d) -> (n, m)`` float64 (the bias column last)."""
        phi = self._map(x)
        return _BIAS(phi) if self.fit_intercept else phi

    @property
    def n_outputs(self) -> int:
        """``m``, the dimension of the linear model (the mapped features, plus 1 with the bias)."""
        return self._n_mapped + int(self.fit_intercept)

    def estimated_memory_bytes(self, n_inputs: int, n_train: int) -> int:
        """Peak bytes of a fit on ``n_train`` windows of ``n_inputs`` features (float64).

        Factor, kept Gram, its inverse and a Cholesky workspace: ``4 m^2``; the features of the
        block and their one-hot products: ``2 n m``; the feature map's draw ``d m``.
        """
        saved = self.n_features
        self.n_features = int(n_inputs)
        try:
            m = self.n_outputs
        finally:
            self.n_features = saved
        return 8 * (4 * m * m + 2 * int(n_train) * m + int(n_inputs) * m)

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

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "RLSC":
        x, y = self._check_fit_xy(x, y)
        self.reset(x.shape[1])
        phi = self.transform(x)
        self._add_classes(y)
        # the upper triangle only (a syrk: half the flops of phi.T @ phi); nothing reads the rest
        gram = add_gram_upper(phi.new_zeros(phi.shape[1], phi.shape[1]), phi)
        gram.diagonal().add_(self.lam)
        # the Gram is kept (2 MB at m = 500) so that a day's update needs no R^T R
        self._deferred = EagerDeferredFactor(cholesky_upper(gram), self.fold_every, gram=gram)
        self.targets = phi.T @ one_hot(y, self.classes)
        self.weights = solve(self.factor, self.targets)
        self.n_seen = int(x.shape[0])
        return self

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "RLSC":
        """Exact update with a block ``x: (k, d)``; before any fit it starts from ``R0``."""
        x, y = self._check_xy(x, y)
        if self._deferred is None:
            self.reset(x.shape[1])
        if x.shape[0] < self.rank_one_below:
            self._learn_block(self.transform(x), y)
            return self
        phi = self.transform(x)
        self._add_classes(y)
        beta = self.forgetting
        self._deferred.add_block(phi, beta)  # the shared kernel (cholesky.refactor), as the controller's update
        self.targets = update_targets(self.targets, phi, one_hot(y, self.classes), beta)
        self.weights = solve(self.factor, self.targets)
        self.n_seen += int(x.shape[0])
        return self

    def forget(self, x: torch.Tensor, y: torch.Tensor, age: int = 0) -> "RLSC":
        """Exact removal of a block ``x: (k, d)`` added ``age`` updates ago: a rank-``k`` downdate.

        ``A <- A - w Phi^T Phi``, ``b <- b - w Phi^T Y`` with ``w = forgetting^age`` (the weight
        the block carries after ``age`` forgetting steps: exact with forgetting too), then
        ``W = A^{-1} b`` (:func:`~deltacl.learners.cholesky.downdate`). With ``forgetting = 1``
        the result equals batch RLSC on what is left. The regularizer ``lambda I`` (scaled by
        the forgetting steps) is never removed, so ``A`` stays positive definite; a block that
        was not added (or a wrong ``age``) can make the downdate fail: ``FloatingPointError``,
        the model unchanged. Classes stay: a class whose windows were all removed keeps its
        column, with ``b`` (so ``W``) zero up to rounding, i.e. a score of 0.

        >>> x = torch.randn(30, 4, dtype=torch.float64); y = torch.arange(30) % 3
        >>> m = RLSC(lam=0.1).fit(x[:20], y[:20]).update(x[20:], y[20:]).forget(x[:10], y[:10], age=1)
        >>> bool(torch.allclose(m.weights, RLSC(lam=0.1).fit(x[10:], y[10:]).weights, atol=1e-10))
        True
        """
        x, y = self._check_xy(x, y)
        self._check_fitted()
        if int(age) != age or age < 0:
            raise ValueError(f"{type(self).__name__}.forget: age must be an integer >= 0, got {age!r}")
        unknown = sorted(set(torch.unique(y).tolist()) - set(self.classes.tolist()))
        if unknown:
            raise ValueError(f"{type(self).__name__}.forget: labels {unknown} were never learned")
        if x.shape[0] > self.n_seen:
            raise ValueError(f"{type(self).__name__}.forget: {x.shape[0]} windows, but the model holds {self.n_seen}")
        weight = self.forgetting ** int(age)
        phi = self.transform(x)
        self._deferred.remove_block(phi, weight)  # the current Gram (deferred samples included); raises, state unchanged, on a failed downdate
        self.targets = downdate_targets(self.targets, phi, one_hot(y, self.classes), weight)
        self.weights = solve(self.factor, self.targets)
        self.n_seen -= int(x.shape[0])
        return self

    def learn_one(self, x: torch.Tensor, y: int) -> "RLSC":
        """Exact update with one sample ``x: (d,)`` of label ``y``; ``O(m^2)``.

        Uses the deferred factor (one ``(m, m)`` mat-vec and ``O(m J)`` work per sample, a
        fold every :attr:`fold_every` samples); the weights are ready to predict on return.
        """
        label = self._check_label(y)
        xa = self._check_sample(x)
        if self._deferred is None:  # not `self.factor`: reading it folds the buffer
            self.reset(x.shape[0])
        # numpy end to end when the sample and the map allow it: no tensor <-> array round trips
        phi = self._transform_one_array(xa) if xa is not None and isinstance(self._deferred, EagerDeferredFactor) else None
        if phi is not None:
            self._learn_one_array(phi, label, self.forgetting)
        else:
            self._learn_one(self._transform_one(x), label)
        return self

    def _transform_one(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`transform` of one sample ``x: (d,)`` -> ``(m,)``."""
        return self.transform(x[None])[0]

    def _transform_one_array(self, x: np.ndarray) -> np.ndarray | None:
        """:meth:`_transform_one` of a float32 / float64 sample array as a float64 array, or ``None``
        where this learner has no numpy form (:meth:`learn_one` then takes the torch path)."""
        return None

    def _check_sample(self, x: torch.Tensor) -> np.ndarray | None:
        """The checks of ``_check_x`` for one sample ``x: (d,)``, at a per-sample cost. Returns
        ``x`` as a numpy view when it is a CPU float32 / float64 tensor without autograd (the
        input of :meth:`learn_one`'s numpy path), else ``None``."""
        name = type(self).__name__
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{name}: x must be a torch.Tensor, got {type(x).__name__}")
        if x.ndim != 1:
            raise ValueError(f"{name}: learn_one takes one sample x of shape (d,), got {tuple(x.shape)}")
        if x.shape[0] == 0:
            raise ValueError(f"{name}: x is empty (0 features)")
        if not x.is_floating_point():
            raise TypeError(f"{name}: x must be floating point, got {x.dtype}")
        if self.n_features is not None and x.shape[0] != self.n_features:
            raise ValueError(f"{name}: x has {x.shape[0]} features, the model was fitted on {self.n_features}")
        # one reduction instead of isfinite().all(); a finite sum proves every entry finite
        xa = x.numpy() if viewable(x, *SAMPLE_ARRAY_DTYPES) else None
        if xa is not None:
            if not math.isfinite(float(xa.sum())) and not bool(np.isfinite(xa).all()):
                raise ValueError(f"{name}: x contains NaN or Inf")
        elif not math.isfinite(float(x.sum())) and not bool(torch.isfinite(x).all()):
            raise ValueError(f"{name}: x contains NaN or Inf")
        return xa

    def _learn_block(self, phi: torch.Tensor, y: torch.Tensor) -> None:
        """Small block ``phi: (k, m)`` sample by sample; forgetting applied once for the block."""
        self._add_classes(y)
        for i, label in enumerate(y.tolist()):
            self._learn_one(phi[i], label, self.forgetting if i == 0 else 1.0)

    def _learn_one(self, phi: torch.Tensor, y: int, beta: float | None = None) -> None:
        """``A <- beta A + phi phi^T``, ``b <- beta b + phi e_y^T``, ``W <- A^{-1} b`` for ``phi: (m,)``.

        ``W += gain (e_y - W^T phi)^T`` with ``gain = A^{-1} phi`` is exact (Sherman-Morrison,
        forgetting included); each fold recomputes ``W = R^{-1} R^{-T} b`` from scratch.
        """
        beta = self.forgetting if beta is None else beta
        deferred = self._deferred
        if isinstance(deferred, EagerDeferredFactor) and viewable(phi, _F64):
            self._learn_one_array(phi.numpy(), y, beta)
            return
        gain = deferred.push(phi, beta)
        column = self._column(y)
        if beta != 1.0:
            self.targets.mul_(beta)
        self.targets[:, column].add_(phi)
        self.weights.addr_(gain, torch.mv(self.weights.T, phi), alpha=-1.0)
        self.weights[:, column].add_(gain)
        self.n_seen += 1
        if deferred.full():
            self._fold()

    def _learn_one_array(self, p: np.ndarray, y: int, beta: float) -> None:
        """:meth:`_learn_one` of a float64 ``p: (m,)`` array with the :class:`EagerDeferredFactor`:
        numpy on cached views (that class says why), 4 calls instead of 6 torch ops."""
        deferred = self._deferred
        gain = deferred.push_array(p, beta)  # first: it raises before any state changes
        column = self._column(y)
        if beta != 1.0:
            self.targets.mul_(beta)
        targets, weights = self._arrays()
        targets[:, column] += p
        _rank_one_update(weights, gain, p @ weights)  # W -= gain (phi^T W), in place
        weights[:, column] += gain
        self.n_seen += 1
        if deferred.full():
            self._fold()

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """numpy views of :attr:`targets` and :attr:`weights` (:func:`~deltacl.learners.numpy_views.views`)."""
        return views(self, "weights", self.targets, self.weights)

    def __getstate__(self) -> dict:
        return without_views(self.__dict__)  # views of this object's tensors: a copy makes its own

    def _column(self, y: int) -> int:
        """Column of label ``y`` in :attr:`classes`, adding the class if new (cached lookup)."""
        if self.__dict__.get("_columns_of") is not self.classes:
            self._columns = {int(c): i for i, c in enumerate(self.classes.tolist())}
            self._columns_of = self.classes
        column = self._columns.get(y)
        if column is None:
            self._add_classes(torch.tensor([y]))
            return self._column(y)
        return column

    def _check_label(self, y: object) -> int:
        """One label: a Python/NumPy integer or a 0-d integer tensor, ``>= 0``."""
        if type(y) is int and y >= 0:  # the common case, fast
            return y
        if isinstance(y, torch.Tensor):
            if y.numel() != 1 or y.ndim > 1 or y.dtype.is_floating_point or y.dtype == torch.bool or y.is_complex():
                raise TypeError(f"{type(self).__name__}: y must be one integer label, got a {y.dtype} tensor of shape {tuple(y.shape)}")
            y = int(y)
        elif isinstance(y, (bool, np.bool_)) or not isinstance(y, numbers.Integral):
            raise TypeError(f"{type(self).__name__}: y must be one integer label, got {type(y).__name__} {y!r}")
        label = int(y)
        if label < 0:
            raise ValueError(f"{type(self).__name__}: labels must be >= 0, got {label}")
        return label

    # -- the factor: R0 of the last fold plus the samples deferred since ---------------------
    @property
    def factor(self) -> torch.Tensor | None:
        """Upper Cholesky factor ``R (m, m)`` of ``A``; folds samples deferred by ``learn_one``."""
        deferred = self.__dict__.get("_deferred")
        if deferred is None:
            return None
        if deferred.count or deferred.scale != 1.0:
            self._fold()
        return deferred.r0

    @factor.setter
    def factor(self, r: torch.Tensor | None) -> None:
        self._deferred = None if r is None else EagerDeferredFactor(r, self.fold_every)

    def _fold(self) -> None:
        """Fold the deferred samples into ``R`` and recompute ``W`` from ``R`` and ``b``."""
        factor = self._deferred.factor()
        self.weights = solve(factor, self.targets)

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

    def test_features(self, x: torch.Tensor) -> torch.Tensor:
        """``transform(x)``: the feature map is fixed by the constructor (and its seed)."""
        self._check_fitted()
        return self.transform(self._check_x(x))

    def scores_of_features(self, z: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        if z.ndim != 2 or z.shape[1] != self.weights.shape[0] or z.dtype != _F64:
            raise ValueError(f"{type(self).__name__}: expected test_features of shape (n, {self.weights.shape[0]}) float64, got {tuple(z.shape)} {z.dtype}")
        return z @ self.weights

    def refresh_weights(self) -> None:
        """Recompute ``W = R^{-1} R^{-T} b`` (drops rounding accumulated by rank-one steps)."""
        self.weights = solve(self.factor, self.targets)

    # -- state ------------------------------------------------------------------------
    def hyperparameters(self) -> dict[str, Any]:
        return {"lam": self.lam, "forgetting": self.forgetting, "fit_intercept": self.fit_intercept}

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"lam": np.logspace(-4, 3, 50).tolist()}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """A larger lambda is a stronger regularization."""
        return (-cls.grid_value(params, "lam"),)

    @classmethod
    def fast_cv_features(cls, params: Mapping[str, Any], x: torch.Tensor) -> torch.Tensor:
        """``(n, m)`` float64: the features of the linear model (feature map, then the bias)."""
        model = cls(**params)
        model.reset(int(x.shape[1]))
        return model.transform(x)

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        return {
            "lam": torch.tensor(self.lam, dtype=_F64),
            "forgetting": torch.tensor(self.forgetting, dtype=_F64),
            "fit_intercept": torch.tensor(int(self.fit_intercept)),  # 0-d int64: 1 = the bias feature is the last column
            "n_inputs": torch.tensor(self.n_features),
            "n_seen": torch.tensor(self.n_seen),
            "classes": self.classes.clone(),
            "factor": torch.triu(self.factor),
            "targets": self.targets.clone(),
            "weights": self.weights.clone(),
            # the kept Gram A (when known): a restored model then updates bit for bit like this one
            **({"gram": self._deferred.gram.clone()} if self._deferred.gram is not None else {}),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "RLSC":
        missing = {"lam", "forgetting", "n_inputs", "n_seen", "classes", "factor", "targets", "weights"} - set(state)
        if missing:
            raise KeyError(f"{type(self).__name__}.load_state_dict: missing entries {sorted(missing)}")
        self.lam = float(state["lam"])
        self.forgetting = float(state["forgetting"])
        # checkpoints written before the intercept existed hold the paper's form (no bias)
        self.fit_intercept = bool(state["fit_intercept"]) if "fit_intercept" in state else False
        self._load_feature_map(state)
        m = self.n_outputs
        if tuple(state["factor"].shape) != (m, m) or state["targets"].shape[0] != m or state["weights"].shape[0] != m:
            raise ValueError(
                f"{type(self).__name__}.load_state_dict: factor {tuple(state['factor'].shape)}, targets {tuple(state['targets'].shape)} "
                f"and weights {tuple(state['weights'].shape)} must have m = {m} rows (fit_intercept = {self.fit_intercept})"
            )
        self.n_seen = int(state["n_seen"])
        self.classes = state["classes"].to(torch.int64).clone()
        gram = state.get("gram")
        self._deferred = EagerDeferredFactor(state["factor"].to(_F64).clone(), self.fold_every, gram=None if gram is None else gram.to(_F64).clone())
        self.targets = state["targets"].to(_F64).clone()
        self.weights = state["weights"].to(_F64).clone()
        return self

    def _load_feature_map(self, state: dict[str, torch.Tensor]) -> None:
        self.n_features = int(state["n_inputs"])

    def _feature_module(self) -> nn.Module:
        return nn.Identity()

    def as_module(self) -> nn.Module:
        self._check_fitted()
        features = self._feature_module()
        if self.fit_intercept:
            features = nn.Sequential(features, BiasFeature())
        return LinearScorer(features, self.weights, self.classes)
