"""The RLSC-family fast path equals the refit-per-setting loop; the kernel bound of the M study."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deltacl.baselines.knn import KNN
from deltacl.baselines.rf_svm import RFSVM
from deltacl.learners import RFRLSC, RLSC
from deltacl.selection import feature_count_study, grid_search, kernel_rlsc_cv, rlsc_grid_search, segment_block_folds
from deltacl.selection.rlsc_fast import supports_fast_path


def toy(n_classes: int = 7, n_reps: int = 2, windows: int = 20, d: int = 8, noise: float = 0.25, seed: int = 0):
    """Class-structured windows in [0, 1]: ``x (n, d)``, ``y (n,)``, ``reps (n,)`` in DELTA order."""
    g = torch.Generator().manual_seed(seed)
    y = torch.arange(n_classes).repeat_interleave(n_reps * windows)
    reps = torch.arange(n_reps).repeat_interleave(windows).repeat(n_classes)
    centers = torch.rand(n_classes, d, generator=g, dtype=torch.float64)
    x = (centers[y] + noise * torch.randn(y.numel(), d, generator=g, dtype=torch.float64)).clamp(0, 1)
    return x, y, reps


@pytest.fixture(scope="module")
def data():
    x, y, reps = toy()
    return x, y, segment_block_folds(y, reps, 5, 3)


def assert_same(fast, naive):
    assert fast.method == "fast" and naive.method == "generic"
    assert [r.params for r in fast.rows] == [r.params for r in naive.rows]
    diff = max(float(np.abs(np.subtract(a.fold_scores, b.fold_scores)).max()) for a, b in zip(fast.rows, naive.rows))
    assert diff <= 1e-8
    assert max(abs(a.score - b.score) for a, b in zip(fast.rows, naive.rows)) <= 1e-8
    assert fast.chosen == naive.chosen and fast.chosen_index == naive.chosen_index


@pytest.mark.parametrize(("n_features", "side"), [(32, "auto"), (32, "dual"), (200, "auto"), (200, "primal")])
def test_rf_rlsc_fast_path_equals_the_naive_loop(data, n_features, side):
    x, y, folds = data
    grid = {"lam": np.logspace(-4, 3, 5).tolist(), "gamma": np.logspace(-1.5, 1.0, 4).tolist()}
    base = {"n_features": n_features, "seed": 3, "forgetting": 1.0}
    fast = rlsc_grid_search(RFRLSC, base, grid, x, y, folds, side=side)
    naive = grid_search(RFRLSC, base, grid, x, y, folds)
    assert_same(fast, naive)
    # the chosen setting is the learner the config would build
    model = RFRLSC(**fast.params).fit(x, y)
    phi = RFRLSC.fast_cv_features(fast.params, x)
    assert torch.equal(model.transform(x), phi)


def test_rlsc_fast_path_equals_the_naive_loop(data):
    x, y, folds = data
    grid = {"lam": np.logspace(-4, 3, 50).tolist()}
    assert_same(rlsc_grid_search(RLSC, {}, grid, x, y, folds), grid_search(RLSC, {}, grid, x, y, folds))


def test_grid_over_m_and_seed_uses_the_fast_path(data):
    x, y, folds = data
    grid = {"n_features": [16, 48], "seed": [0, 1], "lam": [0.01, 1.0]}
    base = {"gamma": 0.5}
    assert_same(rlsc_grid_search(RFRLSC, base, grid, x, y, folds), grid_search(RFRLSC, base, grid, x, y, folds))
    assert supports_fast_path(RFRLSC, grid) and not supports_fast_path(RFRLSC, {"forgetting": [1.0]}) and not supports_fast_path(RLSC, {"gamma": [1.0]})
    assert not supports_fast_path(KNN, {"k": [1]}) and not supports_fast_path(RFSVM, {"C": [1.0]})  # no ridge: no fast path
    with pytest.raises(ValueError, match="no fast path for KNN"):
        rlsc_grid_search(KNN, {}, {"k": [1]}, x, y, folds)


def test_exact_kernel_bounds_and_large_m_approaches_it():
    x, y, reps = toy(n_classes=4, windows=20, d=4, noise=0.35, seed=2)
    folds = segment_block_folds(y, reps, 5, 3)
    lam, gamma = 0.1, 2.0
    kernel = kernel_rlsc_cv(x, y, folds, lam, gamma)
    study = feature_count_study(RFRLSC, x, y, folds, [4, 8, 6000], lam, gamma, base_params={"seed": 0})
    small, _, large = study.curve.rows
    assert abs(large.mean - kernel.mean) <= 0.02  # RF with many features approaches the kernel
    assert kernel.mean >= large.mean - 0.02  # the kernel bounds RF (approximately)
    assert kernel.mean > small.mean  # and a few features are far from it
    rows = study.to_rows()
    assert [r["model"] for r in rows] == ["rf_rlsc"] * 3 + ["kernel_rlsc"] and rows[-1]["n_features"] is None
    assert study.curve.curve("n_features")[1].shape == (3,)


def test_kernel_rlsc_equals_a_direct_solve():
    x, y, reps = toy(n_classes=3, windows=12, d=3, seed=4)
    folds = segment_block_folds(y, reps, 3, 1)
    lam, gamma = 0.05, 1.5
    row = kernel_rlsc_cv(x, y, folds, lam, gamma)
    for (train, val), got in zip(folds, row.fold_scores):
        k = torch.exp(-gamma * torch.cdist(x, x).square())
        targets = torch.nn.functional.one_hot(y[train], 3).double()
        alpha = torch.linalg.solve(k[train][:, train] + lam * torch.eye(train.numel(), dtype=torch.float64), targets)
        pred = (k[val][:, train] @ alpha).argmax(1)
        recall = [float((pred[y[val] == c] == c).double().mean()) for c in range(3)]
        assert got == pytest.approx(np.mean(recall), abs=1e-12)
