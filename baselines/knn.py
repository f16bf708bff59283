"""k-nearest neighbours (Euclidean), in torch: ``torch.cdist`` then ``topk``.

``scores(x)`` are the vote fractions ``(n, c)`` of the ``k`` nearest reference windows (what
scikit-learn's ``KNeighborsClassifier.predict_proba`` gives with uniform weights).
``predict`` breaks a tie in the vote by the nearest neighbour among the tied classes
(scikit-learn takes the smallest label instead); the TorchScript module exports the same
rule as its ``predict_columns`` method, while ``argmax`` of its scores takes the first
tied class. ``update`` appends the new windows to the reference set (``update_rule =
"append"``), so an update equals fitting on the union.

Example:
    >>> x = torch.tensor([[0.0, 0.0], [0.1, 0.0], [1.0, 1.0], [0.9, 1.0]]); y = torch.tensor([0, 0, 4, 4])
    >>> model = KNN(k=3).fit(x, y)
    >>> model.predict(torch.tensor([[0.05, 0.0], [1.0, 0.9]])).tolist()
    [0, 4]
    >>> model.scores(torch.tensor([[0.05, 0.0]])).tolist()
    [[0.6666666666666666, 0.3333333333333333]]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from deltacl.errors import UnsupportedSetting
from deltacl.baselines._common import F64, check_state, columns, decode_json, encode_json
from deltacl.learners.base import Learner, merge_classes
from deltacl.learners.hyperparameters import integer


class KNNModule(nn.Module):
    """Scriptable kNN over a stored reference set.

    Args:
        reference: ``(r, d)`` float64 reference windows.
        labels: ``(r,)`` int64 column (position in ``classes``) of each reference window.
        classes: ``(c,)`` labels.
        k: neighbours that vote.
    """

    def __init__(self, reference: torch.Tensor, labels: torch.Tensor, classes: torch.Tensor, k: int) -> None:
        super().__init__()
        self.register_buffer("reference", reference.clone())
        self.register_buffer("labels", labels.clone())
        self.register_buffer("classes", classes.clone())
        self.k = int(k)

    def neighbours(self, x: torch.Tensor) -> torch.Tensor:
        """Columns ``(n, k)`` of the ``k`` nearest reference windows, nearest first."""
        distances = torch.cdist(x.to(self.reference.dtype), self.reference)
        index = torch.topk(distances, self.k, dim=1, largest=False, sorted=True).indices
        return self.labels[index]

    def votes(self, near: torch.Tensor) -> torch.Tensor:
        """Vote counts ``(n, c)`` of the neighbour columns ``near: (n, k)``."""
        counts = torch.zeros(near.shape[0], self.classes.shape[0], dtype=self.reference.dtype)
        return counts.scatter_add_(1, near, torch.ones(near.shape, dtype=self.reference.dtype))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.votes(self.neighbours(x)) / self.k

    @torch.jit.export
    def predict_columns(self, x: torch.Tensor) -> torch.Tensor:
        """Winning column ``(n,)``: most votes; a tie goes to the tied class with the nearest neighbour."""
        near = self.neighbours(x)
        votes = self.votes(near)
        tied = votes == votes.max(dim=1, keepdim=True).values
        first = tied.gather(1, near).to(torch.int64).argmax(dim=1, keepdim=True)  # first tied neighbour
        return near.gather(1, first).squeeze(1)


class KNN(Learner):
    """kNN classifier with uniform votes.

    Args:
        k: number of neighbours (SPEC §5 grid: 1..49). ``fit`` refuses fewer than ``k`` windows.

    Shapes: ``fit(x: (n, d), y: (n,))``, ``scores(x: (m, d)) -> (m, c)`` float64 vote
    fractions, ``predict(x) -> (m,)`` labels. Distances are computed in float64.
    """

    name = "knn"
    update_rule = "append"
    test_params = {"k": 3}

    def __init__(self, k: int = 1) -> None:
        super().__init__()
        self.k = integer("KNN", "k", k)
        self.reference: torch.Tensor | None = None  # (r, d) float64
        self.labels: torch.Tensor | None = None  # (r,) int64 labels
        self._module: KNNModule | None = None

    def estimated_memory_bytes(self, n_inputs: int, n_train: int) -> int:
        """The float64 reference set, and the distance matrix of a test split (~4x the
        calibration windows: 8 test against 2 calibration repetitions)."""
        return 8 * n_train * n_inputs + 8 * (4 * n_train) * n_train

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "KNN":
        x, y = self._check_fit_xy(x, y)
        self._set_reference(x.to(F64), y)
        return self

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "KNN":
        """Append ``x: (k, d)``, ``y: (k,)`` to the reference set (before any fit: a fit)."""
        if self.reference is None:
            return self.fit(x, y)
        x, y = self._check_xy(x, y)
        self._set_reference(torch.cat([self.reference, x.to(F64)]), torch.cat([self.labels, y]))
        return self

    def _set_reference(self, reference: torch.Tensor, labels: torch.Tensor) -> None:
        if reference.shape[0] < self.k:
            raise UnsupportedSetting(f"KNN: k={self.k} neighbours need at least {self.k} reference windows, got {reference.shape[0]}")
        self.reference, self.labels = reference, labels
        self.n_features = int(reference.shape[1])
        self.classes, _ = merge_classes(None, labels)
        self._module = KNNModule(reference, columns(self.classes, labels), self.classes, self.k)

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        return self._module(self._check_x(x))

    def predict(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        return self.classes[self._module.predict_columns(self._check_x(x))]

    def hyperparameters(self) -> dict[str, Any]:
        return {"k": self.k}

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"k": list(range(1, 50))}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """A larger k is simpler: every k stores the same reference set, so "smallest model"
        does not apply, and averaging more neighbours is the smoother, lower-variance rule
        (kNN's form of stronger regularization). On saturated CV scores this picks the
        largest k that still scores 1.0, where the paper reports k* of 1-2 for its own rule."""
        return (-cls.grid_value(params, "k"),)

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        return {"hyperparameters": encode_json(self.hyperparameters()), "reference": self.reference.clone(), "labels": self.labels.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "KNN":
        check_state(self, state, {"hyperparameters", "reference", "labels"})
        self.__init__(**decode_json(state["hyperparameters"]))
        self._set_reference(state["reference"].to(F64).clone(), state["labels"].to(torch.int64).clone())
        return self

    def as_module(self) -> nn.Module:
        self._check_fitted()
        return KNNModule(self._module.reference, self._module.labels, self.classes, self.k)
