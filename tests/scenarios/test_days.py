"""The days scenario end to end on small in-memory recordings."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from conftest import make_recording
from deltacl.errors import ConfigError, DataFormatError
from deltacl.learners import RFRLSC, RLSC
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import DaySplits, experiences_for_order
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.scenarios.store import StreamFacts
from deltacl.signal.chain import SignalChain

N_DAYS, N_CLASSES, N_REPS = 3, 3, 4
CHAIN = SignalChain(band_high=450.0)


class MemoryDataset:
    """Days of one subject, each day with a different channel gain (a crude shift)."""

    def __init__(self, n_days: int = N_DAYS) -> None:
        self.days = [make_recording(n_classes=N_CLASSES, n_repetitions=N_REPS, rep_samples=600, day=d, seed=d, gain=1.0 + 0.5 * d) for d in range(n_days)]

    def subjects(self):
        return ["S1"]

    def load_subject(self, subject):
        return list(self.days)


def study(tmp_path, learner=lambda: RLSC(lam=0.1), **scenario):
    return run_study(MemoryDataset(), CHAIN, learner, DaysScenario(**scenario), tmp_path, StudyConfig(learner_cls=RLSC, progress=False))


def read_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_run_writes_tidy_rows_summary_and_checkpoints(tmp_path):
    summary = study(tmp_path)
    rows = read_rows(tmp_path / "results.csv")
    test_reps = N_REPS - 2
    assert len(rows) == 3 * N_DAYS * N_DAYS * test_reps  # settings x steps x days x test repetitions
    assert {r["setting"] for r in rows} == {"batch", "incremental", "joint"}
    assert {r["update_rule"] for r in rows if r["setting"] == "joint"} == {"joint_retrain"}
    assert {r["update_rule"] for r in rows if r["setting"] == "incremental"} == {"exact"}
    assert {r["update_rule"] for r in rows if r["setting"] == "batch"} == {"none"}
    assert {int(r["test_repetition"]) for r in rows} == {2, 3}
    assert all(0.0 <= float(r["accuracy"]) <= 1.0 for r in rows)
    assert {r["norm_source"] for r in rows} == {"calibration"}
    # the batch model never changes: every step scores the same on every day
    batch = {(r["step"], r["day"], r["test_repetition"]): r["accuracy"] for r in rows if r["setting"] == "batch"}
    assert all(batch[(s, d, t)] == batch[("0", d, t)] for s, d, t in batch)
    assert json.loads((tmp_path / "summary.json").read_text())["settings"].keys() == {"batch", "incremental", "joint"}
    assert len(summary["settings"]["incremental"]["per_day"]) == N_DAYS
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["S1__0-1-2__batch.pt", "S1__0-1-2__incremental.pt", "S1__0-1-2__joint.pt"]


def test_exact_incremental_equals_joint_retraining(tmp_path):
    study(tmp_path)
    rows = read_rows(tmp_path / "results.csv")
    acc = {(r["setting"], r["step"], r["day"], r["test_repetition"]): float(r["accuracy"]) for r in rows}
    pairs = [(v, acc[("joint", *k[1:])]) for k, v in acc.items() if k[0] == "incremental"]
    assert pairs and all(a == b for a, b in pairs)


def test_incremental_stream_equals_training_on_every_calibration_split(tmp_path):
    study(tmp_path, learner=lambda: RFRLSC(lam=0.05, gamma=1.0, n_features=64, seed=3))
    ckpt = torch.load(tmp_path / "checkpoints" / "S1__0-1-2__incremental.pt", weights_only=True)
    model = RFRLSC().load_state_dict(ckpt["state"])
    days = [DaySplits.from_windows(CHAIN.features(r), 2, N_CLASSES) for r in MemoryDataset().days]
    exps = experiences_for_order(days, (0, 1, 2), "calibration")
    x = torch.cat([e.calibration.x for e in exps])
    y = torch.cat([e.calibration.y for e in exps])
    joint = RFRLSC(lam=0.05, gamma=1.0, n_features=64, seed=3).fit(x, y)
    assert torch.allclose(model.weights, joint.weights, atol=1e-8, rtol=0)


def test_rerun_resumes_without_recomputing_or_duplicating(tmp_path):
    study(tmp_path)
    parts = sorted((tmp_path / "parts").glob("*.csv"))
    before = {p.name: p.stat().st_mtime_ns for p in parts}
    first = read_rows(tmp_path / "results.csv")
    parts[0].unlink()  # as if the run had been killed before this unit finished
    study(tmp_path)
    after = {p.name: p.stat().st_mtime_ns for p in sorted((tmp_path / "parts").glob("*.csv"))}
    assert after.keys() == before.keys()
    assert [after[k] == before[k] for k in sorted(before)] == [k != parts[0].name for k in sorted(before)]
    assert read_rows(tmp_path / "results.csv") == first


def test_all_orders_and_explicit_orders(tmp_path):
    summary = study(tmp_path, orders=[[2, 0, 1], [1, 2, 0]], settings=["incremental"])
    rows = read_rows(tmp_path / "results.csv")
    assert {r["order"] for r in rows} == {"2-0-1", "1-2-0"}
    assert summary["settings"]["incremental"]["streams"] == 2
    assert len(DaysScenario(orders="all").orders_for(4)) == 24


def test_frozen_normalization_reuses_the_first_day_statistics():
    days = [DaySplits.from_windows(CHAIN.features(r), 2, N_CLASSES) for r in MemoryDataset().days]
    frozen = experiences_for_order(days, (1, 0, 2), "frozen")
    first = days[1].stats("calibration")
    assert all(torch.equal(e.stats.minimum, first.minimum) for e in frozen)
    own = experiences_for_order(days, (1, 0, 2), "day")
    assert not torch.equal(own[1].stats.maximum, first.maximum)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        (dict(settings=["online"]), "scenario.settings"),
        (dict(orders="random"), "scenario.orders"),
        (dict(calibration_repetitions=0), "scenario.calibration_repetitions"),
    ],
)
def test_bad_scenario_config(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        DaysScenario(**kwargs)


def test_order_that_is_not_a_permutation():
    with pytest.raises(ConfigError, match="permutations"):
        DaysScenario(orders=[[0, 0, 1]]).orders_for(3)


def test_day_without_enough_repetitions_is_refused():
    feats = CHAIN.features(make_recording(n_classes=2, n_repetitions=2, rep_samples=600))
    with pytest.raises(DataFormatError, match="more than 2 repetitions of class 0"):
        DaySplits.from_windows(feats, 2, 2)


def test_day_missing_a_class_is_refused():
    feats = CHAIN.features(make_recording(n_classes=2, n_repetitions=4, rep_samples=600))
    with pytest.raises(DataFormatError, match="class 2 missing"):
        DaySplits.from_windows(feats, 2, 3)


def test_days_with_different_sampling_rates_are_refused(tmp_path):
    ds = MemoryDataset()
    ds.days[2] = make_recording(n_classes=N_CLASSES, n_repetitions=N_REPS, rep_samples=1200, fs=2000.0, day=2)
    with pytest.raises(DataFormatError, match="'fs'"):
        run_study(ds, CHAIN, lambda: RLSC(), DaysScenario(), tmp_path, StudyConfig(learner_cls=RLSC, progress=False))


@pytest.mark.parametrize("setting", ["batch", "incremental", "joint"])
@pytest.mark.parametrize("evaluate", ["matrix", "summary"])
def test_prefix_tree_equals_running_every_order_from_scratch(setting, evaluate):
    # forgetting < 1 makes the incremental model depend on the order, not only on the set of days
    make = lambda: RLSC(lam=0.1, forgetting=0.7)  # noqa: E731
    days = [DaySplits.from_windows(CHAIN.features(r), 2, N_CLASSES) for r in MemoryDataset(n_days=4).days]
    orders = [o for o in DaysScenario(orders="all").orders_for(4) if o[0] == 1]
    by_day = {e.day: e for e in experiences_for_order(days, orders[0], "frozen")}
    scenario = DaysScenario(evaluate=evaluate)
    facts = StreamFacts("S1", "rlsc", N_CLASSES, "frozen", CHAIN.mode, 200.0, 50.0, seed=0)
    shared = scenario.run_orders(by_day, orders, setting, make, facts)
    for order, result in zip(orders, shared):
        alone = scenario.run_orders(by_day, [order], setting, make, facts)[0]
        assert result.rows == alone.rows
        assert torch.equal(result.learner.weights, alone.learner.weights)
        assert np.allclose(result.matrix.values, alone.matrix.values, equal_nan=True)
    if evaluate == "summary":
        m = shared[0].matrix
        assert np.isnan(m.values).any() and np.isfinite([m.average_accuracy, m.backward_transfer, m.forward_transfer]).all()
    if setting == "incremental":  # the order matters here, so the tree really branched
        assert not torch.equal(shared[0].learner.weights, shared[1].learner.weights)
