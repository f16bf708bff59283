"""``scenario.memory_days``: incremental + the window (update, then an exact downdate) equals
the batch fit on the kept days (``joint`` with the window), the fallback for learners without
``forget``, the row column, the refusals, and old files without the column."""

from __future__ import annotations

import itertools

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.errors import ConfigError
from deltacl.learners import RFRLSC, RLSC, registry
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import Experience, NormSource, Split
from deltacl.scenarios.memory import WINDOW_RETRAIN, MemoryWindow
from deltacl.scenarios.store import COLUMNS, ResultRow, ResultStore, StreamFacts, UnitKey, check_rows

N_DAYS, N_CLASSES, D = 4, 3, 5
FACTS = StreamFacts("S1", "rlsc", N_CLASSES, "calibration", "zero_phase", 200.0, 50.0, 0)
LEARNERS = {"rlsc": lambda: RLSC(lam=0.05), "rf_rlsc": lambda: RFRLSC(lam=0.01, gamma=1.0, n_features=40, seed=3)}


def experiences(seed: int = 0) -> dict[int, Experience]:
    """Four days of class clusters that move from day to day (a drift), 24 calibration windows each."""
    g = torch.Generator().manual_seed(seed)
    centres = torch.rand(N_CLASSES, D, generator=g, dtype=torch.float64)
    out = {}
    for day in range(N_DAYS):
        moved = centres + 0.15 * day * torch.rand(N_CLASSES, D, generator=g, dtype=torch.float64)

        def split(n: int, first_rep: int) -> Split:
            y = torch.arange(n) % N_CLASSES
            x = moved[y] + 0.1 * torch.randn(n, D, generator=g, dtype=torch.float64)
            return Split(x, y, first_rep + (torch.arange(n) // N_CLASSES) % 2)

        out[day] = Experience("S1", day, split(24, 0), split(18, 2), None, NormSource.CALIBRATION)
    return out


def run(memory_days, setting, orders, learner="rlsc", seed=0):
    scenario = DaysScenario(orders=[list(o) for o in orders], memory_days=memory_days)
    return scenario.run_orders(experiences(seed), orders, setting, LEARNERS[learner] if isinstance(learner, str) else learner, FACTS)


ALL_ORDERS = list(itertools.permutations(range(N_DAYS)))


@settings(max_examples=12, deadline=None)
@given(memory_days=st.integers(1, 3), learner=st.sampled_from(sorted(LEARNERS)), seed=st.integers(0, 1000),
       picks=st.lists(st.integers(0, len(ALL_ORDERS) - 1), min_size=1, max_size=4, unique=True))
def test_incremental_with_a_window_equals_the_batch_fit_on_the_kept_days(memory_days, learner, seed, picks):
    orders = [ALL_ORDERS[i] for i in picks]
    incremental = run(memory_days, "incremental", orders, learner, seed)
    joint = run(memory_days, "joint", orders, learner, seed)
    data = experiences(seed)
    probe = torch.cat([e.test.x for e in data.values()])
    for order, inc, ref in zip(orders, incremental, joint):
        kept = order[-memory_days:]
        fitted = LEARNERS[learner]().fit(torch.cat([data[d].calibration.x for d in kept]), torch.cat([data[d].calibration.y for d in kept]))
        for reference in (ref.learner, fitted):
            assert float((inc.learner.weights - reference.weights).abs().max()) <= 1e-8
            assert float((inc.learner.scores(probe) - reference.scores(probe)).abs().max()) <= 1e-8
        # every cell: the incremental model after each step predicts as the window's refit
        assert [r.accuracy for r in inc.rows] == [r.accuracy for r in ref.rows]
        assert {r.memory_days for r in inc.rows} == {memory_days} and {r.update_rule for r in inc.rows} == {"exact"}


def test_every_step_equals_the_refit_on_that_steps_window():
    """Step by step (not just the final model): the rows of the two settings agree cell by cell,
    and without a window the rows are the paper's (memory_days 0)."""
    order = (2, 0, 3, 1)
    for n in (1, 2, 3):
        inc, = run(n, "incremental", [order])
        ref, = run(n, "joint", [order])
        assert [(r.step, r.day, r.accuracy) for r in inc.rows] == [(r.step, r.day, r.accuracy) for r in ref.rows]
    plain, = run(None, "incremental", [order])
    every, = run(N_DAYS, "incremental", [order])  # a window as long as the order keeps everything
    assert {r.memory_days for r in plain.rows} == {0}
    assert [r.accuracy for r in plain.rows] == [r.accuracy for r in every.rows]
    batch, = run(2, "batch", [order])
    assert {r.memory_days for r in batch.rows} == {0} and {r.update_rule for r in batch.rows} == {"none"}


def test_a_learner_without_forget_refits_on_the_kept_days():
    lda = registry()["lda"]
    assert not lda.can_forget()
    order = (0, 1, 2, 3)
    inc, = run(2, "incremental", [order], learner=lambda: lda())
    ref, = run(2, "joint", [order], learner=lambda: lda())
    assert {r.update_rule for r in inc.rows} == {WINDOW_RETRAIN}
    assert [r.accuracy for r in inc.rows] == [r.accuracy for r in ref.rows]
    plain, = run(None, "incremental", [order], learner=lambda: lda())
    assert {r.update_rule for r in plain.rows} == {lda.update_rule}


def test_forgetting_with_a_window_removes_the_weighted_day():
    """forgetting < 1 is handled exactly: the removed day carried beta^N."""
    beta, n, order = 0.7, 2, (1, 3, 0, 2)
    (inc,) = run(n, "incremental", [order], learner=lambda: RLSC(lam=0.05, forgetting=beta))
    data = experiences()
    model = inc.learner
    # after the last step the model holds days 0 (one step old) and 2; the regularizer is beta^3 lambda I
    phi = {d: model.transform(data[d].calibration.x) for d in (0, 2)}
    from deltacl.learners.base import one_hot

    a = beta**3 * 0.05 * torch.eye(D + 1, dtype=torch.float64) + beta * phi[0].T @ phi[0] + phi[2].T @ phi[2]
    b = beta * phi[0].T @ one_hot(data[0].calibration.y, model.classes) + phi[2].T @ one_hot(data[2].calibration.y, model.classes)
    assert float((model.weights - torch.linalg.solve(a, b)).abs().max()) <= 1e-8


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True])
def test_memory_days_is_refused_unless_null_or_a_positive_integer(bad):
    with pytest.raises(ConfigError, match="scenario.memory_days"):
        DaysScenario(memory_days=bad)


