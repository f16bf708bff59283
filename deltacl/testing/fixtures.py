"""Tiny valid files of every format the loaders read, and ways to damage them.

Each builder writes what a lab (or the DELTA / flexemg authors) would write, scaled down so a
whole study is a few hundred kilobytes: DELTA days (``P01/0/P01_00.h5``, one ``(rows, CH + 1)``
matrix with the label last), folder-format days (HDF5 datasets + attributes, or NPZ) and
flexemg trials (``raw`` ADC counts and the struct ``p``). The fault table
(:mod:`deltacl.testing.faults`), the fuzzers (:mod:`deltacl.testing.fuzz`) and
``tests/reliability/`` start from these files and break one thing at a time.

Example:
    >>> delta_matrix(0).shape  # 3 classes x REPS repetitions x ROWS samples, CH channels + label
    (3600, 5)
    >>> sorted(folder_arrays(0))
    ['emg', 'labels', 'repetitions']
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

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

