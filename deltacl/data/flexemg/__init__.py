"""The flexemg recordings (Moin et al., ISCAS 2018; GitHub ``a-moin/flexemg``): real HD-sEMG.

The project's real-data test bed (``shared/data/flexemg``, see its ``ORIGIN.md``): one
subject, 64 channels, 1 kHz, 60 Hz mains, rest + 4 gestures, three sessions on three
different days. On disk::

    <root>/data/001-Session1Train/001-001.mat ... 001-010.mat    session 1 (2017-10-27)
    <root>/data/001-Session1Test/...                              session 1, 10 more trials
    <root>/data/001-Session2Test/...                              session 2 (2017-10-28)
    <root>/data/001-Session3Train/...  <root>/data/001-Session3Test/...   session 3 (2017-11-17)

(``<root>`` may also be the ``data`` folder itself.) Folder names are
``<subject>-Session<k><Train|Test>``; every ``.mat`` file is one *trial*: ``raw`` (28000, 96)
ADC counts, of which columns 0..63 are the EMG, and a struct ``p`` with ``lsbmV`` (mV per
count), ``labelnames`` (``Fist, Raise, Lower, Open``), ``sequence`` (the order of the four
gestures in this trial, values 1..4) and ``timerest`` = ``timegest`` = 5000 samples.

How a subject becomes :class:`~deltacl.data.recording.Recording` days:

* **Days**: one per session, ordered by the session number (Session1 = day 0, ...). Train and
  Test folders of one session are the same day. ``Recording.date`` is the ISO date of the
  session's earliest MAT-header time ("Created on"), or ``None`` when no header is readable.
* **Repetitions**: inside a day the trials are numbered 0..n-1 and trial ``r`` is
  repetition ``r`` of *every* class: first the Train files, then the Test files, each
  sorted by file name. On the real files this is also the recording order (the MAT-header
  times increase along it in every session), so the calibration repetitions (the first two)
  are the first two trials recorded that day, as on a device.
* **Runs**: each trial is its own continuous acquisition: ``run_starts`` = every trial's
  first sample.
* **Labels** (per trial, from the timing): samples ``[0, timerest)`` rest (class 0), then
  four holds of ``timegest`` samples with the gestures of ``p.sequence`` (class ``k`` =
  ``labelnames[k - 1]``), then rest up to the end. ``trim`` (0.2 = the original authors'
  choice) marks that fraction of every period at *both* ends as
  :data:`~deltacl.data.recording.UNLABELED` (transitions): the four holds and the first rest
  period alike (``round(trim * 5000)`` = 1000 samples at each end, leaving 3000 labeled
  samples per period). Trimmed samples stay in the signal, so filters see continuous data.
* **Rest**: the first rest period of a trial is that trial's rest repetition. The final rest
  period (25000..28000) is UNLABELED: a (class, repetition) must be one contiguous block, and
  the first period alone already gives rest as much data as each gesture.
* **Classes**: ``0 rest, 1 fist, 2 raise, 3 lower, 4 open`` (``p.labelnames`` lower-cased).
* **Signal**: EMG columns 0..63 only, ``raw * p.lsbmV`` in millivolts as float32 (exact: the
  counts times 25 * 2**-13). The large DC offset (about 30 mV) is kept: the band-pass removes it.

Checks (each a :class:`~deltacl.errors.DataFormatError` naming the file and field): unreadable
file, missing ``raw``/``p``/``p.<field>``, ``raw`` not ``(timerest + 4 timegest + trailing
rest, >= 64)`` (28000 rows by default), non-numeric or non-finite values, ``p.sequence`` not a
permutation of 1..4, ``timerest``/``timegest`` not the expected 5000, labelnames not the
documented four, ``lsbmV`` not a positive number, ``p.reps`` (when present) not 1. Columns 64..95 must be zero, but two of the
50 real files carry isolated non-zero values there (6 values in one row of
Session1Test/001-008, one value in Session1Train/001-010) while their EMG looks normal, so the
default (``extra_columns="warn"``) warns and ignores those columns; ``"error"`` refuses the
file, ``"ignore"`` is silent.

Code: :mod:`deltacl.data.flexemg.trial` reads and checks one trial file; :class:`FlexEMGDataset`
here turns a subject's trials into days.

Example:
    >>> import tempfile, numpy as np, scipy.io
    >>> root = Path(tempfile.mkdtemp())
    >>> raw = np.full((28000, 96), 10000, np.uint16); raw[:, 64:] = 0
    >>> p = {"lsbmV": 0.0030517578125, "labelnames": np.array(FLEXEMG_GESTURES, dtype=object),
    ...      "sequence": np.array([3, 4, 2, 1]), "timerest": 5000, "timegest": 5000}
    >>> for k, kind in ((1, "Train"), (2, "Test")):
    ...     (root / f"001-Session{k}{kind}").mkdir()
    ...     scipy.io.savemat(root / f"001-Session{k}{kind}" / "001-001.mat", {"raw": raw, "p": p})
    >>> ds = FlexEMGDataset(root)
    >>> ds.subjects()
    ['001']
    >>> day0 = ds.load_subject("001")[0]
    >>> day0.labels[[100, 2500, 5100, 7500, 12500, 26000]].tolist()  # trim 0.2: 100 and 5100 trimmed
    [-1, 0, -1, 3, 4, -1]
    >>> round(float(day0.emg[0, 0]), 4), day0.fs, day0.powerline, day0.class_names[1]
    (30.5176, 1000.0, 60.0, 'fist')
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from deltacl.data.flexemg.trial import (
    EXTRA_COLUMN_POLICIES,
    FLEXEMG_CHANNELS,
    FLEXEMG_CLASSES,
    FLEXEMG_FS,
    FLEXEMG_GESTURES,
    FLEXEMG_POWERLINE,
    Trial,
    TrialFormat,
    header_time,
    read_trial,
    trial_labels,
)
from deltacl.data.recording import Recording
from deltacl.errors import ConfigError, DataFormatError

DEFAULT_ROOT = "../shared/data/flexemg"
_SESSION_DIR = re.compile(r"^(?P<subject>.+)-Session(?P<session>\d+)(?P<kind>Train|Test)$")
_KIND_ORDER = {"Train": 0, "Test": 1}


class FlexEMGDataset:
    """Reads the flexemg recordings: one :class:`Recording` per session (day).

    Args:
        root: the flexemg folder (holding ``data/``) or its ``data`` folder. A relative path
            resolves against the current working directory: the default
            ``../shared/data/flexemg`` fits a run from the project root.
        subjects: subject names to use (e.g. ``["001"]``); ``None`` = every subject found.
        sessions: session numbers to use (e.g. ``[1, 3]``); ``None`` = all. Days are
            re-numbered 0.. in session order.
        trim: fraction of each period left UNLABELED at both ends, in ``[0, 0.5)``.
        fs, powerline: must be 1000 Hz and 60 Hz (the files do not store them; they are
            accepted so that the app can check the filters before loading).
        timerest, timegest, n_samples, extra_columns: see :class:`TrialFormat`.

    Attributes:
        fs, powerline, class_names, n_channels: as the recordings.
    """

    def __init__(
        self,
        root: str | os.PathLike = DEFAULT_ROOT,
        subjects: Sequence[str] | None = None,
        sessions: Sequence[int] | None = None,
        trim: float = 0.2,
        fs: float | None = FLEXEMG_FS,
        powerline: float | None = FLEXEMG_POWERLINE,
        timerest: int = 5000,
        timegest: int = 5000,
        n_samples: int | None = 28000,
        extra_columns: str = "warn",
    ) -> None:
        if fs is not None and float(fs) != FLEXEMG_FS:
            raise ConfigError("dataset.fs", f"{FLEXEMG_FS} (flexemg is sampled at 1 kHz; the files do not store a rate)", fs)
        if powerline is not None and float(powerline) != FLEXEMG_POWERLINE:
            raise ConfigError("dataset.powerline", f"{FLEXEMG_POWERLINE} (flexemg was recorded in the USA)", powerline)
        if not (0.0 <= float(trim) < 0.5):
            raise ConfigError("dataset.trim", "a fraction in [0, 0.5) of each 5 s period, cut at both ends", trim)
        if extra_columns not in EXTRA_COLUMN_POLICIES:
            raise ConfigError("dataset.extra_columns", f"one of {EXTRA_COLUMN_POLICIES}", extra_columns)
        for key, value in (("timerest", timerest), ("timegest", timegest)):
            if int(value) != value or value < 1:
                raise ConfigError(f"dataset.{key}", "a positive number of samples", value)
        self.root = Path(root)
        self.trim = float(trim)
        self.format = TrialFormat(int(timerest), int(timegest), None if n_samples is None else int(n_samples), extra_columns)
        if self.format.n_samples is not None and self.format.n_samples < self.format.min_samples:
            raise ConfigError("dataset.n_samples", f">= timerest + 4 * timegest = {self.format.min_samples}", n_samples)
        self._subjects = None if subjects is None else [str(s) for s in subjects]
        self._sessions = None if sessions is None else [int(s) for s in sessions]
        self.fs = FLEXEMG_FS
        self.powerline = FLEXEMG_POWERLINE
        self.class_names = FLEXEMG_CLASSES
        self.n_channels = FLEXEMG_CHANNELS

    @property
    def data_dir(self) -> Path:
        """The folder holding the ``<subject>-Session<k><Train|Test>`` folders."""
        if not self.root.is_dir():
            raise DataFormatError(self.root, "root", f"the flexemg folder (relative paths resolve against the working directory: {self.root.resolve()})", "no such folder")
        data = self.root / "data"
        return data if data.is_dir() else self.root

    def _session_dirs(self) -> list[tuple[str, int, str, Path]]:
        """``(subject, session, kind, folder)`` of every session folder, sorted."""
        found = []
        for folder in self.data_dir.iterdir():
            match = _SESSION_DIR.match(folder.name)
            if folder.is_dir() and match:
                found.append((match["subject"], int(match["session"]), match["kind"], folder))
        return sorted(found, key=lambda t: (t[0], t[1], _KIND_ORDER[t[2]]))

    def subjects(self) -> list[str]:
        """Subject names found in the folder names, sorted (``['001']``)."""
        found = sorted({s for s, _, _, _ in self._session_dirs()})
        if not found:
            raise DataFormatError(self.data_dir, "root", "folders named <subject>-Session<k><Train|Test> (e.g. 001-Session1Train)", "none")
        if self._subjects is None:
            return found
        missing = [s for s in self._subjects if s not in found]
        if missing:
            raise DataFormatError(self.data_dir, "subjects", f"subjects among {found}", missing)
        return list(self._subjects)

    def trial_files(self, subject: str) -> dict[int, list[tuple[str, Path]]]:
        """``{session: [(kind, file), ...]}`` in session order, Train before Test, files by name."""
        sessions: dict[int, list[tuple[str, Path]]] = {}
        for subj, session, kind, folder in self._session_dirs():
            if subj != subject or (self._sessions is not None and session not in self._sessions):
                continue
            files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".mat" and p.is_file())
            if not files:
                raise DataFormatError(folder, "trials", "at least one .mat trial file", "none")
            sessions.setdefault(session, []).extend((kind, f) for f in files)
        if self._sessions is not None and sorted(sessions) != sorted(set(self._sessions)):
            raise DataFormatError(self.data_dir, "sessions", f"sessions of subject {subject} among {sorted(sessions)}", self._sessions)
        if not sessions:
            raise DataFormatError(self.data_dir, "sessions", f"at least one session folder of subject {subject}", "none")
        return dict(sorted(sessions.items()))

    def load_subject(self, subject: str) -> list[Recording]:
        """All sessions of one subject, in session order (day 0, 1, ...)."""
        recordings = []
        for day, (session, files) in enumerate(self.trial_files(subject).items()):
            trials = [read_trial(path, session, kind, self.format) for kind, path in files]
            recordings.append(self.day_recording(subject, day, trials))
        _warn_if_dates_decrease(recordings)
        return recordings

    def day_recording(self, subject: str, day: int, trials: list[Trial]) -> Recording:
        """One day from its trials in repetition order (trial ``r`` = repetition ``r``)."""
        lengths = [t.n_samples for t in trials]
        starts = np.cumsum([0] + lengths)
        emg = np.empty((int(starts[-1]), FLEXEMG_CHANNELS), np.float32)
        for t, a, b in zip(trials, starts[:-1], starts[1:]):
            t.millivolts(out=emg[a:b])
        labels = np.concatenate([trial_labels(n, t.sequence, self.format.timerest, self.format.timegest, self.trim) for n, t in zip(lengths, trials)])
        repetitions = np.repeat(np.arange(len(trials), dtype=np.int64), lengths)
        times = [t.created for t in trials if t.created is not None]
        folders = list(dict.fromkeys(str(t.path.parent) for t in trials))  # Train folder, then Test
        return Recording(
            subject=subject,
            day=day,
            emg=torch.from_numpy(emg),
            labels=torch.from_numpy(labels),
            repetitions=torch.from_numpy(repetitions),
            fs=self.fs,
            powerline=self.powerline,
            class_names=self.class_names,
            source=" + ".join(folders),
            date=min(times).date().isoformat() if times else None,
            run_starts=tuple(int(s) for s in starts[:-1]),
        )

    def __repr__(self) -> str:
        return f"FlexEMGDataset(root={str(self.root)!r}, trim={self.trim})"


def _warn_if_dates_decrease(recordings: list[Recording]) -> None:
    dated = [r for r in recordings if r.date is not None]
    for a, b in zip(dated, dated[1:]):
        if b.date < a.date:
            warnings.warn(f"{b.source}: session recorded on {b.date}, before the previous session ({a.date}); days follow the session numbers", stacklevel=3)


__all__ = [
    "FLEXEMG_CLASSES",
    "FLEXEMG_GESTURES",
    "FlexEMGDataset",
    "Trial",
    "TrialFormat",
    "header_time",
    "read_trial",
    "trial_labels",
]
