"""Run-folder and config-value cases of the reliability harness (issue 11), as a hostile user tries them.

Each :class:`Case` runs the application (in-process through :func:`deltacl.app.run_reporting`,
or as the real command where the process boundary is the point: Hydra's folder creation, a
file-size limit, two processes in one folder) and classifies what happened:

* ``clean``: the expected outcome: a refusal with one ``deltacl: error:`` line naming the key or
  path and the cause, before any work and leaving nothing half-written; or a correct result
  (resumed, all subjects present, ragged days summarized);
* ``traceback``: an exception other than deltacl's own, or a multi-line / missing message;
* ``silent wrong``: exit 0 where a refusal was due, or a result that is not what it claims.

``tests/reliability/test_run_folder.py`` and ``test_config_values.py`` run every case and
require ``clean``; ``python -m deltacl.reliability`` counts them per family.
"""

from __future__ import annotations

import contextlib
import errno
import inspect
import io
import json
import math
import os
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

#: the small study of the issue's repros (3 days at 1 kHz, 4 repetitions of 0.5 s)
TINY = [
    "+scenario=days",
    "dataset.n_days=3",
    "dataset.fs=1000.0",
    "dataset.repetition_s=0.5",
    "dataset.n_repetitions=4",
    "preprocessing.chain.band_high=450.0",
    "learner=rlsc",
    "logger=none",
    "progress=false",
]
CLEAN, TRACEBACK, SILENT = "clean", "traceback", "silent wrong"


@dataclass
class Outcome:
    case: str
    family: str
    status: str
    detail: str = ""


@dataclass
class Case:
    family: str
    name: str
    run: Callable[[Path], tuple[str, str]]  # workdir -> (status, detail)


@dataclass
class AppResult:
    rc: int
    stderr: str
    summary: dict | None = None

    @property
    def error_lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip() and not line.startswith("warning")]


def compose(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from deltacl.app import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=overrides)


def run_app(run_dir: Path, overrides: list[str], cache: Path | None, base: list[str] = TINY) -> AppResult:
    """The app in this process: exit status 0 / 2 and stderr, or a ``traceback`` (rc 1).

    ``cache``: the synthetic data's folder (``None``: a dataset without one, e.g. ``folder``).
    """
    import warnings

    import deltacl.app

    run_reporting = getattr(deltacl.app, "run_reporting", None) or _report  # _report: the app before run_reporting existed
    err = io.StringIO()
    run_dir.mkdir(parents=True, exist_ok=True)  # Hydra creates the run folder before the app runs
    try:
        cfg = compose([*base, *([] if cache is None else [f"dataset.cache_dir={cache}"]), *overrides])
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = run_reporting(cfg, run_dir)
    except BaseException:  # noqa: BLE001 - what escapes is the finding
        return AppResult(1, err.getvalue() + traceback.format_exc())
    summary = run_dir / "summary.json"
    return AppResult(rc, err.getvalue(), json.loads(summary.read_text()) if rc == 0 and summary.is_file() else None)


def _report(cfg, run_dir: Path) -> int:
    """What ``_main`` of the app did before :func:`deltacl.app.run_reporting` (for comparisons
    against older code): a DeltaclError, a refused component or a config error is rc 2."""
    from hydra.errors import InstantiationException
    from omegaconf.errors import OmegaConfBaseException

    from deltacl.app import run
    from deltacl.errors import DeltaclError

    try:
        run(cfg, run_dir)
    except DeltaclError as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        return 2
    except InstantiationException as exc:
        cause = exc.__cause__ or exc
        if isinstance(cause, DeltaclError | ValueError | TypeError):
            print(f"deltacl: error: {cause}", file=sys.stderr)
            return 2
        raise
    except OmegaConfBaseException as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        return 2
    return 0


