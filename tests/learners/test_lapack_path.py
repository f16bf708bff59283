"""The eager float64 path of the Cholesky kernels (SciPy's ``dsyrk`` / ``dpotrf`` in place on
Fortran-order views) against numpy written here, and the cases that must take torch's path."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.learners import RLSC
from deltacl.learners import cholesky
from deltacl.learners.cholesky import add_gram_upper, cholesky_upper, downdate, potrf_upper, refactor

F64 = torch.float64


def spd(m: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((m + 3, m))
    return z.T @ z + 0.5 * np.eye(m)


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 40), k=st.integers(0, 50), beta=st.floats(0.05, 1.0), negate=st.booleans(), seed=st.integers(0, 10**6), strided=st.booleans())
def test_add_gram_upper_equals_numpy_on_the_upper_triangle(m, k, beta, negate, seed, strided):
    rng = np.random.default_rng(seed)
    old = spd(m, seed)
    x = rng.standard_normal((k, m))
    want = beta * old + (-1.0 if negate else 1.0) * x.T @ x
    xt = torch.from_numpy(np.asfortranarray(x)) if strided else torch.from_numpy(x)  # a strided (k, m) view too
    out = torch.from_numpy(old.copy())
    got = add_gram_upper(out, xt, beta, negate=negate)
    assert got is out  # in place
    upper = np.triu_indices(m)
    np.testing.assert_allclose(got.numpy()[upper], want[upper], rtol=1e-12, atol=1e-12 * np.abs(want).max())


@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 40), seed=st.integers(0, 10**6))
def test_potrf_upper_is_the_upper_factor_with_a_zero_lower_triangle(m, seed):
    a = spd(m, seed)
    junk = a.copy()
    junk[np.tril_indices(m, -1)] = np.nan  # only the upper triangle may be read
    factor, info = potrf_upper(torch.from_numpy(junk))
    r = factor.numpy()
    assert int(info) == 0 and info.dtype == torch.int32
    assert np.all(np.tril(r, -1) == 0) and np.all(np.diag(r) > 0)
    np.testing.assert_allclose(r.T @ r, a, rtol=1e-10, atol=1e-12 * np.abs(a).max())
    np.testing.assert_allclose(r, np.linalg.cholesky(a).T, rtol=1e-9, atol=1e-12)


def test_potrf_upper_reports_the_failing_minor_as_torch_does():
    a = spd(6, 1)
    a[3, 3] = -1.0  # leading minor 4 is not positive definite
    got = potrf_upper(torch.from_numpy(a))[1]
    want = torch.linalg.cholesky_ex(torch.from_numpy(a), upper=True)[1]
    assert int(got) == int(want) == 4
    with pytest.raises(FloatingPointError, match="leading minor 4 of 6"):
        cholesky_upper(torch.from_numpy(a))


def test_refactor_and_downdate_flag_non_finite_and_indefinite_results():
    g = torch.from_numpy(spd(8, 2))
    x = torch.ones(1, 8, dtype=F64)
    assert bool(refactor(g.clone(), x, 0.9)[2])
    assert not bool(refactor(g.clone(), x * float("nan"), 0.9)[2])
    assert not bool(refactor(g.clone(), x * 1e200, 1.0)[2])  # squares overflow
    assert not bool(downdate(g.clone(), x * 100.0, 1.0)[2])  # removes more than is there


def test_other_inputs_take_torch_path_with_the_same_values():
    a = torch.from_numpy(spd(7, 3))
    x = torch.rand(5, 7, dtype=F64)
    eager = refactor(a.clone(), x, 0.7)
    for cast in (lambda t: t.float(), lambda t: t.clone().requires_grad_(False).T.contiguous().T):
        other = refactor(cast(a), cast(x), 0.7)
        assert bool(other[2])
        assert torch.allclose(other[1].double(), eager[1], rtol=1e-5 if other[1].dtype == torch.float32 else 1e-12, atol=1e-6)
    # autograd: torch's ops, differentiable
    leaf = a.clone().requires_grad_(True)
    factor, info = potrf_upper(leaf * 1.0)
    factor.sum().backward()
    assert leaf.grad is not None and int(info) == 0


def test_rlsc_fit_and_update_run_on_scipy_kernels(monkeypatch):
    # the dispatch itself: without it every result above would still hold on torch's path
    used = []
    real = cholesky._scipy
    monkeypatch.setattr(cholesky, "_scipy", lambda name: used.append(name) or real(name))
    x, y = torch.rand(60, 6, dtype=F64), torch.arange(60) % 3
    model = RLSC(lam=0.1).fit(x[:30], y[:30]).update(x[30:], y[30:])
    assert used.count("dsyrk") == 2 and used.count("dpotrf") == 2
    full = RLSC(lam=0.1).fit(x, y)
    assert torch.allclose(model.weights, full.weights, rtol=0, atol=1e-12)


# -- the eager per-sample step (EagerDeferredFactor + RLSC's numpy weight update) ------------
def stream(model, x, y):
    for xi, yi in zip(x, y.tolist()):
        model.learn_one(xi, yi)
    return model


@pytest.mark.parametrize("forgetting", [1.0, 0.97])
def test_eager_step_equals_the_torch_step_and_batch(forgetting):
    from deltacl.learners.cholesky import DeferredFactor, EagerDeferredFactor

    g = torch.Generator().manual_seed(3)
    x, y = torch.rand(300, 12, generator=g, dtype=F64), torch.randint(0, 4, (300,), generator=g)
    eager, torch_path = (RLSC(lam=0.1, forgetting=forgetting) for _ in range(2))
    eager.fold_every = torch_path.fold_every = 32  # streams that cross folds
    eager.fit(x[:40], y[:40]), torch_path.fit(x[:40], y[:40])
    torch_path._deferred.__class__ = DeferredFactor  # the base: torch's ops
    assert isinstance(eager._deferred, EagerDeferredFactor)
    stream(eager, x[40:], y[40:])
    stream(torch_path, x[40:], y[40:])
    assert torch.allclose(eager.weights, torch_path.weights, rtol=0, atol=1e-12)
    if forgetting == 1.0:
        assert torch.allclose(eager.weights, RLSC(lam=0.1).fit(x, y).weights, rtol=0, atol=1e-10)


def test_a_copy_mid_stream_gets_its_own_views():
    import copy
    import pickle

    g = torch.Generator().manual_seed(4)
    x, y = torch.rand(200, 8, generator=g, dtype=F64), torch.randint(0, 3, (200,), generator=g)
    model = RLSC(lam=0.1)
    model.fold_every = 64
    model = stream(model.fit(x[:30], y[:30]), x[30:100], y[30:100])  # views made, buffer part full
    twin, thawed = copy.deepcopy(model), pickle.loads(pickle.dumps(model))
    for m in (model, twin, thawed):
        stream(m, x[100:], y[100:])
    want = RLSC(lam=0.1).fit(x, y).weights
    for m in (model, twin, thawed):  # a stale view would write into the other model's buffers
        assert torch.allclose(m.weights, want, rtol=0, atol=1e-10)


def test_a_new_class_mid_stream_refreshes_the_weight_views():
    g = torch.Generator().manual_seed(5)
    x = torch.rand(120, 6, generator=g, dtype=F64)
    y = torch.cat([torch.randint(0, 2, (60,), generator=g), torch.randint(0, 4, (60,), generator=g)])
    model = RLSC(lam=0.1)
    model.fold_every = 16
    model = stream(model.fit(x[:20], y[:20]), x[20:], y[20:])
    assert model.classes.tolist() == [0, 1, 2, 3]
    assert torch.allclose(model.weights, RLSC(lam=0.1).fit(x, y).weights, rtol=0, atol=1e-10)


def test_a_nan_sample_changes_nothing_on_the_eager_step():
    model = RLSC(lam=0.1).fit(torch.rand(20, 5, dtype=F64), torch.arange(20) % 2)
    model.learn_one(torch.rand(5, dtype=F64), 1)
    before = {k: v.clone() for k, v in model.state_dict().items() if isinstance(v, torch.Tensor)}
    count = model._deferred.count
    with pytest.raises(ValueError):
        model.learn_one(torch.full((5,), float("nan"), dtype=F64), 0)
    assert model._deferred.count == count
    after = model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)


@pytest.mark.parametrize("layout", ["F", "C", "strided"])
def test_rank_one_update_in_place_equals_numpy(layout):
    from deltacl.learners.rlsc import _rank_one_update

    rng = np.random.default_rng(6)
    w0 = rng.standard_normal((9, 4))
    gain, row = rng.standard_normal(9), rng.standard_normal(4)
    w = {"F": np.asfortranarray(w0.copy()), "C": w0.copy(), "strided": np.repeat(w0, 2, axis=1)[:, ::2]}[layout]
    _rank_one_update(w, gain, row)
    np.testing.assert_allclose(w, w0 - np.outer(gain, row), rtol=0, atol=1e-14)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rf_rlsc_streams_on_its_numpy_feature_map(dtype):
    import copy

    from deltacl.learners import RFRLSC

    g = torch.Generator().manual_seed(7)
    x, y = torch.rand(160, 5, generator=g, dtype=dtype), torch.randint(0, 3, (160,), generator=g)
    model = RFRLSC(lam=0.1, gamma=0.5, n_features=40, seed=1).fit(x[:20], y[:20])
    for i in range(20, 90):
        assert torch.allclose(model._transform_one(x[i]), model.feature_map.one(x[i].to(F64)), rtol=0, atol=1e-14)
        model.learn_one(x[i], int(y[i]))
    twin = copy.deepcopy(model)
    twin.feature_map.omega.mul_(2.0)  # the copy's own buffers: the original's views must not see this
    stream(model, x[90:], y[90:])
    want = RFRLSC(lam=0.1, gamma=0.5, n_features=40, seed=1).fit(x, y).weights
    assert torch.allclose(model.weights, want, rtol=0, atol=1e-10)
    assert torch.allclose(twin._transform_one(x[0]), twin.feature_map.one(x[0].to(F64)), rtol=0, atol=1e-14)


def test_a_refit_with_a_new_feature_map_refreshes_the_feature_views():
    from deltacl.learners import RFRLSC

    g = torch.Generator().manual_seed(8)
    x, y = torch.rand(60, 5, generator=g, dtype=F64), torch.randint(0, 3, (60,), generator=g)
    model = RFRLSC(lam=0.1, gamma=0.5, n_features=40, seed=1).fit(x[:20], y[:20])
    model.learn_one(x[20], int(y[20]))  # views made
    model.seed = 2
    model.fit(x[:20, :4], y[:20])  # another draw, another input width: new buffers
    assert torch.allclose(model._transform_one(x[21, :4]), model.feature_map.one(x[21, :4]), rtol=0, atol=1e-14)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_rf_rlsc_learn_one_takes_dtypes_numpy_lacks(dtype):
    from deltacl.learners import RFRLSC

    x, y = torch.rand(30, 4).to(dtype), torch.arange(30) % 2
    model = RFRLSC(lam=0.1, gamma=0.5, n_features=16, seed=0).fit(x[:10], y[:10])
    for i in range(10, 30):
        model.learn_one(x[i], int(y[i]))
    want = RFRLSC(lam=0.1, gamma=0.5, n_features=16, seed=0).fit(x, y).weights
    assert torch.allclose(model.weights, want, rtol=0, atol=1e-10)


def test_rf_rlsc_learn_one_runs_numpy_end_to_end_and_equals_the_torch_path(monkeypatch):
    """learn_one's numpy path (the sample array mapped and learned without a tensor round trip)
    against the same stream through _learn_one's tensors: the same weights."""
    from deltacl.learners import RFRLSC

    g = torch.Generator().manual_seed(11)
    x, y = torch.rand(200, 6, generator=g, dtype=F64), torch.randint(0, 4, (200,), generator=g)
    fast, slow = (RFRLSC(lam=0.1, gamma=0.5, n_features=48, seed=2).fit(x[:30], y[:30]) for _ in range(2))
    fast.fold_every = slow.fold_every = 40
    tensor_maps = []
    transform_one = RFRLSC._transform_one
    monkeypatch.setattr(RFRLSC, "_transform_one", lambda self, xi: tensor_maps.append(self is fast) or transform_one(self, xi))
    stream(fast, x[30:], y[30:])
    for xi, yi in zip(x[30:], y[30:].tolist()):  # slow: the tensor path, _learn_one of _transform_one
        slow._learn_one(slow._transform_one(xi), yi)
    assert tensor_maps.count(True) == 0 and len(tensor_maps) == 170  # `fast` never made a tensor of a sample's features
    assert torch.allclose(fast.weights, slow.weights, rtol=0, atol=1e-12)
    assert torch.allclose(fast.weights, RFRLSC(lam=0.1, gamma=0.5, n_features=48, seed=2).fit(x, y).weights, rtol=0, atol=1e-10)


