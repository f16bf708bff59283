"""select_confident against a few lines of numpy written separately, and scripted == eager."""

import math

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.learners.pseudo_labels import select_confident


def reference(scores: np.ndarray, threshold: float, class_cap: float) -> list[tuple[int, int]]:
    n, c = scores.shape
    chosen = []
    cap = math.ceil(class_cap * n / c)
    for k in range(c):
        rows = []
        for i in range(n):
            s = sorted(scores[i], reverse=True)
            margin = s[0] - s[1] if c > 1 else math.inf
            if int(np.argmax(scores[i])) == k and margin > threshold:
                rows.append((-margin, i))
        chosen += [(i, k) for _, i in sorted(rows)[:cap]]
    return sorted(chosen)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40), c=st.integers(2, 6), seed=st.integers(0, 10_000),
    threshold=st.floats(0.0, 1.5), class_cap=st.floats(0.05, 3.0),
)
def test_matches_numpy_reference(n, c, seed, threshold, class_cap):
    scores = np.random.default_rng(seed).normal(size=(n, c))
    index, positions = select_confident(torch.from_numpy(scores), threshold, class_cap)
    assert list(zip(index.tolist(), positions.tolist())) == reference(scores, threshold, class_cap)


def test_every_selected_window_is_above_threshold_and_capped():
    scores = torch.randn(500, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    index, positions = select_confident(scores, 0.4, 1.0)
    top = scores[index].topk(2, dim=1).values
    assert bool(((top[:, 0] - top[:, 1]) > 0.4).all())
    assert bool((scores[index].argmax(1) == positions).all())
    assert int(torch.bincount(positions, minlength=7).max()) <= math.ceil(500 / 7)


def test_scripted_equals_eager():
    scripted = torch.jit.script(select_confident)
    scores = torch.randn(50, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    for got, want in zip(scripted(scores, 0.2, 0.5), select_confident(scores, 0.2, 0.5)):
        assert torch.equal(got, want)


def test_refuses_nan_scores():
    import pytest

    with pytest.raises(ValueError, match="NaN"):
        select_confident(torch.tensor([[0.0, float("nan")]]), 0.1, 1.0)


def test_refuses_an_infinite_or_non_positive_cap():
    import pytest

    for cap in (float("inf"), 0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="class_cap"):
            select_confident(torch.tensor([[0.0, 1.0]]), 0.1, cap)
    with pytest.raises(Exception, match="class_cap"):
        torch.jit.script(select_confident)(torch.tensor([[0.0, 1.0]]), 0.1, float("inf"))
