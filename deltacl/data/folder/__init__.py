"""A lab's own recordings: one folder per subject, one file per day, HDF5 or NPZ.

The format is simple enough to write from MATLAB or Python without deltacl::

    <root>/<subject>/<day>.h5      (or .hdf5, or .npz)
    e.g. study/S01/day1.h5, study/S01/day2.npz, study/S02/2024-03-01.h5 ...

Fields of one day file (``n`` samples, ``ch`` channels):

=============== ========= =====================================================================
name            required  content
=============== ========= =====================================================================
``emg``         yes       ``(n, ch)`` numeric, finite: raw EMG, any unit (stored as float32)
``labels``      yes       ``(n,)`` integer class index ``0..c-1``; ``-1`` = unlabeled (kept for
                          filtering, yields no window, e.g. transitions)
``repetitions`` yes       ``(n,)`` integer, 0-based repetition index of the sample's gesture:
                          the k-th hold of that class on that day. Per class the indices must
                          be ``0..R-1`` without gaps and each (class, repetition) one
                          contiguous block; on unlabeled samples any value >= -1 is accepted
``fs``          yes       sampling rate in Hz (> 0)
``powerline``   no        mains frequency in Hz (50 or 60), below fs / 2; without it the notch
                          must be off (``preprocessing.chain.notch_quality=null``)
``class_names`` no        ``c`` strings, one per class; default ``c0, c1, ...``
``date``        no        ISO date or date-time string, e.g. ``"2024-03-01"``
``run_starts``  no        integer first sample of each continuous acquisition, starting with 0
                          (filters restart at each; windows never cross one); default ``[0]``
=============== ========= =====================================================================

* **HDF5**: arrays as datasets; ``fs``, ``powerline``, ``date`` as file attributes (a scalar
  dataset is accepted too); ``class_names`` as an attribute or a dataset of strings.
* **NPZ** (``np.savez``): arrays as arrays, scalars as 0-d arrays; ``class_names`` as a
  string array (not ``dtype=object``: files are read with ``allow_pickle=False``).
* Other fields are ignored. Files and folders whose name starts with ``.`` are ignored, as
  are sub-folders of a subject folder; any other file whose extension is not ``.h5``,
  ``.hdf5`` or ``.npz`` is an error.
* **Day order**: by ``date`` when every day file of the subject has one (ties by name),
  else by file name in natural order (``day2`` before ``day10``). Days are numbered 0.. in
  that order. Every day of a subject must share ``fs``, ``powerline``, the channel count and
  ``class_names``; every class should appear on every day with more repetitions than the
  scenario's calibration repetitions (the scenario checks that).

Every violation raises :class:`~deltacl.errors.DataFormatError` naming the file and field.
Code: :mod:`deltacl.data.folder.day_file` reads and checks one day file; :class:`FolderDataset`
here finds, orders and cross-checks a subject's days.

Example:
    >>> import tempfile, numpy as np
    >>> root = Path(tempfile.mkdtemp()); (root / "S01").mkdir()
    >>> labels = np.repeat([0, 1, 0, 1], 50); reps = np.repeat([0, 0, 1, 1], 50)
    >>> for day in ("day1", "day2"):
    ...     np.savez(root / "S01" / f"{day}.npz", emg=np.random.randn(200, 8), labels=labels,
    ...              repetitions=reps, fs=1000.0, powerline=50.0, class_names=np.array(["rest", "fist"]))
    >>> ds = FolderDataset(root)
    >>> ds.subjects(), ds.fs, ds.n_channels, ds.class_names
    (['S01'], 1000.0, 8, ('rest', 'fist'))
    >>> [(r.day, Path(r.source).name, r.repetitions_of(1)) for r in ds.load_subject("S01")]
    [(0, 'day1.npz', [0, 1]), (1, 'day2.npz', [0, 1])]
"""

from __future__ import annotations

import os
import re
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

from deltacl.data.folder.day_file import OPTIONAL, REQUIRED, SUFFIXES, DayFile, read_day_file
from deltacl.data.recording import Recording, choose_subjects
from deltacl.errors import DataFormatError


def _date_key(date: str) -> datetime:
    moment = datetime.fromisoformat(date)
    return moment.astimezone(timezone.utc).replace(tzinfo=None) if moment.tzinfo else moment


