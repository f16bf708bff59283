"""Incremental RLSC / RF-RLSC equal batch RLSC on everything seen (float64, small m)."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.learners import RFRLSC, RLSC

F64 = torch.float64
TOL = 1e-8
FAST = settings(max_examples=30, deadline=None)
STATE_KEYS = {"lam", "forgetting", "fit_intercept", "n_inputs", "n_seen", "classes", "factor", "targets", "weights"}
#: both models with and without the bias feature (RLSC's default has one, RF-RLSC's not)
KINDS = ["rlsc", "rlsc_no_bias", "rf_rlsc", "rf_rlsc_bias"]
RF_KEYS = STATE_KEYS | {"gamma", "seed", "omega", "phase"}

# one step after the first block: ("update", k) or ("learn_one", how many in a row)
STEP = st.one_of(st.tuples(st.just("update"), st.integers(1, 30)), st.tuples(st.just("learn_one"), st.integers(1, 10)))


def make_model(kind: str, lam: float, n_features: int, fold_every: int, forgetting: float = 1.0) -> RLSC:
    if kind.startswith("rlsc"):
        model = RLSC(lam=lam, forgetting=forgetting, fit_intercept=kind == "rlsc")
    else:
        model = RFRLSC(lam=lam, gamma=0.5, n_features=n_features, seed=3, forgetting=forgetting, fit_intercept=kind == "rf_rlsc_bias")
    model.fold_every = fold_every  # small values exercise the fold of the deferred factor
    return model


def make_data(n: int, d: int, n_classes: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Features in [0, 1] ``(n, d)`` and labels in ``[0, n_classes)``."""
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, d, generator=g, dtype=F64), torch.randint(0, n_classes, (n,), generator=g)


def assert_equal_models(inc: RLSC, ref: RLSC, tol: float = TOL) -> None:
    assert torch.equal(inc.classes, ref.classes)
    assert inc.n_seen == ref.n_seen
    assert (inc.weights - ref.weights).abs().max() <= tol
    assert (inc.factor - ref.factor).abs().max() <= tol
    assert (inc.targets - ref.targets).abs().max() <= tol


def run_steps(model: RLSC, x: torch.Tensor, y: torch.Tensor, first: int, steps: list[tuple[str, int]], start_with_fit: bool = True) -> int:
    """Fit (or update) on ``x[:first]``, then apply ``steps``; returns how many samples were used."""
    (model.fit if start_with_fit else model.update)(x[:first], y[:first])
    used = first
    for op, k in steps:
        if op == "update":
            model.update(x[used : used + k], y[used : used + k])
        else:
            for i in range(used, used + k):
                model.learn_one(x[i], int(y[i]))
        used += k
    return used


@FAST
@given(
    kind=st.sampled_from(KINDS),
    d=st.integers(3, 12),
    n_features=st.integers(3, 40),
    lam=st.floats(1e-2, 10.0),
    fold_every=st.sampled_from([1, 2, 3, 5, 64]),
    first=st.integers(1, 30),
    steps=st.lists(STEP, min_size=1, max_size=8),
    start_with_fit=st.booleans(),
    seed=st.integers(0, 10_000),
)
def test_any_update_sequence_equals_batch_fit(kind: str, d: int, n_features: int, lam: float, fold_every: int, first: int, steps: list[tuple[str, int]], start_with_fit: bool, seed: int) -> None:
    n = first + sum(k for _, k in steps)
    x, y = make_data(n, d, n_classes=5, seed=seed)  # 5 labels: new classes keep arriving mid-stream
    inc = make_model(kind, lam, n_features, fold_every)
    run_steps(inc, x, y, first, steps, start_with_fit)
    assert_equal_models(inc, make_model(kind, lam, n_features, 64).fit(x, y))


@pytest.mark.parametrize("kind", KINDS)
def test_long_stream_of_learn_one_equals_batch(kind: str) -> None:
    x, y = make_data(400, 6, n_classes=4, seed=1)
    inc = make_model(kind, 0.01, 30, 64).fit(x[:20], y[:20])
    for i in range(20, 400):
        inc.learn_one(x[i], int(y[i]))
        if i % 97 == 0:  # the weights are ready after every sample, without a fold
            ref = make_model(kind, 0.01, 30, 64).fit(x[: i + 1], y[: i + 1])
            assert (inc.weights - ref.weights).abs().max() <= TOL
    assert_equal_models(inc, make_model(kind, 0.01, 30, 64).fit(x, y))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("how", ["update_small", "update_large", "learn_one"])
def test_new_class_gets_a_column_and_still_equals_batch(kind: str, how: str) -> None:
    x, y = make_data(60, 5, n_classes=2, seed=2)
    y[40:] = torch.tensor([7, 3] * 10)  # never seen; 7 arrives first but sorts after 3: columns (0, 1, 3, 7)
    inc = make_model(kind, 0.1, 20, 4).fit(x[:40], y[:40])
    assert inc.classes.tolist() == [0, 1]
    if how == "learn_one":
        for i in range(40, 60):
            inc.learn_one(x[i], int(y[i]))
    else:
        k = 3 if how == "update_small" else 20
        for s in range(40, 60, k):
            inc.update(x[s : s + k], y[s : s + k])
    assert inc.classes.tolist() == [0, 1, 3, 7]
    assert inc.weights.shape == (inc.n_outputs, 4)
    assert_equal_models(inc, make_model(kind, 0.1, 20, 64).fit(x, y))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("k", [3, 25])  # the rank-one branch and the re-factor branch