def run_cli(args: list[str], cache: Path, timeout: float = 300, preexec: Callable[[], None] | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "DELTACL_CACHE": str(cache), "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    return subprocess.run([sys.executable, "-m", "deltacl", *TINY, *args], capture_output=True, text=True, env=env, timeout=timeout, preexec_fn=preexec)


def refusal(rc: int, stderr: str, must: list[str]) -> tuple[str, str]:
    """Classify a run that must be refused: rc 2, one ``deltacl: error:`` line holding ``must``."""
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith("warning")]
    if "Traceback" in stderr or rc not in (0, 2):
        return TRACEBACK, stderr[-600:]
    if rc == 0:
        return SILENT, "exit 0"
    if len(lines) != 1 or not lines[0].startswith("deltacl: error:"):
        return TRACEBACK, f"{len(lines)} lines: {stderr[-400:]}"
    missing = [m for m in must if m not in lines[0]]
    return (CLEAN, lines[0]) if not missing else (SILENT, f"message lacks {missing}: {lines[0]}")


def temp_files(run_dir: Path) -> list[Path]:
    return sorted(p for p in run_dir.rglob(".*.tmp")) if run_dir.exists() else []


def result_rows(run_dir: Path) -> list[tuple[str, ...]]:
    import csv

    path = run_dir / "results.csv"
    with open(path, newline="", encoding="utf-8") as f:
        return [tuple(r) for r in csv.reader(f)]


# ======================================================================= run folder / resume
def _finished(workdir: Path, name: str, overrides: list[str] = ()) -> tuple[Path, Path, AppResult]:
    run_dir, cache = workdir / name, workdir / "cache"
    first = run_app(run_dir, list(overrides), cache)
    if first.rc != 0:
        raise RuntimeError(f"the first run in {run_dir} failed: {first.stderr[-800:]}")
    return run_dir, cache, first


def rerun_other_settings(workdir: Path) -> tuple[str, str]:
    """lam 1 then lam 1000 + normalization=day in one folder: refused naming both keys, rows kept."""
    run_dir, cache, _ = _finished(workdir, "other-settings", ["learner.lam=1"])
    before = result_rows(run_dir)
    second = run_app(run_dir, ["learner.lam=1000", "preprocessing.normalization=day"], cache)
    status, detail = refusal(second.rc, second.stderr, ["learner.lam: 1 -> 1000", "preprocessing.normalization: 'calibration' -> 'day'", "hydra.run.dir"])
    if status == CLEAN and result_rows(run_dir) != before:
        return SILENT, "results.csv changed"
    return status, detail


def rerun_other_seed(workdir: Path) -> tuple[str, str]:
    run_dir, cache, _ = _finished(workdir, "other-seed")
    second = run_app(run_dir, ["seed=1"], cache)
    return refusal(second.rc, second.stderr, ["seed: 0 -> 1", "delete"])


def rerun_run_only_keys(workdir: Path) -> tuple[str, str]:
    """progress / logger / export do not change results: the run resumes (nothing recomputed)."""
    run_dir, cache, first = _finished(workdir, "run-only")
    parts = {p.name: p.stat().st_mtime_ns for p in (run_dir / "parts").glob("*.csv")}
    second = run_app(run_dir, ["progress=true", "export.n_vote=3"], cache)
    if second.rc != 0:
        return (TRACEBACK if second.rc == 1 else SILENT), second.stderr[-400:]
    now = {p.name: p.stat().st_mtime_ns for p in (run_dir / "parts").glob("*.csv")}
    if now != parts:
        return SILENT, "parts recomputed or changed"
    return CLEAN, f"resumed, {len(parts)} parts untouched"


def rerun_finished_keeps_summary(workdir: Path) -> tuple[str, str]:
    """A finished run re-run: summary.json keeps its hyperparameters and timings."""
    run_dir, cache, first = _finished(workdir, "finished")
    second = run_app(run_dir, [], cache)
    if second.rc != 0:
        return TRACEBACK, second.stderr[-400:]
    a, b = first.summary, second.summary
    if not b["hyperparameters"] or b["hyperparameters"] != a["hyperparameters"]:
        return SILENT, f"hyperparameters {a['hyperparameters']} -> {b['hyperparameters']}"
    if not b["timings"] or b["timings"] != a["timings"]:
        return SILENT, f"timings {a['timings']} -> {b['timings']}"
    if b["settings"] != a["settings"] or b["rows"] != a["rows"]:
        return SILENT, "settings or rows differ"
    return CLEAN, f"hyperparameters {b['hyperparameters']}, timings of {len(b['timings'])} settings kept"