@pytest.mark.filterwarnings("ignore:overflow encountered in reduce:RuntimeWarning")  # the float32 sum of `big`: numpy says so, torch did not
def test_learn_one_checks_every_sample_the_numpy_path_takes():
    from deltacl.learners import RFRLSC

    model = RFRLSC(lam=0.1, gamma=0.5, n_features=16, seed=0).fit(torch.rand(20, 3, dtype=F64), torch.arange(20) % 2)
    for bad in (torch.tensor([0.1, float("inf"), 0.2], dtype=F64), torch.tensor([float("nan"), 0.0, 0.0])):
        with pytest.raises(ValueError, match="x contains NaN or Inf"):
            model.learn_one(bad, 0)
    big = torch.tensor([3e38, 3e38, 1.0], dtype=torch.float32)  # finite, but its float32 sum overflows
    model.learn_one(big, 1)
    negative = torch._neg_view(torch.rand(3, dtype=F64))  # numpy cannot view a tensor with the negative bit
    model.learn_one(negative, 0)
    assert model.n_seen == 22 and bool(torch.isfinite(model.weights).all())


def test_lazily_negated_or_traced_tensors_take_torchs_ops_with_the_same_values():
    """numpy() refuses a tensor with the negative bit: every numpy / SciPy path checks one
    predicate (numpy_views.viewable) and gives such a tensor to torch's ops instead."""
    import copy

    from deltacl.learners.numpy_views import viewable

    g = torch.Generator().manual_seed(5)
    x = torch.rand(30, 6, generator=g, dtype=F64)
    neg = torch._neg_view(-x)  # the values of x, lazily negated twice
    assert torch.equal(neg, x) and not viewable(neg, F64) and viewable(x, F64)
    gram = torch.zeros(6, 6, dtype=F64)
    assert torch.allclose(add_gram_upper(gram.clone(), neg).triu(), add_gram_upper(gram.clone(), x).triu(), rtol=0, atol=1e-12)
    model = RLSC(lam=0.1, fit_intercept=False).fit(x, torch.arange(30) % 3)  # its features are x's columns
    a, b = model._deferred, copy.deepcopy(model._deferred)
    assert torch.allclose(a.push(neg[0]), b.push(x[0]), rtol=0, atol=1e-13)
    twin = copy.deepcopy(model)
    model._learn_one(neg[1], 2)
    twin._learn_one(x[1], 2)
    assert torch.allclose(model.weights, twin.weights, rtol=0, atol=1e-13)
