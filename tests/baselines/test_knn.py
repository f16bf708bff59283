"""kNN against scikit-learn's KNeighborsClassifier, its tie-break, and the append update."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.neighbors import KNeighborsClassifier

from baseline_data import day, make_day, one_thread, tensors  # noqa: F401 (fixtures)
from deltacl.baselines.knn import KNN


@pytest.mark.parametrize("k", [1, 2, 3, 5, 10, 49])
def test_vote_fractions_equal_sklearn_predict_proba(day, k):
    x, y = day
    xt, yt = make_day(300, seed=1)
    ours = KNN(k=k).fit(*tensors(x, y))
    ref = KNeighborsClassifier(n_neighbors=k, algorithm="brute").fit(x, y)
    np.testing.assert_allclose(ours.scores(torch.from_numpy(xt)).numpy(), ref.predict_proba(xt), rtol=0, atol=1e-12)
    assert ours.classes.tolist() == ref.classes_.tolist()


@pytest.mark.parametrize("k", [1, 2, 4, 6])
def test_predictions_equal_sklearn_where_the_vote_is_not_tied(day, k):
    x, y = day
    xt, _ = make_day(300, seed=1)
    ours = KNN(k=k).fit(*tensors(x, y))
    proba = ours.scores(torch.from_numpy(xt))
    top2 = proba.topk(2, dim=1).values
    untied = top2[:, 0] > top2[:, 1]
    ref = KNeighborsClassifier(n_neighbors=k, algorithm="brute").fit(x, y).predict(xt)
    pred = ours.predict(torch.from_numpy(xt)).numpy()
    assert untied.sum() > 100 if k > 1 else bool(untied.all())
    np.testing.assert_array_equal(pred[untied.numpy()], ref[untied.numpy()])


def test_tie_goes_to_the_tied_class_with_the_nearest_neighbour():
    # k = 4 around 0: class 7 at 0.1 and 0.4, class 3 at 0.2 and 0.3, class 9 far away
    x = torch.tensor([[0.1], [0.4], [0.2], [0.3], [5.0]], dtype=torch.float64)
    y = torch.tensor([7, 7, 3, 3, 9])
    model = KNN(k=4).fit(x, y)
    query = torch.tensor([[0.0], [0.5]], dtype=torch.float64)
    assert model.scores(query).tolist() == [[0.5, 0.5, 0.0], [0.5, 0.5, 0.0]]
    assert model.predict(query).tolist() == [7, 7]  # 0.1 is nearest to 0.0; 0.4 to 0.5
    assert model.predict(torch.tensor([[0.24]], dtype=torch.float64)).tolist() == [3]
    scripted = torch.jit.script(model.as_module())
    assert model.classes[scripted.predict_columns(query)].tolist() == [7, 7]


def test_update_appends_and_equals_fit_on_the_union(day):
    x, y = tensors(*day)
    xt = torch.from_numpy(make_day(200, seed=2)[0])
    union = KNN(k=5).fit(x, y)
    appended = KNN(k=5).fit(x[:150], y[:150]).update(x[150:300], y[150:300]).update(x[300:], y[300:])
    assert torch.equal(appended.reference, union.reference) and torch.equal(appended.labels, union.labels)
    assert torch.equal(appended.scores(xt), union.scores(xt))
    assert torch.equal(appended.predict(xt), union.predict(xt))
    assert KNN.update_rule == "append" and KNN().incremental


def test_unseen_class_in_update_is_predicted(day):
    x, y = tensors(*day)
    old = y != 11
    model = KNN(k=3).fit(x[old], y[old])
    assert 11 not in model.classes.tolist()
    model.update(x[~old], y[~old])
    assert model.classes.tolist() == [0, 2, 3, 5, 8, 9, 11]
    assert (model.predict(x[~old]) == 11).double().mean() > 0.9


def test_float32_input_and_fewer_windows_than_k(day):
    x, y = tensors(*day)
    model = KNN(k=3).fit(x.float(), y)
    assert torch.equal(model.predict(x.float()), model.predict(x.float().double()))
    with pytest.raises(ValueError, match="at least 5 reference windows"):
        KNN(k=5).fit(x[:4], y[:4])
    with pytest.raises(ValueError, match="learner.k: expected an integer >= 1"):
        KNN(k=0)


def test_grid_is_one_to_49():
    assert KNN.hyperparameter_grid() == {"k": list(range(1, 50))}
