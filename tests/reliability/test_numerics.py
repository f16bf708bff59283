"""Numerical robustness of the exact incremental RLSC, through the public API only.

(a) **Streaming equals batch.** ``RFRLSC.learn_one`` on every sample of a stream must give the
    weights of ``RFRLSC.fit`` on the whole stream: ``max |W_inc - W_batch| / max |W_batch|``
    below 1e-6. Measured (2-core machine, one torch thread): 1e4 updates at M = 100 give
    ~4e-15 in ~1 s; 1e5 updates at M = 500 (64-d inputs in [0, 1], 7 classes) give ~1e-14 in
    ~30 s (~0.3 ms per update; the slow test prints its figures). With two intra-op threads on a
    loaded machine the same stream took ~50x longer: the timed runs use one thread.
(b) **Tiny lambda, collinear features.** ``RLSC(lam=1e-12)`` on ``[x, x]`` (every column
    duplicated) solves stably while ``lambda`` exceeds the rounding of the Gram matrix
    (``~ eps * ||X^T X||``; inputs in [0, 1] here): weights finite and the predictions those of
    the well-posed equivalent, ``RLSC(lam=5e-13)`` on ``x`` (scores equal to ~1e-15 for
    ``fit`` / ``update``, to ~1e-3 for ``learn_one``, whose Sherman-Morrison gains carry the
    1e14 condition number). When ``lambda`` is below that rounding (inputs x 100) the Cholesky
    factorization fails and ``fit``, ``update`` and ``learn_one`` raise ``FloatingPointError``
    telling to increase lambda: a clear error, never NaN weights.
(c) **Forgetting keeps the factor conditioned.** With ``beta = 0.999`` and bounded, exciting
    inputs (uniform in [0, 1]^64), ``cond_2(R)`` over 2e4 updates stays below 10 at M = 100
    (observed max ~2.1, steady ~1.75) and below 20 at M = 500 (observed max ~7.8 early, steady
    ~3.9), although ``lambda I`` itself is forgotten (``lambda beta^t`` ~ 1e-11 at the end).
    Limitation, documented by a test: with *non-exciting* inputs (the same sample again and
    again) nothing replaces the forgotten ``lambda I``; ``cond(R)`` grows like
    ``beta^(-t/2)`` (~5e4 after 1e4 updates, ~7e6 after 2e4) until the factorization fails
    (~2.5e4 updates at M = 100), which ``learn_one`` reports as ``FloatingPointError``.
(d) **float32 inputs.** The learner keeps float64 state whatever the input dtype (factor,
    targets, weights, feature map); float32 inputs are widened, so the only difference is the
    inputs' own rounding: scores differ from float64 inputs by ~1e-7 relative (max abs ~1e-7
    on scores of size ~1), and the predictions agree.
"""

from __future__ import annotations

import math
import time

import pytest
import torch

from deltacl.learners import RFRLSC, RLSC
from deltacl.testing.numerics import forgetting_condition, one_thread, stream_data, stream_vs_batch


# --------------------------------------------------------------------------- (a) streaming equals batch


def test_learn_one_stream_equals_batch_fast():
    result = stream_vs_batch(10**4, 100)
    assert result["rel_error"] < 1e-6, result


@pytest.mark.slow
def test_learn_one_stream_of_1e5_at_m500_equals_batch(capsys):
    result = stream_vs_batch(10**5, 500)
    with capsys.disabled():
        print(f"\n1e5 learn_one updates at M=500: relative error {result['rel_error']:.2e}, {result['seconds']:.1f} s ({result['us_per_update']:.0f} us/update)")
    assert result["rel_error"] < 1e-6, result


def test_learn_one_then_update_then_fit_agree():
    """Mixed use of the public API (learn_one, update blocks, fit) stays on the batch solution."""
    x, y = stream_data(3000, seed=3)
    with one_thread():
        model = RFRLSC(n_features=200, seed=1).fit(x[:500], y[:500])
        for i in range(500, 1500):
            model.learn_one(x[i], int(y[i]))
        model.update(x[1500:1503], y[1500:1503]).update(x[1503:], y[1503:])
        batch = RFRLSC(n_features=200, seed=1).fit(x, y)
    assert float((model.weights - batch.weights).abs().max() / batch.weights.abs().max()) < 1e-9


# --------------------------------------------------------------------------- (b) tiny lambda, collinear features