def _natural_key(name: str) -> list[Any]:
    """``"day10" -> ["day", 10, ""]``, so ``day2`` sorts before ``day10``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def _check_consistent(days: list[DayFile], fs: float | None, powerline: float | None) -> None:
    """Same fs, mains, channel count and class names on every day (and as configured)."""
    first = days[0]
    for day in days:
        for name, configured, got in (("fs", fs, day.fs), ("powerline", powerline, day.powerline)):
            if configured is not None and got != configured:
                raise DataFormatError(day.path, name, f"{configured} Hz as configured (dataset.{name})", got)
    for day in days[1:]:
        for name, a, b in (
            ("fs", first.fs, day.fs),
            ("powerline", first.powerline, day.powerline),
            ("emg", first.n_channels, day.n_channels),
            ("class_names", first.class_names, day.class_names),
        ):
            if a != b:
                what = "channel count" if name == "emg" else name
                raise DataFormatError(day.path, name, f"the same {what} as {first.path} ({a}) on every day of the subject", b)


class FolderDataset:
    """Reads ``<root>/<subject>/<day>.{h5,hdf5,npz}`` (format in the module docstring).

    Args:
        root: the study folder (one sub-folder per subject). A relative path resolves
            against the current working directory.
        subjects: subject folder names to use; ``None`` = every sub-folder (not starting with ``.``).
        fs, powerline: expected values in Hz; ``None`` = read from the files. A configured
            ``powerline`` also supplies the mains of day files that store none. When given,
            every file must agree (and the app can check the filters before loading).

    Attributes:
        fs, powerline, class_names, n_channels: those of the first day of the first subject
            (or the configured ``fs`` / ``powerline``); read on first access.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        subjects: Sequence[str] | None = None,
        fs: float | None = None,
        powerline: float | None = None,
    ) -> None:
        self.root = Path(root)
        self._subjects = None if subjects is None else [str(s) for s in subjects]
        self._fs = None if fs is None else float(fs)
        self._powerline = None if powerline is None else float(powerline)
        self._probe: DayFile | None = None

    def subjects(self) -> list[str]:
        """Subject folder names, sorted naturally."""
        if not self.root.is_dir():
            raise DataFormatError(self.root, "root", f"a folder of subject folders (relative paths resolve against the working directory: {self.root.resolve()})", "no such folder")
        found = sorted((p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".")), key=_natural_key)
        return choose_subjects(self.root, found, self._subjects, "one sub-folder per subject holding <day>.h5 / <day>.npz files")

    def day_files(self, subject: str) -> list[Path]:
        """Day files of a subject in file-name (natural) order; refuses unknown extensions."""
        folder = self.root / subject
        if not folder.is_dir():
            raise DataFormatError(folder, "subject", "an existing subject folder", "no such folder")
        files = []
        for path in folder.iterdir():
            if path.name.startswith(".") or path.is_dir():
                continue
            if path.suffix.lower() not in SUFFIXES:
                raise DataFormatError(path, "extension", f"one of {SUFFIXES} (or a name starting with '.', which is ignored)", path.suffix or "none")
            files.append(path)
        if not files:
            raise DataFormatError(folder, "days", f"at least one day file ({', '.join(SUFFIXES)})", "none")
        return sorted(files, key=lambda p: _natural_key(p.name))

    def read_days(self, subject: str) -> list[DayFile]:
        """Every day file of a subject, checked, in day order."""
        days = [read_day_file(path) for path in self.day_files(subject)]
        if self._powerline is not None:  # dataset.powerline supplies the mains of files that do not store it
            days = [d if d.powerline is not None else replace(d, powerline=self._powerline) for d in days]
        if all(d.date is not None for d in days):
            days.sort(key=lambda d: _date_key(d.date))  # stable: equal dates keep name order
        _check_consistent(days, self._fs, self._powerline)
        return days

    def load_subject(self, subject: str) -> list[Recording]:
        """All days of one subject, in day order."""
        return [d.recording(subject, day) for day, d in enumerate(self.read_days(subject))]

    def _first_day(self) -> DayFile:
        if self._probe is None:
            self._probe = read_day_file(self.day_files(self.subjects()[0])[0])
        return self._probe

    @property
    def fs(self) -> float:
        return self._fs if self._fs is not None else self._first_day().fs

    @property
    def powerline(self) -> float | None:
        return self._powerline if self._powerline is not None else self._first_day().powerline

    @property
    def class_names(self) -> tuple[str, ...]:
        return self._first_day().class_names

    @property
    def n_channels(self) -> int:
        return self._first_day().n_channels

    def __repr__(self) -> str:
        return f"FolderDataset(root={str(self.root)!r}, fs={self._fs}, powerline={self._powerline})"


__all__ = ["DayFile", "FolderDataset", "OPTIONAL", "REQUIRED", "SUFFIXES", "read_day_file"]
