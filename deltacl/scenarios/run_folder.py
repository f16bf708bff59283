"""The run folder as a resource: atomic writes, temp files, one owner, one fingerprint.

* **Atomic writes** (:func:`atomic_write_bytes`, :func:`atomic_write_text`,
  :func:`atomic_torch_save`): a temporary file ``.{name}.{pid}.tmp`` beside the target,
  flushed, fsynced, then ``os.replace``. Any ``OSError`` (disk full, a file where a folder
  should be, a read-only file system) removes the temporary file and becomes one
  :class:`RunFolderError` naming the path and the cause: the target is either the old
  complete file or the new complete file, never half of one. ``torch.save`` serializes to
  memory first, so a full disk says "No space left on device", not torch's "unexpected pos".
* **Temp files carry the writer's pid**, so a cleanup removes only those of dead processes
  (:func:`remove_stale_temps`), never a live writer's.
* **One owner** (:class:`RunFolderLock`): an advisory ``fcntl.flock`` on ``<run>/.lock``, which
  holds the owner's pid. The kernel drops the lock when its process dies (even by SIGKILL),
  so a stale lock file of a dead pid is simply taken over; a second live process refuses with
  the owner's pid.
* **A fingerprint** (:func:`check_fingerprint`): everything in the resolved config that
  changes results, stored in ``<run>/fingerprint.json`` on the first run. A later run in the
  same folder with other settings is refused with the differing keys, instead of silently
  resuming with rows of the old settings.

Example:
    >>> import tempfile
    >>> run = Path(tempfile.mkdtemp())
    >>> atomic_write_text(run / "a.txt", "complete")
    >>> sorted(p.name for p in run.iterdir())
    ['a.txt']
    >>> with RunFolderLock(run):
    ...     (run / ".lock").read_text() == str(os.getpid())
    True
    >>> check_fingerprint(run, {"learner": {"lam": 1.0}, "seed": 0})  # first run: stored
    >>> _ = (run / "results.csv").write_text("...")  # the run leaves results
    >>> check_fingerprint(run, {"learner": {"lam": 1000.0}, "seed": 0})
    Traceback (most recent call last):
    ...
    deltacl.scenarios.run_folder.RunFolderError: ... holds results of other settings: learner.lam: 1.0 -> 1000.0; ...
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import json
import os
import re
from pathlib import Path
from typing import Any, Iterator

from deltacl.errors import DeltaclError

#: Top-level config keys that do not change any result row, checkpoint or selection:
#: ``progress`` (a progress bar), ``logger`` (TensorBoard events are a view of the rows),
#: ``export`` (controllers are rebuilt from the checkpoints at the end of every run, whatever
#: was done before), ``hydra`` (where and how Hydra runs the job), ``threads`` (torch's
#: thread count: speed only; likewise ``selection.threads``, :data:`RUN_ONLY_SUBKEYS`) and
#: ``cache`` (the feature cache returns the windows it would compute). ``checkpoints`` is NOT
#: run-only: a resumed run with ``checkpoints=true`` would lack the checkpoints of the units
#: done without them.
RUN_ONLY_KEYS = ("progress", "logger", "export", "hydra", "threads", "cache")
RUN_ONLY_SUBKEYS = (("selection", "threads"),)
#: Version of the run folder's layout (part file names, fingerprint contents). A folder of
#: another version is refused like one of other settings. 2: percent-escaped subject ids in
#: part names (version 1, before the fingerprint existed, mapped ``P 1`` and ``P_1`` to one name).
FOLDER_FORMAT = 2
#: Result settings added after a fingerprint format was fixed, with the value that reproduces
#: the results written before them (a fingerprint without the key means this value, so an old
#: folder resumes with nothing recomputed): dotted key -> neutral value.
ADDED_KEYS: dict[str, Any] = {
    "scenario.self_training.threshold": 0.1, "scenario.self_training.class_cap": 1.0, "scenario.memory_days": None,
    "scenario.prequential.delay": 0, "scenario.prequential.fraction": 1.0, "scenario.prequential.smoothing": 50,
}
FINGERPRINT = "fingerprint.json"
LOCK = ".lock"
_TEMP = re.compile(r"^\..+\.(\d+)\.tmp$")


class RunFolderError(DeltaclError):
    """The run folder cannot be used: unwritable, full, owned by another process, or holding
    results of other settings. The message names the path and the cause."""

    @classmethod
    def from_os(cls, path: Path, exc: OSError, action: str = "write") -> "RunFolderError":
        """``OSError`` -> ``cannot write <path>: No space left on device [ENOSPC]``."""
        name = errno.errorcode.get(exc.errno or 0, "")
        cause = exc.strerror or str(exc)
        where = exc.filename if exc.filename and str(exc.filename) != str(path) else None
        detail = f" ({where})" if where else ""
        return cls(f"cannot {action} {path}{detail}: {cause}" + (f" [{name}]" if name else ""))


# ------------------------------------------------------------------------------ atomic writes
def temp_path(path: Path) -> Path:
    """``dir/.{name}.{pid}.tmp``: the writer's pid tells a cleanup whether it is still alive."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def ensure_folder(folder: Path) -> Path:
    """``mkdir -p`` whose failure (a file in the way, a read-only disk) is a :class:`RunFolderError`."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocking = next((p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()), folder)
        raise RunFolderError(f"cannot create the folder {folder}: {blocking} is a file") from None
    except OSError as exc:
        raise RunFolderError.from_os(folder, exc, "create the folder") from None
    return folder


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` completely or not at all (the old file stays)."""
    path = Path(path)
    ensure_folder(path.parent)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise RunFolderError.from_os(path, exc) from None


