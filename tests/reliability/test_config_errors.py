"""Impossible configurations fail before any work starts, with the valid choices listed.

Each case runs the real command (``python -m deltacl ...``) with ``DELTACL_CACHE`` pointing
to an empty folder and checks: the exit status (2 for deltacl's own checks; 1 for Hydra's
composition errors, e.g. an unknown config group option, which Hydra reports itself with the
available options), the message (the key at fault and what is allowed), that no traceback is
printed, that no synthetic data were generated (the cache folder does not exist) and that no
result was written (no ``parts/``, no ``config.yaml`` in the run folder).

The cases run as parallel subprocesses in one fixture, so the whole file takes the time of a
few interpreter starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from deltacl.testing.fixtures import write_folder_study

SCENARIO = "+scenario=days"
#: name: (arguments, exit status, substrings the error output must contain)
CASES: dict[str, tuple[list[str], int, list[str]]] = {
    "band edge at Nyquist": ([SCENARIO, "dataset.fs=1000.0", "preprocessing.chain.band_high=500.0"], 2, ["preprocessing.chain.band_high", "Nyquist", "500.0"]),
    "band edge above Nyquist (folder data at 1 kHz, fs read from the files)": (
        [SCENARIO, "dataset=folder", "dataset.root={study}", "preprocessing.chain.band_high=600.0"], 2, ["preprocessing.chain.band_high", "Nyquist"],
    ),
    "lower band edge above the upper": ([SCENARIO, "preprocessing.chain.band_low=600", "preprocessing.chain.band_high=500"], 2, ["preprocessing.chain.band_low"]),
    "M = 0 (learner.n_features=0)": ([SCENARIO, "learner.n_features=0"], 2, ["learner.n_features: expected an integer >= 1", "got 0"]),
    "M < 0": ([SCENARIO, "learner.n_features=-5"], 2, ["learner.n_features: expected an integer >= 1"]),
    "lambda = 0 (rf_rlsc)": ([SCENARIO, "learner.lam=0"], 2, ["learner.lam: expected a finite number > 0", "got 0"]),
    "lambda < 0 (rlsc)": ([SCENARIO, "learner=rlsc", "learner.lam=-1"], 2, ["RLSC", "learner.lam: expected a finite number > 0"]),
    "lambda not a number": ([SCENARIO, "learner.lam=abc"], 2, ["learner.lam", "abc"]),
    "unknown learner": ([SCENARIO, "learner=nope"], 1, ["Could not find 'learner/nope'", "Available options in 'learner'", "rf_rlsc", "rlsc", "knn", "lda"]),
    "unknown dataset": ([SCENARIO, "dataset=nope"], 1, ["Could not find 'dataset/nope'", "Available options in 'dataset'", "delta", "flexemg", "folder", "synthetic"]),
    "missing scenario": ([], 2, ["scenario", "+scenario=<name>", "'days'"]),
    "unknown scenario": (["+scenario=nope"], 1, ["Could not find 'scenario/nope'", "Available options in 'scenario'", "days"]),
    "bad scenario.settings": ([SCENARIO, "scenario.settings=[batch,foo]"], 2, ["scenario.settings", "['batch', 'renormalize', 'self_training', 'incremental', 'joint', 'prequential']", "foo"]),
    "scenario.settings a string": ([SCENARIO, "scenario.settings=incremental"], 2, ["scenario.settings", "['batch', 'renormalize', 'self_training', 'incremental', 'joint', 'prequential']"]),
    "bad scenario.orders": ([SCENARIO, "scenario.orders=sideways"], 2, ["scenario.orders", "'chronological', 'reverse', 'all'"]),
    "bad preprocessing.normalization": ([SCENARIO, "preprocessing.normalization=global"], 2, ["preprocessing.normalization", "['calibration', 'day', 'frozen']", "global"]),
    "too few repetitions for the split": ([SCENARIO, "dataset.n_repetitions=2"], 2, ["scenario.calibration_repetitions", "dataset.n_repetitions = 2"]),
    "required dataset.root missing (dataset=delta)": ([SCENARIO, "dataset=delta"], 2, ["dataset.root", "required"]),
    "powerline above fs/2": ([SCENARIO, "dataset.fs=1000.0", "dataset.powerline=600.0", "preprocessing.chain.band_high=450"], 2, ["600"]),
    "window not a whole number of samples": ([SCENARIO, "preprocessing.chain.window_ms=0.3"], 2, ["preprocessing.chain.window_ms", "whole number", "more than 5%"]),
}


def case_folder(base: Path, name: str) -> Path:
    return base / f"case{list(CASES).index(name):02d}"  # no odd characters in a Hydra override


def run_case(name: str, args: list[str], base: Path, study: Path) -> subprocess.CompletedProcess:
    folder = case_folder(base, name)
    env = {**os.environ, "DELTACL_CACHE": str(folder / "cache"), "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    args = [a.format(study=study) for a in args]
    return subprocess.run(
        [sys.executable, "-m", "deltacl", f"hydra.run.dir={folder / 'run'}", "progress=false", "logger=none", *args],
        capture_output=True, text=True, env=env, timeout=300,
    )


#: more of the same kind, run by the slow variant only (each case is an interpreter start, ~3 s)
SLOW = {"lower band edge above the upper", "M < 0", "lambda < 0 (rlsc)", "bad scenario.orders", "powerline above fs/2", "window not a whole number of samples"}


def run_cases(tmp_path_factory, names: list[str]):
    base = tmp_path_factory.mktemp("config")
    study = base / "study"
    write_folder_study(study, "h5", n_subjects=1)  # 1 kHz files: band_high 600 is impossible
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {name: pool.submit(run_case, name, CASES[name][0], base, study) for name in names}
        return base, {name: f.result() for name, f in futures.items()}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return run_cases(tmp_path_factory, [n for n in CASES if n not in SLOW])


@pytest.fixture(scope="module")
def slow_results(tmp_path_factory):
    return run_cases(tmp_path_factory, sorted(SLOW))


@pytest.mark.parametrize("name", [n for n in CASES if n not in SLOW])
def test_config_error_is_caught_before_any_work(results, name):
    check(results, name)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SLOW))
def test_more_config_errors_are_caught_before_any_work(slow_results, name):
    check(slow_results, name)


def check(results, name: str) -> None:
    base, done = results
    args, status, needles = CASES[name]
    result = done[name]
    output = result.stdout + result.stderr
    assert result.returncode == status, output
    for needle in needles:
        assert needle in output, f"{needle!r} not in:\n{output}"
    assert "Traceback" not in output, output
    folder = case_folder(base, name)
    assert not (folder / "cache").exists(), "synthetic data were generated"
    run = folder / "run"
    assert not (run / "parts").exists() and not (run / "config.yaml").exists() and not (run / "results.csv").exists()
    if status == 2:
        assert result.stderr.startswith("deltacl: error: "), result.stderr
