"""Bad-input cases of the folder format (:class:`~deltacl.data.folder.FolderDataset`), HDF5 and NPZ.

Every case of :data:`FOLDER_CASES` (plus byte damage and object arrays) runs once per file
format: a valid two-subject study (:func:`~deltacl.testing.fixtures.write_folder_study`) whose
last day is rewritten with the fault: fields missing, wrong shapes and dtypes, NaN / Inf,
labels and repetitions outside their ranges, a class missing, too few repetitions, fs / mains /
class names missing or inconsistent across days, a window longer than a repetition.
:data:`FAULTS` lists them.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from deltacl.errors import ConfigError, DataFormatError
from deltacl.testing.fault_case import Built, Fault, registrar
from deltacl.testing.fixtures import CH, folder_arrays, folder_dataset, folder_meta, garble, h5_data_offset, truncate, write_folder_day, write_folder_study

FAULTS: list[Fault] = []
fault = registrar(FAULTS)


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

