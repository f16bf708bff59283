"""Helpers shared by the baselines: state encoding, class bookkeeping, an affine scorer.

A baseline's state holds its constructor arguments as one JSON string encoded in a
``uint8`` tensor (:func:`encode_json`), so that ``torch.load(..., weights_only=True)``
restores strings and ``None`` values (``max_features="sqrt"``, ``max_depth=None``) from
plain tensors; ``load_state_dict`` re-runs ``__init__`` with them.
"""

from __future__ import annotations

import json
from typing import Any

import torch
from torch import nn

F64 = torch.float64


def encode_json(value: Any) -> torch.Tensor:
    """``value`` (JSON-serializable) as a ``(bytes,)`` uint8 tensor."""
    return torch.tensor(list(json.dumps(value, sort_keys=True).encode()), dtype=torch.uint8)


def decode_json(tensor: torch.Tensor) -> Any:
    """Inverse of :func:`encode_json`."""
    return json.loads(bytes(tensor.to(torch.uint8).tolist()).decode())


def check_state(owner: object, state: dict[str, torch.Tensor], keys: set[str]) -> None:
    """Raise ``KeyError`` naming the learner and the entries ``state`` lacks."""
    missing = keys - set(state)
    if missing:
        raise KeyError(f"{type(owner).__name__}.load_state_dict: missing entries {sorted(missing)}")


def columns(classes: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Column index ``(n,)`` of each label of ``y`` in the sorted ``classes (c,)``."""
    return torch.searchsorted(classes, y)


def grow_rows(old: torch.Tensor, moved: torch.Tensor, n_new: int, fill: float = 0.0) -> torch.Tensor:
    """``(n_new, ...)``: the rows of ``old (c, ...)`` moved to ``moved (c,)``, new rows ``fill``.

    Used when an unseen class arrives: ``moved`` comes from
    :func:`deltacl.learners.base.merge_classes`.
    """
    grown = torch.full((n_new, *old.shape[1:]), fill, dtype=old.dtype)
    grown[moved] = old
    return grown


class AffineScorer(nn.Module):
    """TorchScript-able ``x (n, d) -> feature_map(x) @ weight + bias``: ``(n, c)`` float64.

    ``weight: (m, c)``, ``bias: (c,)``; ``feature_map`` maps ``(n, d) -> (n, m)``.
    """

    def __init__(self, feature_map: nn.Module, weight: torch.Tensor, bias: torch.Tensor, classes: torch.Tensor) -> None:
        super().__init__()
        self.feature_map = feature_map
        self.register_buffer("weight", weight.clone())
        self.register_buffer("bias", bias.clone())
        self.register_buffer("classes", classes.clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.bias, self.feature_map(x.to(self.weight.dtype)), self.weight)
