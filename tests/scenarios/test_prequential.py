"""The prequential setting: test-then-train over each day's test windows (delay, label fraction)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from conftest import TINY, make_recording
from deltacl.errors import ConfigError
from deltacl.learners import RLSC
from deltacl.metrics.summary import summarize
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import DaySplits, experiences_for_order
from deltacl.scenarios.prequential import Prequential, stream
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.scenarios.store import COLUMNS, ResultRow, StreamFacts, check_rows
from deltacl.scenarios.study import build_study
from deltacl.signal.chain import SignalChain

N_DAYS, N_CLASSES, N_REPS = 3, 3, 4
CHAIN = SignalChain(band_high=450.0)
FACTS = StreamFacts("S1", "rlsc", N_CLASSES, "calibration", CHAIN.mode, 200.0, 50.0, seed=0)


class MemoryDataset:
    def __init__(self) -> None:
        self.days = [make_recording(n_classes=N_CLASSES, n_repetitions=N_REPS, rep_samples=600, day=d, seed=d, gain=1.0 + 0.5 * d) for d in range(N_DAYS)]

    def subjects(self):
        return ["S1"]

    def load_subject(self, subject):
        return list(self.days)


def experiences(order=(0, 1, 2)):
    days = [DaySplits.from_windows(CHAIN.features(r), 2, N_CLASSES) for r in MemoryDataset().days]
    return {e.day: e for e in experiences_for_order(days, order, "calibration")}


def run(setting, make=lambda: RLSC(lam=0.1), orders=((0, 1, 2),), **prequential):
    scenario = DaysScenario(settings=[setting], evaluate="matrix", prequential=prequential or None)
    return scenario.run_orders(experiences(orders[0]), list(orders), setting, make, FACTS)


class Recorder(RLSC):
    """RLSC that records its calls: ``("predict", first, stop)`` and ``("learn", x)``."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.calls = []

    def predict(self, x):
        self.calls.append(("predict", x.clone()))
        return super().predict(x)

    def learn_one(self, x, y):
        self.calls.append(("learn", x.clone()))
        return super().learn_one(x, y)


def test_fraction_zero_reproduces_incremental_exactly():
    inc = {(r.step, r.day, r.test_repetition): r.accuracy for r in run("incremental")[0].rows}
    preq = run("prequential", fraction=0.0)[0]
    assert preq.rows and all(r.accuracy == inc[(r.step, r.day, r.test_repetition)] for r in preq.rows)
    assert {(r.label_fraction, r.label_delay) for r in preq.rows} == {(0.0, 0)}
    assert all(s.labelled.sum() == 0 for s in preq.streamed)


def test_fraction_one_delay_zero_equals_a_fit_on_calibration_and_the_windows_seen():
    exps = experiences()
    model = RLSC(lam=0.1).fit(exps[0].calibration.x, exps[0].calibration.y)
    test = exps[0].test
    k = test.y.shape[0] // 2 + 3
    stream(model, test.x[:k], test.y[:k], np.ones(k, dtype=bool), delay=0)
    batch = RLSC(lam=0.1).fit(torch.cat([exps[0].calibration.x, test.x[:k]]), torch.cat([exps[0].calibration.y, test.y[:k]]))
    assert torch.allclose(model.weights, batch.weights, atol=1e-8, rtol=0)
    # the whole stream: after the last day, a fit on every calibration and test window of the order
    final = run("prequential", fraction=1.0, delay=0)[0].learner
    xs = torch.cat([torch.cat([exps[d].calibration.x, exps[d].test.x]) for d in (0, 1, 2)])
    ys = torch.cat([torch.cat([exps[d].calibration.y, exps[d].test.y]) for d in (0, 1, 2)])
    assert torch.allclose(final.weights, RLSC(lam=0.1).fit(xs, ys).weights, atol=1e-8, rtol=0)


@pytest.mark.parametrize("delay", [0, 3, 40])
def test_each_window_is_predicted_before_its_label_is_learned_and_delay_is_honoured(delay):
    exps = experiences()
    model = Recorder(lam=0.1).fit(exps[0].calibration.x, exps[0].calibration.y)
    test = exps[0].test
    n = int(test.y.shape[0])
    labelled = Prequential(fraction=0.5).labelled(0, "S1", 0, n)
    preds = stream(model, test.x, test.y, labelled, delay)
    # replay the calls: which windows were predicted, in order, and when each one was learned
    index = {tuple(test.x[i].tolist()): i for i in range(n)}
    predicted, learned_after = 0, {}
    for kind, x in model.calls:
        if kind == "predict":
            assert torch.equal(x, test.x[predicted : predicted + x.shape[0]])  # stream order, one block after another
            predicted += x.shape[0]
        else:
            learned_after[index[tuple(x.tolist())]] = predicted  # windows predicted before this label was learned
    assert predicted == n and preds.shape == (n,)
    assert sorted(learned_after) == np.flatnonzero(labelled).tolist()  # exactly the labelled windows, each once
    for i, seen in learned_after.items():
        assert seen >= min(n, i + delay + 1)  # learned only once window i + delay was predicted (its own prediction first)
        assert seen <= i + delay + 1 or seen == n  # and as soon as its label arrived (or at the end of the day)


