"""The DELTA dataset layout (Di Domenico et al., Zenodo 10.5281/zenodo.10801000).

On disk::

    <root>/P01/0/P01_00.h5     subject P01, day 0; HDF5 dataset named "P01_00"
    ...
    <root>/P07/5/P07_05.h5

Each file holds one ``(n, channels + 1)`` matrix: the EMG columns, then the label column.
Rows are grouped by class (each class one contiguous block, classes in any order) and
inside a block the repetitions follow each other with equal length. The repetition index
is not stored; it is derived from that structure and checked here.

Example:
    >>> import tempfile, numpy as np
    >>> root = tempfile.mkdtemp()
    >>> m = np.zeros((2 * 2 * 4, 3), np.float32); m[:, :2] = 1.0; m[8:, 2] = 1  # 2 classes x 2 reps x 4 rows
    >>> _ = write_delta_file(delta_path(root, 1, 0), m)
    >>> ds = DeltaDataset(root, n_channels=2, n_repetitions=2, fs=1000.0, powerline=50.0,
    ...                   class_names=("rest", "fist"))
    >>> rec = ds.load_subject("P01")[0]
    >>> rec.repetitions.tolist()
    [0, 0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1]
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from deltacl.data.recording import Recording, choose_subjects, first_non_finite
from deltacl.errors import ConfigError, DataFormatError

#: The seven DELTA classes, in label order.
DELTA_CLASSES: tuple[str, ...] = (
    "rest",
    "hand_closing",
    "hand_opening",
    "wrist_pronation",
    "wrist_supination",
    "wrist_flexion",
    "wrist_extension",
)

_SUBJECT_DIR = re.compile(r"^P(\d{2})$")


def subject_name(subject: int) -> str:
    """``1 -> "P01"``."""
    return f"P{subject:02d}"


def delta_path(root: str | os.PathLike, subject: int, day: int) -> Path:
    """Path of subject ``subject`` (1-based), day ``day`` (0-based) in the DELTA layout."""
    name = subject_name(subject)
    return Path(root) / name / str(day) / f"{name}_{day:02d}.h5"


def write_delta_file(path: str | os.PathLike, matrix: np.ndarray) -> Path:
    """Write one day's ``(n, channels + 1)`` matrix atomically (temp file, then rename)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # unique: concurrent writers never collide
    with h5py.File(tmp, "w") as f:
        f.create_dataset(path.stem, data=matrix)
    os.replace(tmp, path)
    return path


