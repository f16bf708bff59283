"""Cholesky updates against the factor of the explicit matrix (float64, small m)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.learners.cholesky import (
    DeferredFactor,
    add_gram_upper,
    cholesky_upper,
    gram_upper,
    rank_k_update,
    refactor,
    script_deferred_factor,
    solve,
    update_targets,
    woodbury_solve,
)

F64 = torch.float64
TOL = 1e-9
FAST = settings(max_examples=40, deadline=None)


def spd_factor(m: int, seed: int, lam: float = 0.1) -> tuple[torch.Tensor, torch.Tensor]:
    """A well-conditioned ``A = X^T X + lam I (m, m)`` and its upper factor."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(2 * m + 3, m, generator=g, dtype=F64)
    a = x.T @ x + lam * torch.eye(m, dtype=F64)
    return a, torch.linalg.cholesky(a, upper=True)


def samples(k: int, m: int, seed: int) -> torch.Tensor:
    """``(k, m)`` features in [0, 1]."""
    return torch.rand(k, m, generator=torch.Generator().manual_seed(seed + 1), dtype=F64)


def lower_is_zero(r: torch.Tensor) -> bool:
    return bool(torch.equal(torch.tril(r, -1), torch.zeros_like(r)))


@FAST
@given(m=st.integers(1, 30), k=st.integers(1, 12), seed=st.integers(0, 10_000), beta=st.floats(0.3, 1.0))
def test_refactor_is_the_factor_of_the_forgotten_gram_plus_the_block(m: int, k: int, seed: int, beta: float) -> None:
    a, _ = spd_factor(m, seed)
    x = samples(k, m, seed)
    gram, r1, ok = refactor(a.clone(), x, beta)
    a1 = beta * a + x.T @ x
    assert bool(ok)
    assert (torch.triu(gram) - torch.triu(a1)).abs().max() <= TOL
    assert (r1 - torch.linalg.cholesky(a1, upper=True)).abs().max() <= TOL
    assert lower_is_zero(r1)
    targets = samples(m, 3, seed + 1)
    onehot = torch.nn.functional.one_hot(torch.arange(k) % 3, 3).to(F64)
    assert (update_targets(targets, x, onehot, beta) - (beta * targets + x.T @ onehot)).abs().max() <= TOL


def test_refactor_flags_what_it_cannot_factor_instead_of_raising() -> None:
    a, _ = spd_factor(4, 1)
    x = samples(2, 4, 1)
    assert not bool(refactor(-a, x, 1.0)[2])
    assert not bool(refactor(a.clone(), x * float("inf"), 1.0)[2])


@FAST
@given(m=st.integers(1, 40), k=st.integers(1, 50), seed=st.integers(0, 10_000), beta=st.floats(0.3, 1.0), with_gram=st.booleans())
def test_rank_k_update_matches_explicit_factor(m: int, k: int, seed: int, beta: float, with_gram: bool) -> None:
    a, r = spd_factor(m, seed)
    x = samples(k, m, seed)
    r1 = rank_k_update(r, x, beta, gram=a.clone() if with_gram else None)
    assert (r1 - torch.linalg.cholesky(beta * a + x.T @ x, upper=True)).abs().max() <= TOL
    assert lower_is_zero(r1)


def test_rank_k_update_over_several_block_columns() -> None:
    m = 300  # > the 128-column block of gram_upper
    a, r = spd_factor(m, 0, lam=1.0)
    x = samples(40, m, 0)
    r1 = rank_k_update(r, x, 0.9)
    ref = torch.linalg.cholesky(0.9 * a + x.T @ x, upper=True)
    assert (r1 - ref).abs().max() <= 1e-8 * float(ref.abs().max())
    assert lower_is_zero(r1)


@FAST
@given(m=st.integers(1, 30), k=st.integers(0, 20), block=st.integers(1, 12), seed=st.integers(0, 10_000), beta=st.floats(0.3, 1.0))
def test_gram_upper_is_the_upper_triangle_of_the_gram(m: int, k: int, block: int, seed: int, beta: float) -> None:
    a, r = spd_factor(m, seed)
    x = samples(k, m, seed) if k else None
    full = beta * a + (x.T @ x if x is not None else 0.0)
    got = gram_upper(r, x, beta, block=block)
    assert (torch.triu(got) - torch.triu(full)).abs().max() <= TOL * float(full.abs().max())


