"""MLP: learns a separable problem, is deterministic, fine-tunes, grows its output layer.

No scikit-learn equality is checked: MLPClassifier's initialization, batching and early
stopping differ, so only properties are tested.
"""

from __future__ import annotations

import io

import pytest
import torch

from baseline_data import day, make_day, one_thread, tensors  # noqa: F401 (fixtures)
from deltacl.baselines.mlp import MLP

FAST = {"hidden_layers": 1, "units": 32, "lr": 0.01, "max_epochs": 40, "seed": 0}


def accuracy(model: MLP, x: torch.Tensor, y: torch.Tensor) -> float:
    return float((model.predict(x) == y).double().mean())


def test_learns_a_separable_problem_with_early_stopping(day):
    x, y = tensors(*day)
    xt, yt = tensors(*make_day(300, seed=1))
    model = MLP(hidden_layers=2, units=25, lr=0.01, max_epochs=300, patience=5, seed=0).fit(x, y)
    assert accuracy(model, xt, yt) > 0.95
    assert model.epochs_run < 300  # the validation loss stopped improving
    assert model.scores(xt).shape == (300, 7) and model.classes.tolist() == [0, 2, 3, 5, 8, 9, 11]


def test_deterministic_under_seed_and_leaves_the_global_rng_alone(day):
    x, y = tensors(*day)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = MLP(**FAST).fit(x, y).update(x[:50], y[:50])
    assert torch.equal(torch.random.get_rng_state(), before)
    b = MLP(**FAST).fit(x, y).update(x[:50], y[:50])
    assert torch.equal(a.scores(x), b.scores(x))
    c = MLP(**{**FAST, "seed": 1}).fit(x, y)
    assert not torch.equal(a.scores(x), c.scores(x))


def test_fine_tune_changes_the_model_and_keeps_old_classes(day):
    x, y = tensors(*day)
    x2, y2 = tensors(*make_day(140, seed=2))
    model = MLP(**FAST).fit(x, y)
    before = model.scores(x)
    model.update(x2, y2)
    assert not torch.equal(model.scores(x), before)
    assert model.classes.tolist() == [0, 2, 3, 5, 8, 9, 11] and model.n_updates == 1
    assert accuracy(model, x, y) > 0.9  # the old data is still classified
    assert MLP.update_rule == "fine_tune" and MLP().incremental


def test_new_class_grows_the_output_layer_keeping_old_weights(day):
    x, y = tensors(*day)
    old = y != 5
    model = MLP(**{**FAST, "update_epochs": 0}).fit(x[old], y[old])
    weight, bias = model.net.out.weight.detach().clone(), model.net.out.bias.detach().clone()
    model.update(x[~old], y[~old])  # zero epochs: only the growth
    assert model.classes.tolist() == [0, 2, 3, 5, 8, 9, 11]
    kept = [0, 1, 2, 4, 5, 6]
    assert torch.equal(model.net.out.weight[kept], weight) and torch.equal(model.net.out.bias[kept], bias)
    assert torch.equal(model.net.out.weight[3], torch.zeros(32)) and float(model.net.out.bias[3].detach()) == 0.0
    model.update_epochs = 20
    model.update(x[~old], y[~old])
    assert accuracy(model, x[~old], y[~old]) > 0.9


def test_state_round_trip_continues_identically(day):
    x, y = tensors(*day)
    model = MLP(**FAST).fit(x, y).update(x[:70], y[:70])
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    restored = MLP().load_state_dict(torch.load(buf, weights_only=True))
    assert restored.hyperparameters() == model.hyperparameters()
    assert torch.equal(restored.update(x[70:140], y[70:140]).scores(x), model.update(x[70:140], y[70:140]).scores(x))


def test_simplicity_orders_layers_then_units_and_the_grid_has_9_points():
    grid = MLP.hyperparameter_grid()
    points = [{"hidden_layers": h, "units": u} for h in grid["hidden_layers"] for u in grid["units"]]
    assert len(points) == 9
    ordered = sorted(points, key=MLP.simplicity)
    assert ordered[0] == {"hidden_layers": 1, "units": 25} and ordered[-1] == {"hidden_layers": 3, "units": 100}
    assert MLP.simplicity({"hidden_layers": 1, "units": 100}) < MLP.simplicity({"hidden_layers": 2, "units": 25})


def test_bad_arguments():
    with pytest.raises(ValueError, match="hidden_layers"):
        MLP(hidden_layers=0)
    with pytest.raises(ValueError, match="validation_fraction"):
        MLP(validation_fraction=1.0)
