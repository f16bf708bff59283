"""The report regenerates its figures and tables from stored results alone."""

from __future__ import annotations

import csv

import pytest

from deltacl.data.synthetic import SyntheticDelta
from deltacl.learners import RFRLSC, RLSC
from deltacl.report.__main__ import main, write_report
from deltacl.report.stats import wilcoxon_paired
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.signal.chain import SignalChain

SMALL = dict(n_days=3, fs=1000.0, repetition_s=0.5, n_repetitions=4)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    dataset = SyntheticDelta(cache_dir=root / "cache", **SMALL)
    chain = SignalChain(band_high=450.0)
    scenario = DaysScenario(orders="all", evaluate="summary")
    for cls, make in ((RLSC, lambda: RLSC(lam=1.0)), (RFRLSC, lambda: RFRLSC(n_features=64))):
        run_study(dataset, chain, make, scenario, root / "sweep" / cls.name, StudyConfig(learner_cls=cls, progress=False, checkpoints=False))
    return root / "sweep"


def test_report_writes_every_figure_and_table(two_runs, tmp_path):
    written = write_report([str(two_runs)], tmp_path)
    names = {p.name for p in written}
    assert {"accuracy_per_day.png", "rf_rlsc_minus_rlsc.png", "prediction_time.png", "kpca_P01.png"} <= names
    assert {"statistics.csv", "statistics.md", "accuracy_per_day.csv"} <= names
    for p in written:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    with open(tmp_path / "statistics.csv") as f:
        stats = {r["comparison"]: r for r in csv.DictReader(f)}
    assert int(stats["incremental rf_rlsc vs incremental rlsc"]["n"]) == 6  # 3! orders, one subject
    assert float(stats["rlsc: incremental vs batch"]["effect_size"]) > 0
    with open(tmp_path / "accuracy_per_day.csv") as f:
        table = list(csv.DictReader(f))
    assert {(r["learner"], r["setting"]) for r in table} == {(l, s) for l in ("rlsc", "rf_rlsc") for s in ("batch", "incremental", "joint")}
    assert list(table[0])[:4] == ["learner", "setting", "day_position", "day"]
    cell = [r for r in table if (r["learner"], r["setting"], r["day_position"]) == ("rlsc", "incremental", "2")]
    # position 2 holds every real day once per pair of orders: the per-day rows split the "all" row
    assert [r["day"] for r in cell] == ["all", "0", "1", "2"]
    assert int(cell[0]["n"]) == sum(int(r["n"]) for r in cell[1:])
    overall = float(cell[0]["mean"])
    assert overall == pytest.approx(sum(float(r["mean"]) * int(r["n"]) for r in cell[1:]) / int(cell[0]["n"]))


def test_hyperparameter_table_gives_median_and_range(tmp_path):
    import json

    from deltacl.report.__main__ import hyperparameter_table

    (tmp_path / "selection").mkdir()
    for day, lam in enumerate((1e-4, 1e-2, 1e3)):
        (tmp_path / "selection" / f"P01__day{day}__rf_rlsc.json").write_text(json.dumps({"learner": "rf_rlsc", "subject": "P01", "chosen": {"lam": lam}}))
    (row,) = hyperparameter_table([tmp_path])
    assert (row["median"], row["min"], row["max"], row["n_first_days"]) == (1e-2, 1e-4, 1e3, 3)


def test_report_cli_and_merging_the_same_run_twice(two_runs, tmp_path):
    assert main([str(two_runs / "rlsc"), str(two_runs / "rlsc"), "--out", str(tmp_path)]) == 0  # duplicates are merged
    assert (tmp_path / "accuracy_per_day.png").is_file()


def test_report_without_results_fails_clearly(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "results.csv" in capsys.readouterr().err


def test_wilcoxon_effect_size_and_small_samples():
    r = wilcoxon_paired([1.0, 0.9], [0.5, 0.95])
    assert r["n"] == 2 and "only 2" in r["note"]
    assert wilcoxon_paired([0.5] * 4, [0.5] * 4)["effect_size"] == 0.0