def old_format_folder(workdir: Path) -> tuple[str, str]:
    """A folder with parts but no fingerprint (an earlier deltacl): refused, not mixed."""
    run_dir, cache, _ = _finished(workdir, "old-format")
    (run_dir / "fingerprint.json").unlink()
    second = run_app(run_dir, [], cache)
    return refusal(second.rc, second.stderr, ["fingerprint.json", "format 1", "hydra.run.dir"])


# ---------------------------------------------------------------- subjects and days from files
def write_subjects(root: Path, days: dict[str, int]) -> Path:
    """A folder-format study: ``days[subject]`` day files per subject (small 1 kHz fakes)."""
    from deltacl.reliability import folder_arrays, write_folder_day

    for s, (subject, n) in enumerate(days.items()):
        for d in range(n):
            write_folder_day(root / subject / f"day{d + 1}.h5", folder_arrays(10 * s + d))
    return root


FOLDER = ["+scenario=days", "dataset=folder", "preprocessing.chain.band_high=450.0", "learner=rlsc", "logger=none", "progress=false"]


def colliding_subjects(workdir: Path) -> tuple[str, str]:
    """Jörg / Jürg and P 1 / P_1: four subjects, four sets of parts, original ids in the rows."""
    subjects = {"Jörg": 3, "Jürg": 3, "P 1": 3, "P_1": 3}
    root = write_subjects(workdir / "colliding-data", subjects)
    run_dir = workdir / "colliding"
    result = run_app(run_dir, [f"dataset.root={root}"], None, base=FOLDER)
    if result.rc != 0:
        return (TRACEBACK if result.rc == 1 else SILENT), result.stderr[-400:]
    rows = result_rows(run_dir)[1:]
    seen = sorted({r[0] for r in rows})
    parts = len(list((run_dir / "parts").glob("*.csv")))
    per_subject = {s: sum(r[0] == s for r in rows) for s in subjects}
    if seen != sorted(subjects) or parts != 4 * 3 or len(set(per_subject.values())) != 1:
        return SILENT, f"subjects {seen}, {parts} parts, rows {per_subject}"
    return CLEAN, f"{parts} parts, {len(rows)} rows, subjects {seen}"


def ragged_days(workdir: Path) -> tuple[str, str]:
    """Subjects with 3 and 4 days: per-day means over the streams that have that day."""
    root = write_subjects(workdir / "ragged-data", {"A": 3, "B": 4})
    run_dir = workdir / "ragged"
    result = run_app(run_dir, [f"dataset.root={root}"], None, base=FOLDER)
    if result.rc != 0:
        return (TRACEBACK if result.rc == 1 or "Traceback" in result.stderr else SILENT), result.stderr[-400:]
    inc = result.summary["settings"]["incremental"]
    rows = [r for r in result_rows(run_dir)[1:] if r[2] == "incremental" and r[0] == "B" and r[5] == "3" and r[8] == "3"]
    day4 = sum(float(r[10]) for r in rows) / len(rows)
    if len(inc["per_day"]) != 4 or inc["per_day_streams"] != [2, 2, 2, 1] or not math.isclose(inc["per_day"][3], day4, abs_tol=1e-12):
        return SILENT, f"per_day {inc['per_day']}, streams {inc.get('per_day_streams')}, B day 4 {day4}"
    return CLEAN, f"per_day over {inc['per_day_streams']} streams"


# -------------------------------------------------------------------------------- I/O faults
@contextlib.contextmanager
def fault_on_fsync(match: str, code: int = errno.ENOSPC):
    """``os.fsync`` of a file whose path contains ``match`` raises ``OSError(code)``: the disk
    fills up exactly when that file is written (a deferred-allocation file system reports it at
    fsync)."""
    real = os.fsync

    def fsync(fd: int) -> None:
        if match in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(code, os.strerror(code))
        real(fd)

    os.fsync = fsync
    try:
        yield
    finally:
        os.fsync = real


#: a file of each kind a run writes, by a substring of its temp file's path
WRITES = {
    "fingerprint": "fingerprint.json",
    "config.yaml": ".config.yaml.",
    "kpca sample": "/kpca/",
    "checkpoint": "/checkpoints/",
    "timings": "/timings/",
    "part": "/parts/.",
    "results.csv": ".results.csv.",
    "summary.json": ".summary.json.",
}


