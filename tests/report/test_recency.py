"""The recency report: run folders of a memory_days sweep and a forgetting sweep, merged and drawn."""

from __future__ import annotations

import csv

import pytest

from conftest import make_recording
from deltacl.learners import RLSC
from deltacl.report.recency import axes_of, stream_metrics, write_recency
from deltacl.report.results import load_results
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.signal.chain import SignalChain


class Days:
    def __init__(self) -> None:
        self.days = [make_recording(n_classes=3, n_repetitions=4, rep_samples=600, day=d, seed=d, gain=1.0 + 0.5 * d) for d in range(3)]

    def subjects(self):
        return ["S1"]

    def load_subject(self, subject):
        return list(self.days)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    for name, memory, beta in (("m1", 1, 1.0), ("m2", 2, 1.0), ("all", None, 1.0), ("f05", None, 0.5)):
        scenario = DaysScenario(orders=[[0, 1, 2], [2, 1, 0]], evaluate="summary", memory_days=memory)
        run_study(Days(), SignalChain(band_high=450.0), lambda: RLSC(lam=0.1, forgetting=beta), scenario, root / name,
                  StudyConfig(learner_cls=RLSC, progress=False))
    return root


def test_the_sweep_merges_and_both_axes_are_drawn(sweep, tmp_path):
    results = load_results([sweep])  # batch rows of the memory runs are identical: merged once
    axes = axes_of(stream_metrics(results.columns))
    assert set(axes) == {"forgetting", "memory_days"}
    assert set(axes["memory_days"][("rlsc", "incremental")]) == {1, 2, 0}
    assert set(axes["forgetting"][("rlsc", "incremental")]) == {1.0, 0.5}
    assert len(axes["memory_days"][("rlsc", "incremental")][1]) == 2  # one entry per order
    written = write_recency(results.columns, tmp_path)
    assert [p.name for p in written] == ["recency.png", "recency.csv", "recency.md"]
    with open(tmp_path / "recency.csv") as f:
        table = list(csv.DictReader(f))
    cell = {(r["axis"], r["setting"], r["value"]): r for r in table}
    # incremental with a window is the window's refit, exactly: the same accuracies as joint
    for value in ("1", "2", "all"):
        assert cell[("memory_days", "incremental", value)]["acc_mean"] == cell[("memory_days", "joint", value)]["acc_mean"]
    assert (tmp_path / "recency.png").stat().st_size < 150_000


def test_nothing_is_drawn_without_a_varying_axis(sweep, tmp_path):
    assert write_recency(load_results([sweep / "all"]).columns, tmp_path) == []


def test_a_learner_not_swept_along_an_axis_is_left_out():
    cells = {("rlsc", "incremental", 1.0, 0): [{}], ("rlsc", "incremental", 0.5, 0): [{}], ("lda", "incremental", 1.0, 0): [{}],
             ("lda", "incremental", 1.0, 2): [{}]}
    axes = axes_of(cells)
    assert set(axes["forgetting"]) == {("rlsc", "incremental")}
    assert set(axes["memory_days"]) == {("lda", "incremental")}


def test_one_memory_days_run_draws_no_axis(tmp_path):
    """A single ``memory_days=1`` run holds 0 (batch, not windowed) and 1 (incremental): one
    value among the windowed settings, so no memory_days axis (and nothing written)."""
    def rows(setting, days):
        return {"subject": ["S"] * 2, "order": ["0-1"] * 2, "setting": [setting] * 2, "learner": ["rlsc"] * 2, "step": [0, 1],
                "day_position": [0, 1], "accuracy": [0.9, 0.8], "hyperparameters": ['{"forgetting": 1.0}'] * 2, "memory_days": [days] * 2}
    batch, windowed = rows("batch", "0"), rows("incremental", "1")
    one_run = {k: batch[k] + windowed[k] for k in batch}
    assert axes_of(stream_metrics(one_run)) == {} and write_recency(one_run, tmp_path) == []
    full = rows("incremental", "0")
    two_runs = {k: one_run[k] + full[k] for k in batch}  # + a run keeping every day: an axis of 1 vs all
    assert set(axes_of(stream_metrics(two_runs))) == {"memory_days"}
