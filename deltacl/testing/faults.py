"""Bad input: every fault case of every loader, and what running one gave.

:data:`FAULTS` is the table of the three loader modules (DELTA, flexemg, the folder format in
HDF5 and NPZ): each loader x truncated / corrupt files, wrong names, shapes and dtypes, NaN /
Inf, labels outside the classes, a class missing on a day, too few repetitions, fs / mains
missing or inconsistent, a window longer than a repetition. :func:`run_fault` writes one case
and loads it (or runs the whole :func:`~deltacl.scenarios.runner.run_study`); the case is
``ok`` when it ended in one :class:`~deltacl.errors.DeltaclError` of the expected type naming
the file and the field, raised by deltacl (no chained numpy/h5py/scipy traceback), with no
``results.csv`` / ``summary.json`` left. ``tests/reliability/test_bad_input.py`` requires every
case ``ok``; ``python -m deltacl.reliability`` counts them per loader.
"""

from __future__ import annotations

import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

from deltacl.errors import DeltaclError
from deltacl.testing import bad_delta, bad_flexemg, bad_folder
from deltacl.testing.fault_case import Built, Fault, raised_cleanly
from deltacl.testing.fixtures import chain

FAULTS: list[Fault] = [*bad_delta.FAULTS, *bad_flexemg.FAULTS, *bad_folder.FAULTS]


@dataclass
class Outcome:
    """What one fault case gave.

    Attributes:
        status: ``refused`` (a DeltaclError), ``escaped`` (any other exception) or
            ``accepted`` (the study ran: the fault went unnoticed).
        error: the exception, if any.
        right_type: the error is the fault's expected DeltaclError subclass.
        names_file, names_field: the message names the file and the field.
        clean: raised by deltacl code with no chained exception (no numpy/h5py traceback).
        partial: ``results.csv`` or ``summary.json`` was written.
    """

    fault: Fault
    status: str
    error: BaseException | None
    right_type: bool = False
    names_file: bool = False
    names_field: bool = False
    clean: bool = False
    partial: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "refused" and self.right_type and self.names_file and self.names_field and self.clean and not self.partial

    def describe(self) -> str:
        checks = {"type": self.right_type, "file": self.names_file, "field": self.names_field, "clean": self.clean, "no partial": not self.partial}
        failed = [k for k, v in checks.items() if not v]
        return f"{self.fault.id}: {self.status} {type(self.error).__name__ if self.error else ''}: {self.error} (failed: {failed})"


def run_fault(f: Fault, workdir: Path, study: bool | None = None) -> Outcome:
    """Write the case under ``workdir`` and load it (see :class:`Outcome`).

    Args:
        study: run the whole study (``run_study``) rather than only load every subject;
            default: for the faults only a study can detect (``level == "study"``).
    """
    from deltacl.learners.rlsc import RLSC
    from deltacl.scenarios.days import DaysScenario
    from deltacl.scenarios.runner import StudyConfig, run_study

    data, run_dir = workdir / "data", workdir / "run"
    error: BaseException | None = None
    built: Built | None = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dead-channel and extra-column warnings are not the point here
        try:
            built = f.build(data)
            dataset = built.make_dataset()
            if study or (study is None and f.level == "study"):
                scenario = DaysScenario(**{"settings": ("incremental",), **built.scenario})
                config = StudyConfig(learner_cls=RLSC, progress=False, checkpoints=False)
                run_study(dataset, chain(**built.chain), lambda: RLSC(lam=0.1), scenario, run_dir, config)
            else:
                for subject in dataset.subjects():
                    dataset.load_subject(subject)
            status = "accepted"
        except DeltaclError as exc:
            status, error = "refused", exc
        except Exception as exc:  # noqa: BLE001 - that is what is measured
            status, error = "escaped", exc
    out = Outcome(f, status, error, partial=(run_dir / "results.csv").exists() or (run_dir / "summary.json").exists())
    if isinstance(error, DeltaclError):
        message = str(error)
        path = built.path if built is not None else None
        out.right_type = type(error) is f.error
        out.names_field = (getattr(error, "field", None) == f.field) or (getattr(error, "key", None) == f.field)
        out.names_file = path is None or str(path) in message
        out.clean = raised_cleanly(error)
    return out


def run_faults(workdir: Path, faults: list[Fault] | None = None, study: bool | None = None) -> list[Outcome]:
    outcomes = []
    for i, f in enumerate(FAULTS if faults is None else faults):
        case_dir = workdir / f"case{i:03d}"
        outcomes.append(run_fault(f, case_dir, study))
        shutil.rmtree(case_dir, ignore_errors=True)
    return outcomes

