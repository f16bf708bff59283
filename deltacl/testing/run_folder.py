"""Run-folder cases of the reliability harness (issue 11): re-runs, subject names, days, I/O, locks.

* **re-run with other settings**: a finished folder re-run with another learner setting, seed or
  an earlier deltacl's layout is refused naming every differing key; run-only keys resume;
* **colliding subject names** (``Jörg`` / ``Jürg``, ``P 1`` / ``P_1``) and **ragged days**
  (3 and 4 days): every subject's rows, per-day means over the streams that have the day;
* **disk full / unwritable**: ENOSPC at the fsync of every kind of file a run writes, a run
  folder that is a file or under one, EROFS, a real EFBIG under ``RLIMIT_FSIZE``: one line, no
  temp file left, and the rerun completes with the rows of an uninterrupted run;
* **concurrent runs**: a held lock refuses a second process, a dead owner's lock is taken over,
  live writers' temp files are kept, the real command twice at once.

Each function takes a work folder and returns ``(status, detail)`` (see
:mod:`deltacl.testing.app_runs`); ``tests/reliability/test_run_folder.py`` requires ``clean``.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Callable

from deltacl.testing.app_runs import CLEAN, SILENT, TINY, TRACEBACK, AppResult, refusal, result_rows, run_app, run_cli, temp_files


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
    from deltacl.testing.fixtures import folder_arrays, write_folder_day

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