def test_fraction_draws_are_seeded_shared_and_nested():
    p = Prequential(fraction=0.5)
    a = p.labelled(0, "S1", 1, 500)
    assert np.array_equal(a, p.labelled(0, "S1", 1, 500))
    assert not np.array_equal(a, p.labelled(1, "S1", 1, 500)) and not np.array_equal(a, p.labelled(0, "S1", 2, 500))
    assert (Prequential(fraction=0.1).labelled(0, "S1", 1, 500) <= a).all() and Prequential(fraction=1.0).labelled(0, "S1", 1, 500).all()
    # the same draw for every learner and every delay
    one = run("prequential", fraction=0.5, delay=0)[0].streamed
    other = run("prequential", make=lambda: RLSC(lam=3.0), fraction=0.5, delay=5)[0].streamed
    assert [s.prefix for s in one] == [s.prefix for s in other]
    assert all(np.array_equal(s.labelled, t.labelled) for s, t in zip(one, other))


def test_no_cell_of_a_learned_day_and_the_summary():
    result = run("prequential", fraction=1.0)[0]
    cells = {(r.step, r.day_position) for r in result.rows}
    assert cells == {(i, j) for i in range(N_DAYS) for j in range(i, N_DAYS)}  # the diagonal and the days not learned yet
    summary = summarize(result.rows, ["prequential"])["prequential"]
    assert np.isfinite(summary["per_day"]).all() and np.isfinite(summary["forward_transfer"])
    assert np.isnan(summary["average_accuracy"]) and np.isnan(summary["backward_transfer"])  # they need the leaked last row


def test_prefix_tree_equals_every_order_alone():
    orders = [(0, 1, 2), (0, 2, 1)]
    make = lambda: RLSC(lam=0.1, forgetting=0.8)  # noqa: E731
    shared = run("prequential", make=make, orders=orders, fraction=0.5, delay=2)
    for order, result in zip(orders, shared):
        alone = run("prequential", make=make, orders=[order], fraction=0.5, delay=2)[0]
        assert result.rows == alone.rows and torch.equal(result.learner.weights, alone.learner.weights)


