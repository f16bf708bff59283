"""Scoring (mean - 2 std), the tie-break rule, the result table and the grid generators."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deltacl.baselines.knn import KNN
from deltacl.baselines.mlp import MLP
from deltacl.baselines.random_forest import RandomForest
from deltacl.baselines.rf_svm import RFSVM
from deltacl.errors import ConfigError, UnsupportedSetting
from deltacl.learners import RFRLSC, RLSC, Learner
from deltacl.metrics import balanced_accuracy
from deltacl.selection import Row, SearchResult, choose, expand_grid, grid_points, grid_search, segment_block_folds, simplicity_key
from deltacl.selection.rlsc_fast import balanced_accuracies


def table(learner_cls: type[Learner], grid: dict, scores: dict) -> SearchResult:
    rows = [Row(p, scores[tuple(p.values())]) for p in grid_points(grid)]
    return SearchResult(learner_cls.name, {}, grid, rows, choose(learner_cls, rows), 0.0, "generic", 2)


def test_score_is_mean_minus_two_std_and_the_robust_point_wins():
    rows = [Row({"lam": 1.0}, (1.0, 0.6)), Row({"lam": 2.0}, (0.8, 0.8)), Row({"lam": 3.0}, (0.9, 0.7, 0.8))]
    assert rows[0].mean == pytest.approx(0.8) and rows[0].std == pytest.approx(0.2) and rows[0].score == pytest.approx(0.4)
    assert rows[1].score == pytest.approx(0.8)
    assert rows[2].std == pytest.approx(np.std([0.9, 0.7, 0.8]))  # population std (ddof = 0)
    assert Row({}, (0.9, 0.7, 0.8), ddof=1).std == pytest.approx(0.1)
    assert choose(RLSC, rows) == 1  # same mean as row 0, but stable across folds


def test_ties_go_to_the_simplest_model():
    # RLSC: all tie at 1.0 -> the largest lambda; a point 1e-13 below the best still ties
    rows = [Row({"lam": lam}, (1.0, 1.0)) for lam in (0.01, 0.1, 1.0)] + [Row({"lam": 10.0}, (1.0 - 1e-13, 1.0 - 1e-13))]
    assert choose(RLSC, rows) == 3
    rows[3] = Row({"lam": 10.0}, (0.999, 0.999))  # clearly below: not a tie
    assert choose(RLSC, rows) == 2
    # RF-RLSC: largest lambda first, then the smallest gamma
    grid = {"lam": [0.1, 1.0], "gamma": [0.5, 0.05, 5.0]}
    scores = {(lam, g): (1.0, 1.0) for lam in grid["lam"] for g in grid["gamma"]}
    scores[(0.1, 0.05)] = (0.5, 0.5)
    res = table(RFRLSC, grid, scores)
    assert res.chosen == {"lam": 1.0, "gamma": 0.05}
    scores[(1.0, 0.05)] = (0.9, 0.9)
    assert table(RFRLSC, grid, scores).chosen == {"lam": 1.0, "gamma": 0.5}
    # kNN: larger k; RF-SVM: smaller C then smaller gamma; random forest: fewer trees
    assert table(KNN, {"k": [1, 2, 3]}, {(1,): (1.0,), (2,): (1.0,), (3,): (1.0,)}).chosen == {"k": 3}
    assert table(RFSVM, {"C": [10.0, 1.0], "gamma": [1.0, 0.1]}, {(c, g): (1.0,) for c in (10.0, 1.0) for g in (1.0, 0.1)}).chosen == {"C": 1.0, "gamma": 0.1}
    assert table(RandomForest, {"n_trees": [50, 10, 120]}, {(t,): (1.0,) for t in (50, 10, 120)}).chosen == {"n_trees": 10}
    # a class without its own order (the base's ``()``): the grid order
    assert table(Learner, {"a": [3, 1, 2]}, {(a,): (1.0,) for a in (3, 1, 2)}).chosen == {"a": 3}


def test_mlp_rule_prefers_fewer_layers_then_fewer_units():
    combos = [{"hidden_layers": layers, "units": units} for layers in (3, 2, 1) for units in (100, 25, 50)]
    expected = [(1, 25), (1, 50), (1, 100), (2, 25), (2, 50), (2, 100), (3, 25), (3, 50), (3, 100)]
    ordered = sorted(combos, key=lambda p: simplicity_key(MLP, p))
    assert [(p["hidden_layers"], p["units"]) for p in ordered] == expected
    rows = [Row(p, (1.0,)) for p in combos]
    assert rows[choose(MLP, rows)].params == {"hidden_layers": 1, "units": 25}
    # a key the grid does not vary is the constructor's default, shared by every point
    assert simplicity_key(MLP, {"hidden_layers": 2}) == (2, 100)


def test_a_learner_class_defines_its_own_simplicity():
    class Wide(RLSC):
        name = "wide"

        @classmethod
        def simplicity(cls, params):
            return (-params["width"],)

    assert simplicity_key(Wide, {"width": 5}) < simplicity_key(Wide, {"width": 1})
    rows = [Row({"width": w}, (1.0,)) for w in (1, 5, 3)]
    assert choose(Wide, rows) == 1
    unscored = [Row({"width": 1}, (float("nan"),), note="skipped: too wide")]
    with pytest.raises(UnsupportedSetting, match=r"selection\.grids\.wide: .*too wide"):
        choose(Wide, unscored)


def test_result_table_heatmap_and_curve(tmp_path):
    grid = {"n_features": [500], "lam": [0.1, 1.0, 10.0], "gamma": [0.01, 0.1]}
    scores = {(500, lam, g): (lam * g, lam * g) for lam in grid["lam"] for g in grid["gamma"]}
    res = table(RFRLSC, grid, scores)
    lams, gammas, heat = res.heatmap("lam", "gamma")
    assert heat.shape == (3, 2) and list(lams) == grid["lam"] and list(gammas) == grid["gamma"]
    assert heat[2, 1] == pytest.approx(1.0) and heat[0, 0] == pytest.approx(1e-3)
    rows = res.to_rows()
    assert len(rows) == 6 and set(rows[0]) >= {"learner", "lam", "gamma", "n_features", "mean", "std", "score", "chosen", "fold_0", "fold_1"}
    assert sum(r["chosen"] for r in rows) == 1 and res.params == {"n_features": 500, "lam": 10.0, "gamma": 0.1}
    res.to_csv(tmp_path / "grid.csv")
    lines = (tmp_path / "grid.csv").read_text().splitlines()
    assert len(lines) == 7 and lines[0].startswith("learner,method,n_features,lam,gamma,mean,std,score,sq_error,margin,chosen,note,fold_0")
    with pytest.raises(ValueError, match="other varying"):
        res.curve("lam")
    one = table(RLSC, {"lam": [0.1, 1.0]}, {(0.1,): (0.5,), (1.0,): (0.7,)})
    values, curve = one.curve("lam")
    assert list(values) == [0.1, 1.0] and curve.tolist() == [0.5, 0.7]


def test_generic_search_matches_a_hand_loop():
    g = torch.Generator().manual_seed(1)
    y = torch.arange(3).repeat_interleave(24)
    reps = torch.arange(2).repeat_interleave(12).repeat(3)
    x = torch.randn(72, 5, generator=g, dtype=torch.float64) * 0.8 + y[:, None].double()
    folds = segment_block_folds(y, reps, 4, 2)
    res = grid_search(RLSC, {"forgetting": 1.0}, {"lam": [0.01, 100.0]}, x, y, folds)
    for row in res.rows:
        expected = []
        for train, val in folds:
            model = RLSC(lam=row.params["lam"]).fit(x[train], y[train])
            expected.append(balanced_accuracy(model.predict(x[val]), y[val], 3))
        assert list(row.fold_scores) == expected
    assert res.method == "generic" and res.n_folds == 4 and res.elapsed_s > 0
    assert grid_search(RLSC, {"lam": 2.0}, {}, x, y, folds).params == {"lam": 2.0}


def test_batched_balanced_accuracy_equals_the_metric():
    g = torch.Generator().manual_seed(0)
    target = torch.randint(0, 6, (50,), generator=g)
    target[target == 4] = 5  # a class absent from the targets
    preds = torch.randint(0, 6, (7, 50), generator=g)
    batch = balanced_accuracies(preds, target)
    assert batch.tolist() == [balanced_accuracy(p, target, 6) for p in preds]


def test_grid_generators():
    g = expand_grid({"k": {"range": [1, 50]}, "T": {"intspace": [1, 120, 50]}, "lam": {"logspace": [-4, 3, 50]}, "gamma": {"geomspace": [5e-4, 50, 50]}, "h": [1, 2], "M": 500})
    assert g["k"] == list(range(1, 50)) and len(g["T"]) == 50 and g["T"][0] == 1 and g["T"][-1] == 120
    assert g["lam"] == np.logspace(-4, 3, 50).tolist()
    assert g["gamma"] == np.logspace(np.log10(5e-4), np.log10(50), 50).tolist()
    assert g["h"] == [1, 2] and g["M"] == [500]
    for bad in ({"x": {"logspace": [1, 2]}}, {"x": {"nope": [1]}}, {"x": []}, {"x": {"intspace": [1, 3, 10]}}, {"x": {"range": [0.5, 2]}}):
        with pytest.raises(ConfigError):
            expand_grid(bad)


def test_tie_rules_order_tied_points_and_never_pick_an_unscored_one() -> None:
    rows = [
        Row({"lam": 0.01}, (1.0, 1.0), sq_errors=(0.30, 0.30), margins=(0.9, 0.9)),
        Row({"lam": 1.0}, (1.0, 1.0), sq_errors=(0.10, 0.10), margins=(0.5, 0.5)),
        Row({"lam": 100.0}, (1.0, 1.0), sq_errors=(0.60, 0.60), margins=(0.1, 0.1)),
        Row({"lam": 10.0}, (float("nan"), float("nan")), note="skipped"),
        Row({"lam": 0.1}, (0.9, 1.0), sq_errors=(0.0, 0.0), margins=(5.0, 5.0)),  # not tied: lower score
    ]
    assert rows[choose(RLSC, rows, tie_break="squared_error")].params == {"lam": 1.0}
    assert rows[choose(RLSC, rows, tie_break="margin")].params == {"lam": 0.01}
    assert rows[choose(RLSC, rows, tie_break="simplicity")].params == {"lam": 100.0}
    assert rows[choose(RLSC, rows, tie_break="least_regularized")].params == {"lam": 0.01}
    with pytest.raises(ValueError, match="tie_break"):
        choose(RLSC, rows, tie_break="coin")


def test_fast_path_statistics_equal_the_generic_fits() -> None:
    """Squared error and margin of the eigendecomposition path == a fit per fold."""
    from deltacl.selection.rlsc_fast import rlsc_grid_search

    y = torch.arange(3).repeat_interleave(16)
    reps = torch.arange(2).repeat_interleave(8).repeat(3)
    x = torch.rand(48, 4, generator=torch.Generator().manual_seed(1), dtype=torch.float64) + 0.3 * y[:, None]
    folds = segment_block_folds(y, reps, 4, gap=1)
    for cls, grid in ((RLSC, {"lam": [0.01, 1.0]}), (RFRLSC, {"lam": [0.01, 1.0], "gamma": [0.5], "n_features": [20]})):
        fast = rlsc_grid_search(cls, {}, grid, x, y, folds, tie_break="squared_error")
        slow = grid_search(cls, {}, grid, x, y, folds, tie_break="squared_error")
        for a, b in zip(fast.rows, slow.rows):
            assert np.allclose(a.fold_scores, b.fold_scores) and np.allclose(a.sq_errors, b.sq_errors, atol=1e-9)
            assert np.allclose(a.margins, b.margins, atol=1e-9)
        assert fast.chosen == slow.chosen


def test_knn_grid_point_the_fold_cannot_support_is_skipped_with_a_note() -> None:
    y = torch.arange(2).repeat_interleave(8)
    reps = torch.arange(2).repeat_interleave(4).repeat(2)
    x = torch.rand(16, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64) + y[:, None]
    folds = segment_block_folds(y, reps, 2, gap=0)  # 8 training windows per fold
    res = grid_search(KNN, {}, {"k": [1, 3, 9]}, x, y, folds, tie_break="squared_error")
    assert [r.note.startswith("skipped: KNN: k=9") for r in res.rows] == [False, False, True]
    assert np.isnan(res.rows[2].score) and res.chosen["k"] in (1, 3)
    assert "skipped" in res.to_rows()[2]["note"]
