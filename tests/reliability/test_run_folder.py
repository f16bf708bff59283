"""Run folder / resume (issue 11): every case of :mod:`deltacl.testing.runs` must be clean.

Clean means: a refusal with one ``deltacl: error:`` line naming the key or path and the cause,
before any work and with nothing half-written; or the correct result (a resume that recomputes
nothing, every subject's rows, per-day means over ragged days). The cases share one work folder,
so the tiny synthetic data are generated once.
"""

from __future__ import annotations

import os

import pytest

from deltacl.testing.runs import CLEAN, cases, run_case
from deltacl.scenarios.run_folder import RunFolderError, RunFolderLock, check_fingerprint, differences, remove_stale_temps
from deltacl.scenarios.store import UnitKey

FAMILIES = ("Re-run with other settings", "Colliding subject names", "Ragged days", "Disk full / unwritable", "Concurrent runs")
#: real command starts (an interpreter each, ~5 s): the slow run only
SLOW = {"the command twice at once"}
CASES = [c for c in cases() if c.family in FAMILIES]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("run-folder")


@pytest.mark.parametrize("case", [pytest.param(c, id=c.name, marks=[pytest.mark.slow] if c.name in SLOW else []) for c in CASES])
def test_case_is_clean(case, workdir):
    outcome = run_case(case, workdir)
    assert outcome.status == CLEAN, f"{outcome.status}: {outcome.detail}"


def test_part_names_are_injective_and_keep_plain_names():
    subjects = ["P01", "Jörg", "Jürg", "P 1", "P_1", "P%201", "a__b", "a", "ü" * 3]
    names = [UnitKey(s, "0-1-2", "batch", "rlsc").filename() for s in subjects]
    assert len(set(names)) == len(names)
    assert names[0] == "P01__0-1-2__batch__rlsc.csv"
    assert all("/" not in n and " " not in n for n in names)


def test_fingerprint_names_every_differing_key_and_ignores_run_only_keys(tmp_path):
    base = {"learner": {"lam": 1.0, "_target_": "x"}, "seed": 0, "progress": False, "logger": {"enabled": False}, "export": {"n_vote": 5}}
    check_fingerprint(tmp_path, base)
    (tmp_path / "results.csv").write_text("header\n")
    check_fingerprint(tmp_path, {**base, "progress": True, "logger": {"enabled": True}, "export": {"n_vote": 3}})
    with pytest.raises(RunFolderError) as caught:
        check_fingerprint(tmp_path, {**base, "learner": {"lam": 1000.0, "_target_": "x"}, "checkpoints": False})
    message = str(caught.value)
    assert "learner.lam: 1.0 -> 1000.0" in message and "checkpoints: '<absent>' -> False" in message and "hydra.run.dir" in message


def test_differences_are_dotted_paths():
    assert differences({"a": {"b": 1, "c": [1, 2]}}, {"a": {"b": 2, "c": [1, 2]}}) == ["a.b: 1 -> 2"]


def test_lock_is_reentrant_in_one_process(tmp_path):
    with RunFolderLock(tmp_path), RunFolderLock(tmp_path):
        assert (tmp_path / ".lock").read_text() == str(os.getpid())


def test_temp_files_without_a_pid_are_left_alone(tmp_path):
    odd = tmp_path / ".results.csv.tmp"
    odd.write_text("x")
    assert remove_stale_temps(tmp_path) == [] and odd.exists()
