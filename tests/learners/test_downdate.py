"""The exact rank-k downdate (``cholesky.downdate``) against numpy, and ``RLSC.forget`` against batch RLSC."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.learners import RFRLSC, RLSC
from deltacl.learners.base import one_hot
from deltacl.learners.checks import check_forget_undoes_update, checks_for
from deltacl.learners.cholesky import DeferredFactor, cholesky_upper, downdate, downdate_targets, refactor

F64 = torch.float64


def case(seed: int, m: int, k: int, n_keep: int, condition: float) -> tuple[np.ndarray, np.ndarray]:
    """``A = K^T K + diag`` (kept information, eigenvalues spread over ``condition``) and ``X (k, m)`` to remove:
    the Gram handed to ``downdate`` is ``A + X^T X``, summed as a learner sums it."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((m, m)))
    kept = q @ np.diag(np.logspace(0, -np.log10(condition), m)) @ q.T
    keep = rng.standard_normal((n_keep, m))
    return kept + keep.T @ keep, rng.standard_normal((k, m))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), m=st.integers(1, 24), k=st.integers(1, 12), n_keep=st.integers(0, 30),
       condition=st.sampled_from([1.0, 1e3, 1e6, 1e9]))
def test_downdate_equals_numpy_cholesky_of_the_difference(seed, m, k, n_keep, condition):
    kept, x = case(seed, m, k, n_keep, condition)
    total = kept + x.T @ x  # what the model holds before the removal
    gram, factor, ok = downdate(torch.from_numpy(total.copy()), torch.from_numpy(x))
    assert bool(ok)
    reference = np.linalg.cholesky(total - x.T @ x).T  # upper
    scale = np.abs(reference).max()
    # the factor of a matrix with condition c is determined to ~ c * eps (it is, for both computations)
    assert np.abs(np.triu(factor.numpy()) - reference).max() <= 1e-8 * scale * max(1.0, condition * 1e-6)
    assert np.abs(np.triu(gram.numpy()) - np.triu(total - x.T @ x)).max() <= 1e-12 * np.abs(total).max()
    assert torch.equal(factor, torch.triu(factor))


@pytest.mark.parametrize("condition", [1.0, 1e4, 1e8])
def test_weighted_downdate_undoes_the_forgetting_update(condition):
    kept, x = case(3, 16, 5, 10, condition)
    beta = 0.7
    gram, _, ok = refactor(torch.from_numpy(kept.copy()), torch.from_numpy(x), beta)  # beta A + X^T X
    assert bool(ok)
    # a second update: the block X is now 1 forgetting step old, weight beta
    gram, _, ok = refactor(gram, torch.zeros(1, 16, dtype=F64), beta)
    gram, factor, ok = downdate(gram, torch.from_numpy(x), beta)
    assert bool(ok)
    reference = np.linalg.cholesky(beta * beta * kept).T
    assert np.abs(np.triu(factor.numpy()) - reference).max() <= 1e-8 * np.abs(reference).max() * max(1.0, condition * 1e-6)


def test_downdate_refuses_what_was_never_added():
    a = torch.eye(4, dtype=F64)
    x = torch.full((1, 4), 0.6, dtype=F64)  # I - x x^T has eigenvalue 1 - 4 * 0.36 < 0
    _, _, ok = downdate(a.clone(), x)
    assert not bool(ok)
    # exactly singular after the subtraction (within rounding): refused too
    e = torch.zeros(1, 4, dtype=F64)
    e[0, 0] = 1.0
    assert not bool(downdate(a.clone(), e)[2])
    deferred = DeferredFactor(cholesky_upper(a), gram=a.clone())
    before = deferred.r0.clone()
    with pytest.raises(FloatingPointError, match="not positive definite"):
        deferred.remove_block(x)
    assert torch.equal(deferred.r0, before)


def test_downdate_targets_undoes_update_targets():
    b = torch.randn(5, 3, dtype=F64)
    x, y = torch.randn(4, 5, dtype=F64), one_hot(torch.tensor([0, 2, 1, 2]), torch.arange(3))
    assert torch.allclose(downdate_targets(b + x.T @ y, x, y), b, atol=1e-14)


