"""Model selection inside a study: once per subject and first day, stored, reused, recorded."""

from __future__ import annotations

import csv
import json

from conftest import make_recording
from deltacl.learners import RLSC
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.selection import ModelSelection
from deltacl.signal.chain import SignalChain


class Days:
    def __init__(self):
        self.days = [make_recording(n_classes=3, n_repetitions=4, rep_samples=1000, day=d, seed=d, gain=1.0 + 0.4 * d) for d in range(3)]

    def subjects(self):
        return ["S1"]

    def load_subject(self, subject):
        return list(self.days)


def test_selection_runs_per_first_day_and_is_reused(tmp_path):
    selection = ModelSelection(name="tiny", folds="blocks", n_folds=3, gap=3, grids={"rlsc": {"lam": [0.01, 1.0, 100.0]}})
    config = StudyConfig(learner_cls=RLSC, progress=False, selection=selection, base_params={"lam": 5.0})
    scenario = DaysScenario(orders="all", settings=["batch", "incremental"], evaluate="summary")
    make = lambda **params: RLSC(**{"lam": 5.0, **params})  # noqa: E731
    summary = run_study(Days(), SignalChain(band_high=450.0), make, scenario, tmp_path, config)
    chosen = {c["first_day"]: c for c in summary["selection"]["chosen"]}
    assert sorted(chosen) == [0, 1, 2]  # one selection per first day
    assert all(c["chosen"]["lam"] in (0.01, 1.0, 100.0) and c["folds"] == 3 for c in chosen.values())
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    for row in rows:  # every row says which values produced it
        first = int(row["order"].split("-")[0])
        assert json.loads(row["hyperparameters"])["lam"] == chosen[first]["chosen"]["lam"]
    with open(tmp_path / "selection" / "S1__day0__rlsc.csv") as f:
        grid = list(csv.DictReader(f))
    assert [float(r["lam"]) for r in grid] == [0.01, 1.0, 100.0] and sum(r["chosen"] == "True" for r in grid) == 1
    stamp = (tmp_path / "selection" / "S1__day0__rlsc.json").stat().st_mtime_ns
    (tmp_path / "parts" / "S1__first0__batch__rlsc.csv").unlink()
    run_study(Days(), SignalChain(band_high=450.0), make, scenario, tmp_path, config)
    assert (tmp_path / "selection" / "S1__day0__rlsc.json").stat().st_mtime_ns == stamp  # reused, not searched again
