"""The one interface every method implements.

A :class:`Learner` works on feature tensors ``x: (n, d)`` and integer labels ``y: (n,)``:

* ``fit(x, y)`` trains from scratch; ``update(x, y)`` adapts with new data. How a learner
  updates is named by :attr:`Learner.update_rule` (``"exact"`` for the RLSC family, whose
  update equals re-training on everything seen; baselines name their rule, e.g.
  ``"cumulative_retrain"``), so every result can say which rule produced it.
* ``scores(x) -> (n, c)`` per class in :attr:`classes` order; ``predict(x) -> (n,)`` labels.
* ``state_dict()`` / ``load_state_dict()`` hold plain tensors only (loadable with
  ``torch.load(..., weights_only=True)``); ``as_module()`` gives a TorchScript-able
  ``nn.Module`` mapping features to scores.

Labels are arbitrary non-negative integers; a label never seen before may arrive in
``update`` and gets a new class column.

Optional: ``forget(x, y, age=0)`` removes a block an earlier ``fit``/``update`` added, exactly
(the RLSC family: a rank-``k`` Cholesky downdate); the days scenario's ``memory_days`` window
uses it (:mod:`deltacl.scenarios.memory`). The default raises ``NotImplementedError``
(:meth:`Learner.can_forget` says whether a class has it): the window then re-fits on the kept days.

A learner class also describes itself, so that model selection, the runner and the checks
take the class and never branch on its name:

* :meth:`Learner.hyperparameter_grid` — the model-selection grid of SPEC §5, the single
  source (``selection.grids.<name>.<key>`` in a config overrides one key of it);
* :meth:`Learner.simplicity` — the tie-break order of grid points (smaller = simpler:
  stronger regularization, smaller model); default ``()``, the grid order decides;
* :attr:`Learner.test_params` — constructor arguments that make a fit take milliseconds
  (used by :func:`deltacl.learners.checks.check_learner` and the tests);
* :attr:`Learner.fast_cv_keys` and :meth:`Learner.fast_cv_features` — the optional fast
  cross-validation of ridge learners (:mod:`deltacl.selection.rlsc_fast`: every lambda of a
  fold from one eigendecomposition of the features ``fit`` would build);
* :attr:`Learner.supports_m_study` — whether selection's accuracy-vs-M study (random
  Fourier features against the exact Gaussian kernel) applies to the class.

Example:
    >>> from deltacl.learners import RFRLSC
    >>> RFRLSC.name, RFRLSC.update_rule, sorted(RFRLSC.hyperparameter_grid()), RFRLSC.supports_m_study
    ('rf_rlsc', 'exact', ['gamma', 'lam'], True)
    >>> RFRLSC.simplicity({"lam": 1.0, "gamma": 0.1}) < RFRLSC.simplicity({"lam": 0.1, "gamma": 0.1})  # larger lambda: simpler
    True
"""

from __future__ import annotations

import inspect
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import nn


