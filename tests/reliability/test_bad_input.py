"""Bad input, systematically: one table of (loader, fault) over DELTA, flexemg and the folder format.

Every case of :data:`deltacl.testing.faults.FAULTS` writes a small two-subject study whose second
subject carries the fault (so the first subject's work is done before the fault is met) and
must end in exactly one :class:`~deltacl.errors.DeltaclError` of the expected subclass that

* names the file (or folder) and the field (or the config key),
* is raised by deltacl itself, with no chained exception: never a traceback from inside
  numpy / h5py / scipy,
* leaves no ``results.csv`` and no ``summary.json``: never a partial result presented as complete.

Faults that only a study can detect (a class missing on a day, too few repetitions for the
split, a window longer than a repetition) run through ``run_study``; the others through the
loader, and once more through ``run_study`` in the slow variant. The existing single cases in
``tests/data/`` stay; this table is the systematic version the README's figures come from.

Known limit (DELTA): the format stores no repetition index; a class block whose length is a
multiple of ``n_repetitions`` is split evenly, so a day that lost whole repetitions of one class
is indistinguishable from one with shorter repetitions (only a non-divisible block is refused).
"""

from __future__ import annotations

from collections import Counter

import pytest

from deltacl.errors import ConfigError, DataFormatError, DeltaclError
from deltacl.testing.faults import FAULTS, run_fault

KINDS = {"truncated", "corrupt", "names", "shape", "dtype", "nonfinite", "labels", "class_missing", "repetitions", "fs_powerline", "window"}


def check(outcome) -> None:
    assert outcome.status == "refused", outcome.describe()
    err = outcome.error
    assert isinstance(err, DeltaclError) and isinstance(err, (DataFormatError, ConfigError))
    assert type(err) is outcome.fault.error, outcome.describe()
    assert outcome.names_field, f"the message does not name the field {outcome.fault.field!r}: {err}"
    assert outcome.names_file, f"the message does not name the file: {err}"
    assert outcome.clean, f"not raised cleanly by deltacl (chained or from a library): {err!r}"
    assert not outcome.partial, "results.csv or summary.json was written"


@pytest.mark.parametrize("fault", FAULTS, ids=[f.id for f in FAULTS])
def test_fault_is_refused_with_one_clear_error(fault, tmp_path):
    check(run_fault(fault, tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("fault", [f for f in FAULTS if f.level == "file"], ids=[f.id for f in FAULTS if f.level == "file"])
def test_file_faults_through_the_whole_study(fault, tmp_path):
    check(run_fault(fault, tmp_path, study=True))


def test_the_table_covers_every_loader_and_fault_family():
    by_loader = {loader: {f.kind for f in FAULTS if f.loader == loader} for loader in ("delta", "flexemg", "folder-h5", "folder-npz")}
    for loader, kinds in by_loader.items():
        assert kinds == KINDS, f"{loader} lacks {KINDS - kinds}"
    assert len({f.id for f in FAULTS}) == len(FAULTS)
    study = Counter(f.loader for f in FAULTS if f.level == "study")  # too few repetitions, a window too long (+ class missing)
    assert min(study.values()) >= 2 and len(study) == 4


def test_study_level_faults_leave_the_first_subjects_parts_but_no_results(tmp_path):
    """The good subject's parts are kept (resumable), but nothing claims to be complete."""
    fault = next(f for f in FAULTS if f.loader == "folder-h5" and f.name == "class missing on a day")
    outcome = run_fault(fault, tmp_path)
    check(outcome)
    parts = sorted(p.name for p in (tmp_path / "run" / "parts").glob("*.csv"))
    assert parts == ["S01__0-1-2__incremental__rlsc.csv"]
    assert not (tmp_path / "run" / "results.csv").exists() and not (tmp_path / "run" / "summary.json").exists()
