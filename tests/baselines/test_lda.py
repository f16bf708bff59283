"""LDA against scikit-learn's LinearDiscriminantAnalysis(solver="lsqr"), and its exact update."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

from baseline_data import day, make_day, one_thread, tensors  # noqa: F401 (fixtures)
from deltacl.baselines.lda import LDA


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("shrinkage", [0.0, 0.3, 1.0])
def test_equals_sklearn_lsqr(day, shrinkage):
    x, y = day
    xt, _ = make_day(300, seed=1)
    ours = LDA(shrinkage=shrinkage).fit(*tensors(x, y))
    ref = LinearDiscriminantAnalysis(solver="lsqr", shrinkage=shrinkage or None).fit(x, y)
    assert relative_error(ours.scores(torch.from_numpy(xt)).numpy(), ref.decision_function(xt)) < 1e-10
    assert relative_error(ours.coef.numpy(), ref.coef_) < 1e-10
    np.testing.assert_allclose(ours.intercept.numpy(), ref.intercept_, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ours.covariance().numpy(), ref.covariance_, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(ours.predict(torch.from_numpy(xt)).numpy(), ref.predict(xt))


def test_eigen_solver_gives_the_same_predictions(day):
    # with shrinkage 0, "eigen" and "lsqr" are the same classifier up to a shared offset
    x, y = day
    xt, _ = make_day(300, seed=1)
    ref = LinearDiscriminantAnalysis(solver="eigen").fit(x, y)
    np.testing.assert_array_equal(LDA().fit(*tensors(x, y)).predict(torch.from_numpy(xt)).numpy(), ref.predict(xt))


@pytest.mark.parametrize("shrinkage", [0.0, 0.2])
def test_update_equals_fit_on_the_union(day, shrinkage):
    x, y = tensors(*day)
    xt = torch.from_numpy(make_day(300, seed=1)[0])
    union = LDA(shrinkage).fit(x, y)
    inc = LDA(shrinkage).fit(x[:100], y[:100])
    for start in range(100, 400, 60):  # uneven blocks, some missing classes
        inc.update(x[start : start + 60], y[start : start + 60])
    assert (inc.scores(xt) - union.scores(xt)).abs().max() < 1e-8
    counts, means, scatter = inc.stats
    assert torch.equal(counts, union.stats[0])
    assert (means - union.stats[1]).abs().max() < 1e-12 and (scatter - union.stats[2]).abs().max() < 1e-10


def test_unseen_class_gets_its_own_mean_and_the_update_stays_exact(day):
    x, y = tensors(*day)
    late = (y == 5) | (y == 11)
    inc = LDA().fit(x[~late], y[~late]).update(x[late], y[late])
    union = LDA().fit(x, y)
    assert inc.classes.tolist() == [0, 2, 3, 5, 8, 9, 11]
    assert (inc.scores(x) - union.scores(x)).abs().max() < 1e-8
    assert torch.allclose(inc.stats[1][inc.classes == 11][0], x[y == 11].mean(0), atol=1e-12)
    assert (inc.predict(x[late]) == y[late]).double().mean() > 0.9


def test_state_round_trip_keeps_the_statistics(day):
    x, y = tensors(*day)
    model = LDA(0.1).fit(x[:200], y[:200])
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    restored = LDA().load_state_dict(torch.load(buf, weights_only=True))
    assert restored.shrinkage == 0.1
    assert torch.equal(restored.update(x[200:], y[200:]).scores(x), model.update(x[200:], y[200:]).scores(x))


def test_float32_input_and_bad_shrinkage(day):
    x, y = tensors(*day)
    a = LDA().fit(x.float(), y)
    b = LDA().fit(x.float().double(), y)
    assert torch.equal(a.scores(x), b.scores(x))
    with pytest.raises(ValueError, match="shrinkage"):
        LDA(shrinkage=1.5)
    assert LDA.hyperparameter_grid() == {} and LDA.update_rule == "exact"