def disk_full(kind: str) -> Callable[[Path], tuple[str, str]]:
    def case(workdir: Path) -> tuple[str, str]:
        run_dir, cache = workdir / f"enospc-{kind.replace(' ', '-').replace('.', '-')}", workdir / "cache"
        with fault_on_fsync(WRITES[kind]):
            result = run_app(run_dir, [], cache)
        status, detail = refusal(result.rc, result.stderr, ["No space left on device", "ENOSPC", str(run_dir)])
        left = temp_files(run_dir)
        if status == CLEAN and left:
            return SILENT, f"temp files left: {left}"
        again = run_app(run_dir, [], cache)  # the disk has room again: the run completes
        if status == CLEAN and again.rc != 0:
            return SILENT, f"the rerun after the fault failed: {again.stderr[-300:]}"
        if status == CLEAN and result_rows(run_dir) != result_rows(reference_run(workdir)):
            return SILENT, "rows after the rerun differ from an uninterrupted run"
        return status, detail

    return case


def reference_run(workdir: Path) -> Path:
    run_dir = workdir / "reference"
    if not (run_dir / "summary.json").is_file():
        _finished(workdir, "reference")
    return run_dir


def run_dir_is_a_file(workdir: Path) -> tuple[str, str]:
    target = workdir / "a-file"
    target.write_text("not a folder")
    proc = run_cli([f"hydra.run.dir={target}"], workdir / "cache-file")
    return refusal(proc.returncode, proc.stderr, ["hydra.run.dir", str(target), "is a file"])


def run_dir_under_a_file(workdir: Path) -> tuple[str, str]:
    target = workdir / "b-file"
    target.write_text("not a folder")
    proc = run_cli([f"hydra.run.dir={target}/run"], workdir / "cache-file")
    return refusal(proc.returncode, proc.stderr, ["hydra.run.dir", f"{target}/run", "a file"])


def parts_is_a_file(workdir: Path) -> tuple[str, str]:
    """A file where the run's ``parts/`` folder should be (in-process: Hydra made the run folder)."""
    run_dir = workdir / "parts-file"
    run_dir.mkdir(parents=True)
    (run_dir / "parts").write_text("in the way")
    result = run_app(run_dir, [], workdir / "cache")
    return refusal(result.rc, result.stderr, [str(run_dir / "parts")])


def read_only_folder(workdir: Path) -> tuple[str, str]:
    """Every new file in the run folder refused with EROFS (root ignores chmod, so ``open`` is patched)."""
    import builtins

    run_dir = workdir / "read-only"
    run_dir.mkdir(parents=True)
    real_open, real_os_open = builtins.open, os.open

    def deny(path: object) -> None:
        if str(run_dir) in str(path):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def fake_open(file, mode="r", *a, **k):
        if any(c in mode for c in "wax+"):
            deny(file)
        return real_open(file, mode, *a, **k)

    def fake_os_open(path, flags, *a, **k):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            deny(path)
        return real_os_open(path, flags, *a, **k)

    builtins.open, os.open = fake_open, fake_os_open
    try:
        result = run_app(run_dir, [], workdir / "cache")
    finally:
        builtins.open, os.open = real_open, real_os_open
    return refusal(result.rc, result.stderr, ["Read-only file system", str(run_dir)])


def file_size_limit(workdir: Path) -> tuple[str, str]:
    """A real write failure, no root tricks: the real command under RLIMIT_FSIZE = 64 KiB (the
    kpca sample is larger): EFBIG from the kernel; one line, no temp file, no partial file."""
    import resource

    cache = workdir / "cache"
    reference_run(workdir)  # generates the data with no limit
    run_dir = workdir / "fsize"

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    proc = run_cli([f"hydra.run.dir={run_dir}", f"dataset.cache_dir={cache}"], cache, preexec=limit)
    status, detail = refusal(proc.returncode, proc.stderr, ["File too large", str(run_dir / "kpca")])
    if status == CLEAN and (temp_files(run_dir) or list((run_dir / "kpca").glob("*.pt"))):
        return SILENT, f"left behind: {temp_files(run_dir)} {list((run_dir / 'kpca').glob('*'))}"
    return status, detail