def atomic_write_text(path: Path, text: str) -> None:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` to memory, then :func:`atomic_write_bytes` (no partial checkpoint)."""
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temps(folder: Path) -> list[Path]:
    """Delete ``.{name}.{pid}.tmp`` files of this process or of dead processes; returns them.

    Temp files of a live process (another writer) and names without a pid are left alone.
    """
    removed = []
    if not folder.is_dir():
        return removed
    for tmp in folder.glob(".*.tmp"):
        match = _TEMP.match(tmp.name)
        if match is None:
            continue
        pid = int(match.group(1))
        if pid == os.getpid() or not pid_alive(pid):
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            removed.append(tmp)
    return removed


# ------------------------------------------------------------------------------------- lock
_held: dict[Path, list] = {}  # resolved run folder -> [fd, depth]: re-entrant within a process


class RunFolderLock:
    """Exclusive use of a run folder by one process (re-entrant inside that process).

    Raises :class:`RunFolderError` naming the owner's pid when another live process holds it.
    """

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK

    def acquire(self) -> "RunFolderLock":
        key = self.run_dir.resolve()
        if key in _held:
            _held[key][1] += 1
            return self
        ensure_folder(self.run_dir)
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RunFolderError.from_os(self.path, exc, "open the lock file") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunFolderError(
                f"the run folder {self.run_dir} is in use by process {owner} (lock {self.path}); "
                "wait for it to finish, or use another hydra.run.dir"
            ) from None
        pid = str(os.getpid()).encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, pid, 0)
        _held[key] = [fd, 1]
        return self

    def release(self) -> None:
        key = self.run_dir.resolve()
        entry = _held.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] == 0:
            del _held[key]
            os.close(entry[0])  # drops the flock; the file (with a pid now dead or reused) stays

    def __enter__(self) -> "RunFolderLock":
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


# ------------------------------------------------------------------------------ fingerprint
def result_settings(config: dict) -> dict:
    """The resolved config without :data:`RUN_ONLY_KEYS` and :data:`RUN_ONLY_SUBKEYS`.

    >>> result_settings({"seed": 0, "threads": {"default": 1}, "selection": {"name": "fast", "threads": 1}})
    {'seed': 0, 'selection': {'name': 'fast'}}
    """
    out = {k: v for k, v in config.items() if k not in RUN_ONLY_KEYS}
    for group, key in RUN_ONLY_SUBKEYS:
        if isinstance(out.get(group), dict):
            out[group] = {k: v for k, v in out[group].items() if k != key}
    return out


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}} -> {"a.b": 1}`` (lists are values).

    >>> flatten({"learner": {"lam": 1.0}, "seed": 0})
    {'learner.lam': 1.0, 'seed': 0}
    """
    if not isinstance(tree, dict):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def differences(old: dict, new: dict) -> list[str]:
    """``["learner.lam: 1.0 -> 1000.0", ...]`` for every dotted key whose value differs
    (a key of :data:`ADDED_KEYS` that one side lacks counts as its neutral value).

    >>> differences({"scenario": {"orders": "all"}}, {"scenario": {"orders": "all", "memory_days": None}})
    []
    """
    a, b = flatten(old), flatten(new)
    for flat in (a, b):
        if any(k.split(".")[0] == "scenario" for k in flat):  # only where there is a scenario at all
            for key, neutral in ADDED_KEYS.items():
                flat.setdefault(key, neutral)
    absent = "<absent>"
    return [f"{k}: {a.get(k, absent)!r} -> {b.get(k, absent)!r}" for k in sorted(set(a) | set(b)) if a.get(k, absent) != b.get(k, absent)]


#: what a run leaves that a later run reuses (a part marks a unit done; a selection, a kpca
#: sample or a checkpoint is read or kept as it is): a folder holding any of them has results
RESULT_FILES = ("results.csv", "summary.json", "parts/*.csv", "selection/*.json", "kpca/*.pt", "checkpoints/*.pt", "timings/*.json")


def has_results(run_dir: Path) -> bool:
    return any(any(run_dir.glob(pattern)) for pattern in RESULT_FILES)


def check_fingerprint(run_dir: str | os.PathLike, config: dict) -> None:
    """Store ``config``'s result settings in a new run folder, or check them against the stored.

    Args:
        config: the resolved config (a plain dict); :data:`RUN_ONLY_KEYS` are ignored.

    Raises:
        RunFolderError: the folder holds results of other settings or of another folder
            format; the message names every differing key (old -> new) and how to start fresh.
    """
    run_dir = Path(run_dir)
    path = run_dir / FINGERPRINT
    current = {"format": FOLDER_FORMAT, "config": json.loads(json.dumps(result_settings(config), sort_keys=True))}
    fresh = f"start fresh with another hydra.run.dir, or delete {run_dir}"
    if not has_results(run_dir):  # nothing to mix up (a new folder, or a run refused before any result)
        atomic_write_text(path, json.dumps(current, indent=2, sort_keys=True))
        return
    if not path.is_file():
        raise RunFolderError(f"{run_dir} holds results but no {FINGERPRINT} (written by an earlier deltacl, folder format 1); resuming could mix settings: {fresh}")
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        stored_format, stored_config = stored["format"], stored["config"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RunFolderError(f"{path}: unreadable fingerprint ({exc}); {fresh}") from None
    if stored_format != FOLDER_FORMAT:
        raise RunFolderError(f"{run_dir} was written in run folder format {stored_format}, this deltacl writes format {FOLDER_FORMAT}: {fresh}")
    diff = differences(result_settings(stored_config), current["config"])  # a key made run-only later is ignored in old folders too
    if diff:
        raise RunFolderError(f"{run_dir} holds results of other settings: {'; '.join(diff)}; {fresh}")


#: bytes of each recording file that identify its content: the first, middle and last block
DATA_SAMPLE_BYTES = 1 << 16


def data_fingerprint(root: str | os.PathLike | None) -> dict[str, str]:
    """``{relative path: digest}`` of every (non-hidden) file under a dataset's ``root``.

    The digest is sha256 of the size and three 64 KiB samples of the content (start, middle,
    end): cheap for a whole study's recordings, independent of mtimes (a regenerated synthetic
    cache or a copied folder keeps it), and changed by any edit that moves the size or touches
    a sampled block. ``{}`` without a root (data that are not files).

    Example:
        >>> import tempfile; folder = Path(tempfile.mkdtemp()); _ = (folder / "S1").mkdir()
        >>> _ = (folder / "S1" / "day1.npz").write_bytes(b"emg")
        >>> list(data_fingerprint(folder))
        ['S1/day1.npz']
    """
    if root is None or not Path(root).is_dir():
        return {}
    root = Path(root)
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts)):
        size = path.stat().st_size
        digest = hashlib.sha256(str(size).encode())
        with open(path, "rb") as f:
            for offset in sorted({0, max(0, size // 2 - DATA_SAMPLE_BYTES // 2), max(0, size - DATA_SAMPLE_BYTES)}):
                f.seek(offset)
                digest.update(f.read(DATA_SAMPLE_BYTES))
        out[str(path.relative_to(root))] = digest.hexdigest()[:16]
    return out


def check_data_fingerprint(run_dir: str | os.PathLike, data: dict[str, str]) -> None:
    """Record the recordings' :func:`data_fingerprint` in the run folder's fingerprint, or refuse
    a folder whose results came from other recordings (files added, removed or changed)."""
    run_dir = Path(run_dir)
    path = run_dir / FINGERPRINT
    stored = json.loads(path.read_text(encoding="utf-8"))
    if "data" in stored and has_results(run_dir):
        old = stored["data"]
        changed = sorted(k for k in set(old) | set(data) if old.get(k) != data.get(k))
        if changed:
            shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
            raise RunFolderError(
                f"{run_dir} holds results of other recordings (dataset.root): {len(changed)} file(s) added, removed or changed ({shown}); "
                f"start fresh with another hydra.run.dir, or delete {run_dir}"
            )
        return
    stored["data"] = data
    atomic_write_text(path, json.dumps(stored, indent=2, sort_keys=True))


@contextlib.contextmanager
def os_errors_named(path: Path, action: str = "write") -> Iterator[None]:
    """Turn an ``OSError`` inside the block into a :class:`RunFolderError` naming ``path``."""
    try:
        yield
    except RunFolderError:
        raise
    except OSError as exc:
        raise RunFolderError.from_os(path, exc, action) from None
