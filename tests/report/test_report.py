"""The report regenerates its figures and tables from stored results alone."""

from __future__ import annotations

import csv

import pytest
import torch

from deltacl.data.synthetic import SyntheticDelta
from deltacl.learners import RFRLSC, RLSC
from deltacl.report.__main__ import main, write_report
from deltacl.report.stats import wilcoxon_paired
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.selection import ModelSelection
from deltacl.signal.chain import SignalChain

SMALL = dict(n_days=3, fs=1000.0, repetition_s=0.5, n_repetitions=4)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    dataset = SyntheticDelta(cache_dir=root / "cache", **SMALL)
    chain = SignalChain(band_high=450.0)
    scenario = DaysScenario(orders="all", evaluate="summary")
    # a small search for both (2 folds, 2-point axes; the M study at 16 and 32 features): selection tables to draw
    selection = ModelSelection(name="test", n_folds=2, grids={"rlsc": {"lam": [0.1, 1.0]}, "rf_rlsc": {"lam": [0.1, 1.0], "gamma": [0.01, 0.1]}}, m_study={"n_features": [16, 32]})
    for cls, base in ((RLSC, {}), (RFRLSC, {"n_features": 64})):
        config = StudyConfig(learner_cls=cls, progress=False, checkpoints=False, selection=selection, base_params=base)
        run_study(dataset, chain, lambda b=base, c=cls, **p: c(**{**b, **p}), scenario, root / "sweep" / cls.name, config)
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


def test_selection_figures_only_when_asked(two_runs, tmp_path, capsys):
    searches = sorted(p.stem for p in two_runs.rglob("selection/*.csv") if not p.stem.endswith("__m_study"))
    assert len(searches) == 6  # 2 learners x 3 first days
    assert main([str(two_runs), "--out", str(tmp_path / "off"), "--workers", "1"]) == 0
    assert "6 selection figures not drawn" in capsys.readouterr().err
    assert not list((tmp_path / "off").glob("selection_*.png"))
    assert len(list((tmp_path / "off").glob("m_study_*.png"))) == 3  # the M study stays a default figure
    assert main([str(two_runs), "--out", str(tmp_path / "on"), "--workers", "1", "--selection-figures"]) == 0
    assert sorted(p.stem for p in (tmp_path / "on").glob("selection_*.png")) == [f"selection_{s}" for s in searches]
    assert "not drawn" not in capsys.readouterr().err
    assert "--selection-figures" in help_text() and "off by default" in help_text()


def help_text() -> str:
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer), pytest.raises(SystemExit):
        main(["--help"])
    return " ".join(buffer.getvalue().split())


def test_parallel_rendering_writes_the_same_files_as_serial(two_runs, tmp_path):
    serial = write_report([str(two_runs)], tmp_path / "serial", workers=1, selection_figures=True)
    parallel = write_report([str(two_runs)], tmp_path / "parallel", workers=2, selection_figures=True)
    assert [p.name for p in serial] == [p.name for p in parallel] and len(serial) > 15
    for a, b in zip(serial, parallel):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_report_figures_are_the_figures_drawn_directly(two_runs, tmp_path):
    """The pool changes nothing: each PNG is what the figure function gives, saved as before."""
    from deltacl.report import figures
    from deltacl.report.__main__ import kpca
    from deltacl.report.results import load_results

    write_report([str(two_runs)], tmp_path, workers=2)
    results = load_results([str(two_runs)])
    direct = {
        "accuracy_per_day": figures.per_day_boxplots(results.per_day_rows(), results.learners(), results.settings()),
        "kpca_P01": kpca(two_runs / "rlsc" / "kpca" / "P01.pt", 0.05),
    }
    for name, fig in direct.items():
        fig.savefig(tmp_path / f"direct_{name}.png", dpi=130)
        assert (tmp_path / f"direct_{name}.png").read_bytes() == (tmp_path / f"{name}.png").read_bytes(), name


def test_tensorboard_holds_the_png_files(two_runs, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    write_report([str(two_runs)], tmp_path, workers=1)
    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    tags = events.Tags()["images"]
    assert "report/accuracy_per_day" in tags
    (image,) = events.Images("report/accuracy_per_day")
    assert image.encoded_image_string == (tmp_path / "accuracy_per_day.png").read_bytes()
    write_report([str(two_runs)], tmp_path / "none", workers=1, tensorboard=False)
    assert not (tmp_path / "none" / "tensorboard").exists()


def test_gaussian_kpca_matches_scikit_learn():
    import numpy as np
    from sklearn.decomposition import KernelPCA

    from deltacl.report.figures import gaussian_kpca

    g = torch.Generator().manual_seed(0)
    x = torch.rand(60, 5, generator=g, dtype=torch.float64)
    z = gaussian_kpca(x, 0.7)(x).numpy()
    ref = KernelPCA(n_components=2, kernel="rbf", gamma=0.7, eigen_solver="dense").fit_transform(x.numpy())
    np.testing.assert_allclose(np.abs(z), np.abs(ref), atol=1e-9)  # eigenvectors: up to their sign


def test_kpca_cap_keeps_every_day_and_small_samples_untouched(two_runs):
    from deltacl.report.__main__ import read_kpca_sample
    from deltacl.report.figures import cap_sample

    sample = read_kpca_sample(two_runs / "rlsc" / "kpca" / "P01.pt")
    n = sample["days"].numel()
    assert cap_sample(sample, n) is sample
    capped = cap_sample(sample, n // 2)
    assert capped["features"].shape[0] <= n // 2 and set(capped["days"].tolist()) == set(sample["days"].tolist())
    assert torch.equal(capped["features"][0], sample["features"][0])


def test_columnar_loading_gives_the_rows_of_a_plain_csv_reader(two_runs, tmp_path):
    from deltacl.errors import DataFormatError
    from deltacl.report.results import OPTIONAL_KEY, load_results
    from deltacl.scenarios.store import DEFAULTS

    reference = []
    for path in sorted(two_runs.rglob("results.csv")):
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                reference.append({**OPTIONAL_KEY, **{k: str(v) for k, v in DEFAULTS.items()}, **row, **{k: int(row[k]) for k in ("step", "day", "day_position", "test_repetition", "n_windows", "n_classes")}, "accuracy": float(row["accuracy"])})
    results = load_results([str(two_runs / "rf_rlsc"), str(two_runs / "rlsc"), str(two_runs / "rf_rlsc")])  # the repeat is merged away
    assert results.rows == reference
    assert results.per_day_rows() == [r for r in reference if r["step"] == r["day_position"]]
    bad = tmp_path / "bad"
    bad.mkdir()
    lines = (two_runs / "rlsc" / "results.csv").read_text().splitlines()
    (bad / "results.csv").write_text("\n".join([lines[0], lines[1], lines[2].rsplit(",", 3)[0]]) + "\n")
    with pytest.raises(DataFormatError, match="line 3"):
        load_results([bad])


def test_default_workers_are_the_idle_cores(monkeypatch):
    import os

    from deltacl.report import render

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    for load, workers in ((0.3, 2), (1.2, 1), (6.5, 1)):
        monkeypatch.setattr(os, "getloadavg", lambda load=load: (load, load, load))
        assert render.default_workers() == workers
    assert render.pool_size(None, 1) == 1