def test_memory_days_is_checked_when_the_study_is_built(compose):
    from deltacl.scenarios.study import build_study

    cfg = compose(["+scenario=days", "scenario.memory_days=0"])
    with pytest.raises(ConfigError, match="scenario.memory_days"):
        build_study(cfg)
    assert build_study(compose(["+scenario=days", "scenario.memory_days=2"])).scenario.memory.days == 2
    assert build_study(compose(["+scenario=days"])).scenario.memory.days is None


def test_an_old_part_without_the_column_resumes_and_reads_as_all_days(tmp_path):
    row = FACTS.row(order="0-1", setting="incremental", update_rule="exact", step=1, trained_day=1, day=0, day_position=0,
                    test_repetition=2, accuracy=0.5, n_windows=10, hyperparameters="{}")
    assert "memory_days" in COLUMNS and row.memory_days == 0
    store = ResultStore(tmp_path)
    key = UnitKey("S1", "0-1", "incremental", "rlsc")
    store.write(key, [row])
    part = store.parts / key.filename()
    header = part.read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS[: len(header)]) and "memory_days" not in header  # all defaults: written as before the column
    reopened = ResultStore(tmp_path)
    assert reopened.done(key) and not reopened.quarantined
    assert reopened.rows() == [row]
    assert check_rows(reopened.consolidate())[0]["memory_days"] == "0"


def test_window_bookkeeping():
    window = MemoryWindow(1)
    assert window.kept((0,)) == (0,) and window.removed((0,)) is None and window.removed((0, 4)) == 0
    assert MemoryWindow(None).column("incremental") == 0 and MemoryWindow(3).column("joint") == 3 and MemoryWindow(3).column("batch") == 0


def test_an_old_run_folder_without_the_key_resumes_and_a_window_is_refused_there(tmp_path, compose):
    from omegaconf import OmegaConf

    from deltacl.scenarios.run_folder import RunFolderError, check_fingerprint

    config = OmegaConf.to_container(compose(["+scenario=days"]), resolve=True)
    old = {**config, "scenario": {k: v for k, v in config["scenario"].items() if k != "memory_days"}}  # before the key existed
    check_fingerprint(tmp_path, old)
    (tmp_path / "results.csv").write_text("")  # the folder holds results now
    check_fingerprint(tmp_path, config)  # memory_days: null is what the old results were: accepted
    window = {**config, "scenario": {**config["scenario"], "memory_days": 2}}
    with pytest.raises(RunFolderError, match="scenario.memory_days: None -> 2"):
        check_fingerprint(tmp_path, window)


def test_a_window_is_refused_with_a_later_budget_of_0_and_the_label_free_settings_keep_every_day():
    with pytest.raises(ConfigError, match="scenario.memory_days.*later \\[0, 2\\]"):
        DaysScenario(calibration_repetitions={"first": 2, "later": [0, 2]}, memory_days=1)
    DaysScenario(calibration_repetitions={"first": 2, "later": [1, 2]}, memory_days=1)  # labelled later days: fine
    scenario = DaysScenario(memory_days=1, settings=["self_training", "renormalize"])
    for setting in scenario.settings:
        (result,) = scenario.run_orders(experiences(), [(0, 1, 2, 3)], setting, LEARNERS["rlsc"], FACTS)
        assert {row.memory_days for row in result.rows} == {0}  # not windowed, and the rows say so
