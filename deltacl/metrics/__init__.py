"""Accuracy per test repetition (torchmetrics) and the accuracy matrix with ACC/BWT/FWT."""

from deltacl.metrics.accuracy import BalancedAccuracy, balanced_accuracy
from deltacl.metrics.matrix import AccuracyMatrix

__all__ = ["BalancedAccuracy", "balanced_accuracy", "AccuracyMatrix"]
