"""Balanced accuracy (mean per-class recall), as a torchmetrics ``Metric`` and a function.

Balanced accuracy averages recall over the classes present in the targets, so it equals
``sklearn.metrics.balanced_accuracy_score``. (torchmetrics' ``average="macro"`` also counts
classes absent from the targets as 0, which is not the paper's metric.)

Example:
    >>> preds, target = torch.tensor([0, 0, 1, 1]), torch.tensor([0, 0, 0, 2])
    >>> round(balanced_accuracy(preds, target, num_classes=3), 4)
    0.3333
    >>> from deltacl.metrics import BalancedAccuracy  # built on first use (torchmetrics)
    >>> metric = BalancedAccuracy(num_classes=3)
    >>> metric.update(preds[:2], target[:2]); metric.update(preds[2:], target[2:])
    >>> round(float(metric.compute()), 4)
    0.3333
"""

from __future__ import annotations

import torch


def balanced_accuracy(preds: torch.Tensor, target: torch.Tensor, num_classes: int) -> float:
    """Mean recall over the classes that occur in ``target``; ``preds, target: (n,)`` labels.

    The functional twin of :class:`BalancedAccuracy` (the same two counts, without the
    ``Metric`` object: the study calls it for every test repetition, and importing torchmetrics
    costs a run ~1-3 s of start-up, so it is imported only when the class is used).
    """
    if preds.shape != target.shape or target.ndim != 1 or target.numel() == 0:
        raise ValueError(f"balanced_accuracy: expected two equal non-empty (n,) label tensors, got {tuple(preds.shape)} and {tuple(target.shape)}")
    hits, support = counts(preds, target, num_classes)
    return float(recall_mean(hits, support))


def counts(preds: torch.Tensor, target: torch.Tensor, num_classes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(hits, support)``: ``(num_classes,)`` correct predictions and targets per class."""
    return torch.bincount(target[preds == target], minlength=num_classes), torch.bincount(target, minlength=num_classes)


def recall_mean(hits: torch.Tensor, support: torch.Tensor) -> torch.Tensor:
    """Mean recall (float64) over the classes seen in the targets."""
    present = support > 0
    return (hits[present].double() / support[present].double()).mean()


def __getattr__(name: str):
    """``BalancedAccuracy`` is built on first use (it subclasses torchmetrics' ``Metric``)."""
    if name == "BalancedAccuracy":
        cls = _balanced_accuracy_class()
        globals()[name] = cls
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _balanced_accuracy_class() -> type:
    from torchmetrics import Metric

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
            hits, support = counts(preds, target, self.num_classes)
            self.hits += hits
            self.support += support

        def compute(self) -> torch.Tensor:
            """Mean recall (float64) over the classes seen in the targets."""
            return recall_mean(self.hits, self.support)

    BalancedAccuracy.__module__ = __name__
    BalancedAccuracy.__qualname__ = "BalancedAccuracy"
    return BalancedAccuracy