def test_update_before_fit_equals_fit(kind: str, k: int) -> None:
    x, y = make_data(k, 4, n_classes=3, seed=4)
    assert_equal_models(make_model(kind, 0.5, 15, 64).update(x, y), make_model(kind, 0.5, 15, 64).fit(x, y))


def test_learn_one_before_fit_equals_fit() -> None:
    x, y = make_data(12, 4, n_classes=3, seed=5)
    model = RFRLSC(lam=0.2, n_features=10)
    for xi, yi in zip(x, y):
        model.learn_one(xi, int(yi))
    assert_equal_models(model, RFRLSC(lam=0.2, n_features=10).fit(x, y))


@FAST
@given(
    kind=st.sampled_from(KINDS),
    beta=st.floats(0.7, 0.999),
    first=st.integers(5, 30),
    steps=st.lists(STEP, min_size=1, max_size=6),
    fold_every=st.sampled_from([1, 3, 64]),
    seed=st.integers(0, 10_000),
)
def test_forgetting_equals_the_weighted_batch_solution(kind: str, beta: float, first: int, steps: list[tuple[str, int]], fold_every: int, seed: int) -> None:
    d, lam, n_classes = 4, 0.05, 3
    n = first + sum(k for _, k in steps)
    x, y = make_data(n, d, n_classes, seed)
    y[:n_classes] = torch.arange(n_classes)  # every class in the first block: fixed columns
    model = make_model(kind, lam, 12, fold_every, forgetting=beta)
    run_steps(model, x, y, first, steps)
    # reference by hand: fit gives A = P0^T P0 + lam I; every update() call (any size) does
    # A <- beta A + P^T P once, every learn_one sample does it once (lambda decays with A).
    phi = model.transform(x)
    onehot = torch.nn.functional.one_hot(y, n_classes).to(F64)
    a = phi[:first].T @ phi[:first] + lam * torch.eye(phi.shape[1], dtype=F64)
    b = phi[:first].T @ onehot[:first]
    used = first
    for op, k in steps:
        blocks = [(used, used + k)] if op == "update" else [(i, i + 1) for i in range(used, used + k)]
        for s, e in blocks:
            a = beta * a + phi[s:e].T @ phi[s:e]
            b = beta * b + phi[s:e].T @ onehot[s:e]
        used += k
    assert (model.weights - torch.linalg.solve(a, b)).abs().max() <= TOL
    assert (model.factor - torch.linalg.cholesky(a, upper=True)).abs().max() <= TOL
    assert (model.targets - b).abs().max() <= TOL


def fitted(kind: str = "rf_rlsc") -> tuple[RLSC, torch.Tensor, torch.Tensor]:
    x, y = make_data(30, 4, n_classes=3, seed=6)
    return make_model(kind, 0.1, 16, 64).fit(x[:20], y[:20]), x, y


@pytest.mark.parametrize("kind", KINDS)
def test_bad_inputs_raise_with_a_message(kind: str) -> None:
    model, x, y = fitted(kind)
    before = model.weights.clone()
    nan = x[:3].clone()
    nan[1, 2] = float("nan")
    cases = [
        (ValueError, "features", lambda: model.update(x[:3, :3], y[:3])),  # wrong width after fit
        (ValueError, "features", lambda: model.learn_one(x[0, :3], 1)),
        (ValueError, "features", lambda: model.scores(x[:2, :3])),
        (ValueError, "NaN", lambda: model.update(nan, y[:3])),
        (ValueError, "NaN", lambda: model.learn_one(nan[1], 1)),
        (ValueError, "empty", lambda: model.update(x[:0], y[:0])),
        (TypeError, "integer", lambda: model.update(x[:3], y[:3].to(F64))),
        (TypeError, "integer", lambda: model.learn_one(x[0], 1.5)),
        (TypeError, "integer", lambda: model.learn_one(x[0], 1.0)),
        (TypeError, "integer", lambda: model.learn_one(x[0], True)),
        (TypeError, "integer", lambda: model.learn_one(x[0], torch.tensor(1.0))),
        (ValueError, "3 samples but y has 2", lambda: model.update(x[:3], y[:2])),
        (ValueError, ">= 0", lambda: model.update(x[:3], torch.tensor([0, -1, 1]))),
        (ValueError, ">= 0", lambda: model.learn_one(x[0], -2)),
        (ValueError, r"shape \(d,\)", lambda: model.learn_one(x[:2], 1)),
        (TypeError, "torch.Tensor", lambda: model.learn_one(x[0].numpy(), 1)),
        (TypeError, "floating point", lambda: model.learn_one(torch.ones(4, dtype=torch.int64), 1)),
    ]
    for error, message, call in cases:
        with pytest.raises(error, match=message):
            call()
    assert torch.equal(model.weights, before)
    assert model.classes.tolist() == [0, 1, 2]
    model.learn_one(x[0], np.int64(1))  # NumPy and 0-d tensor integers are fine
    model.learn_one(x[1], torch.tensor(2))