class DeltaDataset:
    """Reads subjects and days from a folder in the DELTA layout.

    Args:
        root: folder holding ``P01/``, ``P02/``, ...
        n_channels: EMG columns expected before the label column (64 for DELTA).
        n_repetitions: repetitions per class block (10 for DELTA).
        fs: sampling rate in Hz (not stored in the files; 2000 for DELTA).
        powerline: mains frequency in Hz (50 for DELTA).
        class_names: names of the label values 0..c-1.
        subjects: subject names to use (e.g. ``["P01"]``); ``None`` = every ``Pxx`` folder.
        days: day indices to use; ``None`` = every day folder of the subject.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        n_channels: int = 64,
        n_repetitions: int = 10,
        fs: float = 2000.0,
        powerline: float = 50.0,
        class_names: Sequence[str] = DELTA_CLASSES,
        subjects: Sequence[str] | None = None,
        days: Sequence[int] | None = None,
    ) -> None:
        self.root = Path(root)
        self.n_channels = _config_int("n_channels", n_channels, "the number of EMG columns (64 for DELTA)")
        self.n_repetitions = _config_int("n_repetitions", n_repetitions, "the repetitions per class block (10 for DELTA)")
        self.fs = _config_hz("fs", fs, "a sampling rate > 0 Hz (DELTA files do not store it: 2000 for DELTA)")
        self.powerline = _config_hz("powerline", powerline, "a mains frequency > 0 Hz (DELTA files do not store it: 50 for DELTA)")
        if not self.powerline < self.fs / 2:
            raise ConfigError("dataset.powerline", f"a mains frequency below fs/2 = {self.fs / 2} Hz", powerline)
        if isinstance(class_names, str) or not class_names or not all(isinstance(c, str) for c in class_names):
            raise ConfigError("dataset.class_names", "a non-empty list of class names", class_names)
        self.class_names = tuple(class_names)
        self._subjects = list(subjects) if subjects is not None else None
        self._days = list(days) if days is not None else None

    def subjects(self) -> list[str]:
        """Subject names, sorted."""
        if not self.root.is_dir():
            raise DataFormatError(self.root, "root", "an existing folder in the DELTA layout (P01/0/P01_00.h5 ...)", "no such folder")
        found = sorted(p.name for p in self.root.iterdir() if p.is_dir() and _SUBJECT_DIR.match(p.name))
        return choose_subjects(self.root, found, self._subjects, "subject folders named P01, P02, ...")

    def day_files(self, subject: str) -> list[Path]:
        folder = self.root / subject
        if self._days is not None:
            days = self._days
        else:
            days = sorted(int(p.name) for p in folder.iterdir() if p.is_dir() and p.name.isdigit())
            if not days:
                raise DataFormatError(folder, "days", "day folders named 0, 1, ...", "none")
        return [folder / str(d) / f"{subject}_{d:02d}.h5" for d in days]

    def load_subject(self, subject: str) -> list[Recording]:
        """All days of one subject, in day order."""
        return [self.load_file(path, subject, day) for day, path in enumerate(self.day_files(subject))]

    def load_file(self, path: Path, subject: str, day: int) -> Recording:
        matrix = read_delta_matrix(path, self.n_channels)
        labels, repetitions = derive_repetitions(matrix[:, -1], self.n_repetitions, len(self.class_names), path)
        if matrix.dtype == np.float32:  # a view: the label column stays behind it, no copy of the day
            emg = torch.from_numpy(matrix[:, :-1])
        else:
            emg = torch.from_numpy(np.ascontiguousarray(matrix[:, :-1], dtype=np.float32))
        return Recording(
            subject=subject,
            day=day,
            emg=emg,
            labels=labels,
            repetitions=repetitions,
            fs=self.fs,
            powerline=self.powerline,
            class_names=self.class_names,
            source=str(path),
            run_starts=clip_starts(labels, repetitions),
        )


#: HDF5 element types read straight into a torch buffer (native byte order only).
_TORCH_READABLE = {np.dtype(np.float32): torch.float32, np.dtype(np.float64): torch.float64}
#: What h5py raises on a damaged file: it has no single error type (corrupt metadata gives
#: OSError, RuntimeError, KeyError or ValueError; a corrupt size, MemoryError or OverflowError).
H5_ERRORS: tuple[type[BaseException], ...] = (OSError, RuntimeError, KeyError, ValueError, TypeError, MemoryError, OverflowError)
#: A filtered (compressed) HDF5 dataset may claim at most this many times the file's size.
MAX_COMPRESSION = 1000


def read_h5_dataset(path: Path, node, field: str) -> np.ndarray:
    """The array of one HDF5 dataset, as a :class:`DataFormatError` when the file is damaged.

    The size the dataset claims is checked against the file before anything is allocated: an
    unfiltered dataset must fit in the file, a compressed one in ``MAX_COMPRESSION`` times it
    (a corrupt dataspace can claim terabytes).
    """
    try:
        shape, itemsize = tuple(int(n) for n in node.shape), int(node.dtype.itemsize)
        filtered = node.id.get_create_plist().get_nfilters() > 0
    except H5_ERRORS as exc:
        raise DataFormatError(path, field, "a readable dataset", f"corrupt metadata ({type(exc).__name__}: {exc})") from None
    nbytes = itemsize
    for n in shape:
        nbytes *= n  # Python ints: no overflow
    size = Path(path).stat().st_size
    if nbytes > size * (MAX_COMPRESSION if filtered else 1):
        raise DataFormatError(path, field, f"a dataset the file can hold ({size} bytes{', compressed' if filtered else ''})", f"shape {shape} of {nbytes} bytes (corrupt file?)")
    try:
        if node.dtype in _TORCH_READABLE and len(shape) > 0:
            # read into torch-allocated memory: numpy would ask for huge pages for a whole day
            # (see deltacl.data.recording.FINITE_SCAN_ROWS: 200 ms of compaction per file here)
            out = torch.empty(shape, dtype=_TORCH_READABLE[node.dtype]).numpy()
            if out.size:
                node.read_direct(out)
            return out
        return np.asarray(node[()])
    except H5_ERRORS as exc:
        raise DataFormatError(path, field, "a readable dataset", f"corrupt data ({type(exc).__name__}: {exc})") from None


def read_delta_matrix(path: Path, n_channels: int) -> np.ndarray:
    """Read and check the ``(n, n_channels + 1)`` matrix of one DELTA file."""
    import h5py

    if not path.is_file():
        raise DataFormatError(path, "file", "an existing HDF5 file in the DELTA layout", "no such file")
    try:
        handle = h5py.File(path, "r")
    except H5_ERRORS as exc:
        raise DataFormatError(path, "file", "a readable HDF5 file", f"unreadable ({exc})") from None
    name = path.stem
    with handle as f:
        try:
            found = name in f
            node = f[name] if found else None
            keys = sorted(str(k) for k in f.keys()) if not found else []
        except H5_ERRORS as exc:
            raise DataFormatError(path, name, f"a readable dataset named {name!r}", f"corrupt file structure ({type(exc).__name__}: {exc})") from None
        if not found:
            raise DataFormatError(path, name, f"a dataset named {name!r} (like the file stem)", f"datasets {keys}")
        if not isinstance(node, h5py.Dataset):
            raise DataFormatError(path, name, "an HDF5 dataset", type(node).__name__)
        matrix = read_h5_dataset(path, node, name)
    want = n_channels + 1
    if matrix.ndim != 2 or matrix.shape[1] != want:
        hint = " (it looks transposed, as MATLAB writes column-major)" if matrix.ndim == 2 and matrix.shape[0] == want else ""
        raise DataFormatError(path, name, f"a (samples, {want}) matrix: {n_channels} EMG columns then the label column{hint}", tuple(matrix.shape))
    if matrix.dtype == bool or not np.issubdtype(matrix.dtype, np.number) or np.iscomplexobj(matrix):
        raise DataFormatError(path, name, "real numeric values", matrix.dtype)
    if matrix.shape[0] == 0:
        raise DataFormatError(path, name, "at least one row", 0)
    bad = first_non_finite(matrix)
    if bad is not None:
        row, col = bad
        what = "label column" if col == n_channels else f"EMG channel {col}"
        raise DataFormatError(path, name, "finite values (no NaN/Inf)", f"a non-finite value at row {row}, {what}")
    return matrix


def _config_int(key: str, value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"dataset.{key}", f"an integer >= 1: {what}", value)
    return int(value)


def _config_hz(key: str, value: object, what: str) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"dataset.{key}", what, value) from None
    if isinstance(value, bool) or not np.isfinite(number) or number <= 0:
        raise ConfigError(f"dataset.{key}", what, value)
    return number


def clip_starts(labels: torch.Tensor, repetitions: torch.Tensor) -> tuple[int, ...]:
    """DELTA stores every repetition as its own 2 s clip: each one starts a new run."""
    lab, rep = labels.numpy(), repetitions.numpy()
    return (0, *(int(i) + 1 for i in np.flatnonzero((rep[1:] != rep[:-1]) | (lab[1:] != lab[:-1]))))


def derive_repetitions(label_column: np.ndarray, n_repetitions: int, n_classes: int, path: object) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels and repetition indices from the DELTA block structure.

    Args:
        label_column: ``(n,)`` label per row (any numeric dtype, integer-valued).
    Returns:
        ``labels (n,)`` and ``repetitions (n,)``, both int64.
    """
    name = Path(str(path)).stem
    field = f"{name}[:, -1] (labels)"
    if not np.all(label_column == np.round(label_column)):
        bad = int(np.flatnonzero(label_column != np.round(label_column))[0])
        raise DataFormatError(path, field, "integer class labels", f"{label_column[bad]!r} at row {bad}")
    labels = label_column.astype(np.int64)
    lo, hi = int(labels.min()), int(labels.max())
    if lo < 0 or hi >= n_classes:
        raise DataFormatError(path, field, f"labels in [0, {n_classes - 1}]", f"range [{lo}, {hi}]")
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(labels)]])
    block_labels = labels[starts]
    if len(set(block_labels.tolist())) != len(block_labels):
        raise DataFormatError(path, field, "each class in one contiguous block of rows", f"block order {block_labels.tolist()}")
    repetitions = np.empty_like(labels)
    for start, stop, label in zip(starts, stops, block_labels):
        length = stop - start
        if length % n_repetitions:
            raise DataFormatError(
                path, field, f"class {label}'s block to split into {n_repetitions} equal repetitions",
                f"{length} rows (rows {start}..{stop - 1})",
            )
        repetitions[start:stop] = np.arange(length) // (length // n_repetitions)
    return torch.from_numpy(labels), torch.from_numpy(repetitions)
