"""``selection=paper`` / ``selection=fast``: compose, instantiate, SPEC §5 grid sizes, ``select``."""

from __future__ import annotations

import numpy as np
import pytest
from hydra.utils import instantiate

from conftest import compose_config
from deltacl.baselines.knn import KNN
from deltacl.baselines.lda import LDA
from deltacl.baselines.mlp import MLP
from deltacl.errors import ConfigError
from deltacl.learners import RFRLSC, RLSC, registry
from deltacl.selection import ModelSelection, grid_size

from test_selection_rlsc_fast import toy


def selection(name: str, *overrides: str) -> ModelSelection:
    cfg = compose_config([f"selection={name}", *overrides])
    assert cfg.selection.name == name
    sel = instantiate(cfg.selection)
    assert isinstance(sel, ModelSelection) and sel.name == name
    return sel


def test_none_stays_a_plain_name(compose):
    cfg = compose(["selection=none"])
    assert dict(cfg.selection) == {"name": "none"}


#: ``conf/selection/paper.yaml``'s grids as written before the classes became their single
#: source (deltacl 642acf8); selection=paper must still search exactly these values
PAPER_YAML_BEFORE = {
    "knn": {"k": {"range": [1, 50]}},
    "mlp": {"hidden_layers": [1, 2, 3], "units": [25, 50, 100]},
    "random_forest": {"n_trees": {"intspace": [1, 120, 50]}},
    "rlsc": {"lam": {"logspace": [-4, 3, 50]}},
    "rf_rlsc": {"n_features": [500], "lam": {"logspace": [-4, 3, 50]}, "gamma": {"geomspace": [5.0e-4, 50.0, 50]}},
    "rf_svm": {"n_features": [500], "C": {"logspace": [-3, 4, 50]}, "gamma": {"geomspace": [5.0e-4, 50.0, 50]}},
    "lda": {},
}


def test_paper_searches_exactly_the_grids_it_searched_before_they_moved_to_the_classes():
    from deltacl.selection import expand_grid

    sel = selection("paper")
    assert set(registry()) == set(PAPER_YAML_BEFORE)
    for name, cls in registry().items():
        before = expand_grid(PAPER_YAML_BEFORE[name], name)
        assert sel.grid_for(cls) == before, name  # same keys, same order, same values
    # the YAML keeps only what differs from a class's own grid (M pinned to 500)
    assert sel.grids == {"rf_rlsc": {"n_features": [500]}, "rf_svm": {"n_features": [500]}}


def test_a_config_key_overrides_one_key_of_the_class_grid():
    sel = selection("paper", "+selection.grids.rf_rlsc.lam=[0.1,1.0]", "+selection.grids.mlp.units=[25]")
    assert sel.grid_for(RFRLSC) == {"n_features": [500], "lam": [0.1, 1.0], "gamma": RFRLSC.hyperparameter_grid()["gamma"]}
    assert sel.grids["mlp"] == {"units": [25]}
    assert sel.grid_for(MLP) == {"units": [25], "hidden_layers": [1, 2, 3]}  # the class's other key stays
    fast = selection("fast", "~selection.grids.rlsc.lam", "+selection.grids.rlsc.lam=[0.5]")  # a key fast lists: delete, then add
    assert fast.grid_for(RLSC) == {"lam": [0.5]}


def test_paper_grids_are_exactly_spec_section_5():
    sel = selection("paper")
    assert (sel.folds, sel.gap, sel.penalty) == (10, 3, 2.0)
    g = {name: sel.grid_for(cls) for name, cls in registry().items()}
    assert g["knn"] == {"k": list(range(1, 50))}
    assert grid_size(g["mlp"]) == 9 and g["mlp"] == {"hidden_layers": [1, 2, 3], "units": [25, 50, 100]}
    trees = g["random_forest"]["n_trees"]
    assert len(trees) == 50 and len(set(trees)) == 50 and trees[0] == 1 and trees[-1] == 120
    assert g["rlsc"] == {"lam": np.logspace(-4, 3, 50).tolist()}
    assert grid_size(g["rf_rlsc"]) == 2500 and g["rf_rlsc"]["n_features"] == [500]
    assert g["rf_rlsc"]["lam"] == RFRLSC.hyperparameter_grid()["lam"] and g["rf_rlsc"]["gamma"] == RFRLSC.hyperparameter_grid()["gamma"]
    assert g["rf_rlsc"]["gamma"][0] == pytest.approx(5e-4) and g["rf_rlsc"]["gamma"][-1] == pytest.approx(50.0)
    assert grid_size(g["rf_svm"]) == 2500 and g["rf_svm"]["n_features"] == [500]
    assert g["rf_svm"]["C"][0] == pytest.approx(1e-3) and g["rf_svm"]["C"][-1] == pytest.approx(1e4) and len(g["rf_svm"]["gamma"]) == 50
    assert g["lda"] == {}
    assert sel.m_study_n_features == [10, 20, 50, 100, 200, 500, 1000]


