"""Accuracy per test repetition (torchmetrics), the accuracy matrix with ACC/BWT/FWT, and the
per-setting summaries of result rows (:mod:`deltacl.metrics.summary`).

A new metric: a function of an :class:`AccuracyMatrix` (or a property on it) and one line in
:func:`~deltacl.metrics.summary.summarize`; its test checks it against a few lines of numpy."""

from deltacl.metrics.accuracy import balanced_accuracy
from deltacl.metrics.matrix import AccuracyMatrix
from deltacl.metrics.summary import matrices_from_rows, ragged_mean, summarize


def __getattr__(name: str):
    """``BalancedAccuracy`` imports torchmetrics on first use (start-up: :mod:`deltacl.metrics.accuracy`)."""
    if name == "BalancedAccuracy":
        from deltacl.metrics import accuracy

        return accuracy.BalancedAccuracy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["BalancedAccuracy", "balanced_accuracy", "AccuracyMatrix", "matrices_from_rows", "ragged_mean", "summarize"]
