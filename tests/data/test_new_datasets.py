"""New data sets run on the first try: lab folders at 200 Hz, 512 Hz and 1 kHz, written with
numpy alone, run the whole study (``selection=fast``, every day order) given only ``dataset.root``;
the refusal paths end in one ``deltacl: error:`` line, and short data adapt instead of crashing."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

CLASSES = ("rest", "fist", "open", "pinch")


def write_study(root: Path, fs: float, channels: int, hold_s: float = 1.5, reps: int = 4, days: int = 3, mains: float | None = 50.0) -> Path:
    """One subject, ``days`` NPZ day files: every class x repetition a hold of ``hold_s`` with a
    class-specific channel pattern, unlabeled rests between, mains hum, a gain shift per day."""
    rng = np.random.default_rng(int(fs) + channels)
    pattern = rng.uniform(0.5, 4.0, (len(CLASSES), channels))
    pattern[0] = 0.3  # rest: low activity everywhere
    hold, gap = int(round(hold_s * fs)), int(round(0.3 * fs))
    for day in range(days):
        gain = rng.uniform(0.7, 1.4, channels)
        emg, labels, repetitions = [], [], []
        for r in range(reps):
            for c in range(len(CLASSES)):
                emg.append(rng.standard_normal((hold, channels)) * pattern[c] * gain)
                emg.append(rng.standard_normal((gap, channels)) * 0.3 * gain)
                labels += [c] * hold + [-1] * gap
                repetitions += [r] * hold + [-1] * gap
        x = np.concatenate(emg)
        if mains is not None:
            x += 0.5 * np.sin(2 * np.pi * mains * np.arange(len(x)) / fs)[:, None]
        fields = {"emg": x.astype(np.float32), "labels": np.array(labels), "repetitions": np.array(repetitions), "fs": np.asarray(fs), "class_names": np.array(CLASSES)}
        if mains is not None:
            fields["powerline"] = np.asarray(mains)
        (root / "S01").mkdir(parents=True, exist_ok=True)
        np.savez(root / "S01" / f"day{day + 1}.npz", **fields)
    return root


def deltacl(run_dir: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "deltacl", "+scenario=days", "dataset=folder", f"hydra.run.dir={run_dir}", "progress=false", *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def later_day_incremental(run_dir: Path) -> float:
    with open(run_dir / "results.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["setting"] == "incremental" and r["step"] == r["day_position"] != "0"]
    return float(np.mean([float(r["accuracy"]) for r in rows]))


@pytest.mark.parametrize(
    "fs, channels, window_ms, hop_ms",
    [
        (200.0, 8, 200.0, 50.0),
        (512.0, 8, 104 / 512 * 1000, 26 / 512 * 1000),  # 102.4 and 25.6 samples: hop 26, window 4 hops
        pytest.param(1000.0, 64, 200.0, 50.0, marks=pytest.mark.slow),
    ],
)
def test_a_lab_folder_runs_the_whole_study_with_only_its_root(tmp_path, fs, channels, window_ms, hop_ms):
    root = write_study(tmp_path / "study", fs, channels)
    run = tmp_path / "run"
    result = deltacl(run, f"dataset.root={root}", "selection=fast", "scenario.orders=all")
    assert result.returncode == 0, result.stderr[-2000:]
    with open(run / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["order"] for r in rows} == {"0-1-2", "0-2-1", "1-0-2", "1-2-0", "2-0-1", "2-1-0"}
    assert {(float(r["window_ms"]), float(r["hop_ms"])) for r in rows} == {(window_ms, hop_ms)}  # recorded in every row
    summary = json.loads((run / "summary.json").read_text())
    assert summary["preprocessing"]["band"][1] == "auto" and summary["preprocessing"]["round_to_samples"] is True
    chosen = summary["selection"]["chosen"]
    assert len(chosen) == 3 and all(c["fold_rule"] == "segments" for c in chosen)  # one selection per first day
    assert later_day_incremental(run) > 0.8


@pytest.mark.slow
def test_no_mains_frequency_needs_the_notch_off(tmp_path):
    root = write_study(tmp_path / "study", 1000.0, 8, hold_s=1.0, mains=None)
    refused = deltacl(tmp_path / "r1", f"dataset.root={root}", "learner=rlsc", "logger=none")
    assert refused.returncode == 2 and refused.stderr.startswith("deltacl: error: preprocessing.chain.notch_quality: expected null (no notch)")
    assert "Traceback" not in refused.stderr and not (tmp_path / "r1" / "results.csv").exists()
    ran = deltacl(tmp_path / "r2", f"dataset.root={root}", "learner=rlsc", "logger=none", "preprocessing.chain.notch_quality=null", "preprocessing.chain.band_high=null")
    assert ran.returncode == 0, ran.stderr[-2000:]
    assert json.loads((tmp_path / "r2" / "summary.json").read_text())["preprocessing"]["band"] == [20.0, None]


def test_short_holds_adapt_the_folds_and_skip_unsupported_grid_points(tmp_path):
    """0.5 s holds at 200 Hz: 7 windows per segment. Block folds lower their gap (recorded);
    kNN's k = 49 exceeds every fold's training windows and is skipped with a note."""
    root = write_study(tmp_path / "study", 200.0, 8, hold_s=0.5)
    run = tmp_path / "run"
    result = deltacl(run, f"dataset.root={root}", "learner=knn", "selection=fast", "selection.folds=blocks", "logger=none")
    assert result.returncode == 0, result.stderr[-2000:]
    record = json.loads(next((run / "selection").glob("*.json")).read_text())
    assert record["fold_rule"] == "blocks" and record["gap"] < 3 and "gap 3 ->" in record["fold_note"]
    assert record["skipped_points"] >= 1 and record["chosen"]["k"] < 49
    with open(next((run / "selection").glob("*.csv"))) as f:
        notes = {r["k"]: r["note"] for r in csv.DictReader(f)}
    assert notes["49"].startswith("skipped: KNN: k=49 neighbours need at least 49 reference windows")


def test_rounding_off_refuses_a_rate_without_whole_samples_before_any_work(tmp_path):
    root = write_study(tmp_path / "study", 512.0, 8, hold_s=1.0, days=2)
    result = deltacl(tmp_path / "run", f"dataset.root={root}", "preprocessing.chain.round_to_samples=false", "logger=none")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.startswith("deltacl: error: preprocessing.chain.hop_ms: expected a whole number (>= 1) of samples at fs = 512.0 Hz")
    assert not (tmp_path / "run" / "results.csv").exists()


def test_configured_mains_fills_files_that_store_none(tmp_path):
    from deltacl.data.folder import FolderDataset

    root = write_study(tmp_path / "study", 1000.0, 4, hold_s=0.5, mains=None)
    assert FolderDataset(root).load_subject("S01")[0].powerline is None
    assert FolderDataset(root, powerline=50.0).load_subject("S01")[0].powerline == 50.0
