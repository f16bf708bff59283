"""One flexemg trial file (``<subject>-Session<k><Train|Test>/<subject>-<nnn>.mat``) read and checked.

:func:`read_trial` checks the MAT structure (:mod:`deltacl.data.matv5`), loads ``raw`` and the
struct ``p`` and refuses, with a :class:`~deltacl.errors.DataFormatError` naming the file and
the field, everything listed under "Checks" in :mod:`deltacl.data.flexemg`;
:func:`trial_labels` derives the per-sample labels from the timing. The data set that turns
trials into days is :class:`deltacl.data.flexemg.FlexEMGDataset`.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from deltacl.data.matv5 import check_mat_structure
from deltacl.data.recording import UNLABELED
from deltacl.errors import DataFormatError

#: The gesture names stored in every file's ``p.labelnames``, in label order (labels 1..4).
FLEXEMG_GESTURES: tuple[str, ...] = ("Fist", "Raise", "Lower", "Open")
#: Class names of the recordings: rest, then the gestures lower-cased.
FLEXEMG_CLASSES: tuple[str, ...] = ("rest",) + tuple(g.lower() for g in FLEXEMG_GESTURES)
FLEXEMG_FS = 1000.0
FLEXEMG_POWERLINE = 60.0
FLEXEMG_CHANNELS = 64
EXTRA_COLUMN_POLICIES = ("warn", "error", "ignore")
_CREATED = re.compile(rb"Created on:\s*\w{3}\s+(\w{3})\s+(\d{1,2})\s+(\d{1,2}):(\d{2}):(\d{2})\s+(\d{4})")
_MONTHS = {m: i + 1 for i, m in enumerate(("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"))}


@dataclass(frozen=True)
class TrialFormat:
    """What a trial file must look like.

    Attributes:
        timerest: samples of the first rest period (``p.timerest`` must equal it).
        timegest: samples of each gesture hold (``p.timegest`` must equal it).
        n_samples: rows of ``raw``; ``None`` = any length >= ``timerest + 4 * timegest``.
        extra_columns: what non-zero values in the columns after the 64 EMG ones do:
            ``"warn"``, ``"error"`` or ``"ignore"``.
    """

    timerest: int = 5000
    timegest: int = 5000
    n_samples: int | None = 28000
    extra_columns: str = "warn"

    @property
    def min_samples(self) -> int:
        return self.timerest + len(FLEXEMG_GESTURES) * self.timegest


@dataclass(frozen=True)
class Trial:
    """One trial file read and checked.

    Attributes:
        path: the ``.mat`` file.
        session: session number (the day), ``kind``: ``"Train"`` or ``"Test"`` (its folder).
        counts: ``(n, 64)`` EMG columns of ``raw`` as stored (ADC counts).
        lsb: millivolts per count (``p.lsbmV``).
        sequence: the four gesture labels (1..4) in hold order.
        created: the MAT-header time, ``None`` if unreadable.
    """

    path: Path
    session: int
    kind: str
    counts: np.ndarray = field(repr=False)
    lsb: float
    sequence: tuple[int, ...]
    created: datetime | None

    @property
    def n_samples(self) -> int:
        return int(self.counts.shape[0])

    def millivolts(self, out: np.ndarray | None = None) -> np.ndarray:
        """``(n, 64)`` float32 EMG in mV, written into ``out`` when given."""
        if out is None:
            out = np.empty(self.counts.shape, np.float32)
        np.multiply(self.counts, np.float32(self.lsb), out=out, casting="unsafe")
        return out


def header_time(header: bytes | str | None) -> datetime | None:
    """The "Created on" time of a MAT-file header, or ``None``.

    Example:
        >>> header_time(b"MATLAB 5.0 MAT-file, Platform: PCWIN, Created on: Fri Oct 27 16:33:09 2017")
        datetime.datetime(2017, 10, 27, 16, 33, 9)
        >>> header_time(b"MATLAB 5.0 MAT-file written by someone") is None
        True
    """
    if isinstance(header, str):
        header = header.encode("latin-1", "replace")
    match = _CREATED.search(header or b"")
    if not match or match.group(1).decode() not in _MONTHS:
        return None
    month = _MONTHS[match.group(1).decode()]
    day, hour, minute, second, year = (int(g) for g in match.group(2, 3, 4, 5, 6))
    try:
        return datetime(year, month, day, hour, minute, second)
    except ValueError:
        return None


def trial_labels(n: int, sequence: Sequence[int], timerest: int, timegest: int, trim: float) -> np.ndarray:
    """Per-sample labels of one trial from its timing.

    Args:
        n: samples in the trial (>= ``timerest + 4 * timegest``).
        sequence: gesture label (1..4) of each of the four holds, in order.
        trim: fraction of every period (first rest and holds) left UNLABELED at both ends.
    Returns:
        ``(n,)`` int64: 0 in the (trimmed) first rest period, the gesture inside each
        (trimmed) hold, :data:`UNLABELED` elsewhere (trims and the final rest period).

    Example:
        >>> lab = trial_labels(55, [2, 1, 4, 3], timerest=10, timegest=10, trim=0.2)
        >>> lab[:20].tolist()
        [-1, -1, 0, 0, 0, 0, 0, 0, -1, -1, -1, -1, 2, 2, 2, 2, 2, 2, -1, -1]
        >>> lab[46:].tolist()
        [3, 3, -1, -1, -1, -1, -1, -1, -1]
    """
    labels = np.full(n, UNLABELED, dtype=np.int64)
    rest_cut = int(round(trim * timerest))
    labels[rest_cut : timerest - rest_cut] = 0
    hold_cut = int(round(trim * timegest))
    for j, gesture in enumerate(sequence):
        start = timerest + j * timegest
        labels[start + hold_cut : start + timegest - hold_cut] = int(gesture)
    return labels


def read_trial(path: Path, session: int, kind: str, fmt: TrialFormat = TrialFormat()) -> Trial:
    """Load and check one trial file (see the module docstring for the checks)."""
    mat = _loadmat(path)
    raw = _raw_matrix(path, mat, fmt)
    p = _struct(path, mat)
    _check_period(path, p, "timerest", fmt.timerest)
    _check_period(path, p, "timegest", fmt.timegest)
    _check_labelnames(path, p)
    sequence = _sequence(path, p)
    _check_reps(path, p)
    lsb = _lsb(path, p)
    _check_extra_columns(path, raw, fmt.extra_columns)
    return Trial(path, session, kind, raw[:, :FLEXEMG_CHANNELS], lsb, sequence, header_time(mat.get("__header__")))


def _loadmat(path: Path) -> dict[str, Any]:
    import scipy.io

    check_mat_structure(path)
    try:
        return scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # scipy raises many types (MatReadError, ValueError, NotImplementedError for v7.3, ...)
        raise DataFormatError(path, "file", "a MATLAB v5/v7 .mat file readable by scipy.io.loadmat", f"unreadable ({type(exc).__name__}: {exc})") from None


def _raw_matrix(path: Path, mat: dict[str, Any], fmt: TrialFormat) -> np.ndarray:
    if "raw" not in mat:
        raise DataFormatError(path, "raw", "a (samples, 96) matrix of ADC counts", f"no such variable (variables: {_variables(mat)})")
    raw = np.asarray(mat["raw"])
    rows = f"{fmt.n_samples}" if fmt.n_samples is not None else f">= {fmt.min_samples} (timerest + 4 * timegest + trailing rest)"
    expected = f"a ({rows}, >= {FLEXEMG_CHANNELS}) matrix: {FLEXEMG_CHANNELS} EMG columns first"
    if raw.ndim != 2:
        raise DataFormatError(path, "raw", expected, raw.shape)
    n, cols = raw.shape
    if cols < FLEXEMG_CHANNELS or (n != fmt.n_samples if fmt.n_samples is not None else n < fmt.min_samples):
        hint = " (it looks transposed)" if raw.shape[::-1] == (fmt.n_samples or -1, 96) else ""
        raise DataFormatError(path, "raw", expected + hint, raw.shape)
    if raw.dtype == bool or not np.issubdtype(raw.dtype, np.number) or np.iscomplexobj(raw):
        raise DataFormatError(path, "raw", "real numeric ADC counts", raw.dtype)
    if np.issubdtype(raw.dtype, np.floating):
        finite = np.isfinite(raw)
        if not finite.all():
            row, col = np.argwhere(~finite)[0]
            raise DataFormatError(path, "raw", "finite values (no NaN/Inf)", f"{raw[row, col]} at (sample, column) = ({row}, {col})")
    return raw


def _struct(path: Path, mat: dict[str, Any]) -> Any:
    if "p" not in mat:
        raise DataFormatError(path, "p", "a struct with lsbmV, labelnames, sequence, timerest, timegest", f"no such variable (variables: {_variables(mat)})")
    p = mat["p"]
    if not hasattr(p, "_fieldnames"):
        raise DataFormatError(path, "p", "a MATLAB struct", type(p).__name__)
    return p


def _field(path: Path, p: Any, name: str, expected: str) -> Any:
    if name not in p._fieldnames:
        raise DataFormatError(path, f"p.{name}", expected, f"missing (p has fields {list(p._fieldnames)})")
    return getattr(p, name)


def _scalar(path: Path, p: Any, name: str, expected: str) -> float:
    value = np.asarray(_field(path, p, name, expected))
    if value.size != 1 or value.dtype == bool or not np.issubdtype(value.dtype, np.number) or np.iscomplexobj(value):
        raise DataFormatError(path, f"p.{name}", expected, repr(value.tolist()))
    number = float(value.reshape(()))
    if not np.isfinite(number):
        raise DataFormatError(path, f"p.{name}", expected, number)
    return number


def _check_period(path: Path, p: Any, name: str, expected: int) -> None:
    want = f"{expected} samples (configured timing; the labels follow from it)"
    if _scalar(path, p, name, want) != expected:
        raise DataFormatError(path, f"p.{name}", want, np.asarray(getattr(p, name)).tolist())


def _check_labelnames(path: Path, p: Any) -> None:
    want = f"the gesture names {list(FLEXEMG_GESTURES)}"
    names = np.atleast_1d(np.asarray(_field(path, p, "labelnames", want), dtype=object)).tolist()
    # compare as strings only: a damaged file can hold arrays here, whose == is elementwise
    if len(names) != len(FLEXEMG_GESTURES) or not all(isinstance(n, str) and n.strip() == g for n, g in zip(names, FLEXEMG_GESTURES)):
        raise DataFormatError(path, "p.labelnames", want, [n if isinstance(n, str) else type(n).__name__ for n in names])


def _sequence(path: Path, p: Any) -> tuple[int, ...]:
    want = "a permutation of 1..4 (the order of the four gestures in this trial)"
    values = np.atleast_1d(np.asarray(_field(path, p, "sequence", want)))
    if values.ndim != 1 or values.dtype == bool or not np.issubdtype(values.dtype, np.number) or np.iscomplexobj(values):
        raise DataFormatError(path, "p.sequence", want, repr(values.tolist()))
    if not np.all(np.isfinite(values)) or sorted(values.tolist()) != list(range(1, len(FLEXEMG_GESTURES) + 1)):
        raise DataFormatError(path, "p.sequence", want, values.tolist())
    return tuple(int(v) for v in values)


def _check_reps(path: Path, p: Any) -> None:
    """``p.reps`` is optional; when present it must say one repetition per trial (the timing assumes it)."""
    if "reps" in p._fieldnames:
        want = "1 (one repetition of every gesture per trial)"
        if _scalar(path, p, "reps", want) != 1:
            raise DataFormatError(path, "p.reps", want, np.asarray(p.reps).tolist())


def _lsb(path: Path, p: Any) -> float:
    want = "a positive number: millivolts per ADC count"
    lsb = _scalar(path, p, "lsbmV", want)
    if lsb <= 0:
        raise DataFormatError(path, "p.lsbmV", want, lsb)
    return lsb


def _check_extra_columns(path: Path, raw: np.ndarray, policy: str) -> None:
    extra = raw[:, FLEXEMG_CHANNELS:]
    if policy == "ignore" or extra.size == 0 or not extra.any():
        return
    rows, cols = np.nonzero(extra)
    where = f"{len(rows)} non-zero value(s) in {len(np.unique(rows))} row(s), first at (sample, column) = ({rows[0]}, {cols[0] + FLEXEMG_CHANNELS})"
    field_name = f"raw[:, {FLEXEMG_CHANNELS}:]"
    if policy == "error":
        raise DataFormatError(path, field_name, "all zeros (only columns 0..63 are EMG)", where)
    warnings.warn(f"{path}: field {field_name!r}: expected all zeros (only columns 0..63 are EMG), got {where}; ignored", stacklevel=3)


def _variables(mat: dict[str, Any]) -> list[str]:
    return sorted(k for k in mat if not k.startswith("__"))