# ------------------------------------------------------------------------------ concurrency
HOLD_LOCK = "import sys, time; from deltacl.scenarios.run_folder import RunFolderLock; RunFolderLock(sys.argv[1]).acquire(); print('locked', flush=True); time.sleep(120)"


@contextlib.contextmanager
def lock_held_by_child(run_dir: Path):
    child = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(run_dir)], stdout=subprocess.PIPE, text=True)
    try:
        if child.stdout.readline().strip() != "locked":
            raise RuntimeError("the child could not take the lock")
        yield child.pid
    finally:
        child.kill()
        child.wait()


def second_process_refused(workdir: Path) -> tuple[str, str]:
    run_dir = workdir / "locked"
    with lock_held_by_child(run_dir) as pid:
        result = run_app(run_dir, [], workdir / "cache")
    status, detail = refusal(result.rc, result.stderr, [f"in use by process {pid}", str(run_dir)])
    if status == CLEAN and (run_dir / "parts").exists():
        return SILENT, "work started in a locked folder"
    return status, detail


def stale_lock_taken_over(workdir: Path) -> tuple[str, str]:
    """The lock file of a killed run (its pid dead, no flock held): the next run takes it over."""
    run_dir = workdir / "stale"
    with lock_held_by_child(run_dir):
        pass  # killed: the file keeps its dead pid
    result = run_app(run_dir, [], workdir / "cache")
    if result.rc != 0:
        return (TRACEBACK if result.rc == 1 else SILENT), result.stderr[-300:]
    if (run_dir / ".lock").read_text() != str(os.getpid()):
        return SILENT, "the lock file does not name the new owner"
    return CLEAN, "completed after a dead owner"


def live_temp_files_kept(workdir: Path) -> tuple[str, str]:
    """``ResultStore()`` deletes temp files of dead pids and its own, never a live writer's."""
    from deltacl.scenarios.store import ResultStore

    parts = workdir / "temps" / "parts"
    parts.mkdir(parents=True)
    writer = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])  # a live process (another writer)
    try:
        dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
        files = {who: parts / f".P01__0-1-2__batch__rlsc.csv.{pid}.tmp" for who, pid in (("live", writer.pid), ("dead", dead), ("own", os.getpid()))}
        for f in files.values():
            f.write_text("partial")
        ResultStore(parts.parent)
        kept = {who: f.exists() for who, f in files.items()}
    finally:
        writer.kill()
        writer.wait()
    if kept != {"live": True, "dead": False, "own": False}:
        return SILENT, f"kept {kept}"
    return CLEAN, "live kept, dead and own removed"


