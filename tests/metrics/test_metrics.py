"""Balanced accuracy against scikit-learn; the accuracy-matrix summaries against their formulas."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import balanced_accuracy_score

from deltacl.metrics import AccuracyMatrix, BalancedAccuracy, balanced_accuracy


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 8).flatmap(lambda c: st.tuples(st.just(c), st.lists(st.tuples(st.integers(0, c - 1), st.integers(0, c - 1)), min_size=1, max_size=60))))
def test_balanced_accuracy_equals_sklearn(case):
    n_classes, pairs = case
    target = torch.tensor([t for t, _ in pairs])
    preds = torch.tensor([p for _, p in pairs])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = balanced_accuracy_score(target.numpy(), preds.numpy())
    assert balanced_accuracy(preds, target, n_classes) == pytest.approx(expected, abs=1e-12)
    metric = BalancedAccuracy(num_classes=n_classes)
    half = len(pairs) // 2
    metric.update(preds[:half], target[:half])
    metric.update(preds[half:], target[half:])
    assert float(metric.compute()) == pytest.approx(expected, abs=1e-12)


def test_balanced_accuracy_rejects_mismatched_inputs():
    with pytest.raises(ValueError, match="equal non-empty"):
        balanced_accuracy(torch.tensor([0, 1]), torch.tensor([0]), 2)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 7).flatmap(lambda t: st.lists(st.floats(0, 1), min_size=t * t, max_size=t * t).map(lambda v: np.array(v).reshape(t, t))))
def test_matrix_summaries_follow_their_formulas(values):
    t = values.shape[0]
    m = AccuracyMatrix.from_array(values, chance=0.2)
    assert m.average_accuracy == pytest.approx(sum(values[t - 1, j] for j in range(t)) / t)
    assert m.backward_transfer == pytest.approx(sum(values[t - 1, j] - values[j, j] for j in range(t - 1)) / (t - 1))
    assert m.forward_transfer == pytest.approx(sum(values[j - 1, j] - 0.2 for j in range(1, t)) / (t - 1))
    assert m.per_day.tolist() == [values[j, j] for j in range(t)]


def test_a_never_updated_model_has_zero_backward_transfer():
    row = np.array([0.9, 0.7, 0.6])
    m = AccuracyMatrix.from_array(np.tile(row, (3, 1)), chance=1 / 7)
    assert m.backward_transfer == 0.0


def test_matrix_must_be_square():
    with pytest.raises(ValueError, match="square"):
        AccuracyMatrix.from_array(np.zeros((2, 3)), chance=0.5)