@pytest.mark.parametrize(
    "value, key",
    [({"delay": -1}, "scenario.prequential.delay"), ({"delay": 1.5}, "scenario.prequential.delay"), ({"fraction": 1.2}, "scenario.prequential.fraction"),
     ({"smoothing": 0}, "scenario.prequential.smoothing"), ({"lag": 1}, "scenario.prequential")],
)
def test_bad_prequential_config(value, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        DaysScenario(prequential=value)


def test_random_forest_is_refused_and_the_config_is_checked(compose):
    with pytest.raises(ConfigError, match="no 'prequential' for learner random_forest"):
        build_study(compose(["+scenario=days", "learner=random_forest", "scenario.settings=[incremental,prequential]"]))
    with pytest.raises(ConfigError, match=r"scenario\.prequential\.fraction"):
        build_study(compose(["+scenario=days", *TINY, "scenario.settings=[prequential]", "scenario.prequential.fraction=2"]))
    study = build_study(compose(["+scenario=days", *TINY, "scenario.settings=[prequential]", "scenario.prequential.delay=7"]))
    assert study.scenario.prequential == Prequential(delay=7, fraction=1.0, smoothing=50)


def test_run_writes_curves_resumes_and_reports(tmp_path):
    from deltacl.report.__main__ import write_report

    runs = []
    for fraction in (0.0, 1.0):
        folder = tmp_path / f"f{fraction}"
        scenario = DaysScenario(settings=["incremental", "prequential"], orders="all", evaluate="summary", prequential={"fraction": fraction, "delay": 2, "smoothing": 5})
        run_study(MemoryDataset(), CHAIN, lambda: RLSC(lam=0.1), scenario, folder, StudyConfig(learner_cls=RLSC, progress=False))
        runs.append(folder)
    curves = sorted((runs[1] / "prequential").glob("*.csv"))
    assert [c.name for c in curves] == [f"S1__first{d}__prequential__rlsc.csv" for d in range(N_DAYS)]
    with open(curves[0]) as f:
        lines = list(csv.DictReader(f))
    assert {r["prefix"] for r in lines} == {"0", "0-1", "0-2", "0-1-2", "0-2-1"} and {r["labelled"] for r in lines} == {"1"}
    rows = {(r["setting"], r["step"], r["day"], r["test_repetition"]): r for r in csv.DictReader(open(runs[1] / "results.csv"))}
    assert {(r["label_fraction"], r["label_delay"]) for k, r in rows.items() if k[0] == "prequential"} == {("1.0", "2")}
    assert {(r["label_fraction"], r["label_delay"]) for k, r in rows.items() if k[0] == "incremental"} == {("0.0", "0")}
    before = {p: p.stat().st_mtime_ns for p in [*curves, *(runs[1] / "parts").glob("*.csv")]}
    scenario = DaysScenario(settings=["incremental", "prequential"], orders="all", evaluate="summary", prequential={"fraction": 1.0, "delay": 2, "smoothing": 5})
    run_study(MemoryDataset(), CHAIN, lambda: RLSC(lam=0.1), scenario, runs[1], StudyConfig(learner_cls=RLSC, progress=False))
    assert {p: p.stat().st_mtime_ns for p in before} == before  # nothing recomputed
    written = write_report([str(tmp_path)], tmp_path / "report", workers=1, tensorboard=False)
    assert {p.name for p in written} >= {"prequential.png", "prequential.md", "prequential.csv"}
    table = list(csv.DictReader(open(tmp_path / "report" / "prequential.csv")))
    assert [(t["fraction"], t["delay"]) for t in table] == [("0.0", "2"), ("1.0", "2")]
    assert float(table[0]["difference"]) == 0.0  # fraction 0 is incremental


def test_old_results_without_the_new_columns_still_load(tmp_path):
    old = [c for c in COLUMNS if c not in ("label_delay", "label_fraction")]
    row = ResultRow("P01", "0-1", "incremental", "rlsc", "exact", 1, 1, 0, 0, 2, 0.9, 37, 7, "calibration", "zero_phase", 200.0, 50.0, 0, "{}")
    path = tmp_path / "P01__0-1__incremental__rlsc.csv"
    text = ",".join(old) + "\n" + ",".join(str(getattr(row, c)) for c in old) + "\n"
    path.write_text(text)
    parsed = check_rows(path, path.name)
    assert ResultRow.from_csv_dict(parsed[0]) == row and (row.label_delay, row.label_fraction) == (0, 0.0)
    json.dumps(parsed)  # plain text values


def test_a_folder_written_before_the_prequential_key_resumes(tmp_path):
    from deltacl.scenarios.run_folder import RunFolderError, check_fingerprint

    old = {"seed": 0, "scenario": {"settings": ["batch", "incremental"], "orders": "all"}}
    check_fingerprint(tmp_path, old)
    (tmp_path / "results.csv").write_text("x\n")  # the folder holds results now
    check_fingerprint(tmp_path, {**old, "scenario": {**old["scenario"], "prequential": {"delay": 0, "fraction": 1.0, "smoothing": 50}}})
    with pytest.raises(RunFolderError, match=r"scenario\.prequential\.delay: 0 -> 3"):  # the old folder ran with the defaults
        check_fingerprint(tmp_path, {**old, "scenario": {**old["scenario"], "prequential": {"delay": 3, "fraction": 1.0, "smoothing": 50}}})
    with pytest.raises(RunFolderError, match="scenario.settings"):
        check_fingerprint(tmp_path, {**old, "scenario": {**old["scenario"], "settings": ["prequential"]}})
    new = tmp_path / "new"
    check_fingerprint(new, {**old, "scenario": {**old["scenario"], "prequential": {"delay": 0}}})
    (new / "results.csv").write_text("x\n")
    with pytest.raises(RunFolderError, match=r"scenario\.prequential\.delay: 0 -> 20"):
        check_fingerprint(new, {**old, "scenario": {**old["scenario"], "prequential": {"delay": 20}}})


def test_the_last_label_reference_equals_a_plain_loop():
    from deltacl.report.prequential import last_label_accuracy

    rng = np.random.default_rng(3)
    for _ in range(50):
        n, delay = int(rng.integers(1, 60)), int(rng.integers(0, 8))
        labels, labelled = np.repeat(rng.integers(0, 4, 12), 5)[:n], rng.random(n) < rng.random()
        correct, last = 0, -1
        for i in range(n):  # written separately: before window i, the labels of windows j <= i - delay - 1 have arrived
            j = i - delay - 1
            if j >= 0 and labelled[j]:
                last = labels[j]
            correct += int(last == labels[i])
        assert last_label_accuracy(labels, labelled, delay) == correct / n