def collinear(scale: float, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(300, 10, generator=g, dtype=torch.float64) * scale
    y = (x[:, 0] > x[:, 1]).long() + (x[:, 2] > 0.5 * scale).long()
    test = torch.rand(100, 10, generator=g, dtype=torch.float64) * scale
    return x, y, test, torch.cat([x, x], 1), torch.cat([test, test], 1)


@pytest.mark.parametrize("how", ["fit", "update", "learn_one"])
def test_tiny_lambda_with_duplicated_columns_solves_stably(how):
    x, y, test, xd, testd = collinear(1.0)
    reference = RLSC(lam=5e-13).fit(x, y)  # [x, x] with lambda = x with lambda / 2
    with one_thread():
        if how == "fit":
            model = RLSC(lam=1e-12).fit(xd, y)
        elif how == "update":
            model = RLSC(lam=1e-12).fit(xd[:100], y[:100]).update(xd[100:], y[100:])
        else:
            model = RLSC(lam=1e-12)
            for i in range(len(y)):
                model.learn_one(xd[i], int(y[i]))
    assert bool(torch.isfinite(model.weights).all())
    assert torch.equal(model.predict(testd), reference.predict(test))
    scale = float(reference.scores(test).abs().max())
    tolerance = 1e-9 if how != "learn_one" else 1e-2  # learn_one's gains carry cond ~ 1e14
    assert float((model.scores(testd) - reference.scores(test)).abs().max()) < tolerance * scale


@pytest.mark.parametrize("how", ["fit", "update", "learn_one"])
def test_tiny_lambda_below_the_rounding_fails_clearly(how):
    _, y, _, xd, _ = collinear(100.0)
    with one_thread(), pytest.raises(FloatingPointError, match="increase lambda"):
        if how == "fit":
            RLSC(lam=1e-12).fit(xd, y)
        elif how == "update":
            RLSC(lam=1e-12).fit(xd[:100], y[:100]).update(xd[100:], y[100:])
        else:
            model = RLSC(lam=1e-12)
            for i in range(len(y)):
                model.learn_one(xd[i], int(y[i]))
            model.factor  # reading the factor folds the deferred samples


# --------------------------------------------------------------------------- (c) forgetting and conditioning


def test_forgetting_keeps_the_factor_conditioned_fast():
    trace = forgetting_condition(20000, 100, beta=0.999, every=2000)
    assert len(trace) == 10 and all(math.isfinite(c) for _, c, _ in trace)
    assert max(c for _, c, _ in trace) < 10.0, trace
    assert max(d for _, _, d in trace) < 10.0, trace


@pytest.mark.slow
def test_forgetting_keeps_the_factor_conditioned_at_m500(capsys):
    trace = forgetting_condition(20000, 500, beta=0.999, every=1000)
    with capsys.disabled():
        print(f"\ncond(R) with forgetting 0.999, M=500, 2e4 updates: max {max(c for _, c, _ in trace):.2f}, last {trace[-1][1]:.2f}")
    assert max(c for _, c, _ in trace) < 20.0, trace


def test_forgetting_without_excitation_fails_clearly_not_silently():
    """The same sample forever: lambda I is forgotten and nothing replaces it (documented limit)."""
    x = torch.rand(64, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    model = RFRLSC(lam=0.01, n_features=50, forgetting=0.99)  # 0.99: the windup shows within 3000 updates
    conds = []
    with one_thread(), pytest.raises(FloatingPointError, match="increase lambda"):
        for i in range(20000):
            model.learn_one(x, i % 2)
            if (i + 1) % 500 == 0:
                conds.append(float(torch.linalg.cond(model.factor)))
                assert bool(torch.isfinite(model.weights).all())
    assert len(conds) >= 2 and conds[-1] > 1e3 * conds[0]  # it grew before it failed


# --------------------------------------------------------------------------- (d) float32 inputs


def test_float32_inputs_keep_float64_state():
    x, y = stream_data(2000, seed=5)
    x32 = x.float()
    with one_thread():
        m64 = RFRLSC(n_features=200).fit(x[:1000], y[:1000])
        m32 = RFRLSC(n_features=200).fit(x32[:1000], y[:1000])
        for i in range(1000, 1300):
            m64.learn_one(x[i], int(y[i]))
            m32.learn_one(x32[i], int(y[i]))
        m64.update(x[1300:], y[1300:])
        m32.update(x32[1300:], y[1300:])
    for name in ("factor", "targets", "weights"):
        assert getattr(m32, name).dtype == torch.float64
    assert m32.feature_map.omega.dtype == torch.float64
    state = m32.state_dict()
    assert all(v.dtype in (torch.float64, torch.int64) for v in state.values())
    s64, s32 = m64.scores(x), m32.scores(x32)
    assert s32.dtype == torch.float64
    rel = float((s64 - s32).abs().max() / s64.abs().max())
    assert rel < 1e-5, rel  # only the inputs' own float32 rounding (~6e-8) propagates
    assert float((m64.predict(x) != m32.predict(x32)).float().mean()) < 1e-3


def test_timing_of_a_fast_stream_is_reported():
    start = time.perf_counter()
    result = stream_vs_batch(2000, 100, seed=9)
    assert result["seconds"] <= time.perf_counter() - start and result["us_per_update"] > 0