@FAST
@given(m=st.integers(1, 30), k=st.integers(1, 20), block=st.integers(1, 12), seed=st.integers(0, 10_000), beta=st.floats(0.3, 1.0))
def test_add_gram_upper_updates_the_upper_triangle_in_place(m: int, k: int, block: int, seed: int, beta: float) -> None:
    a, _ = spd_factor(m, seed)
    x = samples(k, m, seed)
    out = a.clone()
    assert add_gram_upper(out, x, beta, block=block) is out
    full = beta * a + x.T @ x
    assert (torch.triu(out) - torch.triu(full)).abs().max() <= TOL * float(full.abs().max())


@FAST
@given(
    m=st.integers(1, 25),
    capacity=st.integers(1, 6),
    steps=st.lists(st.floats(0.5, 1.0), min_size=1, max_size=20),
    seed=st.integers(0, 10_000),
    with_gram=st.booleans(),
)
def test_deferred_factor_gains_and_factor_are_exact(m: int, capacity: int, steps: list[float], seed: int, with_gram: bool) -> None:
    a, r = spd_factor(m, seed)
    lazy = DeferredFactor(r, capacity=capacity, gram=a.clone() if with_gram else None)
    x = samples(len(steps), m, seed)
    for xi, beta in zip(x, steps):
        a = beta * a + torch.outer(xi, xi)
        gain = lazy.push(xi, beta)
        assert (gain - torch.linalg.solve(a, xi)).abs().max() <= TOL
        assert lazy.count <= capacity
    factor = lazy.factor()
    assert lazy.count == 0 and lazy.scale == 1.0
    assert (factor - torch.linalg.cholesky(a, upper=True)).abs().max() <= TOL
    assert lower_is_zero(factor)


@FAST
@given(
    m=st.integers(1, 20),
    pending=st.lists(st.floats(0.5, 1.0), max_size=5),
    k=st.integers(1, 30),
    beta=st.floats(0.5, 1.0),
    seed=st.integers(0, 10_000),
    with_gram=st.booleans(),
)
def test_deferred_factor_add_block_matches_explicit_factor(m: int, pending: list[float], k: int, beta: float, seed: int, with_gram: bool) -> None:
    a, r = spd_factor(m, seed)
    lazy = DeferredFactor(r, capacity=8, gram=a.clone() if with_gram else None)
    for xi, b in zip(samples(len(pending), m, seed + 7), pending):
        a = b * a + torch.outer(xi, xi)
        lazy.push(xi, b)
    x = samples(k, m, seed)
    a = beta * a + x.T @ x
    got = lazy.add_block(x, beta)
    assert (got - torch.linalg.cholesky(a, upper=True)).abs().max() <= TOL
    assert lazy.count == 0 and lazy.gram is not None
    assert (torch.triu(lazy.gram) - torch.triu(a)).abs().max() <= TOL * float(a.abs().max())
    x2 = samples(3, m, seed + 1)  # the kept Gram serves the next block
    assert (lazy.add_block(x2) - torch.linalg.cholesky(a + x2.T @ x2, upper=True)).abs().max() <= TOL


def test_deferred_factor_forget_only_scales_the_factor() -> None:
    a, r = spd_factor(6, 3)
    lazy = DeferredFactor(r, capacity=4)
    lazy.forget(0.5)
    lazy.forget(0.5)
    assert (lazy.factor() - torch.linalg.cholesky(0.25 * a, upper=True)).abs().max() <= TOL


def test_deferred_factor_survives_tiny_forgetting_scales() -> None:
    a, r = spd_factor(5, 1)
    lazy = DeferredFactor(r, capacity=1000)
    x = samples(60, 5, 1)
    for xi in x:  # 0.2^60 ~ 1e-42: the scale must be folded away before it underflows
        a = 0.2 * a + torch.outer(xi, xi)
        lazy.push(xi, 0.2)
    ref = torch.linalg.cholesky(a, upper=True)
    assert (lazy.factor() - ref).abs().max() <= 1e-8 * float(ref.abs().max())


def test_deferred_factor_rejects_non_finite_without_changing_state() -> None:
    a, r = spd_factor(4, 2)
    lazy = DeferredFactor(r, capacity=3)
    lazy.push(samples(1, 4, 2)[0], 0.9)
    bad = torch.tensor([1.0, float("nan"), 0.0, 0.0], dtype=F64)
    with pytest.raises(ValueError, match="non-finite"):
        lazy.push(bad, 0.5)
    assert lazy.count == 1 and lazy.scale == pytest.approx(0.9)
    with pytest.raises(ValueError, match="capacity"):
        DeferredFactor(r, capacity=0)


