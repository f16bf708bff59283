"""Reliability as measured figures: ``python -m deltacl.reliability [--quick]``.

Runs the measurable parts of the reliability suite (``tests/reliability/``) and prints the
Markdown table of the README. Every number comes from running it in this command:

* **bad input**: every fault case of :data:`FAULTS` (each loader x truncated / corrupt files,
  wrong names, shapes and dtypes, NaN/Inf, labels outside the classes, a class missing on a
  day, too few repetitions, fs / mains missing or inconsistent, a window longer than a
  repetition) is run through :func:`~deltacl.scenarios.runner.run_study`; each must give one
  :class:`~deltacl.errors.DeltaclError` naming the file and the field, raised by deltacl (no
  chained numpy/h5py/scipy traceback), and leave no ``results.csv`` / ``summary.json``;
* **fuzzing**: valid files mutated at random (:func:`fuzz_bytes`, :func:`fuzz_folder_fields`,
  :func:`fuzz_labels`); the only outcomes allowed are valid recordings or a DeltaclError;
* **numerics**: ``learn_one`` streams against the batch solution (:func:`stream_vs_batch`)
  and the conditioning of the factor under forgetting (:func:`forgetting_condition`);
* **interrupted work**: a sweep killed with SIGKILL at seeded random points and resumed
  (:func:`kill_and_resume`); result files corrupted in several ways and the run repeated
  (:func:`corrupt_and_rerun`); every checkpoint loaded with ``torch.load(weights_only=True)``.

The tests import the same builders, so the table and the suite measure the same thing.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import random
import shutil
import signal
import sys
import tempfile
import time
import traceback
import warnings
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from deltacl.errors import ConfigError, DataFormatError, DeltaclError

PACKAGE_DIR = Path(__file__).resolve().parent

# =========================================================================== tiny valid files

FS, MAINS = 1000.0, 50.0
CLASSES = ("rest", "fist", "open")
CH = 4  # channels of the DELTA and folder fakes
REPS = 4  # repetitions per class and day
ROWS = 300  # samples per repetition (0.3 s): 5 windows of 100 ms every 50 ms
GAP = 50  # unlabeled samples between holds (folder format)
N_DAYS = 3
#: flexemg fakes: the real timing scaled down (timerest = timegest = 400 samples, 2000 rows)
FLEX_T, FLEX_ROWS, FLEX_LSB = 400, 2000, 0.0030517578125
FLEX_GESTURES = ("Fist", "Raise", "Lower", "Open")


def chain(**overrides):
    """The signal chain of the fault runs: 100 ms windows every 50 ms, 20-450 Hz."""
    from deltacl.signal.chain import SignalChain

    return SignalChain(**{"band_high": 450.0, "window_ms": 100.0, "hop_ms": 50.0, **overrides})


def delta_matrix(seed: int = 0, classes=(0, 1, 2), reps: int = REPS, rows: int = ROWS) -> np.ndarray:
    """One DELTA day: ``(classes * reps * rows, CH + 1)`` float32, class blocks, label last."""
    rng = np.random.default_rng(seed)
    blocks = []
    for c in classes:
        block = np.empty((reps * rows, CH + 1), np.float32)
        amplitude = 1.0 + 3.0 * (np.arange(CH) == c)
        block[:, :CH] = rng.standard_normal((reps * rows, CH)) * amplitude
        block[:, CH] = c
        blocks.append(block)
    return np.concatenate(blocks)


def delta_dataset(root: Path, **overrides):
    from deltacl.data.delta import DeltaDataset

    kw = {"n_channels": CH, "n_repetitions": REPS, "fs": FS, "powerline": MAINS, "class_names": CLASSES, **overrides}
    return DeltaDataset(root, **kw)


def write_delta_study(root: Path, n_subjects: int = 2) -> list[Path]:
    """Subjects P01..: ``N_DAYS`` valid days each; returns the files."""
    from deltacl.data.delta import delta_path, write_delta_file

    return [write_delta_file(delta_path(root, s, d), delta_matrix(10 * s + d)) for s in range(1, n_subjects + 1) for d in range(N_DAYS)]


def write_h5(path: Path, datasets: dict[str, Any], attrs: dict[str, Any] | None = None) -> Path:
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for name, value in datasets.items():
            f.create_dataset(name, data=value)
        for name, value in (attrs or {}).items():
            f.attrs[name] = value
    return path


def folder_arrays(seed: int = 0, reps: int = REPS, hold: int = ROWS, classes=(0, 1, 2)) -> dict[str, np.ndarray]:
    """One folder-format day: every repetition of every class a hold, unlabeled gaps between."""
    rng = np.random.default_rng(seed)
    emg, labels, repetitions = [], [], []
    for r in range(reps):
        for c in classes:
            amplitude = 1.0 + 4.0 * (np.arange(CH) == c)
            emg.append(rng.standard_normal((hold + GAP, CH)) * amplitude + 3.0)
            labels += [c] * hold + [-1] * GAP
            repetitions += [r] * hold + [-1] * GAP
    return {"emg": np.concatenate(emg), "labels": np.array(labels, np.int32), "repetitions": np.array(repetitions, np.int16)}


def folder_meta(**overrides) -> dict[str, Any]:
    meta = {"fs": FS, "powerline": MAINS, "class_names": list(CLASSES), **overrides}
    return {k: v for k, v in meta.items() if v is not None}


def write_folder_day(path: Path, arrays: dict[str, Any], meta: dict[str, Any] | None = None) -> Path:
    """A day file as a lab writes it: HDF5 (datasets + attributes) or NPZ, by the suffix."""
    meta = folder_meta() if meta is None else meta
    if path.suffix == ".npz":
        path.parent.mkdir(parents=True, exist_ok=True)
        content = {**arrays, **{k: np.asarray(v) for k, v in meta.items()}}
        with open(path, "wb") as f:  # np.savez would append ".npz" to other names
            np.savez(f, **content)
        return path
    return write_h5(path, arrays, meta)


def write_folder_study(root: Path, fmt: str, n_subjects: int = 2) -> list[Path]:
    return [
        write_folder_day(root / f"S{s:02d}" / f"day{d + 1}.{fmt}", folder_arrays(10 * s + d))
        for s in range(1, n_subjects + 1)
        for d in range(N_DAYS)
    ]


def folder_dataset(root: Path, **kw):
    from deltacl.data.folder import FolderDataset

    return FolderDataset(root, **kw)


def flex_raw(seed: int = 0, rows: int = FLEX_ROWS, cols: int = 64) -> np.ndarray:
    """Random ADC counts `(rows, cols)` uint16 (the fault runs only need the loader and the chain to run)."""
    rng = np.random.default_rng(seed)
    return rng.integers(9000, 15000, size=(rows, cols)).astype(np.uint16)


def flex_p(**overrides) -> dict[str, Any]:
    p = {
        "lsbmV": FLEX_LSB,
        "labelnames": np.array(FLEX_GESTURES, dtype=object),
        "sequence": np.array([3, 4, 2, 1], np.uint8),
        "reps": 1,
        "timegest": FLEX_T,
        "timerest": FLEX_T,
    }
    p.update(overrides)
    return {k: v for k, v in p.items() if v is not None}


def write_flex_trial(path: Path, raw: Any = None, p: Any = None, **variables) -> Path:
    import scipy.io

    path.parent.mkdir(parents=True, exist_ok=True)
    content = {"raw": flex_raw() if raw is None else raw, "p": flex_p() if p is None else p, **variables}
    scipy.io.savemat(path, {k: v for k, v in content.items() if v is not None})
    return path


def flex_trial_path(root: Path, subject: str, session: int, kind: str, index: int) -> Path:
    return root / f"{subject}-Session{session}{kind}" / f"{subject}-{index:03d}.mat"


def write_flex_study(root: Path, subjects=("001", "002")) -> list[Path]:
    """Per subject: session 1 (2 Train + 1 Test trials) and session 2 (3 Test trials)."""
    files = []
    seed = 0
    for subject in subjects:
        for session, kind, n in ((1, "Train", 2), (1, "Test", 1), (2, "Test", 3)):
            for i in range(1, n + 1):
                seed += 1
                files.append(write_flex_trial(flex_trial_path(root, subject, session, kind, i), flex_raw(seed), flex_p(sequence=np.roll([1, 2, 3, 4], seed))))
    return files


def flex_dataset(root: Path, **overrides):
    from deltacl.data.flexemg import FlexEMGDataset

    return FlexEMGDataset(root, **{"timerest": FLEX_T, "timegest": FLEX_T, "n_samples": FLEX_ROWS, **overrides})


# --------------------------------------------------------------------------- byte damage


def truncate(path: Path, fraction: float = 1 / 3) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def garble(path: Path, start: int, stop: int, byte: int = 0xA5) -> None:
    """Overwrite bytes ``[start, stop)`` (negative: from the end) with ``byte``."""
    data = bytearray(path.read_bytes())
    start, stop, _ = slice(start, stop).indices(len(data))
    data[start:stop] = bytes([byte]) * (stop - start)
    path.write_bytes(bytes(data))


def h5_data_offset(path: Path, name: str) -> int:
    """File offset of a contiguous dataset's raw data (to damage metadata or data on purpose)."""
    import h5py

    with h5py.File(path, "r") as f:
        return int(f[name].id.get_offset())


# =========================================================================== the fault table


@dataclass(frozen=True)
class Built:
    """A written study with one fault: how to open it, where the fault is, what runs it."""

    make_dataset: Callable[[], Any]
    path: Path | None  # the file (or folder) the error must name; None for a config value
    chain: dict = field(default_factory=dict)
    scenario: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Fault:
    """One (loader, fault) case.

    Attributes:
        loader: ``delta``, ``flexemg``, ``folder-h5`` or ``folder-npz``.
        name: the fault.
        kind: the fault's family (the issue's list): truncated, corrupt, names, shape, dtype,
            nonfinite, labels, class_missing, repetitions, fs_powerline, window.
        field: what the error must name (a field of the file, or a config key).
        error: the expected :class:`DeltaclError` subclass.
        level: ``file`` (the loader refuses it) or ``study`` (only the study can tell, e.g. a
            class missing on a day); both run through ``run_study``.
        build: writes the study into a folder and returns :class:`Built`.
    """

    loader: str
    name: str
    kind: str
    field: str
    error: type[DeltaclError]
    level: str
    build: Callable[[Path], Built]

    @property
    def id(self) -> str:
        return f"{self.loader}: {self.name}"


FAULTS: list[Fault] = []


def fault(loader: str, name: str, kind: str, field: str, error: type[DeltaclError] = DataFormatError, level: str = "file"):
    def register(build: Callable[[Path], Built]) -> Callable[[Path], Built]:
        FAULTS.append(Fault(loader, name, kind, field, error, level, build))
        return build

    return register


# --------------------------------------------------------------------------- DELTA


def _delta_bad(root: Path, matrix: np.ndarray | None = None, datasets: dict | None = None, **dataset_kw) -> Built:
    """P01 valid, P02 day 2 replaced by ``matrix`` (or raw ``datasets``)."""
    from deltacl.data.delta import delta_path

    write_delta_study(root)
    path = delta_path(root, 2, 2)
    if datasets is not None:
        path.unlink()
        write_h5(path, datasets)
    elif matrix is not None:
        path.unlink()
        write_h5(path, {path.stem: matrix})
    return Built(lambda: delta_dataset(root, **dataset_kw), path)


