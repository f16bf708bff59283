"""Random forest: the tensor traversal against scikit-learn, plain-tensor state, cumulative retrain."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from sklearn.ensemble import RandomForestClassifier

from baseline_data import day, make_day, one_thread, tensors  # noqa: F401 (fixtures)
from deltacl.baselines.random_forest import RandomForest


def sklearn_forest(model: RandomForest, x: np.ndarray, y: np.ndarray) -> RandomForestClassifier:
    return RandomForestClassifier(n_estimators=model.n_trees, max_depth=model.max_depth, random_state=model.seed, n_jobs=1).fit(x, y)


@pytest.mark.parametrize("n_trees, max_depth", [(1, None), (25, None), (60, 4)])
def test_tensor_predictor_equals_sklearn(day, n_trees, max_depth):
    x, y = day
    xt, _ = make_day(500, seed=1)
    model = RandomForest(n_trees=n_trees, max_depth=max_depth, seed=3).fit(*tensors(x, y))
    ref = sklearn_forest(model, x, y)
    np.testing.assert_allclose(model.scores(torch.from_numpy(xt)).numpy(), ref.predict_proba(xt), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(model.predict(torch.from_numpy(xt)).numpy(), ref.predict(xt))
    np.testing.assert_array_equal(model.predict(torch.from_numpy(xt).float()).numpy(), ref.predict(xt.astype(np.float32)))


def test_state_is_plain_tensors_and_a_loaded_forest_predicts_like_sklearn(day):
    x, y = day
    xt, _ = make_day(500, seed=1)
    model = RandomForest(n_trees=30, seed=1).fit(*tensors(x, y))
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    assert state["tree_value"].shape[:1] == (30,) and state["tree_children"].shape[2] == 2
    restored = RandomForest().load_state_dict(state)
    assert restored.n_trees == 30 and restored.seed == 1
    ref = sklearn_forest(model, x, y)
    np.testing.assert_array_equal(restored.predict(torch.from_numpy(xt)).numpy(), ref.predict(xt))
    scripted = torch.jit.script(restored.as_module())
    assert torch.equal(scripted(torch.from_numpy(xt)), model.scores(torch.from_numpy(xt)))


def test_cumulative_retrain_equals_fit_on_the_union(day):
    x, y = tensors(*day)
    xt = torch.from_numpy(make_day(300, seed=1)[0])
    union = RandomForest(n_trees=20, seed=5).fit(x, y)
    inc = RandomForest(n_trees=20, seed=5).fit(x[:150], y[:150]).update(x[150:], y[150:])
    assert torch.equal(inc.scores(xt), union.scores(xt))
    assert torch.equal(inc.x, x) and RandomForest.update_rule == "cumulative_retrain" and not inc.incremental


def test_unseen_class_in_update(day):
    x, y = tensors(*day)
    old = y != 0
    model = RandomForest(n_trees=15).fit(x[old], y[old]).update(x[~old], y[~old])
    assert model.classes.tolist() == [0, 2, 3, 5, 8, 9, 11]
    assert (model.predict(x[~old]) == 0).double().mean() > 0.9


def test_grid_has_50_tree_counts_between_1_and_120():
    grid = RandomForest.hyperparameter_grid()["n_trees"]
    assert len(grid) == 50 and grid[0] == 1 and grid[-1] == 120 and all(isinstance(t, int) for t in grid)
    assert grid == sorted(set(grid))