def two_commands_at_once(workdir: Path) -> tuple[str, str]:
    """The real command twice in one folder at the same time: one runs, the other refuses."""
    run_dir, cache = workdir / "concurrent", workdir / "cache"
    reference = reference_run(workdir)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    cmd = [sys.executable, "-m", "deltacl", *TINY, f"hydra.run.dir={run_dir}", f"dataset.cache_dir={cache}"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    ok = [r for r in results if r[0] == 0]
    refused = [r for r in results if r[0] != 0]
    if len(ok) == 2:  # the second started after the first finished: a resume, also correct
        return (CLEAN, "ran one after the other") if result_rows(run_dir) == result_rows(reference) else (SILENT, "rows differ")
    if len(ok) != 1:
        return TRACEBACK, str(results)[-400:]
    status, detail = refusal(refused[0][0], refused[0][1], ["in use by process"])
    if status == CLEAN and result_rows(run_dir) != result_rows(reference):
        return SILENT, "rows of the run differ from the reference"
    return status, detail


# ============================================================================= config values
def refused_up_front(overrides: list[str], must: list[str]) -> Callable[[Path], tuple[str, str]]:
    """A config refused before any work: one line, no data generated, no run folder content."""

    def case(workdir: Path) -> tuple[str, str]:
        tag = f"{abs(hash(tuple(overrides))):x}"
        run_dir, cache = workdir / f"refused-{tag}", workdir / f"cache-{tag}"
        result = run_app(run_dir, overrides, cache)
        status, detail = refusal(result.rc, result.stderr, must)
        if status == CLEAN and (cache.exists() or (run_dir / "parts").exists()):
            return SILENT, "work started before the refusal"
        return status, detail

    return case


ORDER_CASES = {
    "duplicate orders": (["scenario.orders=[[0,1,2],[0,1,2]]"], ["scenario.orders", "distinct"]),
    "empty orders": (["scenario.orders=[]"], ["scenario.orders", "at least one"]),
    "order with a repeated day": (["scenario.orders=[[0,1,1]]"], ["scenario.orders", "permutation"]),
    "order with an unknown day": (["scenario.orders=[[0,1,3]]"], ["scenario.orders", "permutation"]),
    "order shorter than the days": (["scenario.orders=[[0,1]]"], ["scenario.orders", "dataset.n_days = 3"]),
    "orders of two lengths": (["scenario.orders=[[0,1,2],[0,1]]"], ["scenario.orders", "one length"]),
    "orders not nested": (["scenario.orders=[0,1,2]"], ["scenario.orders", "day orders"]),
}

EXPORT_CASES = {
    "export.dtype=float16": (["export.enabled=true", "export.dtype=float16"], ["export.dtype", "float32", "float64"]),
    "export.dtype=foo": (["export.enabled=true", "export.dtype=foo"], ["export.dtype", "'foo'"]),
    "export.n_vote=0": (["export.enabled=true", "export.n_vote=0"], ["export.n_vote", "[1, 1000]"]),
    "export.n_vote=2.5": (["export.enabled=true", "export.n_vote=2.5"], ["export.n_vote"]),
    "export.setting=joint": (["export.enabled=true", "export.setting=joint"], ["export.setting", "incremental"]),
    "export.setting not run": (["export.enabled=true", "export.setting=batch", "scenario.settings=[incremental]"], ["export.setting", "scenario.settings"]),
    "export of a kNN": (["export.enabled=true", "learner=knn"], ["export.enabled", "RLSC-family"]),
}

MEMORY_CASES = {
    "rf_svm M = 10^7": (["learner=rf_svm", "learner.n_features=10000000"], ["learner.n_features", "GiB", "10000000"]),
}

CLI_HYPERPARAMETERS = {
    "learner.lam=inf (rlsc)": (["learner.lam=inf"], ["learner.lam"]),
    "learner.gamma=inf (rf_rlsc)": (["learner=rf_rlsc", "learner.gamma=inf"], ["learner.gamma"]),
    "learner.C=nan (rf_svm)": (["learner=rf_svm", "learner.C=nan"], ["learner.C", "finite"]),
}

#: numeric constructor arguments for which 0 is a valid value (the rest must be > 0 or >= 1)
ZERO_ALLOWED = {"seed", "validation_fraction", "weight_decay", "min_delta", "update_epochs", "update_max_iter", "shrinkage", "rank_one_below"}


def numeric_hyperparameters(cls) -> list[str]:
    """Constructor arguments annotated ``int`` / ``float`` (optional or not), bools excluded."""
    out = []
    for name, param in inspect.signature(cls.__init__).parameters.items():
        note = str(param.annotation)
        if name != "self" and ("int" in note or "float" in note) and "bool" not in note:
            out.append(name)
    return out


def bad_values(name: str) -> list[float]:
    values = [math.inf, -math.inf, math.nan, -1.0]
    return values if name in ZERO_ALLOWED else [*values, 0.0]


def hyperparameter_cases() -> list[tuple[str, str, float]]:
    """``(learner, argument, bad value)`` for every registered learner's numeric arguments."""
    from deltacl.learners import registry

    return [(lname, arg, v) for lname, cls in registry().items() for arg in numeric_hyperparameters(cls) for v in bad_values(arg)]


def construct_refused(learner: str, arg: str, value: float) -> tuple[str, str]:
    """Constructing the learner with ``arg=value`` must raise a ValueError (a ConfigError is
    one; the app turns either into one ``deltacl: error:`` line) that names ``arg``."""
    from deltacl.learners import registry

    try:
        registry()[learner](**{arg: value})
    except ValueError as exc:
        return (CLEAN, str(exc)) if arg in str(exc) else (SILENT, f"message does not name {arg}: {exc}")
    except Exception as exc:  # noqa: BLE001 - an OverflowError from int(inf), ...: a traceback in the CLI
        return (TRACEBACK, f"{type(exc).__name__}: {exc}")
    return SILENT, "accepted"


def estimate_refused(learner_cls: type, n_features: int) -> Callable[[Path], tuple[str, str]]:
    """The memory check alone (DELTA sizes), for a learner whose real run would allocate the
    memory it lacks before failing (not run on a shared machine)."""

    def case(workdir: Path) -> tuple[str, str]:
        from deltacl.errors import ConfigError
        from deltacl.learners.memory import check_memory

        try:
            check_memory(learner_cls(n_features=n_features), 64, 3108)
        except ConfigError as exc:
            ok = exc.key == "learner.n_features" and "GiB" in str(exc)
            return (CLEAN, str(exc)) if ok else (SILENT, f"names {exc.key}: {exc}")
        return SILENT, "estimate fits: the run would allocate until it fails"

    return case


def cases() -> list[Case]:
    """Every case, by family (the order of the harness table)."""
    out = [
        Case("Re-run with other settings", "learner.lam and preprocessing.normalization changed", rerun_other_settings),
        Case("Re-run with other settings", "seed changed", rerun_other_seed),
        Case("Re-run with other settings", "run-only keys changed (progress, export)", rerun_run_only_keys),
        Case("Re-run with other settings", "finished run re-run: summary kept", rerun_finished_keeps_summary),
        Case("Re-run with other settings", "folder of an earlier deltacl (no fingerprint)", old_format_folder),
        Case("Colliding subject names", "Jörg / Jürg and P 1 / P_1", colliding_subjects),
        Case("Ragged days", "subjects with 3 and 4 days", ragged_days),
    ]
    out += [Case("Duplicate / empty orders", name, refused_up_front(o, m)) for name, (o, m) in ORDER_CASES.items()]
    out += [Case("Non-finite hyperparameters", name, refused_up_front(o, m)) for name, (o, m) in CLI_HYPERPARAMETERS.items()]
    out += [Case("Export settings", name, refused_up_front(o, m)) for name, (o, m) in EXPORT_CASES.items()]
    out += [Case("Learner memory", name, refused_up_front(o, m)) for name, (o, m) in MEMORY_CASES.items()]
    from deltacl.learners import RFRLSC

    out.append(Case("Learner memory", "rf_rlsc M = 10^7 (estimate only)", estimate_refused(RFRLSC, 10_000_000)))
    out += [Case("Disk full / unwritable", f"ENOSPC writing the {kind}", disk_full(kind)) for kind in WRITES]
    out += [
        Case("Disk full / unwritable", "hydra.run.dir is a file", run_dir_is_a_file),
        Case("Disk full / unwritable", "hydra.run.dir under a file", run_dir_under_a_file),
        Case("Disk full / unwritable", "a file where parts/ should be", parts_is_a_file),
        Case("Disk full / unwritable", "read-only run folder (EROFS)", read_only_folder),
        Case("Disk full / unwritable", "real EFBIG (RLIMIT_FSIZE 64 KiB)", file_size_limit),
        Case("Concurrent runs", "second process while the lock is held", second_process_refused),
        Case("Concurrent runs", "stale lock of a dead pid", stale_lock_taken_over),
        Case("Concurrent runs", "temp files of live / dead / own pids", live_temp_files_kept),
        Case("Concurrent runs", "the command twice at once", two_commands_at_once),
    ]
    return out


def run_case(case: Case, workdir: Path) -> Outcome:
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        status, detail = case.run(workdir)
    except Exception:  # noqa: BLE001 - the harness itself must report, not stop
        status, detail = TRACEBACK, traceback.format_exc()[-600:]
    return Outcome(case.name, case.family, status, detail)


def run_all(workdir: Path, log: Callable[[str], None] = print) -> tuple[list[Outcome], list[Outcome], float]:
    """Every case and every hyperparameter construction; returns both outcome lists and the seconds."""
    started = time.perf_counter()
    outcomes = [run_case(c, workdir) for c in cases()]
    constructions = [Outcome(f"{lname}({arg}={v})", "Non-finite hyperparameters", *construct_refused(lname, arg, v)) for lname, arg, v in hyperparameter_cases()]
    for o in outcomes + constructions:
        if o.status != CLEAN:
            log(f"NOT CLEAN [{o.family}] {o.case}: {o.status}: {o.detail}")
    return outcomes, constructions, time.perf_counter() - started