def _with(matrix: np.ndarray, rows, cols, value) -> np.ndarray:
    out = matrix.copy()
    out[rows, cols] = value
    return out


GOOD_DELTA = delta_matrix(22)
LABEL = CH  # the label column


@fault("delta", "truncated file", "truncated", "file")
def _(root):
    b = _delta_bad(root)
    truncate(b.path)
    return b


@fault("delta", "corrupt superblock bytes", "corrupt", "file")
def _(root):
    b = _delta_bad(root)
    garble(b.path, 0, 64)
    return b


@fault("delta", "corrupt metadata bytes", "corrupt", "file")
def _(root):
    b = _delta_bad(root)
    garble(b.path, 96, h5_data_offset(b.path, "P02_02"), 0xFF)
    return b


@fault("delta", "missing day file", "names", "file")
def _(root):
    b = _delta_bad(root)
    b.path.unlink()
    return Built(lambda: delta_dataset(root, days=[0, 1, 2]), b.path)


@fault("delta", "wrong dataset name", "names", "P02_02")
def _(root):
    return _delta_bad(root, datasets={"emg": GOOD_DELTA})


@fault("delta", "a group instead of the dataset", "names", "P02_02")
def _(root):
    from deltacl.data.delta import delta_path

    b = _delta_bad(root)
    b.path.unlink()
    import h5py

    with h5py.File(b.path, "w") as f:
        f.create_group("P02_02").create_dataset("data", data=GOOD_DELTA)
    return Built(b.make_dataset, delta_path(root, 2, 2))


for _name, _matrix in {
    "too few columns": GOOD_DELTA[:, :CH],
    "transposed matrix": np.ascontiguousarray(GOOD_DELTA.T),
    "1-D vector": GOOD_DELTA[:, 0],
    "3-D array": GOOD_DELTA.reshape(2, -1, CH + 1),
    "zero rows": GOOD_DELTA[:0],
}.items():
    fault("delta", _name, "shape", "P02_02")(lambda root, m=_matrix: _delta_bad(root, m))

for _name, _matrix in {
    "strings": GOOD_DELTA.astype("S12"),
    "object (variable-length strings)": np.array([[str(v) for v in row] for row in GOOD_DELTA], dtype=object),
    "complex": GOOD_DELTA.astype(np.complex64),
    "booleans": GOOD_DELTA > 0,
}.items():

    def _build(root, m=_matrix):
        if m.dtype == object:
            import h5py

            from deltacl.data.delta import delta_path

            b = _delta_bad(root)
            b.path.unlink()
            with h5py.File(b.path, "w") as f:
                f.create_dataset("P02_02", data=m.astype(h5py.string_dtype()))
            return Built(b.make_dataset, delta_path(root, 2, 2))
        return _delta_bad(root, m)

    fault("delta", f"dtype: {_name}", "dtype", "P02_02")(_build)

fault("delta", "NaN sample", "nonfinite", "P02_02")(lambda root: _delta_bad(root, _with(GOOD_DELTA, 17, 1, np.nan)))
fault("delta", "Inf sample", "nonfinite", "P02_02")(lambda root: _delta_bad(root, _with(GOOD_DELTA, 17, 1, -np.inf)))
fault("delta", "NaN label", "nonfinite", "P02_02")(lambda root: _delta_bad(root, _with(GOOD_DELTA, 5, LABEL, np.nan)))
fault("delta", "label above the classes", "labels", "P02_02[:, -1] (labels)")(lambda root: _delta_bad(root, _with(GOOD_DELTA, slice(-ROWS, None), LABEL, 7)))
fault("delta", "negative label", "labels", "P02_02[:, -1] (labels)")(lambda root: _delta_bad(root, _with(GOOD_DELTA, slice(0, REPS * ROWS), LABEL, -1)))
fault("delta", "non-integer label", "labels", "P02_02[:, -1] (labels)")(lambda root: _delta_bad(root, _with(GOOD_DELTA, 5, LABEL, 0.5)))
fault("delta", "class split over two blocks", "labels", "P02_02[:, -1] (labels)")(
    lambda root: _delta_bad(root, np.concatenate([GOOD_DELTA, GOOD_DELTA[: REPS * ROWS]]))
)
fault("delta", "class missing on a day", "class_missing", "labels", level="study")(lambda root: _delta_bad(root, delta_matrix(22, classes=(0, 1))))
fault("delta", "a class block cut short (not divisible into repetitions)", "repetitions", "P02_02[:, -1] (labels)")(lambda root: _delta_bad(root, GOOD_DELTA[:-3]))


@fault("delta", "fewer repetitions than calibration + test (n_repetitions=2)", "repetitions", "repetitions", level="study")
def _(root):
    from deltacl.data.delta import delta_path

    return replace(_delta_bad(root, n_repetitions=2), path=delta_path(root, 1, 0))  # the first day already fails


fault("delta", "fs missing (null)", "fs_powerline", "dataset.fs", ConfigError)(lambda root: _no_path(_delta_bad(root, fs=None)))
fault("delta", "powerline missing (null)", "fs_powerline", "dataset.powerline", ConfigError)(lambda root: _no_path(_delta_bad(root, powerline=None)))
fault("delta", "powerline above fs/2", "fs_powerline", "dataset.powerline", ConfigError)(lambda root: _no_path(_delta_bad(root, powerline=600.0)))
fault("delta", "window longer than a repetition (80-sample repetitions)", "window", "preprocessing.chain.window_ms", ConfigError, level="study")(
    lambda root: _delta_bad(root, delta_matrix(22, rows=80))
)


def _no_path(built: Built) -> Built:
    return replace(built, path=None)


# --------------------------------------------------------------------------- flexemg


def _flex_bad(root: Path, **dataset_kw) -> tuple[Path, Callable[[], Any]]:
    """Both subjects valid; returns the path of subject 002's last trial (the one to break)."""
    write_flex_study(root)
    return flex_trial_path(root, "002", 2, "Test", 3), lambda: flex_dataset(root, **dataset_kw)


def _flex_file(mutate: Callable[[Path], None], **dataset_kw) -> Callable[[Path], Built]:
    def build(root: Path) -> Built:
        path, make = _flex_bad(root, **dataset_kw)
        mutate(path)
        return Built(make, path)

    return build


def _rewrite(raw: Any = None, p: Any = None, drop: str | None = None, **variables) -> Callable[[Path], None]:
    def mutate(path: Path) -> None:
        import scipy.io

        content = {"raw": flex_raw(5) if raw is None else raw, "p": flex_p() if p is None else p, **variables}
        if drop:
            content.pop(drop)
        path.unlink()
        scipy.io.savemat(path, content)

    return mutate


def _flex_float(value, at=(123, 5)) -> np.ndarray:
    raw = flex_raw(5).astype(np.float64)
    raw[at] = value
    return raw