class Learner(ABC):
    """Base class: input checks and the label bookkeeping shared by all learners."""

    #: registry name, also the ``learner=<name>`` config choice.
    name: ClassVar[str] = "learner"
    #: how ``update`` adapts: "exact", "fine_tune", "cumulative_retrain", ...
    update_rule: ClassVar[str] = "none"
    #: whether :meth:`learn_one` once per window is affordable (the ``prequential`` setting of the
    #: days scenario refuses a class that says no, e.g. a retrain on everything seen per window)
    learns_per_window: ClassVar[bool] = True

    def __init__(self) -> None:
        self.classes: torch.Tensor | None = None  # (c,) sorted int64 labels
        self.n_features: int | None = None

    # -- the contract -------------------------------------------------------------------
    @abstractmethod
    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "Learner":
        """Train from scratch on ``x: (n, d)``, ``y: (n,)``."""

    @abstractmethod
    def update(self, x: torch.Tensor, y: torch.Tensor) -> "Learner":
        """Adapt with new data ``x: (k, d)``, ``y: (k,)`` by :attr:`update_rule`."""

    @abstractmethod
    def scores(self, x: torch.Tensor) -> torch.Tensor:
        """Class scores ``(n, c)``, columns in :attr:`classes` order."""

    @abstractmethod
    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to restore the fitted learner, as plain tensors."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "Learner":
        """Restore from :meth:`state_dict`."""

    def learn_one(self, x: torch.Tensor, y: int) -> "Learner":
        """Learn one window ``x: (d,)`` of label ``y`` by :attr:`update_rule`: ``update`` on a
        block of one (the RLSC family overrides it with its exact rank-one path)."""
        return self.update(x[None], torch.tensor([int(y)]))

    def forget(self, x: torch.Tensor, y: torch.Tensor, age: int = 0) -> "Learner":
        """Remove the block ``x: (k, d)``, ``y: (k,)`` that an earlier ``fit`` / ``update`` added,
        ``age`` updates ago (``age`` forgetting steps have scaled its contribution since: a
        learner with a forgetting factor ``beta`` removes ``beta^age`` of it). Afterwards the
        model equals one that never saw the block. Classes stay, even when the block held the
        last windows of one (they were seen; what a learner then predicts for them is its own).
        Optional; the default raises ``NotImplementedError``."""
        raise NotImplementedError(f"{type(self).__name__} has no exact forget (removal of a block)")

    @classmethod
    def can_forget(cls) -> bool:
        """Whether the class implements :meth:`forget`."""
        return cls.forget is not Learner.forget

    # -- what the class says about itself (module docstring) ------------------------------
    #: constructor arguments that make ``fit`` on ~100 windows take milliseconds
    test_params: ClassVar[dict[str, Any]] = {}
    #: grid keys the fast ridge CV can search (needs :meth:`fast_cv_features`); () = none
    fast_cv_keys: ClassVar[tuple[str, ...]] = ()
    #: ridge on ``n_features`` random Fourier features of ``exp(-gamma ||x - x'||^2)``: the
    #: accuracy-vs-M study of :meth:`deltacl.selection.ModelSelection.m_study` applies
    supports_m_study: ClassVar[bool] = False

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        """Model-selection grid (SPEC §5); empty when the learner has no hyperparameters."""
        return {}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """Tie-break key of a grid point's ``params``, smaller = simpler; ``()``: grid order."""
        return ()

    @classmethod
    def fast_cv_features(cls, params: Mapping[str, Any], x: torch.Tensor) -> torch.Tensor:
        """``(n, m)`` float64 features of ``x: (n, d)`` exactly as ``cls(**params).fit`` maps
        them, for a ridge CV over :attr:`fast_cv_keys`; only ridge learners have one."""
        raise NotImplementedError(f"{cls.__name__} has no fast cross-validation path")

    @classmethod
    def grid_value(cls, params: Mapping[str, Any], key: str) -> float:
        """``params[key]`` as a float, else the constructor's default for ``key`` (the value
        every point of a grid without ``key`` shares): the pieces of :meth:`simplicity`."""
        if key in params and params[key] is not None:
            return float(params[key])
        default = inspect.signature(cls.__init__).parameters[key].default
        return 0.0 if default is None or default is inspect.Parameter.empty else float(default)

    def hyperparameters(self) -> dict[str, Any]:
        """The values in use, for logs and result rows."""
        return {}

    #: the constructor argument that sets the model's size (named when the memory check of
    #: :meth:`estimated_memory_bytes` refuses a setting), e.g. ``"n_features"``; None: the data
    memory_key: ClassVar[str | None] = None

    def estimated_memory_bytes(self, n_inputs: int, n_train: int) -> int:
        """Peak bytes ``fit``/``update``/``predict`` need for ``n_train`` windows of ``n_inputs``
        features (checked against the free memory before any work, see
        :mod:`deltacl.learners.memory`). Default: two float64 copies of the training data;
        learners whose state grows with a hyperparameter override it.
        """
        return 2 * 8 * int(n_train) * int(n_inputs)

    def as_module(self) -> nn.Module:
        """A TorchScript-able module ``features (n, d) -> scores (n, c)``."""
        raise NotImplementedError(f"{type(self).__name__} has no TorchScript module")

    @property
    def incremental(self) -> bool:
        """Whether ``update`` is a native rule rather than a fallback."""
        return self.update_rule not in ("none", "cumulative_retrain")

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        """Predicted labels ``(n,)`` int64."""
        self._check_fitted()
        return self.classes[self.scores(x).argmax(dim=1)]

    # -- scoring one test split many times (the accuracy matrix) -------------------------
    def test_features(self, x: torch.Tensor) -> torch.Tensor:
        """``x: (n, d)`` checked and mapped by the part of scoring that depends only on the
        constructor arguments and the input width, never on the data a fit or update saw (the
        random feature map of RF-RLSC; the identity by default). The scenario computes it once
        per test split and scores every later model of the stream with :meth:`scores_of_features`
        (``scores_of_features(test_features(x)) == scores(x)``, checked by
        :func:`deltacl.learners.checks.check_learner`)."""
        return self._check_x(x)

    def scores_of_features(self, z: torch.Tensor) -> torch.Tensor:
        """Class scores ``(n, c)`` of ``z = test_features(x)``."""
        return self.scores(z)

    def predict_features(self, z: torch.Tensor) -> torch.Tensor:
        """Predicted labels ``(n,)`` of ``z = test_features(x)``."""
        self._check_fitted()
        return self.classes[self.scores_of_features(z).argmax(dim=1)]

    # -- shared checks ------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if self.classes is None:
            raise RuntimeError(f"{type(self).__name__}: call fit() before predict/scores/update")

    def _check_x(self, x: torch.Tensor, what: str = "x") -> torch.Tensor:
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"{type(self).__name__}: {what} must be a torch.Tensor, got {type(x).__name__}")
        if x.ndim != 2:
            raise ValueError(f"{type(self).__name__}: {what} must have shape (n, d), got {tuple(x.shape)}")
        if x.shape[0] == 0:
            raise ValueError(f"{type(self).__name__}: {what} is empty (0 samples)")
        if not torch.is_floating_point(x):
            raise TypeError(f"{type(self).__name__}: {what} must be floating point, got {x.dtype}")
        if self.n_features is not None and x.shape[1] != self.n_features:
            raise ValueError(f"{type(self).__name__}: {what} has {x.shape[1]} features, the model was fitted on {self.n_features}")
        # one reduction is the fast path; the elementwise check only runs when the sum is not finite
        if not math.isfinite(float(x.sum())) and not bool(torch.isfinite(x).all()):
            raise ValueError(f"{type(self).__name__}: {what} contains NaN or Inf")
        return x

    def _check_fit_xy(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_check_xy` ignoring the fitted width (``fit`` may change it); state untouched."""
        saved, self.n_features = self.n_features, None
        try:
            return self._check_xy(x, y)
        finally:
            self.n_features = saved

    def _check_xy(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self._check_x(x)
        if not isinstance(y, torch.Tensor) or y.ndim != 1:
            raise ValueError(f"{type(self).__name__}: y must be a 1-D tensor of labels, got {getattr(y, 'shape', type(y))}")
        if y.shape[0] != x.shape[0]:
            raise ValueError(f"{type(self).__name__}: x has {x.shape[0]} samples but y has {y.shape[0]} labels")
        if y.dtype.is_floating_point or y.dtype == torch.bool or y.is_complex():
            raise TypeError(f"{type(self).__name__}: y must hold integer labels, got {y.dtype}")
        if int(y.min()) < 0:
            raise ValueError(f"{type(self).__name__}: labels must be >= 0, got {int(y.min())}")
        return x, y.to(torch.int64)


def merge_classes(known: torch.Tensor | None, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sorted union of ``known (c,)`` and ``labels``, and where each old class moved.

    Returns ``(classes (c',), old_positions (c,))`` so that ``new[:, old_positions] = old``.
    """
    new = torch.unique(labels) if known is None else torch.unique(torch.cat([known, labels]))
    if known is None:
        return new, torch.empty(0, dtype=torch.int64)
    return new, torch.searchsorted(new, known)


def one_hot(y: torch.Tensor, classes: torch.Tensor, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(n, c)`` one-hot targets of labels ``y`` in ``classes`` order."""
    index = torch.searchsorted(classes, y)
    out = torch.zeros(y.shape[0], classes.shape[0], dtype=dtype)
    out[torch.arange(y.shape[0]), index] = 1.0
    return out