def test_paper_grids_name_constructor_arguments_of_the_registered_learners():
    sel = selection("paper")
    for cls in registry().values():
        ModelSelection._check_grid_keys(cls, sel.grid_for(cls))


def test_fast_is_smaller():
    paper, fast = selection("paper"), selection("fast")
    assert fast.folds == 5 and set(fast.grids) == set(registry())
    for cls in registry().values():
        assert grid_size(fast.grid_for(cls)) <= grid_size(paper.grid_for(cls))
    assert grid_size(fast.grid_for(RFRLSC)) == 64


def test_select_uses_the_fast_path_and_returns_buildable_params():
    x, y, reps = toy(windows=20)
    sel = ModelSelection(name="t", folds="blocks", n_folds=5, gap=3, grids={"rf_rlsc": {"n_features": [32], "lam": {"logspace": [-3, 1, 3]}, "gamma": {"geomspace": [0.1, 10, 3]}}, "rlsc": {"lam": [0.1, 1.0]}, "lda": {}})
    base = {"_target_": "deltacl.learners.RFRLSC", "lam": 0.01, "gamma": 0.5, "n_features": 500, "seed": 7, "forgetting": 1.0}
    res = sel.select(RFRLSC, base, x, y, reps)
    assert res.method == "fast" and len(res.rows) == 9 and res.extra["selection"] == "t"
    model = RFRLSC(**res.params)
    assert model.seed == 7 and model.n_random == 32 and "_target_" not in res.params
    generic = ModelSelection(name="t", folds="blocks", n_folds=5, gap=3, fast_path=False, grids=sel.grids).select(RFRLSC, base, x, y, reps)
    assert generic.method == "generic" and generic.chosen == res.chosen
    assert sel.select(RLSC, {"lam": 1.0}, x, y, reps).method == "fast"
    # no grid: the base parameters, unsearched
    none = sel.select(LDA, {"shrinkage": 0.0}, x, y, reps)
    assert none.method == "none" and none.params == {"shrinkage": 0.0} and none.rows == []
    # a learner missing from the config: its class's own grid
    assert ModelSelection(n_folds=5).grid_for(RLSC) == {"lam": RLSC.hyperparameter_grid()["lam"]}


def test_generic_learners_and_clear_errors():
    x, y, reps = toy(windows=20)
    sel = ModelSelection(name="t", folds="blocks", n_folds=5, gap=3, grids={"knn": {"k": [1, 3]}, "rlsc": {"nope": [1]}})
    res = sel.select(KNN, {}, x, y, reps)
    assert res.method == "generic" and len(res.rows) == 2 and res.learner == "knn"
    with pytest.raises(ConfigError, match=r"selection.grids.rlsc.nope"):
        sel.select(RLSC, {}, x, y, reps)
    with pytest.raises(TypeError, match="expected a Learner class"):
        sel.select("rlsc", {}, x, y, reps)  # a name is not a learner
    with pytest.raises(ValueError, match="share n"):
        sel.select(KNN, {}, x, y[:-1], reps)
    with pytest.raises(ConfigError, match="selection.grids.rlsc.lam"):
        ModelSelection(grids={"rlsc": {"lam": {"logspace": [1, 2]}}})
    with pytest.raises(ConfigError, match=r"selection\.n_folds"):
        ModelSelection(n_folds=1)
    with pytest.raises(ConfigError, match=r"selection\.folds: .*the fold count is selection\.n_folds"):
        ModelSelection(folds=5)  # the 0.1 meaning of `folds`
    with pytest.raises(ConfigError, match=r"selection\.tie_break"):
        ModelSelection(tie_break="coin")


def test_m_study_from_the_config():
    x, y, reps = toy(n_classes=3, windows=20, d=4)
    sel = ModelSelection(name="t", folds="blocks", n_folds=5, gap=3, m_study={"n_features": [8, 64]})
    study = sel.m_study(RFRLSC, {"lam": 0.1, "gamma": 1.0, "seed": 0}, x, y, reps)
    assert [r.params["n_features"] for r in study.curve.rows] == [8, 64] and 0 <= study.kernel.mean <= 1
    assert [r["model"] for r in study.to_rows()] == ["rf_rlsc", "rf_rlsc", "kernel_rlsc"]
    with pytest.raises(ConfigError, match="m_study"):
        ModelSelection(name="t").m_study(RFRLSC, {"lam": 0.1, "gamma": 1.0}, x, y, reps)
    assert not RLSC.supports_m_study
    with pytest.raises(ConfigError, match=r"selection\.m_study: .*random Fourier features"):
        sel.m_study(RLSC, {"lam": 0.1, "gamma": 1.0}, x, y, reps)