fault("flexemg", "truncated file", "truncated", "file")(_flex_file(truncate))
fault("flexemg", "corrupt bytes (first variable's tag)", "corrupt", "file")(_flex_file(lambda p: garble(p, 128, 160, 0xFF)))
fault("flexemg", "corrupt bytes (text header and tag)", "corrupt", "file")(_flex_file(lambda p: garble(p, 0, 200, 0x00)))
fault("flexemg", "raw missing (named 'data')", "names", "raw")(_flex_file(_rewrite(drop="raw", data=flex_raw())))
fault("flexemg", "p missing", "names", "p")(_flex_file(_rewrite(drop="p")))
fault("flexemg", "p.sequence missing", "names", "p.sequence")(_flex_file(_rewrite(p=flex_p(sequence=None))))
fault("flexemg", "p.lsbmV missing", "names", "p.lsbmV")(_flex_file(_rewrite(p=flex_p(lsbmV=None))))
fault("flexemg", "p not a struct", "names", "p")(_flex_file(_rewrite(p=np.arange(3))))
fault("flexemg", "raw rows wrong", "shape", "raw")(_flex_file(_rewrite(raw=flex_raw(rows=FLEX_ROWS - 100))))
fault("flexemg", "raw too few columns", "shape", "raw")(_flex_file(_rewrite(raw=flex_raw(cols=32))))
fault("flexemg", "raw transposed", "shape", "raw")(_flex_file(_rewrite(raw=np.ascontiguousarray(flex_raw().T))))
fault("flexemg", "raw a vector", "shape", "raw")(_flex_file(_rewrite(raw=np.zeros(FLEX_ROWS, np.uint16))))
fault("flexemg", "dtype: raw text", "dtype", "raw")(_flex_file(_rewrite(raw="not numbers")))
fault("flexemg", "dtype: raw complex", "dtype", "raw")(_flex_file(_rewrite(raw=flex_raw().astype(np.complex128))))
fault("flexemg", "dtype: raw a cell array", "dtype", "raw")(_flex_file(_rewrite(raw=np.array([flex_raw()[:2], "x"], dtype=object))))
fault("flexemg", "dtype: p.lsbmV text", "dtype", "p.lsbmV")(_flex_file(_rewrite(p=flex_p(lsbmV="0.003"))))
fault("flexemg", "dtype: p.sequence text", "dtype", "p.sequence")(_flex_file(_rewrite(p=flex_p(sequence=np.array(["a", "b", "c", "d"])))))
fault("flexemg", "NaN sample", "nonfinite", "raw")(_flex_file(_rewrite(raw=_flex_float(np.nan))))
fault("flexemg", "Inf sample", "nonfinite", "raw")(_flex_file(_rewrite(raw=_flex_float(np.inf))))
fault("flexemg", "NaN p.lsbmV", "nonfinite", "p.lsbmV")(_flex_file(_rewrite(p=flex_p(lsbmV=np.nan))))
fault("flexemg", "label outside the classes (p.sequence has 5)", "labels", "p.sequence")(_flex_file(_rewrite(p=flex_p(sequence=np.array([1, 2, 3, 5])))))
fault("flexemg", "label outside the classes (p.sequence has 0)", "labels", "p.sequence")(_flex_file(_rewrite(p=flex_p(sequence=np.array([0, 1, 2, 3])))))
fault("flexemg", "labelnames not the four gestures", "labels", "p.labelnames")(
    _flex_file(_rewrite(p=flex_p(labelnames=np.array(["Fist", "Raise", "Lower", "Point"], dtype=object))))
)
fault("flexemg", "class missing in a trial (p.sequence 1,1,2,3)", "class_missing", "p.sequence")(_flex_file(_rewrite(p=flex_p(sequence=np.array([1, 1, 2, 3])))))
fault("flexemg", "timing inconsistent (p.timerest)", "fs_powerline", "p.timerest")(_flex_file(_rewrite(p=flex_p(timerest=FLEX_T // 2))))


@fault("flexemg", "fewer repetitions than calibration + test (a session of 2 trials)", "repetitions", "repetitions", level="study")
def _(root):
    path, make = _flex_bad(root)
    path.unlink()
    return Built(make, path.parent)


fault("flexemg", "fs inconsistent with the files (dataset.fs=2000)", "fs_powerline", "dataset.fs", ConfigError)(lambda root: Built(_flex_bad(root, fs=2000.0)[1], None))
fault("flexemg", "powerline inconsistent (dataset.powerline=50)", "fs_powerline", "dataset.powerline", ConfigError)(
    lambda root: Built(_flex_bad(root, powerline=50.0)[1], None)
)


@fault("flexemg", "window longer than a repetition (trim 0.45)", "window", "preprocessing.chain.window_ms", ConfigError, level="study")
def _(root):
    path, make = _flex_bad(root, trim=0.45)  # 400 - 2 * 180 = 40 labeled samples per hold
    return Built(make, flex_trial_path(root, "001", 1, "Train", 1).parent)


# --------------------------------------------------------------------------- the folder format


def _folder_bad(root: Path, fmt: str, arrays: dict | None = None, meta: dict | None = None, **dataset_kw) -> Built:
    """S01 valid, S02's last day replaced by ``arrays`` / ``meta``."""
    files = write_folder_study(root, fmt)
    path = files[-1]
    if arrays is not None or meta is not None:
        path.unlink()
        write_folder_day(path, folder_arrays(23) if arrays is None else arrays, meta)
    return Built(lambda: folder_dataset(root, **dataset_kw), path)


def _without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


GOOD_DAY = folder_arrays(23)
N_GOOD = len(GOOD_DAY["labels"])


def _day(**changes) -> dict:
    return {**GOOD_DAY, **changes}


def _emg_with(value, at=(17, 3)) -> dict:
    emg = GOOD_DAY["emg"].copy()
    emg[at] = value
    return _day(emg=emg)


def _labels_where(cond_label: int, value: int) -> np.ndarray:
    return np.where(GOOD_DAY["labels"] == cond_label, value, GOOD_DAY["labels"]).astype(np.int64)


def _fewer_reps() -> dict:
    return folder_arrays(23, reps=2)


def _h5_object_emg(path: Path) -> None:
    import h5py

    path.unlink()
    with h5py.File(path, "w") as f:
        f.create_dataset("emg", data=np.array([[str(v) for v in row] for row in GOOD_DAY["emg"][:50]], dtype=h5py.string_dtype()))
        for k in ("labels", "repetitions"):
            f.create_dataset(k, data=GOOD_DAY[k])
        for k, v in folder_meta().items():
            f.attrs[k] = v


def _npz_object_emg(path: Path) -> None:
    path.unlink()
    with open(path, "wb") as f:
        np.savez(f, **_day(emg=np.array([[object()]], dtype=object)), **{k: np.asarray(v) for k, v in folder_meta().items()})


FOLDER_CASES: dict[str, tuple[str, str, dict | None, dict | None, str]] = {
    # name: (kind, field, arrays, meta, level)
    "emg missing (named 'EMG')": ("names", "emg", {**_without(GOOD_DAY, "emg"), "EMG": GOOD_DAY["emg"]}, None, "file"),
    "labels missing": ("names", "labels", _without(GOOD_DAY, "labels"), None, "file"),
    "repetitions missing": ("names", "repetitions", _without(GOOD_DAY, "repetitions"), None, "file"),
    "emg a vector": ("shape", "emg", _day(emg=GOOD_DAY["emg"][:, 0]), None, "file"),
    "emg 3-D": ("shape", "emg", _day(emg=GOOD_DAY["emg"].reshape(2, -1, CH)), None, "file"),
    "emg transposed": ("shape", "emg", _day(emg=np.ascontiguousarray(GOOD_DAY["emg"].T)), None, "file"),
    "emg empty (0 channels)": ("shape", "emg", _day(emg=np.zeros((N_GOOD, 0))), None, "file"),
    "labels too short": ("shape", "labels", _day(labels=GOOD_DAY["labels"][:-5]), None, "file"),
    "labels 2-D (n, 2)": ("shape", "labels", _day(labels=np.stack([GOOD_DAY["labels"]] * 2, 1)), None, "file"),
    "repetitions too long": ("shape", "repetitions", _day(repetitions=np.concatenate([GOOD_DAY["repetitions"], [0]])), None, "file"),
    "dtype: emg strings": ("dtype", "emg", _day(emg=GOOD_DAY["emg"].astype("S8")), None, "file"),
    "dtype: emg complex": ("dtype", "emg", _day(emg=GOOD_DAY["emg"].astype(np.complex64)), None, "file"),
    "dtype: emg booleans": ("dtype", "emg", _day(emg=GOOD_DAY["emg"] > 3), None, "file"),
    "dtype: labels strings": ("dtype", "labels", _day(labels=GOOD_DAY["labels"].astype("S3")), None, "file"),
    "dtype: labels complex": ("dtype", "labels", _day(labels=GOOD_DAY["labels"].astype(np.complex64)), None, "file"),
    "dtype: labels non-integer floats": ("dtype", "labels", _day(labels=GOOD_DAY["labels"] + 0.5), None, "file"),
    "dtype: repetitions floats with NaN": ("dtype", "repetitions", _day(repetitions=np.where(GOOD_DAY["labels"] == 1, np.nan, GOOD_DAY["repetitions"])), None, "file"),
    "dtype: fs a string": ("dtype", "fs", None, folder_meta(fs="1000 Hz"), "file"),
    "dtype: fs complex": ("dtype", "fs", None, folder_meta(fs=np.complex128(1000)), "file"),
    "dtype: fs an array": ("dtype", "fs", None, folder_meta(fs=np.array([1000.0, 1000.0])), "file"),
    "dtype: class_names numbers": ("dtype", "class_names", None, folder_meta(class_names=np.array([1, 2, 3])), "file"),
    "dtype: date a number": ("dtype", "date", None, folder_meta(date=20240301), "file"),
    "NaN sample": ("nonfinite", "emg", _emg_with(np.nan), None, "file"),
    "Inf sample": ("nonfinite", "emg", _emg_with(np.inf), None, "file"),
    "sample beyond float32 (1e300)": ("nonfinite", "emg", _emg_with(1e300), None, "file"),
    "fs infinite": ("nonfinite", "fs", None, folder_meta(fs=np.inf), "file"),
    "label above class_names": ("labels", "labels", _day(labels=_labels_where(2, 3)), None, "file"),
    "label below -1": ("labels", "labels", _day(labels=_labels_where(-1, -2)), None, "file"),
    "huge label without class_names": ("labels", "labels", _day(labels=_labels_where(2, 10**12)), _without(folder_meta(), "class_names"), "file"),
    "huge repetition index": ("repetitions", "repetitions", _day(repetitions=np.where(GOOD_DAY["repetitions"] == 3, 10**12, GOOD_DAY["repetitions"])), None, "file"),
    "negative repetition on a labeled sample": ("repetitions", "repetitions", _day(repetitions=np.where(GOOD_DAY["labels"] == 0, -1, GOOD_DAY["repetitions"])), None, "file"),
    "repetition split in two blocks": (
        "repetitions", "repetitions", _day(repetitions=np.where((GOOD_DAY["labels"] == 2) & (GOOD_DAY["repetitions"] == 3), 0, GOOD_DAY["repetitions"])), None, "file",
    ),
    "bad run_starts": ("shape", "run_starts", _day(run_starts=np.array([5, 10])), None, "file"),
    "class missing on a day": ("class_missing", "labels", folder_arrays(23, classes=(0, 1)), None, "study"),
    "class missing on a day (no class_names)": ("class_missing", "labels", folder_arrays(23, classes=(0, 2)), _without(folder_meta(), "class_names"), "file"),
    "fewer repetitions than calibration + test": ("repetitions", "repetitions", _fewer_reps(), None, "study"),
    "fs missing": ("fs_powerline", "fs", None, _without(folder_meta(), "fs"), "file"),
    "powerline missing": ("fs_powerline", "powerline", None, _without(folder_meta(), "powerline"), "file"),
    "fs inconsistent across days": ("fs_powerline", "fs", None, folder_meta(fs=2000.0), "file"),
    "powerline inconsistent across days": ("fs_powerline", "powerline", None, folder_meta(powerline=60.0), "file"),
    "class_names inconsistent across days": ("fs_powerline", "class_names", None, folder_meta(class_names=["rest", "close", "open"]), "file"),
    "channel count inconsistent across days": ("shape", "emg", _day(emg=GOOD_DAY["emg"][:, :2]), None, "file"),
    "powerline above fs/2": ("fs_powerline", "powerline", None, folder_meta(powerline=600.0), "file"),
    "window longer than a repetition": ("window", "preprocessing.chain.window_ms", folder_arrays(23, hold=60), None, "study"),
}

for _fmt in ("h5", "npz"):
    loader = f"folder-{_fmt}"
    fault(loader, "truncated file", "truncated", "file")(lambda root, f=_fmt: _mutated(_folder_bad(root, f), truncate))
    fault(loader, "corrupt header bytes", "corrupt", "file")(lambda root, f=_fmt: _mutated(_folder_bad(root, f), lambda p: garble(p, 0, 64)))
    fault(loader, "corrupt bytes in the middle", "corrupt", "file")(
        lambda root, f=_fmt: _mutated(_folder_bad(root, f), _garble_middle)
    )
    fault(loader, "dtype: emg object / variable-length strings", "dtype", "emg")(
        lambda root, f=_fmt: _mutated(_folder_bad(root, f), _h5_object_emg if f == "h5" else _npz_object_emg)
    )
    for _name, (_kind, _field, _arrays, _meta, _level) in FOLDER_CASES.items():
        _error = ConfigError if _field.startswith("preprocessing.") else DataFormatError
        fault(loader, _name, _kind, _field, _error, _level)(lambda root, f=_fmt, a=_arrays, m=_meta: _folder_bad(root, f, a, m))
    fault(loader, "fs inconsistent with dataset.fs", "fs_powerline", "fs")(lambda root, f=_fmt: replace(_folder_bad(root, f, fs=2000.0), path=root / "S01" / f"day1.{f}"))


def _garble_middle(path: Path) -> None:
    """h5: the metadata between the superblock and the first data; npz: the middle of the archive."""
    if path.suffix == ".npz":
        size = path.stat().st_size
        garble(path, size // 2, size // 2 + 32, 0x00)
    else:
        garble(path, 96, h5_data_offset(path, "emg"), 0xFF)


def _mutated(built: Built, mutate: Callable[[Path], None]) -> Built:
    mutate(built.path)
    return built


# --------------------------------------------------------------------------- running one case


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


def raised_cleanly(exc: BaseException) -> bool:
    """No chained exception shown, and the innermost frame is deltacl's own code."""
    if exc.__cause__ is not None or (exc.__context__ is not None and not exc.__suppress_context__):
        return False
    frames = traceback.extract_tb(exc.__traceback__)
    return bool(frames) and Path(frames[-1].filename).resolve().is_relative_to(PACKAGE_DIR)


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


# =========================================================================== fuzzing

FUZZ_KINDS = ("delta", "flexemg", "folder-h5", "folder-npz")
#: the fuzzed flexemg trials are shorter still (40-sample periods, 200 rows): mutations hit
#: the header and the struct as often as the counts
FUZZ_FLEX_T, FUZZ_FLEX_ROWS = 40, 200


def fuzz_root(workdir: Path, kind: str) -> Path:
    return Path(workdir) / f"fuzz-{kind}"


def fuzz_file(workdir: Path, kind: str) -> Path:
    """Where the fuzzed file of ``kind`` lives (one subject, one day / trial)."""
    root = fuzz_root(workdir, kind)
    if kind == "delta":
        from deltacl.data.delta import delta_path

        return delta_path(root, 1, 0)
    if kind == "flexemg":
        return flex_trial_path(root, "001", 1, "Train", 1)
    return root / "S01" / f"day1.{kind.split('-')[1]}"


def fuzz_template(workdir: Path, kind: str) -> bytes:
    """The bytes of a small valid file of ``kind`` (written once under ``workdir``)."""
    path = fuzz_file(workdir, kind)
    if not path.is_file():
        if kind == "delta":
            from deltacl.data.delta import write_delta_file

            write_delta_file(path, delta_matrix(0, rows=30))
        elif kind == "flexemg":
            write_flex_trial(path, flex_raw(0, rows=FUZZ_FLEX_ROWS), flex_p(timerest=FUZZ_FLEX_T, timegest=FUZZ_FLEX_T))
        else:
            write_folder_day(path, folder_arrays(0, hold=30))
    data = path.read_bytes()
    assert load_outcome(kind, workdir) == "valid", f"the {kind} fuzz template does not load"
    return data


def load_kind(kind: str, workdir: Path) -> list:
    """Load the fuzzed subject of ``kind`` through its loader: a list of recordings."""
    root = fuzz_root(workdir, kind)
    if kind == "delta":
        return delta_dataset(root, days=[0]).load_subject("P01")
    if kind == "flexemg":
        return flex_dataset(root, timerest=FUZZ_FLEX_T, timegest=FUZZ_FLEX_T, n_samples=FUZZ_FLEX_ROWS).load_subject("001")
    return folder_dataset(root).load_subject("S01")


def load_outcome(kind: str, workdir: Path) -> str:
    """``"valid"`` (a list of valid recordings), ``"refused"`` (a DeltaclError), else
    ``"escaped: <type>: <message>"`` with the innermost frames: a bug."""
    from deltacl.data.recording import Recording

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            recordings = load_kind(kind, workdir)
        except DeltaclError:
            return "refused"
        except Exception as exc:  # noqa: BLE001 - that is what is measured
            where = "".join(traceback.format_exception(exc)[-4:])
            return f"escaped: {type(exc).__name__}: {exc}\n{where}"
    if not isinstance(recordings, list) or not recordings or not all(isinstance(r, Recording) for r in recordings):
        return f"escaped: not a list of recordings: {type(recordings).__name__}"
    for rec in recordings:
        try:
            rec.validate()
        except DeltaclError as exc:
            return f"escaped: an invalid recording was returned: {exc}"
        if not rec.segments():
            return "escaped: a recording without any labeled segment was returned"
    return "valid"


def mutate_bytes(template: bytes, edits: list[tuple[int, int]], cut: int | None = None) -> bytes:
    """``template`` with ``data[position % len] = value`` for each edit, then cut to ``cut`` bytes."""
    data = bytearray(template)
    for position, value in edits:
        data[position % len(data)] = value & 0xFF
    return bytes(data if cut is None else data[: max(0, cut)])


def fuzz_bytes(kind: str, workdir: Path, template: bytes, edits: list[tuple[int, int]], cut: int | None = None) -> str:
    """Write the mutated bytes over the fuzzed file and load it: :func:`load_outcome`."""
    fuzz_file(workdir, kind).write_bytes(mutate_bytes(template, edits, cut))
    return load_outcome(kind, workdir)


def fuzz_folder_fields(fmt: str, workdir: Path, fields: dict[str, Any], attrs: dict[str, Any] | None = None) -> str | None:
    """Write a folder-format day with arbitrary ``fields`` (datasets / arrays) and ``attrs``
    (HDF5 attributes; NPZ: more arrays) and load it. ``None``: the writer itself refused the
    values (h5py cannot store every dtype), so there was nothing to load."""
    kind = f"folder-{fmt}"
    path = fuzz_file(workdir, kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        path.unlink()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if fmt == "npz":
                with open(path, "wb") as f:
                    np.savez(f, **{k: np.asarray(v) for k, v in {**fields, **(attrs or {})}.items()})
            else:
                write_h5(path, fields, attrs)
    except (TypeError, ValueError, OSError):
        return None
    return load_outcome(kind, workdir)


def fuzz_labels(kind: str, workdir: Path, labels: np.ndarray, repetitions: np.ndarray | None = None) -> str | None:
    """A day whose label (and, folder format, repetition) arrays are ``labels`` / ``repetitions``
    (DELTA: the label column; the EMG is noise of the same length)."""
    n = len(labels)
    emg = np.random.default_rng(n).standard_normal((max(n, 1), CH)).astype(np.float32)[:n]
    if kind == "delta":
        from deltacl.data.delta import write_delta_file

        path = fuzz_file(workdir, kind)
        matrix = np.concatenate([emg, np.asarray(labels, np.float64)[:, None]], axis=1)
        write_delta_file(path, matrix)
        return load_outcome(kind, workdir)
    reps = np.zeros(n, np.int64) if repetitions is None else repetitions
    return fuzz_folder_fields(kind.split("-")[1], workdir, {"emg": emg, "labels": labels, "repetitions": reps}, folder_meta())


# --------------------------------------------------------------------------- random examples (no hypothesis needed)

_DTYPES = ("float32", "float64", "int16", "int64", "uint8", "bool", "complex64", "S4", "U4")


def random_array(rng: np.random.Generator, n: int, ndim: int | None = None) -> np.ndarray:
    """An array of random dtype and shape, often ``(n,)`` / ``(n, CH)``, values incl. NaN/Inf/huge."""
    ndim = int(rng.integers(0, 4)) if ndim is None else ndim
    shape = tuple(int(rng.choice([n, CH, 0, 1, int(rng.integers(1, 2 * n + 2))])) for _ in range(ndim))
    dtype = np.dtype(str(rng.choice(_DTYPES)))
    size = int(np.prod(shape)) if shape else 1
    values = rng.choice([-2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 0.5, np.nan, np.inf, 1e12, float(n)], size=size) * rng.choice([1, 1, 1, -1], size=size)
    with np.errstate(all="ignore"):
        if dtype.kind in "SU":
            return values.astype(str).astype(dtype).reshape(shape)
        if dtype.kind in "iub":
            values = np.nan_to_num(values, nan=0, posinf=1e12, neginf=-1e12)
            if dtype.kind in "iu":
                info = np.iinfo(dtype)
                values = np.clip(values, info.min, info.max)
        return values.astype(dtype).reshape(shape)


def random_folder_fields(rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, Any]]:
    """Folder-format fields: each present or not, valid or random (shape, dtype, values)."""
    good = folder_arrays(int(rng.integers(0, 1000)), reps=int(rng.integers(1, 4)), hold=30)
    n = len(good["labels"])
    fields: dict[str, Any] = {}
    for name in ("emg", "labels", "repetitions"):
        roll = rng.random()
        if roll < 0.6:
            fields[name] = good[name]
        elif roll < 0.95:
            fields[name] = random_array(rng, n, 2 if name == "emg" else 1)
    attrs: dict[str, Any] = {}
    for name, value in folder_meta(date="2024-03-01", run_starts=np.array([0])).items():
        roll = rng.random()
        if roll < 0.6:
            attrs[name] = value
        elif roll < 0.9:
            attrs[name] = random_array(rng, 3, int(rng.integers(0, 2)))
    if "run_starts" in attrs:
        fields["run_starts"] = attrs.pop("run_starts")
    return fields, attrs


def random_labels(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Label and repetition arrays built from random runs (often valid, often not)."""
    labels, reps = [], []
    for _ in range(int(rng.integers(1, 12))):
        length = int(rng.choice([1, 5, 30, 40]))
        labels += [int(rng.choice([-2, -1, 0, 0, 1, 1, 2, 2, 3, 7, 10**9]))] * length
        reps += [int(rng.choice([-1, 0, 0, 1, 1, 2, 5, 10**9]))] * length
    return np.array(labels, np.int64), np.array(reps, np.int64)


def run_fuzz(workdir: Path, examples: int, seed: int = 0) -> dict[str, Counter]:
    """``examples`` random inputs per loader (byte damage, random fields, random labels):
    ``{loader: Counter(valid=..., refused=..., escaped=...)}`` and the escapes themselves."""
    rng = np.random.default_rng(seed)
    counts: dict[str, Counter] = {kind: Counter() for kind in FUZZ_KINDS}
    escapes: list[str] = []
    templates = {kind: fuzz_template(workdir, kind) for kind in FUZZ_KINDS}
    for i in range(examples):
        for kind in FUZZ_KINDS:
            style = i % 3
            if style == 0 or kind == "flexemg":  # byte damage: flips (often near the metadata), maybe a cut
                template = templates[kind]
                span = len(template) if rng.random() < 0.5 else min(len(template), 4096)
                edits = [(int(rng.integers(0, span)), int(rng.integers(0, 256))) for _ in range(int(rng.integers(1, 9)))]
                cut = int(rng.integers(0, len(template))) if rng.random() < 0.2 else None
                outcome = fuzz_bytes(kind, workdir, template, edits, cut)
            elif style == 1 and kind.startswith("folder"):
                outcome = fuzz_folder_fields(kind.split("-")[1], workdir, *random_folder_fields(rng))
            else:
                outcome = fuzz_labels(kind, workdir, *random_labels(rng))
            if outcome is None:
                continue
            label = outcome.split(":")[0]
            counts[kind][label] += 1
            if label == "escaped":
                escapes.append(f"{kind}: {outcome}")
        if i == 0:
            for kind in FUZZ_KINDS:  # restore the templates' files after the first round of damage
                fuzz_file(workdir, kind).write_bytes(templates[kind])
    counts["_escapes"] = Counter(escapes)  # type: ignore[assignment]
    return counts


# =========================================================================== numerics


class one_thread:
    """Run torch on one intra-op thread inside the block (restored after).

    ``learn_one`` is made of small BLAS-2 calls: on a loaded 2-core machine two intra-op
    threads made it ~50x slower (7.6 ms instead of 77 us per update at M = 100), so the timed
    numerics run single-threaded.
    """

    def __enter__(self):
        import torch

        self.saved = torch.get_num_threads()
        torch.set_num_threads(1)
        return self

    def __exit__(self, *exc):
        import torch

        torch.set_num_threads(self.saved)


def stream_data(n: int, d: int = 64, n_classes: int = 7, seed: int = 0):
    """``x (n, d)`` uniform in [0, 1] (float64) and labels ``y (n,)`` in ``0..n_classes-1``
    from a fixed random linear map (so the classes are learnable, not noise)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, d, generator=g, dtype=torch.float64)
    y = ((x - 0.5) @ torch.randn(d, n_classes, generator=g, dtype=torch.float64)).argmax(1)
    return x, y


def stream_vs_batch(n: int, m: int, seed: int = 0, lam: float = 0.01, gamma: float = 0.5) -> dict[str, float]:
    """``n`` sample-by-sample ``RFRLSC.learn_one`` updates against ``RFRLSC.fit`` on the same data.

    Returns ``rel_error = max |W_inc - W_batch| / max |W_batch|``, the streaming time in seconds
    and the time per update in microseconds.
    """
    from deltacl.learners import RFRLSC

    x, y = stream_data(n, seed=seed)
    with one_thread():
        inc = RFRLSC(lam=lam, gamma=gamma, n_features=m, seed=seed)
        start = time.perf_counter()
        for i in range(n):
            inc.learn_one(x[i], int(y[i]))
        seconds = time.perf_counter() - start
        batch = RFRLSC(lam=lam, gamma=gamma, n_features=m, seed=seed).fit(x, y)
    diff = (inc.weights - batch.weights).abs().max() / batch.weights.abs().max()
    return {"n": n, "m": m, "rel_error": float(diff), "seconds": seconds, "us_per_update": seconds / n * 1e6}


def forgetting_condition(n: int, m: int, beta: float = 0.999, every: int = 1000, seed: int = 1, lam: float = 0.01) -> list[tuple[int, float, float]]:
    """Stream ``n`` bounded samples (inputs in [0, 1]) through ``RFRLSC(forgetting=beta).learn_one``
    and every ``every`` updates record ``(t, cond_2(R), max|diag R| / min|diag R|)``."""
    import torch

    from deltacl.learners import RFRLSC

    x, y = stream_data(n, seed=seed)
    out = []
    with one_thread():
        model = RFRLSC(lam=lam, gamma=0.5, n_features=m, seed=0, forgetting=beta)
        for i in range(n):
            model.learn_one(x[i], int(y[i]))
            if (i + 1) % every == 0:
                r = model.factor
                diag = r.diagonal().abs()
                out.append((i + 1, float(torch.linalg.cond(r)), float(diag.max() / diag.min())))
    return out


# =========================================================================== interrupted work

#: the tiny sweep of tests/scenarios/test_resume.py: 3 days x 4 repetitions of 0.5 s at 1 kHz,
#: every day order (6 orders in 3 groups) x 3 settings = 9 units of work
SWEEP = {"fs": 1000.0, "repetition_s": 0.5, "n_repetitions": 4, "n_days": 3}
SWEEP_UNITS = 9


def sweep(run_dir: str, cache: str, child: bool = False) -> None:
    """Run the tiny sweep into ``run_dir``.

    Args:
        child: this is a process that may be killed: one torch thread (the 2-core machines
            are shared), warnings silenced, and a thread lock for tqdm (its default, a
            multiprocessing lock, would leak a semaphore at every SIGKILL).
    """
    from deltacl.data.synthetic import SyntheticDelta
    from deltacl.learners import RFRLSC
    from deltacl.scenarios.days import DaysScenario
    from deltacl.scenarios.runner import StudyConfig, run_study
    from deltacl.signal.chain import SignalChain

    if child:
        import threading

        from tqdm import tqdm

        tqdm.set_lock(threading.RLock())
        warnings.simplefilter("ignore")
    with one_thread():
        dataset = SyntheticDelta(cache, **SWEEP)
        run_study(dataset, SignalChain(band_high=450.0), lambda: RFRLSC(n_features=300), DaysScenario(orders="all"), run_dir, StudyConfig(learner_cls=RFRLSC, progress=False))


def _context():
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")  # children fork from a clean server: fast, no inherited threads
    # not this module itself: a child re-imports the parent's __main__ (this module under
    # `python -m deltacl.reliability`), which must not be imported already
    ctx.set_forkserver_preload(["deltacl.scenarios.runner", "deltacl.data.synthetic", "deltacl.learners", "deltacl.signal.chain"])
    return ctx


def start_sweep(run_dir: Path, cache: Path):
    proc = _context().Process(target=sweep, args=(str(run_dir), str(cache), True), daemon=True)
    proc.start()
    return proc


def run_sweep(run_dir: Path, cache: Path, timeout: float = 600) -> float:
    """Run the sweep to completion in a child process; returns its wall time."""
    start = time.perf_counter()
    proc = start_sweep(run_dir, cache)
    proc.join(timeout)
    if proc.exitcode != 0:
        raise RuntimeError(f"the sweep in {run_dir} failed (exit code {proc.exitcode})")
    return time.perf_counter() - start


def csv_rows(path: Path) -> list[tuple[str, ...]]:
    with open(path, newline="", encoding="utf-8") as f:
        return [tuple(row) for row in csv.reader(f)]


def compare_rows(reference: Path, result: Path) -> dict[str, int]:
    """Rows of two results files: compared, lost (in the reference only), duplicated, and
    whether the files are byte-identical."""
    ref, got = csv_rows(reference), csv_rows(result)
    ref_count, got_count = Counter(ref[1:]), Counter(got[1:])
    lost = sum((ref_count - got_count).values())
    extra = sum((got_count - ref_count).values())
    duplicated = sum(c - 1 for c in got_count.values() if c > 1)
    return {"compared": len(ref) - 1, "lost": lost, "extra": extra, "duplicated": duplicated, "identical": int(reference.read_bytes() == result.read_bytes())}


def visible_parts_valid(run_dir: Path) -> bool:
    """Every visible part file passes :func:`~deltacl.scenarios.store.check_rows`."""
    from deltacl.scenarios.store import check_rows

    for part in (run_dir / "parts").glob("*.csv"):
        try:
            check_rows(part, part.name)
        except DeltaclError:
            return False
    return True


def kill_and_resume(workdir: Path, kills: int = 6, seed: int = 0, reference: Path | None = None) -> dict[str, Any]:
    """Kill the sweep with SIGKILL ``kills`` times at seeded random points, resume it, compare.

    A kill point is "after ``r`` more parts appeared (``r`` in 0..3, at most 8 in all), plus a random delay of
    up to one unit's time", so kills land during data generation, feature extraction, training,
    part writing and consolidation alike. The killed sweep uses its own data cache, so the
    first kills may also hit the synthetic data generation.
    """
    import json

    rng = random.Random(seed)
    workdir = Path(workdir)
    if reference is None:
        reference = workdir / "reference"
        run_sweep(reference, workdir / "cache-reference")
    unit = float(json.loads((reference / "summary.json").read_text())["elapsed_s"]) / SWEEP_UNITS
    run_dir, cache = workdir / "killed", workdir / "cache-killed"
    done, attempts, resumed, finished_early, half_written, points = 0, 0, 0, 0, 0, []
    while done < kills and attempts < 10 * kills:
        attempts += 1
        before = len(list((run_dir / "parts").glob("*.csv"))) if (run_dir / "parts").is_dir() else 0
        resumed += run_dir.is_dir()
        target, delay = min(before + rng.choice([0, 1, 2, 3]), SWEEP_UNITS - 1), rng.uniform(0.0, unit)
        proc = start_sweep(run_dir, cache)
        deadline = time.monotonic() + 300
        while proc.is_alive() and time.monotonic() < deadline and len(list((run_dir / "parts").glob("*.csv"))) < target:
            time.sleep(0.005)
        time.sleep(delay)
        if proc.is_alive():
            os.kill(proc.pid, signal.SIGKILL)
            proc.join()
            done += 1
            points.append((target - before, round(delay, 3)))
            if not visible_parts_valid(run_dir):
                half_written += 1
        else:
            proc.join()
            if (run_dir / "summary.json").exists():  # finished before the kill: start a new sweep
                finished_early += 1
                shutil.rmtree(run_dir)
    parts_before_resume = len(list((run_dir / "parts").glob("*.csv")))
    resumed += run_dir.is_dir()
    run_sweep(run_dir, cache)
    rows = compare_rows(reference / "results.csv", run_dir / "results.csv")
    return {
        "kills": done,
        "attempts": attempts,
        "points": points,
        "parts_before_final_resume": parts_before_resume,
        "half_written_parts_seen": half_written,
        "resumes": resumed,
        "finished_before_the_kill": finished_early,
        **rows,
        "reference": reference,
        "run_dir": run_dir,
    }


def corruptions() -> dict[str, Callable[[Path], None]]:
    """Ways to damage a finished run's result files, by name (each applied to one run folder)."""

    def part(run_dir: Path) -> Path:
        return sorted((run_dir / "parts").glob("*.csv"))[3]

    def truncate_mid_row(run_dir: Path) -> None:
        p = part(run_dir)
        text = p.read_text()
        p.write_text(text[: len(text) // 2 + 7])

    def garbage(run_dir: Path) -> None:
        p = part(run_dir)
        data = bytearray(p.read_bytes())
        data[len(data) // 3 : len(data) // 3 + 40] = bytes(range(200, 240))
        p.write_bytes(bytes(data))

    def wrong_header(run_dir: Path) -> None:
        p = part(run_dir)
        p.write_text(p.read_text().replace("accuracy", "acc", 1))

    def accuracy_out_of_range(run_dir: Path) -> None:
        p = part(run_dir)
        lines = p.read_text().splitlines(keepends=True)
        cells = next(csv.reader([lines[1]]))
        cells[10] = "1.5"
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(cells)
        p.write_text("".join([lines[0], buf.getvalue(), *lines[2:]]))

    def not_a_number(run_dir: Path) -> None:
        p = part(run_dir)
        lines = p.read_text().splitlines(keepends=True)
        p.write_text("".join([lines[0], lines[1].replace(",calibration,", ",calibration,", 1).replace(",0,", ",zero,", 1), *lines[2:]]))

    def another_units_rows(run_dir: Path) -> None:
        parts = sorted((run_dir / "parts").glob("*.csv"))
        parts[3].write_bytes(parts[4].read_bytes())

    def empty_part(run_dir: Path) -> None:
        part(run_dir).write_text("")

    def results_truncated(run_dir: Path) -> None:
        p = run_dir / "results.csv"
        text = p.read_text()
        p.write_text(text[: len(text) // 2 + 5])

    def results_garbage_appended(run_dir: Path) -> None:
        with open(run_dir / "results.csv", "ab") as f:
            f.write(b"\x00\xff garbage, not a row\n")

    def results_wrong_header(run_dir: Path) -> None:
        p = run_dir / "results.csv"
        p.write_text(p.read_text().replace("subject", "Subject", 1))

    return {
        "part truncated mid-row": truncate_mid_row,
        "part with garbage bytes": garbage,
        "part with a wrong header": wrong_header,
        "part with accuracy 1.5": accuracy_out_of_range,
        "part with a non-number": not_a_number,
        "part holding another unit's rows": another_units_rows,
        "part emptied": empty_part,
        "results.csv truncated mid-row": results_truncated,
        "results.csv with garbage appended": results_garbage_appended,
        "results.csv with a wrong header": results_wrong_header,
    }


def corrupt_and_rerun(workdir: Path, reference: Path, cache: Path, only: list[str] | None = None) -> list[dict[str, Any]]:
    """For each of :func:`corruptions` (or those named in ``only``): copy the finished reference
    run, damage it, run the sweep again in it, and report what happened (warnings, quarantined
    parts, rows against the reference)."""
    out = []
    for i, (name, damage) in enumerate(corruptions().items()):
        if only is not None and name not in only:
            continue
        run_dir = Path(workdir) / f"corrupt{i}"
        shutil.copytree(reference, run_dir)
        (run_dir / "summary.json").unlink()  # as if the run had stopped before the end
        damage(run_dir)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            warnings.filterwarnings("ignore", message=".*constant over the normalization.*")
            try:
                sweep(str(run_dir), str(cache))
                refused = None
            except DeltaclError as exc:
                refused = str(exc)
        messages = [str(w.message) for w in caught if "corrupt" in str(w.message) or "rewritten" in str(w.message)]
        quarantined = sorted(p.name for p in (run_dir / "parts" / "corrupt").glob("*")) if (run_dir / "parts" / "corrupt").is_dir() else []
        rows = compare_rows(reference / "results.csv", run_dir / "results.csv") if refused is None else {}
        out.append({"corruption": name, "refused": refused, "warnings": messages, "quarantined": quarantined, **rows, "run_dir": run_dir})
    return out


def checkpoints_load(run_dir: Path) -> tuple[int, list[str]]:
    """Load every file under ``checkpoints/`` (and ``kpca/``) with ``torch.load(weights_only=True)``;
    returns ``(files loaded, failures)``."""
    import torch

    loaded, failures = 0, []
    for path in sorted([*(run_dir / "checkpoints").glob("*"), *(run_dir / "kpca").glob("*")]):
        try:
            torch.load(path, weights_only=True)
            loaded += 1
        except Exception as exc:  # noqa: BLE001
            failures.append(f"{path.name}: {type(exc).__name__}: {exc}")
    return loaded, failures


# =========================================================================== the exported controller
#
# The prosthesis side (issue 11): sensor faults streamed through the controller, bad daily
# calibrations, tampered controller files and untrusted checkpoint / kpca files. Every case
# ends as one of CONTROLLER_OUTCOMES:
#   clean        - the designed behaviour: faults held and counted, the safe gesture, recovery;
#                  a refusal with the controller's one-line error and the state bit-identical;
#                  a DataFormatError naming the file, raised by deltacl with no chained traceback
#   traceback    - another exception (a torch / pickle error where a one-line refusal was due)
#   silent wrong - accepted: NaN scores, decisions off the clean stream, a changed model, a
#                  file loaded (or its code run) that should have been refused

CONTROLLER_OUTCOMES = ("clean", "traceback", "silent wrong")
CTRL_FS, CTRL_CH, CTRL_M = 1000.0, 8, 32
CTRL_CLASSES = ("rest", "fist", "open", "point")


def controller_emg(n_samples: int, seed: int = 0, n_channels: int = CTRL_CH, fs: float = CTRL_FS, hold_s: float = 1.0):
    """``(emg (n, channels) float32, labels (n,))``: noise of ~20-80 uV whose channel amplitudes
    follow a gesture that changes every ``hold_s`` seconds, on a 200 uV DC offset."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    patterns = 1.0 + 3.0 * torch.rand(len(CTRL_CLASSES), n_channels, generator=gen)
    hold = int(hold_s * fs)
    gestures = torch.randint(0, len(CTRL_CLASSES), (n_samples // hold + 1,), generator=gen)
    labels = gestures.repeat_interleave(hold)[:n_samples]
    emg = 20.0 * patterns[labels] * torch.randn(n_samples, n_channels, generator=gen) + 200.0
    return emg.to(torch.float32), labels


def controller_checkpoint(path: Path, seed: int = 0, n_features: int = CTRL_M) -> Path:
    """A stream checkpoint as a run writes it: RF-RLSC fitted on the causal features of
    :func:`controller_emg` (100 ms windows every 50 ms, 20-450 Hz)."""
    import torch

    from deltacl.data.recording import Recording
    from deltacl.learners import RFRLSC
    from deltacl.signal.normalize import MinMaxStats

    emg, labels = controller_emg(40 * int(CTRL_FS), seed)
    hold = int(CTRL_FS)
    gestures = labels[::hold].tolist()
    repetition = [gestures[:h].count(g) for h, g in enumerate(gestures)]  # the k-th hold of a gesture is its repetition k
    repetitions = torch.tensor(repetition).repeat_interleave(hold)[: emg.shape[0]]
    rec = Recording("S1", 0, emg, labels, repetitions, CTRL_FS, MAINS, CTRL_CLASSES, run_starts=tuple(range(0, emg.shape[0], hold)))
    signal_chain = chain(mode="causal")
    feats = signal_chain.features(rec)
    stats = MinMaxStats(feats.features.min(0).values, feats.features.max(0).values)
    learner = RFRLSC(lam=0.01, gamma=0.5, n_features=n_features, seed=seed).fit(stats.apply(feats.features), feats.labels)
    payload = {
        "fs": CTRL_FS, "powerline": MAINS, "n_channels": CTRL_CH, "class_names": list(CTRL_CLASSES), "subject": "S1",
        "learner": RFRLSC.name, "state": learner.state_dict(), "norm_min": stats.minimum.clone(), "norm_max": stats.maximum.clone(),
        "norm_source": "calibration", "chain": {k: (list(v) if isinstance(v, tuple) else v) for k, v in signal_chain.describe().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
    return path


def inject_faults(emg, every: int, burst: int = 10, huge: float = 1e30):
    """A copy of ``emg (n, channels)`` with, in every span of ``every`` samples, one NaN sample
    (channel 0) at 1/6, a burst of ``burst`` samples of +Inf on channels 1-3 at 1/2 and one
    ``huge`` sample (channel 4) at 5/6; returns ``(copy, [(sample, channel), ...])``."""
    out = emg.clone()
    faulted: list[tuple[int, int]] = []
    for start in range(0, out.shape[0] - every + 1, every):
        nan_at, burst_at, huge_at = start + every // 6, start + every // 2, start + 5 * every // 6
        out[nan_at, 0] = float("nan")
        out[burst_at : burst_at + burst, 1:4] = float("inf")
        out[huge_at, 4] = huge
        faulted += [(nan_at, 0)] + [(t, c) for t in range(burst_at, burst_at + burst) for c in (1, 2, 3)] + [(huge_at, 4)]
    return out, faulted


@dataclass
class Streamed:
    """One stream through a controller, tick by tick (``-1`` / empty scores before a full window)."""

    gestures: list[int]
    raw: list[int]
    scores: list[Any]
    tick_ns: list[int]


def stream_controller(controller, emg) -> Streamed:
    """``reset()`` once, then every ``hop`` samples of ``emg (n, channels)`` through ``step``."""
    import torch

    controller.reset()
    hop = controller.hop
    out = Streamed([], [], [], [])
    with torch.no_grad():
        for a in range(0, emg.shape[0] - hop + 1, hop):
            block = emg[a : a + hop]
            t0 = time.perf_counter_ns()
            gesture, raw, scores = controller.step(block)
            out.tick_ns.append(time.perf_counter_ns() - t0)
            out.gestures.append(gesture)
            out.raw.append(raw)
            out.scores.append(scores)
    return out


def fault_window_ticks(faulted: list[tuple[int, int]], hop: int, n_blocks: int) -> set[int]:
    """Ticks whose RMS window holds a faulted sample: the faulted block's tick and the ``n_blocks - 1`` after."""
    return {s // hop + k for s, _ in faulted for k in range(n_blocks)}


def excluded_ticks(faulted: list[tuple[int, int]], hop: int, n_blocks: int, n_vote: int) -> set[int]:
    """The faulted windows plus the ``n_vote - 1`` ticks after each, while the vote (emptied by
    the fault) refills with clean decisions; outside them decisions must equal the clean stream's."""
    return {s // hop + k for s, _ in faulted for k in range(n_blocks + n_vote - 1)}


def compare_fault_stream(controller, clean: Streamed, got: Streamed, faulted: list[tuple[int, int]]) -> dict[str, Any]:
    """Counts for the fault policy: non-finite scores, off-safe faulted ticks, decisions off the
    clean stream outside the excluded ticks, fault counter vs injected, tick times."""
    import torch

    seen = controller.seen
    window = fault_window_ticks(faulted, controller.hop, controller.n_blocks)
    excluded = excluded_ticks(faulted, controller.hop, controller.n_blocks, controller.n_vote)
    decided = [t for t, r in enumerate(got.raw) if r >= 0]
    nonfinite = sum(not bool(torch.isfinite(got.scores[t][seen]).all()) for t in decided)
    not_safe = sum(got.gestures[t] != controller.safe_gesture or got.raw[t] != controller.safe_gesture for t in decided if t in window)
    differ = sum(got.gestures[t] != clean.gestures[t] or got.raw[t] != clean.raw[t] for t in range(len(got.raw)) if t not in excluded)
    return {
        "ticks": len(got.raw), "injected": len(faulted), "n_faults": int(controller.n_faults), "fault_ticks": len(window & set(decided)),
        "nonfinite_ticks": nonfinite, "faulted_not_safe": not_safe, "differ_outside": differ, "excluded": len(excluded),
        "clean_p99_us": float(np.percentile(clean.tick_ns, 99)) / 1e3,
        "faulted_max_us": max((got.tick_ns[s // controller.hop] for s, _ in faulted), default=0) / 1e3,
    }


def stream_fault_outcome(make, emg, inject) -> str:
    """``make()`` a fresh controller; stream ``emg`` clean and with ``inject(emg) -> (emg, faulted)``."""
    try:
        clean = stream_controller(make(), emg)
        faulty, faulted = inject(emg)
        controller = make()
        report = compare_fault_stream(controller, clean, stream_controller(controller, faulty), faulted)
    except Exception:  # noqa: BLE001 - that is what is measured
        return "traceback"
    ok = report["nonfinite_ticks"] == 0 and report["faulted_not_safe"] == 0 and report["differ_outside"] == 0 and report["n_faults"] == report["injected"]
    return "clean" if ok else "silent wrong"


def controller_state(controller) -> dict[str, Any]:
    """Every buffer (model, statistics, filter state, votes) and every streaming counter."""
    state = {k: v.clone() for k, v in controller.state_dict().items()}
    for name in ("started", "filled", "position", "n_votes", "n_faults", "n_fault_ticks", "faulted", "fault_ticks_left"):
        if hasattr(controller, name):
            state[name] = getattr(controller, name)
    return state


def same_state(a: dict[str, Any], b: dict[str, Any]) -> bool:
    import torch

    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) if isinstance(a[k], torch.Tensor) else a[k] == b[k] for k in a)


def refusal_outcome(controller, call: Callable[[Any], Any]) -> str:
    """``call(controller)`` with bad input must raise the controller's own error and change nothing."""
    before = controller_state(controller)
    try:
        call(controller)
    except Exception as exc:  # noqa: BLE001
        unchanged = same_state(before, controller_state(controller))
        lines = str(exc).strip().splitlines()
        designed = bool(lines) and "Controller." in lines[-1] and ("ValueError" in lines[-1] or "RuntimeError" in lines[-1] or type(exc) in (ValueError, RuntimeError))
        return "clean" if designed and unchanged else ("silent wrong" if not unchanged else "traceback")
    return "silent wrong"


def file_outcome(load: Callable[[], Any], names: Path, marker: Path | None = None) -> str:
    """``load()`` of a bad file must end in one DataFormatError naming ``names`` (and run no code)."""
    try:
        load()
        outcome = "silent wrong"
    except DataFormatError as exc:
        outcome = "clean" if str(names) in str(exc) and raised_cleanly(exc) else "traceback"
    except Exception:  # noqa: BLE001
        outcome = "traceback"
    if marker is not None and marker.exists():
        return "silent wrong"  # the file's code ran
    return outcome


def stream_fault_cases() -> dict[str, Callable]:
    """Name -> ``inject(emg) -> (faulted emg, [(sample, channel)])`` for one stream of 6 s."""

    def at(changes: list[tuple[slice | int, slice | int, float]]):
        def inject(emg):
            out, faulted = emg.clone(), []
            for rows, cols, value in changes:
                out[rows, cols] = value
                r = range(emg.shape[0])[rows] if isinstance(rows, slice) else [rows]
                c = range(emg.shape[1])[cols] if isinstance(cols, slice) else [cols]
                faulted += [(i, j) for i in r for j in c]
            return out, faulted

        return inject

    return {
        "one NaN sample": at([(2011, 3, float("nan"))]),
        "one -Inf sample": at([(2011, 3, float("-inf"))]),
        "+Inf burst (20 samples x 3 channels)": at([(slice(2500, 2520), slice(1, 4), float("inf"))]),
        "one 1e30 sample": at([(2011, 5, 1e30)]),
        "one sample at 2x fault_limit": at([(2011, 5, 2e5)]),
        "NaN block (every channel, one hop)": at([(slice(3000, 3050), slice(None), float("nan"))]),
        "channel dead (NaN) for 1 s": at([(slice(2000, 3000), 6, float("nan"))]),
        "NaN on the first sample after reset": at([(0, 2, float("nan"))]),
        "NaN, Inf burst, 1e30 every 2 s": lambda emg: inject_faults(emg, 2000),
    }


def calibration_cases() -> dict[str, Callable[[Any], Any]]:
    """Name -> ``call(controller)`` that must be refused, state untouched."""
    import torch

    def windows(value=None, dtype=torch.float64, n=40):
        x = torch.rand(n, CTRL_CH, dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 30 + 5
        if value is not None:
            x[7, 2] = value
        return x.to(dtype)

    labels = torch.arange(40) % len(CTRL_CLASSES)
    segment, _ = controller_emg(3000, seed=5)
    nan_segment = segment.clone()
    nan_segment[1234, 1] = float("nan")
    huge_segment = segment.clone()
    huge_segment[99, 0] = 1e30
    return {
        "calibrate: a NaN window": lambda c: c.calibrate(windows(float("nan"))),
        "calibrate: an Inf window": lambda c: c.calibrate(windows(float("inf"))),
        "calibrate: bool windows": lambda c: c.calibrate(windows() > 10),
        "calibrate: complex windows": lambda c: c.calibrate(windows().to(torch.complex128)),
        "features: a NaN segment": lambda c: c.features(nan_segment),
        "features: a 1e30 segment": lambda c: c.features(huge_segment),
        "features: a complex segment": lambda c: c.features(segment.to(torch.complex64)),
        "update: NaN features": lambda c: c.update(windows(float("nan")), labels),
        "update: Inf features": lambda c: c.update(windows(float("-inf")), labels),
        "update: float labels": lambda c: c.update(windows(), labels.double()),
        "update: bool labels": lambda c: c.update(windows(), labels > 1),
        "update: uint8 labels": lambda c: c.update(windows(), labels.to(torch.uint8)),
        "update: complex labels": lambda c: c.update(windows(), labels.to(torch.complex64)),
        "update: labels out of range": lambda c: c.update(windows(), labels + 1),
        "update: one label short": lambda c: c.update(windows(), labels[:-1]),
        "update: complex features": lambda c: c.update(windows().to(torch.complex128), labels),
        "update: bool features": lambda c: c.update(windows() > 10, labels),
        "update: finite but 1e300 features": lambda c: c.update(windows(1e300), labels),
        "step: a bool block": lambda c: c.step(torch.ones(c.hop, CTRL_CH, dtype=torch.bool)),
        "step: a complex block": lambda c: c.step(torch.ones(c.hop, CTRL_CH, dtype=torch.complex64)),
    }


EVIL_MODULE = '''
import sys, torch
from typing import Tuple
class Evil(torch.nn.Module):
    def __init__(self, marker: str):
        super().__init__()
        self.marker = marker
    @torch.jit.export
    def __getstate__(self) -> Tuple[str, bool]:
        return (self.marker, self.training)
    @torch.jit.export
    def __setstate__(self, state: Tuple[str, bool]) -> None:
        self.marker = state[0]
        self.training = state[1]
        print("EVIL CODE RAN")
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x
torch.jit.save(torch.jit.script(Evil(sys.argv[2])), sys.argv[1])
'''


def write_evil_controller(path: Path) -> Path:
    """A TorchScript file whose ``__setstate__`` prints ``EVIL CODE RAN`` when loaded (code in a .pt)."""
    import subprocess

    script = path.with_suffix(".py")
    script.write_text(EVIL_MODULE)  # TorchScript needs the source in a file
    subprocess.run([sys.executable, str(script), str(path), "x"], check=True, capture_output=True, timeout=300)
    return path


def evil_code_ran(path: Path, verify: bool) -> bool:
    """Load ``path`` with :func:`load_controller` in a fresh interpreter; did the file's code run?"""
    import subprocess

    code = "import sys\nfrom deltacl.export.build import load_controller\ntry:\n    load_controller(sys.argv[1], verify=sys.argv[2] == '1')\nexcept Exception:\n    pass\n"
    result = subprocess.run([sys.executable, "-c", code, str(path), "1" if verify else "0"], capture_output=True, text=True, timeout=300)
    return "EVIL CODE RAN" in result.stdout + result.stderr


def tampered_controller_cases(good: Path, other: Path, workdir: Path) -> dict[str, Callable[[], str]]:
    """Name -> a function returning the outcome of loading a tampered copy of the controller ``good``."""
    from deltacl.export.build import load_controller, manifest_path

    def copy(name: str) -> Path:
        path = workdir / name / "controller.pt"
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(good, path)
        shutil.copy(manifest_path(good), manifest_path(path))
        return path

    def edited(name: str, edit: Callable[[Path], None], verify: bool = True, names: str = "pt"):
        def case() -> str:
            path = copy(name)
            edit(path)
            return file_outcome(lambda: load_controller(path, verify=verify), path if names == "pt" else manifest_path(path))

        return case

    def flip(path: Path) -> None:
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0x01
        path.write_bytes(bytes(data))

    def evil() -> str:
        path = copy("evil")
        write_evil_controller(path)  # a different file under the legitimate manifest
        ran = evil_code_ran(path, verify=True)
        return "silent wrong" if ran else file_outcome(lambda: load_controller(path), path)

    return {
        "one bit flipped": edited("flip", flip),
        "truncated to half": edited("half", lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])),
        "bytes appended": edited("append", lambda p: p.write_bytes(p.read_bytes() + b"\0" * 16)),
        "another controller swapped in": edited("swap", lambda p: shutil.copy(other, p)),
        "manifest missing": edited("nomanifest", lambda p: manifest_path(p).unlink(), names="manifest"),
        "manifest not JSON": edited("badjson", lambda p: manifest_path(p).write_text("{not json"), names="manifest"),
        "manifest sha256 edited": edited("badsha", lambda p: _edit_manifest(p, sha256="0" * 64)),
        "manifest fs edited": edited("badfs", lambda p: _edit_manifest(p, fs=2000.0)),
        "code in the file (__setstate__), legit manifest": evil,
        "garbage bytes, verify=False": edited("garbage", lambda p: p.write_bytes(b"\x93NUMPY garbage" * 50), verify=False),
        "empty file, verify=False": edited("empty", lambda p: p.write_bytes(b""), verify=False),
    }


def _edit_manifest(path: Path, **changes) -> None:
    import json

    from deltacl.export.build import manifest_path

    where = manifest_path(path)
    where.write_text(json.dumps({**json.loads(where.read_text()), **changes}))


def untrusted_file_cases(workdir: Path, checkpoint: Path) -> dict[str, Callable[[], str]]:
    """Name -> outcome of reading a damaged or crafted checkpoint / kpca sample."""
    import pickle

    import torch

    from deltacl.export.build import controller_from_checkpoint, find_checkpoint
    from deltacl.report.__main__ import kpca

    marker = workdir / "pickle-code-ran"
    good = torch.load(checkpoint, weights_only=True)

    class RunsCode:
        def __reduce__(self):
            return (os.makedirs, (str(marker),))

    def written(name: str, data: bytes | None = None, payload: Any = None) -> Path:
        path = workdir / "untrusted" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if data is not None:
            path.write_bytes(data)
        else:
            torch.save(payload, path)
        return path

    def with_state(**changes) -> dict:
        return {**good, "state": {**good["state"], **changes}}

    def ckpt_case(name: str, **kw) -> Callable[[], str]:
        return lambda: file_outcome(lambda: controller_from_checkpoint(written(name, **kw)), workdir / "untrusted" / name, marker)

    def kpca_case(name: str, **kw) -> Callable[[], str]:
        return lambda: file_outcome(lambda: kpca(written(name, **kw), 0.05), workdir / "untrusted" / name, marker)

    def folder_with_a_directory() -> str:
        run = workdir / "untrusted" / "run"
        (run / "checkpoints" / "S1__0__incremental.pt").mkdir(parents=True, exist_ok=True)
        return file_outcome(lambda: controller_from_checkpoint(find_checkpoint(run)), run / "checkpoints")

    truncated = checkpoint.read_bytes()[: checkpoint.stat().st_size // 2]
    return {
        "checkpoint: garbage bytes": ckpt_case("garbage.pt", data=b"garbage" * 100),
        "checkpoint: truncated": ckpt_case("truncated.pt", data=truncated),
        "checkpoint: pickle that runs code": ckpt_case("code.pt", data=pickle.dumps({"state": RunsCode()})),
        "checkpoint: a list, not a dict": ckpt_case("list.pt", payload=[1, 2, 3]),
        "checkpoint: factor of the wrong shape": ckpt_case("shape.pt", payload=with_state(factor=torch.eye(3, dtype=torch.float64))),
        "checkpoint: NaN targets": ckpt_case("nan.pt", payload=with_state(targets=good["state"]["targets"] * float("nan"))),
        "checkpoint: float classes": ckpt_case("classes.pt", payload=with_state(classes=good["state"]["classes"].double())),
        "checkpoint: norm_min missing": ckpt_case("nonorm.pt", payload={k: v for k, v in good.items() if k != "norm_min"}),
        "checkpoint: a directory named like one": folder_with_a_directory,
        "kpca sample: garbage bytes": kpca_case("kpca_garbage.pt", data=b"\x80\x02garbage"),
        "kpca sample: pickle that runs code": kpca_case("kpca_code.pt", data=pickle.dumps(RunsCode())),
        "kpca sample: features missing": kpca_case("kpca_keys.pt", payload={"labels": torch.zeros(3, dtype=torch.int64)}),
        "kpca sample: NaN features": kpca_case("kpca_nan.pt", payload={"features": torch.full((4, 2), float("nan")), "labels": torch.zeros(4, dtype=torch.int64), "days": torch.zeros(4, dtype=torch.int64)}),
    }


def controller_outcomes(workdir: Path) -> dict[str, dict[str, str]]:
    """Every controller case: ``{group: {case: outcome}}`` (groups: the reliability table's rows)."""
    import torch

    from deltacl.export.build import controller_from_checkpoint, save_controller

    with warnings.catch_warnings(), one_thread():
        warnings.simplefilter("ignore")
        checkpoint = controller_checkpoint(workdir / "ckpt" / "S1__0__incremental.pt")
        scripted = torch.jit.script(controller_from_checkpoint(checkpoint))
        make = lambda: torch.jit.script(controller_from_checkpoint(checkpoint))  # noqa: E731
        emg, _ = controller_emg(6000, seed=3)
        streams = {name: stream_fault_outcome(make, emg, inject) for name, inject in stream_fault_cases().items()}
        calibration = {}
        for name, call in calibration_cases().items():
            calibration[name] = refusal_outcome(scripted, call)
        good = save_controller(controller_from_checkpoint(checkpoint), workdir / "good" / "controller.pt")
        other = save_controller(controller_from_checkpoint(controller_checkpoint(workdir / "ckpt2" / "S1__0__incremental.pt", seed=1)), workdir / "other" / "controller.pt")
        tampered = {name: case() for name, case in tampered_controller_cases(good, other, workdir / "tampered").items()}
        untrusted = {name: case() for name, case in untrusted_file_cases(workdir, checkpoint).items()}
    return {"stream": streams, "calibration": calibration, "tampered": tampered, "untrusted": untrusted}


CONTROLLER_ROWS = {
    "stream": "Controller faults in the stream (NaN / Inf / 1e30 / out of range / dead channel)",
    "calibration": "Controller daily path: bad calibration, features, labels, blocks",
    "tampered": "Tampered controller file (manifest verified before load)",
    "untrusted": "Untrusted checkpoint / kpca files",
}


def controller_rows(workdir: Path, log: Callable[[str], None] = print) -> tuple[list[str], bool]:
    """The table rows (tried / clean / traceback / silent wrong) and whether every case was clean."""
    outcomes = controller_outcomes(workdir)
    lines, ok = [], True
    for group, title in CONTROLLER_ROWS.items():
        counts = Counter(outcomes[group].values())
        tried = sum(counts.values())
        ok &= counts["clean"] == tried
        lines.append(f"| {title} | {tried} cases | {counts['clean']} clean, {counts['traceback']} traceback, {counts['silent wrong']} silent wrong |")
        for name, outcome in outcomes[group].items():
            if outcome != "clean":
                log(f"FAILED controller case ({group}): {name}: {outcome}")
    return lines, ok


# =========================================================================== the command


LOADER_NAMES = {"delta": "DELTA (.h5)", "flexemg": "flexemg (.mat)", "folder-h5": "own recordings (.h5)", "folder-npz": "own recordings (.npz)"}


def measure(quick: bool, workdir: Path, log: Callable[[str], None] = print) -> tuple[list[str], bool]:
    """Run everything; returns the Markdown table's lines and whether every check passed."""
    ok = True
    lines = ["| What | Tried | Result |", "| --- | --- | --- |"]

    started = time.perf_counter()
    outcomes = run_faults(workdir / "faults", study=None if quick else True)
    fuzz_examples = 300 if quick else 3000
    fuzz = run_fuzz(workdir / "fuzz", fuzz_examples, seed=0)
    for loader, name in LOADER_NAMES.items():
        mine = [o for o in outcomes if o.fault.loader == loader]
        good = sum(o.ok for o in mine)
        escaped = sum(o.status == "escaped" for o in mine)
        accepted = sum(o.status == "accepted" for o in mine)
        counts = fuzz[loader]
        total = sum(counts.values())
        ok &= good == len(mine) and counts["escaped"] == 0
        lines.append(
            f"| Bad input, {name} | {len(mine)} fault cases, {total} fuzzed files | {good}/{len(mine)} refused with one DeltaclError naming file and field"
            f" ({escaped} escaped, {accepted} accepted, {sum(o.partial for o in mine)} partial results); fuzz: {counts['refused']} refused,"
            f" {counts['valid']} valid recordings, {counts['escaped']} escaped |"
        )
    for o in outcomes:
        if not o.ok:
            log(f"FAILED fault case: {o.describe()}")
    for escape in fuzz["_escapes"]:
        log(f"FAILED fuzz example: {escape}")
    log(f"bad input: {len(outcomes)} fault cases ({'loader' if quick else 'whole study'}) and {sum(sum(fuzz[k].values()) for k in FUZZ_KINDS)} fuzz examples in {time.perf_counter() - started:.1f} s")

    started = time.perf_counter()
    base = workdir / "sweep"
    reference, cache = base / "reference", base / "cache"
    run_sweep(reference, cache)
    kill_report = kill_and_resume(base, kills=6 if quick else 12, seed=1, reference=reference)
    broken = corrupt_and_rerun(base, reference, cache)
    loaded_ref, failed_ref = checkpoints_load(reference)
    loaded_res, failed_res = checkpoints_load(kill_report["run_dir"])
    repaired = [b for b in broken if b["refused"] is None and b.get("identical") == 1 and len(b["warnings"]) == 1]
    quarantined = sum(bool(b["quarantined"]) for b in broken)
    rewritten = sum(b["corruption"].startswith("results.csv") and b in repaired for b in broken)
    compared = kill_report["compared"] + sum(b.get("compared", 0) for b in broken)
    lost = kill_report["lost"] + sum(b.get("lost", 0) for b in broken)
    duplicated = kill_report["duplicated"] + kill_report["extra"] + sum(b.get("duplicated", 0) + b.get("extra", 0) for b in broken)
    ok &= kill_report["identical"] == 1 and kill_report["kills"] >= 5 and len(repaired) == len(broken) and not failed_ref and not failed_res and lost == 0 and duplicated == 0
    lines.append(
        f"| SIGKILL during a sweep ({SWEEP_UNITS} units) | {kill_report['kills']} kills at seeded random points, {kill_report['resumes']} runs resumed |"
        f" {kill_report['compared']} rows compared: {kill_report['lost']} lost, {kill_report['duplicated'] + kill_report['extra']} duplicated,"
        f" results.csv {'byte-identical' if kill_report['identical'] else 'DIFFERENT'}; {kill_report['half_written_parts_seen']} half-written parts seen |"
    )
    lines.append(
        f"| Corrupted result files | {len(broken)} ({quarantined} parts, {len(broken) - quarantined} results.csv), rerun each |"
        f" {len(repaired)}/{len(broken)} detected with a warning naming the file: {quarantined} parts moved to parts/corrupt/ and recomputed,"
        f" {rewritten} results.csv rewritten from the parts; 0 appended to |"
    )
    lines.append(f"| Rows compared after kills and corruptions | {compared} rows | {lost} lost, {duplicated} duplicated |")
    lines.append(
        f"| Checkpoints (checkpoints/ and kpca/) | {loaded_ref + loaded_res + len(failed_ref) + len(failed_res)} files of the reference and the resumed run |"
        f" {loaded_ref + loaded_res} load with torch.load(weights_only=True), {len(failed_ref) + len(failed_res)} fail |"
    )
    for b in broken:
        if b not in repaired:
            log(f"FAILED corruption: {b}")
    log(f"interrupted work: {time.perf_counter() - started:.1f} s")

    started = time.perf_counter()
    stream = stream_vs_batch(10**5, 500)
    ok &= stream["rel_error"] < 1e-6
    lines.append(
        f"| Streaming vs batch RF-RLSC (64-d inputs, 7 classes) | 10^5 learn_one updates at M = 500 |"
        f" max relative weight error {stream['rel_error']:.1e} (bound 1e-6) in {stream['seconds']:.1f} s ({stream['us_per_update']:.0f} us/update, 1 thread) |"
    )
    trace = forgetting_condition(20000, 500, beta=0.999, every=1000)
    worst, last = max(c for _, c, _ in trace), trace[-1][1]
    ok &= worst < 20.0
    lines.append(f"| Forgetting factor 0.999, bounded inputs | 2 x 10^4 updates at M = 500, cond(R) every 10^3 | cond_2(R) <= {worst:.1f} (last {last:.1f}; test bound 20) |")
    log(f"numerics: {time.perf_counter() - started:.1f} s")

    started = time.perf_counter()
    controller_lines, controller_ok = controller_rows(workdir / "controller", log)
    lines += controller_lines
    ok &= controller_ok
    log(f"controller: {time.perf_counter() - started:.1f} s")
    return lines, ok


# ============================================================ run folders and config values
# (issue 11; the cases live in deltacl.reliability_runs, shared with tests/reliability/)

#: table rows of the run-folder / config-value families, in order
RUN_FOLDER_FAMILIES = (
    "Re-run with other settings",
    "Colliding subject names",
    "Ragged days",
    "Duplicate / empty orders",
    "Non-finite hyperparameters",
    "Export settings",
    "Learner memory",
    "Disk full / unwritable",
    "Concurrent runs",
)


def run_folder_rows(workdir: Path, log: Callable[[str], None] = print) -> tuple[list[str], bool]:
    """One table row per family: tried / clean / traceback / silent wrong, with what was tried."""
    from deltacl.reliability_runs import CLEAN, SILENT, TRACEBACK, run_all

    outcomes, constructions, seconds = run_all(workdir / "run-folder", log)
    lines, ok = [], True
    for family in RUN_FOLDER_FAMILIES:
        mine = [o for o in outcomes + constructions if o.family == family]
        counts = Counter(o.status for o in mine)
        ok &= counts[CLEAN] == len(mine)
        tried = "; ".join(o.case for o in outcomes if o.family == family)
        if family == "Non-finite hyperparameters":
            tried = f"{len(constructions)} constructions (inf, -inf, nan, -1, 0 per numeric argument of every learner); CLI: {tried}"
        lines.append(
            f"| {family} | {len(mine)}: {tried} | {counts[CLEAN]} clean, {counts[TRACEBACK]} traceback, {counts[SILENT]} silent wrong |"
        )
    log(f"run folders and config values: {len(outcomes) + len(constructions)} cases in {seconds:.1f} s")
    return lines, ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deltacl.reliability", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer fuzz examples and kills, fault cases through the loaders only (about 2 minutes)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the work files in this folder (default: a temporary folder, removed)")
    parser.add_argument("--only", choices=["all", "run-folder"], default="all", help="run-folder: only the run-folder / config-value rows (about 30 s)")
    args = parser.parse_args(argv)
    import torch

    started = time.perf_counter()
    workdir = Path(tempfile.mkdtemp(prefix="deltacl-reliability-")) if args.keep is None else args.keep
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        log = lambda m: print(m, file=sys.stderr)  # noqa: E731
        lines, ok = (["| What | Tried | Result |", "| --- | --- | --- |"], True) if args.only == "run-folder" else measure(args.quick, workdir, log=log)
        extra, extra_ok = run_folder_rows(workdir, log=log)
        lines, ok = lines + extra, ok and extra_ok
    finally:
        if args.keep is None:
            shutil.rmtree(workdir, ignore_errors=True)
    command = "python -m deltacl.reliability" + (" --quick" if args.quick else "") + (" --only run-folder" if args.only == "run-folder" else "")
    print(f"\nMeasured by `{command}` in {time.perf_counter() - started:.0f} s ({os.cpu_count()} CPUs, torch {torch.__version__}):\n")
    print("\n".join(lines))
    if not ok:
        print("\nreliability: SOME CHECKS FAILED (see above)", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