LEARNERS = [(RLSC, {"lam": 0.1}), (RFRLSC, {"lam": 0.01, "gamma": 1.0, "n_features": 48, "seed": 2})]


@pytest.mark.parametrize(("cls", "params"), LEARNERS)
@pytest.mark.parametrize("block", [3, 40])  # rank-one path (block < rank_one_below) and the re-factor path
def test_forget_equals_batch_rlsc_on_what_is_left(cls, params, block):
    g = torch.Generator().manual_seed(0)
    x = torch.rand(120, 5, generator=g, dtype=F64)
    y = torch.arange(120) % 3
    model = cls(**params).fit(x[:40], y[:40]).update(x[40 : 40 + block], y[40 : 40 + block]).update(x[80:], y[80:])
    model.forget(x[:40], y[:40], age=2)
    keep = torch.cat([torch.arange(40, 40 + block), torch.arange(80, 120)])
    reference = cls(**params).fit(x[keep], y[keep])
    assert float((model.weights - reference.weights).abs().max()) <= 1e-8
    assert float((model.scores(x) - reference.scores(x)).abs().max()) <= 1e-8
    assert model.n_seen == reference.n_seen


def test_forget_with_forgetting_removes_the_weighted_contribution():
    x = torch.rand(90, 4, dtype=F64)
    y = torch.arange(90) % 3
    beta, lam = 0.6, 0.1
    model = RLSC(lam=lam, forgetting=beta).fit(x[:30], y[:30]).update(x[30:60], y[30:60]).update(x[60:], y[60:])
    model.forget(x[:30], y[:30], age=2)
    phi = model.transform(x)
    a = beta**2 * lam * torch.eye(5, dtype=F64) + beta * phi[30:60].T @ phi[30:60] + phi[60:].T @ phi[60:]
    b = beta * phi[30:60].T @ one_hot(y[30:60], model.classes) + phi[60:].T @ one_hot(y[60:], model.classes)
    assert float((model.weights - torch.linalg.solve(a, b)).abs().max()) <= 1e-8


def test_forget_refuses_and_keeps_the_model():
    x = torch.rand(60, 4, dtype=F64)
    y = torch.arange(60) % 3
    model = RLSC(lam=0.1).fit(x[:30], y[:30])
    before = model.weights.clone()
    with pytest.raises(FloatingPointError):
        model.forget(x[30:], y[30:])  # never added: the downdate is refused
    assert torch.equal(model.weights, before)
    with pytest.raises(ValueError, match="never learned"):
        model.forget(x[:3], torch.tensor([0, 1, 7]))
    with pytest.raises(ValueError, match="age"):
        model.forget(x[:3], y[:3], age=-1)
    with pytest.raises(RuntimeError):
        RLSC().forget(x, y)


def test_check_learner_runs_the_forget_check_where_it_applies():
    from deltacl.learners import registry

    KNN = registry()["knn"]
    assert check_forget_undoes_update in checks_for(RLSC) and check_forget_undoes_update in checks_for(RFRLSC)
    assert check_forget_undoes_update not in checks_for(KNN) and not KNN.can_forget()
    check_forget_undoes_update(RLSC)
    with pytest.raises(NotImplementedError):
        KNN(**KNN.test_params).forget(torch.zeros(1, 2), torch.zeros(1, dtype=torch.int64))


def test_forget_after_learn_one_equals_batch_and_a_refusal_leaves_the_pending_samples():
    """Samples ``learn_one`` deferred (not yet folded) are part of what ``forget`` downdates; a
    refused ``forget`` leaves the model with them still pending, bit for bit."""
    g = torch.Generator().manual_seed(1)
    x = torch.rand(80, 5, generator=g, dtype=F64)
    y = torch.arange(80) % 3
    model = RLSC(lam=0.1).fit(x[:40], y[:40])
    for i in range(40, 50):
        model.learn_one(x[i], int(y[i]))
    assert model._deferred.count == 10  # pending, not folded
    with pytest.raises(FloatingPointError):
        model.forget(x[50:], y[50:])  # never added
    assert model._deferred.count == 10
    model.forget(x[:40], y[:40])
    reference = RLSC(lam=0.1).fit(x[40:50], y[40:50])
    assert float((model.weights - reference.weights).abs().max()) <= 1e-8
