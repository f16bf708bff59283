"""The calibration budget axis: ``scenario.calibration_repetitions={first: k, later: [j, ...]}``."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import make_recording
from deltacl.errors import ConfigError
from deltacl.learners import RLSC
from deltacl.report.budget import budget_table, write_budget_report
from deltacl.report.results import load_results
from deltacl.scenarios.budget import CalibrationBudget
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import DaySplits, experiences_for_order
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.scenarios.store import COLUMNS, ResultStore
from deltacl.scenarios.study import build_study
from deltacl.signal.chain import SignalChain

N_DAYS, N_CLASSES, N_REPS, REP_SAMPLES, FS = 3, 3, 5, 600, 1000.0
CHAIN = SignalChain(band_high=450.0)
BUDGET = {"first": 2, "later": [0, 1, 2]}


class MemoryDataset:
    """Days of one subject, each day with its own channel gain (a shift)."""

    def __init__(self) -> None:
        self.days = [make_recording(n_classes=N_CLASSES, n_repetitions=N_REPS, rep_samples=REP_SAMPLES, fs=FS, day=d, seed=d, gain=1.0 + 0.5 * d) for d in range(N_DAYS)]

    def subjects(self):
        return ["S1"]

    def load_subject(self, subject):
        return list(self.days)


class CountingRLSC(RLSC):
    """RLSC that counts its updates and refuses an empty one."""

    calls: list[int] = []

    def update(self, x, y):
        assert x.shape[0] > 0, "update with 0 rows"
        CountingRLSC.calls.append(int(x.shape[0]))
        return super().update(x, y)


def study(run_dir, calibration_repetitions=BUDGET, learner=lambda: RLSC(lam=0.1), **scenario):
    scenario = {"orders": "all", **scenario}
    return run_study(MemoryDataset(), CHAIN, learner, DaysScenario(calibration_repetitions, **scenario), run_dir, StudyConfig(learner_cls=RLSC, progress=False))


def read_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    "value, message",
    [
        (0, "an integer >= 1"),
        ({"first": 0, "later": 1}, "first: an integer >= 1"),
        ({"first": 2, "later": [1, -1]}, "later: an integer >= 0"),
        ({"first": 2, "later": []}, "later: an integer >= 0"),
        ({"first": 2, "later": [1, 1]}, "later: distinct"),
        ({"first": 2}, "exactly the keys first and later"),
        ({"first": 2, "later": 1, "extra": 3}, "exactly the keys first and later"),
        ("two", "an integer >= 1 or"),
    ],
)
def test_bad_budgets_are_refused_naming_the_key(value, message):
    with pytest.raises(ConfigError, match=f"scenario.calibration_repetitions: expected {message}"):
        DaysScenario(calibration_repetitions=value)


def test_budget_from_the_command_line(compose):
    cfg = compose(["+scenario=days", "scenario.calibration_repetitions={first:2,later:[0,1,2]}", "scenario.orders=all"])
    scenario = build_study(cfg).scenario
    assert (scenario.budget.first, scenario.budget.later, scenario.budget.test_from, scenario.calibration_repetitions) == (2, (0, 1, 2), 2, 2)
    assert build_study(compose(["+scenario=days", "scenario.calibration_repetitions={first:1,later:3}"])).scenario.budget.later == (3,)
    with pytest.raises(ConfigError, match="scenario.calibration_repetitions: expected fewer than dataset.n_repetitions = 3"):
        build_study(compose(["+scenario=days", "scenario.calibration_repetitions={first:2,later:[0,3]}", "dataset.n_repetitions=3"]))


def test_test_split_is_identical_across_budgets_and_settings(tmp_path):
    study(tmp_path, {"first": 1, "later": [0, 1, 3]})
    rows = read_rows(tmp_path / "results.csv")
    assert {r["later_repetitions"] for r in rows} == {"0", "1", "3"}
    split = {}
    for r in rows:  # every (budget, setting) tests the same repetitions of each day, with the same windows
        split.setdefault((r["later_repetitions"], r["setting"]), set()).add((r["day"], r["test_repetition"], r["n_windows"]))
    assert len(set(map(frozenset, split.values()))) == 1
    assert {int(rep) for _, rep, _ in next(iter(split.values()))} == set(range(3, N_REPS))  # index >= the largest budget (3)
    # an int budget keeps today's rule: the repetitions after the first k
    study(tmp_path / "int", 2)
    assert {int(r["test_repetition"]) for r in read_rows(tmp_path / "int" / "results.csv")} == set(range(2, N_REPS))


def test_an_int_budget_keeps_names_and_rows_and_the_scalar_form_unit_equals_it(tmp_path):
    study(tmp_path / "int", 2)
    study(tmp_path / "axis", BUDGET)
    int_parts = sorted(p.name for p in (tmp_path / "int" / "parts").glob("*.csv"))
    assert int_parts == sorted(f"S1__first{d}__{s}__rlsc.csv" for d in range(N_DAYS) for s in ("batch", "incremental", "joint"))
    axis_parts = {p.name for p in (tmp_path / "axis" / "parts").glob("*.csv")}
    assert axis_parts == set(int_parts) | {n.replace(".csv", f"__later{j}.csv") for n in int_parts for j in (0, 1)}
    for name in int_parts:  # later == first == the largest budget: the int budget's unit, byte for byte
        assert (tmp_path / "axis" / "parts" / name).read_bytes() == (tmp_path / "int" / "parts" / name).read_bytes()
    int_ckpts = sorted(p.name for p in (tmp_path / "int" / "checkpoints").iterdir())
    assert "S1__0-1-2__incremental.pt" in int_ckpts and "S1__0-1-2__later0__incremental.pt" in {p.name for p in (tmp_path / "axis" / "checkpoints").iterdir()}
    for name in int_ckpts:
        a, b = (torch.load(tmp_path / run / "checkpoints" / name, weights_only=True) for run in ("int", "axis"))
        assert torch.equal(a["state"]["weights"], b["state"]["weights"]) and torch.equal(a["norm_min"], b["norm_min"])


def test_an_old_run_folder_resumes_with_nothing_recomputed(tmp_path, monkeypatch):
    study(tmp_path, 2)
    old_width = COLUMNS.index("hyperparameters") + 1
    for part in (tmp_path / "parts").glob("*.csv"):  # parts as written before the budget columns
        with open(part, newline="") as f:
            rows = [row[:old_width] for row in csv.reader(f)]
        with open(part, "w", newline="") as f:
            csv.writer(f, lineterminator="\n").writerows(rows)
    before = {p.name: p.read_bytes() for p in (tmp_path / "parts").glob("*.csv")}

    def refuse(*args, **kwargs):
        raise AssertionError("a unit was recomputed")

    monkeypatch.setattr(DaysScenario, "run_orders", refuse)
    study(tmp_path, 2)
    assert {p.name: p.read_bytes() for p in (tmp_path / "parts").glob("*.csv")} == before
    assert not ResultStore(tmp_path).quarantined
    assert {r.later_repetitions for r in ResultStore(tmp_path).rows()} == {-1}
    assert load_results([tmp_path]).n_rows == len(ResultStore(tmp_path).rows())


def test_budget_zero_is_a_day_without_recording(tmp_path):
    CountingRLSC.calls = []
    study(tmp_path, {"first": 2, "later": [0]}, learner=lambda: CountingRLSC(lam=0.1), orders="chronological")
    assert CountingRLSC.calls == []  # nothing to update with: update is never called with 0 rows
    rows = read_rows(tmp_path / "results.csv")
    acc = {(r["setting"], r["step"], r["day"], r["test_repetition"]): r["accuracy"] for r in rows}
    for setting in ("incremental", "joint"):  # = batch on every later day (joint refits on the first day alone)
        assert all(acc[(setting, *k[1:])] == v for k, v in acc.items() if k[0] == "batch")
    assert {(r["later_repetitions"], r["labelled_s_per_day"]) for r in rows} == {("0", "0.0")}


def test_budget_zero_splits_and_normalization():
    days = [DaySplits.from_windows(CHAIN.features(r), 2, N_CLASSES, test_from=2) for r in MemoryDataset().days]
    none = [DaySplits.from_windows(CHAIN.features(r), 0, N_CLASSES, test_from=2) for r in MemoryDataset().days]
    exps = experiences_for_order(days, (1, 0, 2), "calibration", none)
    empty = exps[1].calibration
    assert empty.x.shape == (0, exps[1].test.x.shape[1]) and empty.x.dtype == exps[1].test.x.dtype and empty.y.shape == (0,)
    first = days[1].stats("calibration")  # the most recent day with a recording: the order's first day
    assert all(torch.equal(e.stats.minimum, first.minimum) and torch.equal(e.stats.maximum, first.maximum) for e in exps)
    assert torch.equal(exps[2].test.x, first.apply(none[2].windows.features)[none[2].test_mask])
    own = experiences_for_order(days, (1, 0, 2), "day", none)  # the whole day (offline) still works
    assert torch.equal(own[2].stats.maximum, none[2].stats("day").maximum)
    assert torch.equal(own[2].test.x, exps[2].test.x) is False


def test_rows_carry_the_later_budget_and_the_labelled_seconds(tmp_path):
    study(tmp_path, BUDGET, orders="chronological")
    rows = read_rows(tmp_path / "results.csv")
    n_windows = math.floor((REP_SAMPLES / FS * 1000 - 200.0) / 50.0) + 1  # windows of one repetition (200 ms, hop 50 ms)
    repetition_s = ((n_windows - 1) * 50.0 + 200.0) / 1000.0
    for r in rows:
        assert float(r["labelled_s_per_day"]) == pytest.approx(int(r["later_repetitions"]) * N_CLASSES * repetition_s)
    assert repetition_s == pytest.approx(REP_SAMPLES / FS)  # whole windows tile this recording's repetitions


def test_budget_report_matches_a_numpy_reference(tmp_path):
    study(tmp_path, BUDGET, settings=["batch", "incremental"])
    results = load_results([tmp_path])
    table = {(t["setting"], t["later_repetitions"]): t for t in budget_table(results.per_day_rows())}
    rows = read_rows(tmp_path / "results.csv")
    for (setting, later), t in table.items():
        streams = []
        for order in {r["order"] for r in rows}:
            cells = {}
            for r in rows:
                if (r["setting"], int(r["later_repetitions"]), r["order"]) == (setting, later, order) and r["step"] == r["day_position"] != "0":
                    cells.setdefault(r["day_position"], []).append(float(r["accuracy"]))
            streams.append(np.mean([np.mean(v) for v in cells.values()]))
        assert (t["mean"], t["std"], t["streams"]) == (pytest.approx(np.mean(streams)), pytest.approx(np.std(streams)), 6)
    assert sorted(table) == [(s, j) for s in ("batch", "incremental") for j in (0, 1, 2)]
    (tmp_path / "report").mkdir()
    written = write_budget_report(results, tmp_path / "report")
    assert sorted(p.name for p in written) == ["budget.csv", "budget.md", "budget.png"]
    study(tmp_path / "int", 2)
    assert write_budget_report(load_results([tmp_path / "int"]), tmp_path) == []  # one budget: nothing to draw


def test_budget_values_and_tags():
    b = CalibrationBudget.parse({"first": 1, "later": [2, 0]})
    assert (b.values, b.test_from, b.unit_tag(2), b.unit_tag(0), b.train_repetitions(3)) == ((0, 1, 2), 2, "later2", "later0", 5)
    assert CalibrationBudget.parse({"first": 2, "later": 2}).unit_tag(2) == ""


def test_every_setting_runs_a_day_without_recording(tmp_path):
    """The budget axis beside the other options: no setting calls ``update`` with 0 rows on a
    later day without a recording; the label-free settings add nothing there, ``prequential``
    still learns the day's stream, and a memory window is refused up front."""
    from deltacl.scenarios.days import SETTINGS

    CountingRLSC.calls = []
    study(tmp_path, {"first": 2, "later": [0]}, learner=lambda: CountingRLSC(lam=0.1), orders="chronological", settings=list(SETTINGS))
    rows = read_rows(tmp_path / "results.csv")
    assert {r["setting"] for r in rows} == set(SETTINGS)
    assert all(n > 0 for n in CountingRLSC.calls)  # update never saw an empty block
    assert {r["pseudo_labelled"] for r in rows if r["setting"] == "self_training"} == {"0"}
    import json

    (timings,) = (tmp_path / "timings").glob("*prequential*.json")
    assert json.loads(timings.read_text())["learned_windows"] > 0  # the days without a recording still learn their stream
    with pytest.raises(ConfigError, match="scenario.memory_days"):
        DaysScenario({"first": 2, "later": [0]}, memory_days=2)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.tuples(st.integers(-2, 9), st.integers(0, 12)), max_size=60), min_size=1, max_size=4),
       st.sampled_from([(200.0, 50.0), (150.0, 25.0), (100.0, 100.0)]))
def test_repetition_seconds_is_the_mean_span_of_every_class_repetition(days, window_hop):
    """Against a count of the (day, class, repetition) triples written separately."""
    from collections import Counter

    from deltacl.scenarios.budget import repetition_seconds

    window, hop = window_hop
    labels = [torch.tensor([y for y, _ in day], dtype=torch.int64) for day in days]
    reps = [torch.tensor([r for _, r in day], dtype=torch.int64) for day in days]
    spans = [((n - 1) * hop + window) / 1000.0 for day in days for n in Counter(day).values()]
    got = repetition_seconds(labels, reps, window, hop)
    if not spans:
        assert math.isnan(got)
    else:
        assert got == pytest.approx(sum(spans) / len(spans), rel=1e-12)


def test_repetition_seconds_refuses_labels_and_repetitions_of_other_lengths():
    from deltacl.scenarios.budget import repetition_seconds

    with pytest.raises(ValueError, match=r"one length, got \(3,\) and \(1,\)"):
        repetition_seconds([torch.tensor([0, 0, 1])], [torch.tensor([0])], 200.0, 50.0)
