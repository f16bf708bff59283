"""Config values (issue 11): refused before any work, with the key at fault.

* day orders: duplicates, an empty list, repeated or unknown days, wrong length, not nested;
* every numeric hyperparameter of every registered learner: ``inf``, ``-inf``, ``nan``, ``-1``
  and (where 0 is not meaningful) ``0`` refused at construction, naming the parameter;
* export settings: the export CLI's choices, checked before the study;
* learner memory: an impossible size refused with the estimated GiB before the data.
"""

from __future__ import annotations

import pytest

from deltacl.errors import ConfigError
from deltacl.export.__main__ import main as export_main
from deltacl.export.settings import EXPORT_DTYPES, check_export_settings
from deltacl.learners import registry
from deltacl.learners.memory import check_memory
from deltacl.testing.config_values import construct_refused, hyperparameter_cases, numeric_hyperparameters
from deltacl.testing.runs import CLEAN, cases, run_case
from deltacl.scenarios.days import DaysScenario
from deltacl.metrics.summary import ragged_mean

FAMILIES = ("Duplicate / empty orders", "Non-finite hyperparameters", "Export settings", "Learner memory")
CASES = [c for c in cases() if c.family in FAMILIES]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("config-values")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case_is_refused_up_front(case, workdir):
    outcome = run_case(case, workdir)
    assert outcome.status == CLEAN, f"{outcome.status}: {outcome.detail}"


@pytest.mark.parametrize(("learner", "arg", "value"), hyperparameter_cases(), ids=lambda v: str(v))
def test_bad_hyperparameter_is_refused_at_construction(learner, arg, value):
    status, detail = construct_refused(learner, arg, value)
    assert status == CLEAN, f"{learner}({arg}={value}): {status}: {detail}"


def test_every_learner_has_numeric_hyperparameters_walked():
    walked = {name: numeric_hyperparameters(cls) for name, cls in registry().items()}
    assert {"lam", "gamma", "n_features", "forgetting"} <= set(walked["rf_rlsc"]) and {"lam", "forgetting"} <= set(walked["rlsc"])
    assert {"C", "gamma", "n_features", "tol"} <= set(walked["rf_svm"]) and walked["knn"] == ["k"]
    assert all(walked[name] for name in registry() if name != "lda") and walked["lda"] == ["shrinkage"]


@pytest.mark.parametrize("orders", [[[0, 1, 2], [0, 1, 2]], [], [[0, 1, 1]], [[0, 2]], [[0, 1, 2], [0, 1]], [0, 1, 2], [["a"]]])
def test_bad_orders_are_refused_by_the_scenario_itself(orders):
    with pytest.raises(ConfigError) as caught:
        DaysScenario(orders=orders)
    assert caught.value.key == "scenario.orders"


def test_export_cli_offers_the_same_dtypes(capsys):
    with pytest.raises(SystemExit):
        export_main(["somewhere", "--dtype", "float16"])
    assert f"choose from {', '.join(repr(d) for d in EXPORT_DTYPES)}" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="export.setting"):
        check_export_settings("batch", 5, "float32", ("incremental",))


def test_memory_check_names_the_size_key_and_the_figure():
    big = registry()["rf_svm"](n_features=10_000_000)
    with pytest.raises(ConfigError) as caught:
        check_memory(big, 64, 3108, available=8 * 2**30)
    assert caught.value.key == "learner.n_features" and "GiB" in str(caught.value) and "8.0 GiB available" in str(caught.value)
    assert check_memory(registry()["rf_svm"](), 64, 3108, available=8 * 2**30) > 0


def test_ragged_mean_averages_the_streams_that_have_the_day():
    assert ragged_mean([[0.5, 1.0, 1.0], [1.0, 1.0, 0.5, 0.25]]) == ([0.75, 1.0, 0.75, 0.25], [0.25, 0.0, 0.25, 0.0], [2, 2, 2, 1])