def test_solves() -> None:
    a, r = spd_factor(7, 4)
    b = samples(3, 7, 4).T
    assert (solve(r, b) - torch.linalg.solve(a, b)).abs().max() <= TOL
    u = samples(2, 7, 5)
    lazy = DeferredFactor(r, capacity=4)  # builds the Sherman-Morrison row K of u[0]
    lazy.push(u[0])
    got, h = woodbury_solve(torch.cholesky_inverse(r, upper=True), lazy.correction[:1], u[1])
    assert (h - torch.linalg.solve(a, u[1])).abs().max() <= TOL
    assert (got - torch.linalg.solve(a + torch.outer(u[0], u[0]), u[1])).abs().max() <= TOL


def test_cholesky_upper_reports_non_positive_definite() -> None:
    with pytest.raises(FloatingPointError, match="not positive definite"):
        cholesky_upper(torch.tensor([[1.0, 2.0], [2.0, 1.0]], dtype=F64))


def test_kernels_are_torchscript_compatible() -> None:
    # scripted, the kernels run torch's own ops; eagerly, float64 goes through SciPy's BLAS /
    # LAPACK (dsyrk, dpotrf): the same values up to rounding, on the triangle that is read
    a, r = spd_factor(5, 6)
    x = samples(3, 5, 6)
    for fn, args in (
        (update_targets, (r, x, x @ r, 0.9)),
        (rank_k_update, (r, x, 0.9)),
        (gram_upper, (r, x, 0.9, 2)),
        (add_gram_upper, (r.T @ r, x, 0.9, 2)),  # in place: each call gets its own copy below
    ):
        scripted = torch.jit.script(fn)
        got = scripted(*(t.clone() if isinstance(t, torch.Tensor) else t for t in args))
        want = fn(*(t.clone() if isinstance(t, torch.Tensor) else t for t in args))
        assert torch.allclose(torch.triu(got), torch.triu(want), atol=1e-12, rtol=0), fn.__name__
    p = torch.linalg.inv(a)
    q1, h1 = torch.jit.script(woodbury_solve)(p, x[:2], x[2])
    q2, h2 = woodbury_solve(p, x[:2], x[2])
    assert torch.allclose(q1, q2, atol=1e-12, rtol=0) and torch.allclose(h1, h2, atol=1e-12, rtol=0)
    (g1, r1, ok1), (g2, r2, ok2) = torch.jit.script(refactor)(r.T @ r, x, 0.8), refactor(r.T @ r, x, 0.8)
    assert bool(ok1) and bool(ok2) and lower_is_zero(r1) and lower_is_zero(r2)
    assert torch.allclose(torch.triu(g1), torch.triu(g2), atol=1e-12, rtol=0) and torch.allclose(r1, r2, atol=1e-12, rtol=0)


def test_deferred_factor_is_torchscript_compatible() -> None:
    script_deferred_factor()

    @torch.jit.script
    def stream(r0: torch.Tensor, xs: torch.Tensor, beta: float) -> tuple[torch.Tensor, torch.Tensor]:
        lazy = DeferredFactor(r0, 3, None)
        gain = torch.empty(0, dtype=r0.dtype)
        for i in range(xs.shape[0]):
            gain = lazy.push(xs[i], beta)
        return lazy.factor(), gain

    a, r = spd_factor(6, 7)
    x = samples(8, 6, 7)
    factor, gain = stream(r, x, 0.9)
    for xi in x:
        a = 0.9 * a + torch.outer(xi, xi)
    assert (factor - torch.linalg.cholesky(a, upper=True)).abs().max() <= TOL
    assert (gain - torch.linalg.solve(a, x[-1])).abs().max() <= TOL


@given(st.integers(1, 40), st.integers(0, 2**31 - 1))
@settings(max_examples=25, deadline=None)
def test_symmetric_mv_equals_a_numpy_product_and_leaves_its_inputs(m: int, seed: int) -> None:
    """``symmetric_mv`` (BLAS dsymv on one triangle) == numpy's full product, for any size."""
    import numpy as np

    from deltacl.learners.cholesky import symmetric_mv

    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, m))
    p = a @ a.T  # symmetric, both triangles
    u = rng.normal(size=m)
    pt, ut = torch.from_numpy(p.copy()), torch.from_numpy(u.copy())
    got = symmetric_mv(pt, ut).numpy()
    assert np.abs(got - p @ u).max() <= 1e-12 * max(1.0, np.abs(p).sum(1).max() * np.abs(u).max())
    assert np.array_equal(pt.numpy(), p) and np.array_equal(ut.numpy(), u)
    # float32 and non-contiguous inputs take torch.mv, with the same result
    assert torch.allclose(symmetric_mv(pt.T.contiguous().T, ut), pt @ ut, atol=1e-12, rtol=0)
    assert torch.allclose(symmetric_mv(pt.float(), ut.float()), (pt @ ut).float(), atol=1e-3, rtol=1e-4)
