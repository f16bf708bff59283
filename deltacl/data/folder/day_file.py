"""One day file of the folder format (HDF5 or NPZ) read and checked: :func:`read_day_file` -> :class:`DayFile`.

The fields and their rules are the table in :mod:`deltacl.data.folder`; every violation raises a
:class:`~deltacl.errors.DataFormatError` naming the file and the field. The data set that
orders a subject's day files and checks them against each other is
:class:`deltacl.data.folder.FolderDataset`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from deltacl.data.recording import UNLABELED, Recording
from deltacl.errors import DataFormatError

SUFFIXES = (".h5", ".hdf5", ".npz")
REQUIRED = ("emg", "labels", "repetitions", "fs")
OPTIONAL = ("powerline", "class_names", "date", "run_starts")


@dataclass(frozen=True)
class DayFile:
    """The checked contents of one day file.

    Attributes:
        path: the file.
        emg: ``(n, ch)`` float32; labels, repetitions: ``(n,)`` int64.
        fs, powerline: Hz. class_names: one per class. date: ISO string or ``None``.
        run_starts: first sample of each run.
    """

    path: Path
    emg: np.ndarray = field(repr=False)
    labels: np.ndarray = field(repr=False)
    repetitions: np.ndarray = field(repr=False)
    fs: float
    powerline: float | None
    class_names: tuple[str, ...]
    date: str | None
    run_starts: tuple[int, ...]

    @property
    def n_channels(self) -> int:
        return int(self.emg.shape[1])

    def recording(self, subject: str, day: int) -> Recording:
        """The :class:`Recording` of this file as day ``day`` of ``subject``."""
        return Recording(
            subject=subject,
            day=day,
            emg=torch.from_numpy(self.emg),
            labels=torch.from_numpy(self.labels),
            repetitions=torch.from_numpy(self.repetitions),
            fs=self.fs,
            powerline=self.powerline,
            class_names=self.class_names,
            source=str(self.path),
            date=self.date,
            run_starts=self.run_starts,
        )


# --------------------------------------------------------------------------- raw field access


def _read_h5(path: Path) -> dict[str, Any]:
    """Every dataset (by name) and file attribute of an HDF5 file; datasets win over attributes."""
    import h5py

    from deltacl.data.delta import H5_ERRORS, read_h5_dataset

    try:
        handle = h5py.File(path, "r")
    except H5_ERRORS as exc:
        raise DataFormatError(path, "file", "a readable HDF5 file", f"unreadable ({exc})") from None
    fields: dict[str, Any] = {}
    with handle as f:
        key = "file"
        try:  # a damaged file fails anywhere in here, with any of H5_ERRORS
            for key in list(f.attrs.keys()):
                fields[str(key)] = f.attrs[key]
            key = "file"
            nodes = list(f.items())
        except H5_ERRORS as exc:
            raise DataFormatError(path, str(key), "a readable HDF5 file" if key == "file" else "a readable attribute", f"corrupt ({type(exc).__name__}: {exc})") from None
        for key, node in nodes:
            if isinstance(node, h5py.Dataset):
                fields[str(key)] = read_h5_dataset(path, node, str(key))
    return fields


def _read_npz(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as archive:
            names = list(archive.files)
            fields = {}
            for key in names:
                try:
                    fields[key] = archive[key]
                except ValueError as exc:  # object arrays need pickle
                    raise DataFormatError(path, key, "a plain numeric or string array (no dtype=object; files are read without pickle)", f"unreadable ({exc})") from None
    except DataFormatError:
        raise
    except Exception as exc:  # zipfile.BadZipFile, OSError, ValueError, EOFError ...
        raise DataFormatError(path, "file", "a readable .npz archive (numpy.savez)", f"unreadable ({type(exc).__name__}: {exc})") from None
    return fields


_READERS: dict[str, Callable[[Path], dict[str, Any]]] = {".h5": _read_h5, ".hdf5": _read_h5, ".npz": _read_npz}


def _decode(value: Any, path: Path, name: str) -> Any:
    """``bytes`` as UTF-8 text (HDF5 stores fixed-length strings as bytes); other values as they are."""
    if not isinstance(value, bytes):
        return value
    try:
        return value.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, name, "UTF-8 text", f"undecodable bytes {value[:16]!r} ({exc.reason})") from None


def _integers(path: Path, name: str, value: Any, n: int | None) -> np.ndarray:
    """``value`` as a 1-D int64 array of length ``n`` (``None`` = any); integral floats accepted (MATLAB doubles)."""
    array = np.asarray(value)
    if array.ndim == 2 and 1 in array.shape:  # MATLAB column or row vector
        array = array.reshape(-1)
    if array.ndim != 1 or (n is not None and array.shape[0] != n):
        want = f"a ({n},) vector, one value per EMG sample (emg has {n} rows)" if n is not None else "a 1-D vector"
        raise DataFormatError(path, name, want, f"shape {array.shape}")
    if array.dtype == bool or not np.issubdtype(array.dtype, np.number) or np.iscomplexobj(array):
        raise DataFormatError(path, name, "integer values", array.dtype)
    if np.issubdtype(array.dtype, np.floating):
        bad = ~np.isfinite(array) | (array != np.round(array))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataFormatError(path, name, "integer values", f"{array[i].item()!r} at index {i}")
    return array.astype(np.int64)


def _number(path: Path, name: str, value: Any) -> float:
    array = np.asarray(_decode(value, path, name))
    if array.size != 1 or array.dtype == bool or not np.issubdtype(array.dtype, np.number) or np.iscomplexobj(array):
        raise DataFormatError(path, name, "a single real number (Hz)", repr(array.tolist()))
    number = float(array.reshape(()))
    if not np.isfinite(number) or number <= 0:
        raise DataFormatError(path, name, "a finite number > 0 (Hz)", number)
    return number


def _strings(path: Path, name: str, value: Any) -> tuple[str, ...]:
    array = np.atleast_1d(np.asarray(value, dtype=object))
    items = [_decode(v, path, name) for v in array.reshape(-1).tolist()] if array.ndim <= 1 else None
    if items is None or not items or not all(isinstance(v, str) for v in items):
        raise DataFormatError(path, name, "a list of strings, one per class", repr(np.asarray(value).tolist()))
    items = [v.strip() for v in items]
    if len(set(items)) != len(items):
        raise DataFormatError(path, name, "distinct class names", items)
    return tuple(items)


def _date(path: Path, value: Any) -> str:
    array = np.asarray(_decode(value, path, "date"))
    text = _decode(array.reshape(()).item(), path, "date") if array.size == 1 else None
    if not isinstance(text, str):
        raise DataFormatError(path, "date", "an ISO date string, e.g. '2024-03-01'", repr(array.tolist()))
    try:
        datetime.fromisoformat(text.strip())
    except ValueError:
        raise DataFormatError(path, "date", "an ISO date string, e.g. '2024-03-01' or '2024-03-01T14:30'", repr(text)) from None
    return text.strip()


# --------------------------------------------------------------------------- one file


def read_day_file(path: str | os.PathLike) -> DayFile:
    """Read and check one day file (see the module docstring for the format)."""
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise DataFormatError(path, "extension", f"one of {SUFFIXES}", path.suffix or "none")
    if not path.is_file():
        raise DataFormatError(path, "file", "an existing day file", "no such file")
    fields = reader(path)
    missing = [name for name in REQUIRED if name not in fields]
    if missing:
        raise DataFormatError(path, missing[0], f"the required fields {list(REQUIRED)}", f"missing (fields present: {sorted(fields)})")
    emg = _emg(path, fields["emg"])
    n = emg.shape[0]
    if np.asarray(fields["labels"]).shape == (emg.shape[1],) and emg.shape[1] != n:
        raise DataFormatError(path, "emg", f"a (samples, channels) matrix matching labels ({emg.shape[1]} samples): it looks transposed", emg.shape)
    labels = _integers(path, "labels", fields["labels"], n)
    repetitions = _integers(path, "repetitions", fields["repetitions"], n)
    _check_label_values(path, labels, repetitions)
    repetitions = np.where(labels == UNLABELED, np.maximum(repetitions, 0), repetitions)
    fs = _number(path, "fs", fields["fs"])
    powerline = _number(path, "powerline", fields["powerline"]) if "powerline" in fields else None
    n_classes = int(labels.max()) + 1
    if "class_names" in fields:
        names = _strings(path, "class_names", fields["class_names"])
    else:  # the classes are the labels 0..max: every one must have samples (and max cannot be huge)
        present = np.unique(labels[labels != UNLABELED])
        if len(present) != n_classes:
            absent = int(np.flatnonzero(present != np.arange(len(present)))[0]) if (present != np.arange(len(present))).any() else len(present)
            raise DataFormatError(
                path, "labels", "class indices 0..c-1 that all have samples (without class_names the classes are the labels found)",
                f"label {n_classes - 1} but no sample of class {absent}",
            )
        names = tuple(f"c{i}" for i in range(n_classes))
    if n_classes > len(names):
        raise DataFormatError(path, "labels", f"class indices in [0, {len(names) - 1}] (one per class_names entry) or -1", f"label {n_classes - 1}")
    _check_repetitions_complete(path, labels, repetitions)
    date = _date(path, fields["date"]) if "date" in fields else None
    starts = tuple(int(s) for s in _integers(path, "run_starts", fields["run_starts"], None)) if "run_starts" in fields else (0,)
    return DayFile(path, emg, labels, repetitions, fs, powerline, names, date, starts)


def _emg(path: Path, value: Any) -> np.ndarray:
    emg = np.asarray(value)
    if emg.ndim != 2 or emg.shape[0] == 0 or emg.shape[1] == 0:
        raise DataFormatError(path, "emg", "a non-empty (samples, channels) matrix", f"shape {emg.shape}")
    if emg.dtype == bool or not np.issubdtype(emg.dtype, np.number) or np.iscomplexobj(emg):
        raise DataFormatError(path, "emg", "real numeric values", emg.dtype)
    emg = np.ascontiguousarray(emg, dtype=np.float32)
    finite = np.isfinite(emg)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise DataFormatError(path, "emg", "finite values (no NaN/Inf)", f"{emg[row, col]} at (sample, channel) = ({row}, {col})")
    return emg


def _check_label_values(path: Path, labels: np.ndarray, repetitions: np.ndarray) -> None:
    if int(labels.min()) < UNLABELED:
        i = int(np.argmin(labels))
        raise DataFormatError(path, "labels", f"class indices >= 0, or {UNLABELED} = unlabeled", f"{labels[i]} at sample {i}")
    if int(labels.max()) < 0:
        raise DataFormatError(path, "labels", "at least one labeled sample", "all samples unlabeled")
    bad = ((labels != UNLABELED) & (repetitions < 0)) | (repetitions < -1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataFormatError(path, "repetitions", "indices >= 0 on labeled samples (-1 only on unlabeled ones)", f"{repetitions[i]} at sample {i}")


def _check_repetitions_complete(path: Path, labels: np.ndarray, repetitions: np.ndarray) -> None:
    """Per class, repetition indices must be exactly 0..R-1: a skipped index is a repetition with no samples."""
    labeled = labels != UNLABELED
    pairs = np.unique(np.stack([labels[labeled], repetitions[labeled]], axis=1), axis=0)
    for label in np.unique(pairs[:, 0]):
        reps = pairs[pairs[:, 0] == label, 1]  # sorted, distinct
        gaps = np.flatnonzero(reps != np.arange(len(reps)))  # not a set of range(max): max may be huge
        if len(gaps):
            raise DataFormatError(
                path, "repetitions",
                f"0-based repetition indices 0..{int(reps.max())} for class {int(label)}, each with samples",
                f"repetition {int(gaps[0])} of class {int(label)} has no samples",
            )

