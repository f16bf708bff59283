"""RF-RLSC: RLSC on random Fourier features (the paper's proposed classifier).

Example:
    >>> x = torch.rand(60, 4, dtype=torch.float64); y = (x.sum(1) > 2).long()
    >>> model = RFRLSC(lam=0.01, gamma=1.0, n_features=100, seed=0).fit(x[:30], y[:30])
    >>> model.update(x[30:], y[30:]).predict(x[:3]).shape
    torch.Size([3])
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from deltacl.learners.random_features import RandomFourierFeatures
from deltacl.learners.hyperparameters import integer, positive
from deltacl.learners.numpy_views import viewable, views
from deltacl.learners.rlsc import RLSC, SAMPLE_ARRAY_DTYPES


class RFRLSC(RLSC):
    """RLSC on ``M`` random Fourier features of a Gaussian kernel ``exp(-gamma ||x - x'||^2)``.

    Args:
        lam: ridge parameter.
        gamma: kernel width.
        n_features: ``M``, the number of random features (500 in the paper).
        seed: seed of the random feature draw (stored in the state with the draw itself).
        fit_intercept: append a constant 1 after the random features (see :class:`RLSC`).
            Off by default: the random features already span near-constant functions, and
            the bias changed RF-RLSC's later-day accuracy by less than 0.01 (README "Intercept").
        forgetting, rank_one_below: as in :class:`RLSC`.
    """

    name = "rf_rlsc"
    memory_key = "n_features"  # the factor and Gram grow as M^2
    test_params = {"lam": 0.05, "gamma": 1.0, "n_features": 48, "seed": 1}
    fast_cv_keys = ("lam", "gamma", "n_features", "seed")
    supports_m_study = True

    def __init__(
        self, lam: float = 0.01, gamma: float = 0.5, n_features: int = 500, seed: int = 0, forgetting: float = 1.0, rank_one_below: int = 8, fit_intercept: bool = False
    ) -> None:
        super().__init__(lam=lam, forgetting=forgetting, rank_one_below=rank_one_below, fit_intercept=fit_intercept)
        self.gamma = positive("RFRLSC", "gamma", gamma)
        self.n_random = integer("RFRLSC", "n_features", n_features, minimum=1)
        self.seed = integer("RFRLSC", "seed", seed, minimum=0)
        self.feature_map: RandomFourierFeatures | None = None

    def _build_feature_map(self, n_inputs: int) -> None:
        self.n_features = n_inputs
        self.feature_map = RandomFourierFeatures(n_inputs, self.n_random, self.gamma, self.seed)

    def _map(self, x: torch.Tensor) -> torch.Tensor:
        return self.feature_map(x.to(torch.float64))

    def _transform_one(self, x: torch.Tensor) -> torch.Tensor:
        if self.fit_intercept:
            return super()._transform_one(x)
        if not viewable(x, *SAMPLE_ARRAY_DTYPES):
            return self.feature_map.one(x.to(torch.float64))  # e.g. bfloat16, which numpy lacks
        return torch.from_numpy(self._transform_one_array(x.numpy()))

    def _transform_one_array(self, x: np.ndarray) -> np.ndarray | None:
        if self.fit_intercept:
            return None
        # numpy on cached views of omega and phase: 3 calls, ~15 us, where the module's
        # addmv + cos_ + mul_ and its attribute lookups take ~50 us on a 2.25 GHz core
        omega, phase, scale = self._feature_arrays()
        phi = x.astype(np.float64, copy=False) @ omega
        phi += phase
        np.cos(phi, out=phi)
        phi *= scale
        return phi

    def _feature_arrays(self) -> tuple[np.ndarray, np.ndarray, float]:
        """``(omega (d, M), phase (M,), sqrt(2 / M))``, the first two numpy views re-made when the
        feature map's buffers are other tensors (:func:`~deltacl.learners.numpy_views.views`)."""
        fm = self.feature_map
        omega, phase = views(self, "feature_map", fm.omega, fm.phase)
        return omega, phase, fm.scale

    @property
    def _n_mapped(self) -> int:
        return self.n_random

    def hyperparameters(self) -> dict[str, Any]:
        return {**super().hyperparameters(), "gamma": self.gamma, "n_features": self.n_random, "seed": self.seed}

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"lam": np.logspace(-4, 3, 50).tolist(), "gamma": np.logspace(np.log10(5e-4), np.log10(50), 50).tolist()}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """A larger lambda, then a smaller gamma (a wider, smoother kernel), then fewer features."""
        return (-cls.grid_value(params, "lam"), cls.grid_value(params, "gamma"), cls.grid_value(params, "n_features"))

    def state_dict(self) -> dict[str, torch.Tensor]:
        state = super().state_dict()
        state.update(
            gamma=torch.tensor(self.gamma, dtype=torch.float64),
            seed=torch.tensor(self.seed),
            omega=self.feature_map.omega.clone(),
            phase=self.feature_map.phase.clone(),
        )
        return state

    def _load_feature_map(self, state: dict[str, torch.Tensor]) -> None:
        missing = {"gamma", "seed", "omega", "phase"} - set(state)
        if missing:
            raise KeyError(f"RFRLSC.load_state_dict: missing entries {sorted(missing)}")
        self.n_features = int(state["n_inputs"])
        self.gamma = float(state["gamma"])
        self.seed = int(state["seed"])
        self.feature_map = RandomFourierFeatures.from_buffers(state["omega"].to(torch.float64), state["phase"].to(torch.float64))
        self.n_random = int(state["omega"].shape[1])

    def _feature_module(self) -> nn.Module:
        return RandomFourierFeatures.from_buffers(self.feature_map.omega, self.feature_map.phase)
