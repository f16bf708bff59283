"""The learner contract (in the spirit of river's check_estimator): every registered learner.

Each check is one property any Learner must have; a new learner added to REGISTRY is
checked automatically. Per-learner settings small enough for speed live in SMALL.
"""

from __future__ import annotations

import io

import pytest
import torch

from deltacl.learners import Learner, registry

REGISTRY = registry()

SMALL: dict[str, dict] = {
    "rlsc": {"lam": 0.1},
    "rf_rlsc": {"lam": 0.05, "gamma": 1.0, "n_features": 48, "seed": 1},
    "knn": {"k": 3},
    "mlp": {"hidden_layers": 1, "units": 32, "lr": 0.01, "max_epochs": 60, "update_epochs": 20, "seed": 0},
    "random_forest": {"n_trees": 10, "seed": 0},
    "rf_svm": {"C": 10.0, "gamma": 1.0, "n_features": 64, "seed": 1},
}


def make(name: str) -> Learner:
    return REGISTRY[name](**SMALL.get(name, {}))


def data(n: int = 90, d: int = 6, classes: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    y = torch.arange(n) % classes
    centers = torch.rand(classes, d, generator=g, dtype=torch.float64)
    x = centers[y] + 0.05 * torch.randn(n, d, generator=g, dtype=torch.float64)
    return x, y


names = pytest.mark.parametrize("name", sorted(REGISTRY))


@names
def test_registry_name_matches(name):
    assert REGISTRY[name].name == name


@names
def test_shapes_and_dtypes(name):
    x, y = data()
    model = make(name).fit(x, y)
    assert model.predict(x).shape == (90,) and model.predict(x).dtype == torch.int64
    assert model.scores(x).shape == (90, 3)
    assert model.classes.tolist() == [0, 1, 2]
    assert set(model.predict(x).tolist()) <= {0, 1, 2}
    assert model.predict(x.float()).shape == (90,)  # float32 input is accepted


@names
def test_learns_separable_data(name):
    x, y = data()
    assert (make(name).fit(x, y).predict(x) == y).double().mean() > 0.9


@names
def test_deterministic(name):
    x, y = data()
    assert torch.equal(make(name).fit(x, y).scores(x), make(name).fit(x, y).scores(x))


@names
def test_state_dict_round_trip_through_weights_only_load(name):
    x, y = data()
    model = make(name).fit(x[:60], y[:60]).update(x[60:], y[60:])
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    restored = REGISTRY[name]().load_state_dict(state)
    assert torch.equal(restored.scores(x), model.scores(x))
    assert torch.equal(restored.predict(x), model.predict(x))
    # and it keeps learning identically
    assert torch.equal(restored.update(x[:9], y[:9]).scores(x), model.update(x[:9], y[:9]).scores(x))


@names
def test_update_then_predict(name):
    x, y = data()
    model = make(name).fit(x[:45], y[:45])
    model.update(x[45:], y[45:])
    assert model.predict(x).shape == (90,)
    assert model.update_rule in {"exact", "fine_tune", "cumulative_retrain", "warm_start", "append", "none"}


@names
def test_class_unseen_so_far_gets_a_column(name):
    x, y = data(classes=4)
    first = y < 3
    model = make(name).fit(x[first], y[first])
    assert model.classes.tolist() == [0, 1, 2]
    model.update(x[~first], y[~first])
    assert model.classes.tolist() == [0, 1, 2, 3]
    assert model.scores(x).shape == (90, 4)
    assert (model.predict(x[~first]) == 3).double().mean() > 0.5


@names
def test_non_contiguous_labels(name):
    x, y = data()
    labels = torch.tensor([2, 5, 9])[y]
    model = make(name).fit(x, labels)
    assert set(model.predict(x).tolist()) <= {2, 5, 9}


@names
@pytest.mark.parametrize(
    "bad, error, match",
    [
        (lambda x, y: (x[:0], y[:0]), ValueError, "empty"),
        (lambda x, y: (x, y[:-1]), ValueError, "labels"),
        (lambda x, y: (x[:, 0], y), ValueError, r"shape \(n, d\)"),
        (lambda x, y: (x, y.double()), TypeError, "integer labels"),
        (lambda x, y: (x.masked_fill(x > 0.9, float("nan")), y), ValueError, "NaN"),
        (lambda x, y: (x, y - 1), ValueError, ">= 0"),
    ],
    ids=["empty", "length-mismatch", "1d-x", "float-labels", "nan", "negative-label"],
)
def test_bad_input_is_refused_clearly(name, bad, error, match):
    x, y = data()
    with pytest.raises(error, match=match):
        make(name).fit(*bad(x, y))


@names
def test_wrong_width_after_fit_and_predict_before_fit(name):
    x, y = data()
    with pytest.raises(RuntimeError, match="fit"):
        make(name).predict(x)
    model = make(name).fit(x, y)
    with pytest.raises(ValueError, match="features"):
        model.predict(x[:, :4])
    with pytest.raises(ValueError, match="features"):
        model.update(x[:, :4], y)


@names
def test_as_module_is_scriptable_and_matches_scores(name):
    x, y = data()
    model = make(name).fit(x, y)
    scripted = torch.jit.script(model.as_module())
    assert torch.allclose(scripted(x), model.scores(x), atol=1e-12, rtol=0)


@names
def test_hyperparameter_grid_names_constructor_arguments(name):
    grid = REGISTRY[name].hyperparameter_grid()
    make(name)  # the grid keys are constructor arguments:
    for key, values in grid.items():
        assert values, key
        REGISTRY[name](**{**SMALL.get(name, {}), key: values[0]})