@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_round_trip(kind: str) -> None:
    model, x, y = fitted(kind)
    for i in range(20, 25):  # deferred samples: the state must fold them
        model.learn_one(x[i], int(y[i]))
    buffer = io.BytesIO()
    torch.save(model.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    assert set(state) - {"gram"} == (RF_KEYS if kind.startswith("rf") else STATE_KEYS)  # gram: kept when known
    fresh = (RLSC(fit_intercept=kind != "rlsc") if kind.startswith("rlsc") else RFRLSC(fit_intercept=kind != "rf_rlsc_bias")).load_state_dict(state)
    assert fresh.fit_intercept == model.fit_intercept  # from the state, not the constructor
    assert torch.equal(fresh.predict(x), model.predict(x))
    assert torch.equal(fresh.scores(x), model.scores(x))
    for i in range(25, 30):  # and both keep learning alike
        model.learn_one(x[i], int(y[i]))
        fresh.learn_one(x[i], int(y[i]))
    assert (fresh.scores(x) - model.scores(x)).abs().max() <= 1e-10
    assert_equal_models(fresh, make_model(kind, 0.1, 16, 64).fit(x, y))


@pytest.mark.parametrize("kind", KINDS)
def test_as_module_scripts_and_gives_the_same_scores(kind: str) -> None:
    model, x, y = fitted(kind)
    model.learn_one(x[25], int(y[25]))
    scripted = torch.jit.script(model.as_module())
    assert (scripted(x) - model.scores(x)).abs().max() <= 1e-12
    assert torch.equal(scripted.classes, model.classes)


def test_factor_read_folds_and_assignment_replaces_the_state() -> None:
    model, x, y = fitted()
    model.learn_one(x[20], int(y[20]))
    assert model._deferred.count == 1
    r = model.factor
    assert model._deferred.count == 0
    assert torch.equal(torch.tril(r, -1), torch.zeros_like(r))
    model.factor = r.clone()
    assert torch.equal(model.factor, r)
    model.refresh_weights()
    assert_equal_models(model, make_model("rf_rlsc", 0.1, 16, 64).fit(x[:21], y[:21]))


@pytest.mark.parametrize("kind", ["rlsc", "rf_rlsc_bias"])
def test_intercept_equals_ridge_on_a_ones_column_in_numpy(kind: str) -> None:
    """Independent reference: ``W = (Z^T Z + lambda I)^{-1} Z^T Y`` with ``Z = [phi(x), 1]`` in numpy."""
    x, y = make_data(60, 5, 3, seed=11)
    model = make_model(kind, 0.3, 20, 64).fit(x[:30], y[:30]).update(x[30:], y[30:])
    phi = (x.numpy() if kind == "rlsc" else model.feature_map(x).numpy())
    z = np.hstack([phi, np.ones((60, 1))])
    targets = np.eye(3)[y.numpy()]
    w = np.linalg.solve(z.T @ z + 0.3 * np.eye(z.shape[1]), z.T @ targets)
    assert model.weights.shape == (phi.shape[1] + 1, 3)
    assert np.abs(model.weights.numpy() - w).max() <= TOL
    assert np.abs(model.scores(x).numpy() - z @ w).max() <= TOL


def test_intercept_fixes_a_boundary_the_origin_cannot_pass() -> None:
    """Two classes on [0, 1] split at x = 0.5 along a line through the origin: without a bias
    RLSC scores both classes proportionally to x, so one class wins everywhere."""
    x = torch.linspace(0.01, 1, 200, dtype=F64)[:, None]
    y = (x[:, 0] > 0.5).long()
    acc = {bias: float((RLSC(lam=1e-3, fit_intercept=bias).fit(x, y).predict(x) == y).double().mean()) for bias in (False, True)}
    assert acc[True] >= 0.99 and acc[False] <= 0.75, acc


def test_state_without_intercept_key_loads_as_the_paper_form() -> None:
    model, x, y = fitted("rlsc_no_bias")
    state = model.state_dict()
    del state["fit_intercept"]  # a checkpoint written before the intercept existed
    fresh = RLSC().load_state_dict(state)
    assert fresh.fit_intercept is False and torch.equal(fresh.scores(x), model.scores(x))


@pytest.mark.parametrize("bad", [float("inf"), float("nan"), 0.0, -1.0, "1", True])
@pytest.mark.parametrize("name", ["lam", "gamma"])
def test_non_finite_or_non_positive_hyperparameters_are_refused(name: str, bad: object) -> None:
    with pytest.raises(ValueError, match=name):
        RFRLSC(**{name: bad})
