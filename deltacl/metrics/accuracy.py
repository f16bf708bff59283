"""Balanced accuracy (mean per-class recall), as a torchmetrics ``Metric`` and a function.

Balanced accuracy averages recall over the classes present in the targets, so it equals
``sklearn.metrics.balanced_accuracy_score``. (torchmetrics' ``average="macro"`` also counts
classes absent from the targets as 0, which is not the paper's metric.)

Example:
    >>> preds, target = torch.tensor([0, 0, 1, 1]), torch.tensor([0, 0, 0, 2])
    >>> round(balanced_accuracy(preds, target, num_classes=3), 4)
    0.3333
    >>> metric = BalancedAccuracy(num_classes=3)
    >>> metric.update(preds[:2], target[:2]); metric.update(preds[2:], target[2:])
    >>> round(float(metric.compute()), 4)
    0.3333
"""

from __future__ import annotations

import torch
from torchmetrics import Metric


def balanced_accuracy(preds: torch.Tensor, target: torch.Tensor, num_classes: int) -> float:
    """Mean recall over the classes that occur in ``target``; ``preds, target: (n,)`` labels."""
    if preds.shape != target.shape or target.ndim != 1 or target.numel() == 0:
        raise ValueError(f"balanced_accuracy: expected two equal non-empty (n,) label tensors, got {tuple(preds.shape)} and {tuple(target.shape)}")
    metric = BalancedAccuracy(num_classes)
    metric.update(preds, target)
    return float(metric.compute())


class BalancedAccuracy(Metric):
    """Accumulating balanced accuracy: ``update(preds, target)`` then ``compute()``."""

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, num_classes: int, **kwargs) -> None:
        super().__init__(**kwargs)
        self.num_classes = num_classes
        self.add_state("hits", default=torch.zeros(num_classes, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("support", default=torch.zeros(num_classes, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, preds: torch.Tensor, target: torch.Tensor) -> None:
        """``preds, target: (n,)`` integer labels in ``[0, num_classes)``."""
        self.support += torch.bincount(target, minlength=self.num_classes)
        self.hits += torch.bincount(target[preds == target], minlength=self.num_classes)

    def compute(self) -> torch.Tensor:
        """Mean recall (float64) over the classes seen in the targets."""
        present = self.support > 0
        return (self.hits[present].double() / self.support[present].double()).mean()
