"""RF-SVM against scikit-learn's LinearSVC on the same random features, and its warm start.

Tolerance: liblinear (``dual=False``, trust-region Newton, ``tol=1e-10``) and our Newton
method solve the same strictly convex problem to different stopping rules; the weights
agree to ~1e-6 relative, so predictions agree on >= 99% of windows (in practice all).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.svm import LinearSVC

from baseline_data import day, make_day, one_thread, tensors  # noqa: F401 (fixtures)
from deltacl.baselines.rf_svm import RFSVM, objective
from deltacl.learners import RFRLSC


@pytest.mark.parametrize("C, gamma", [(10.0, 0.5), (1e-2, 0.05), (1e3, 0.02), (1.0, 5.0)])
def test_agrees_with_linearsvc_on_the_same_features(day, C, gamma):
    x, y = day
    xt, _ = make_day(300, seed=1)
    model = RFSVM(C=C, gamma=gamma, n_features=500, seed=0).fit(*tensors(x, y))
    assert model.converged
    phi, phi_t = (model.feature_map(torch.from_numpy(a)).numpy() for a in (x, xt))
    ref = LinearSVC(C=C, loss="squared_hinge", penalty="l2", dual=False, tol=1e-10, max_iter=100_000).fit(phi, y)
    agree = (model.predict(torch.from_numpy(xt)).numpy() == ref.predict(phi_t)).mean()
    assert agree >= 0.99
    scale = np.abs(ref.coef_).max()
    assert np.abs(model.coef.numpy() - ref.coef_).max() < 1e-5 * scale
    assert np.abs(model.intercept.numpy() - ref.intercept_).max() < 1e-5 * scale
    assert ref.classes_.tolist() == model.classes.tolist()


def test_uses_the_random_features_of_rf_rlsc(day):
    x, y = tensors(*day)
    svm = RFSVM(gamma=0.3, n_features=100, seed=7).fit(x, y)
    rls = RFRLSC(gamma=0.3, n_features=100, seed=7).fit(x, y)
    assert torch.equal(svm.feature_map.omega, rls.feature_map.omega) and torch.equal(svm.feature_map.phase, rls.feature_map.phase)


def test_warm_start_starts_from_the_previous_weights(day):
    x, y = tensors(*day)
    x2, y2 = tensors(*make_day(140, seed=2))
    before = RFSVM(C=10.0, n_features=200, seed=0).fit(x, y)
    # no iterations: the update is exactly the starting point
    frozen = RFSVM(C=10.0, n_features=200, seed=0, update_max_iter=0).fit(x, y).update(x2, y2)
    assert torch.equal(frozen.weights, before.weights)
    # one Newton step from the old weights differs from one step from zero
    one = RFSVM(C=10.0, n_features=200, seed=0, update_max_iter=1).fit(x, y).update(x2, y2)
    with pytest.warns(RuntimeWarning, match="did not reach tol"):
        cold = RFSVM(C=10.0, n_features=200, seed=0, max_iter=1).fit(x2, y2)
    assert not torch.allclose(one.weights, cold.weights, atol=1e-6)
    # converged, the objective is the new data's alone: the start point is forgotten (not exact)
    warm = RFSVM(C=10.0, n_features=200, seed=0, anchor="zero").fit(x, y).update(x2, y2)
    alone = RFSVM(C=10.0, n_features=200, seed=0).fit(x2, y2)
    assert torch.allclose(warm.weights, alone.weights, atol=1e-7)
    union = RFSVM(C=10.0, n_features=200, seed=0).fit(torch.cat([x, x2]), torch.cat([y, y2]))
    assert not torch.allclose(warm.weights, union.weights, atol=1e-3)


def test_anchor_previous_regularizes_toward_the_old_weights(day):
    x, y = tensors(*day)
    x2, y2 = tensors(*make_day(140, seed=2))
    model = RFSVM(C=10.0, n_features=200, seed=0, anchor="previous").fit(x, y)
    old = model.weights.clone()
    model.update(x2, y2)
    z = model.transform(x2)
    t = -torch.ones(z.shape[0], old.shape[1], dtype=torch.float64)
    t[torch.arange(z.shape[0]), torch.searchsorted(model.classes, y2)] = 1.0
    grad = objective(z, t, model.weights, old, model.C)[1]
    assert grad.norm() < 1e-8 * objective(z, t, old * 0, old, model.C)[1].norm()  # stationary for the anchored objective
    alone = RFSVM(C=10.0, n_features=200, seed=0).fit(x2, y2)
    assert not torch.allclose(model.weights, alone.weights, atol=1e-3)


def test_unseen_class_starts_from_a_zero_column_and_is_predicted(day):
    x, y = tensors(*day)
    old = y != 3
    model = RFSVM(n_features=200, seed=0, update_max_iter=0).fit(x[old], y[old])
    weights = model.weights.clone()
    model.update(x[~old], y[~old])
    assert model.classes.tolist() == [0, 2, 3, 5, 8, 9, 11]
    assert torch.equal(model.weights[:, 2], torch.zeros(201, dtype=torch.float64))
    assert torch.equal(model.weights[:, [0, 1, 3, 4, 5, 6]], weights)
    trained = RFSVM(n_features=200, seed=0).fit(x[old], y[old]).update(x[~old], y[~old])
    assert (trained.predict(x[~old]) == 3).double().mean() > 0.9


def test_non_convergence_warns_and_bad_arguments(day):
    x, y = tensors(*day)
    with pytest.warns(RuntimeWarning, match="did not reach tol"):
        RFSVM(C=1e3, n_features=100, max_iter=1).fit(x, y)
    with pytest.raises(ValueError, match="anchor"):
        RFSVM(anchor="old")
    with pytest.raises(ValueError, match="learner.C: expected a finite number > 0"):
        RFSVM(C=0.0)


def test_grid_is_50_by_50_log():
    grid = RFSVM.hyperparameter_grid()
    assert len(grid["C"]) == 50 and len(grid["gamma"]) == 50
    assert np.isclose(grid["C"][0], 1e-3) and np.isclose(grid["C"][-1], 1e4)
    assert np.isclose(grid["gamma"][0], 5e-4) and np.isclose(grid["gamma"][-1], 50)
    assert RFSVM.update_rule == "warm_start"
