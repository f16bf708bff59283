"""The folder format: files written with numpy and h5py only load, run a study, and bad ones are refused.

Every day file here is written the way a lab would write it, without deltacl's code.
"""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np
import pytest

from deltacl.data.folder import FolderDataset, read_day_file
from deltacl.data.recording import UNLABELED
from deltacl.errors import DataFormatError

FS, MAINS, CH = 1000.0, 50.0, 6
CLASSES = ("rest", "fist", "open")
REPS, HOLD, GAP = 4, 600, 100  # repetitions per class, samples per hold, unlabeled samples between holds


def day_arrays(seed: int, gain: float = 1.0) -> dict:
    """One day: every class x repetition a 600-sample hold, separated by unlabeled gaps."""
    rng = np.random.default_rng(seed)
    emg, labels, reps = [], [], []
    for r in range(REPS):
        for c in range(len(CLASSES)):
            amplitude = 1.0 + 4.0 * (np.arange(CH) % len(CLASSES) == c) * (c > 0)
            emg.append(rng.standard_normal((HOLD + GAP, CH)) * amplitude * gain + 3.0)  # + DC offset
            labels += [c] * HOLD + [UNLABELED] * GAP
            reps += [r] * HOLD + [-1] * GAP
    return {"emg": np.concatenate(emg), "labels": np.array(labels, np.int32), "repetitions": np.array(reps, np.int16)}


def write_h5(path: Path, arrays: dict, attrs: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for name, value in arrays.items():
            f.create_dataset(name, data=value)
        for name, value in attrs.items():
            f.attrs[name] = value
    return path


def write_npz(path: Path, arrays: dict, attrs: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays, **{k: np.asarray(v) for k, v in attrs.items()})
    return path


def meta(**overrides) -> dict:
    attrs = {"fs": FS, "powerline": MAINS, "class_names": list(CLASSES)}
    attrs.update(overrides)
    return {k: v for k, v in attrs.items() if v is not None}


def write_study(root: Path) -> Path:
    """S01: day1.h5, day2.npz, day10.h5 (natural order); S02: dated days whose names disagree with the dates."""
    write_h5(root / "S01" / "day1.h5", day_arrays(1), meta())
    write_npz(root / "S01" / "day2.npz", day_arrays(2, gain=1.2), meta())
    write_h5(root / "S01" / "day10.h5", day_arrays(3, gain=0.8), meta())
    write_h5(root / "S02" / "a.h5", day_arrays(4), meta(date="2024-03-05"))
    write_npz(root / "S02" / "b.npz", day_arrays(5), meta(date="2024-03-01"))
    return root


def refused(excinfo: pytest.ExceptionInfo, path: Path, field: str) -> bool:
    return f"{path}: field {field!r}" in str(excinfo.value)


def test_round_trip_both_formats_and_day_order(tmp_path):
    root = write_study(tmp_path)
    ds = FolderDataset(root)
    assert ds.subjects() == ["S01", "S02"]
    assert (ds.fs, ds.powerline, ds.n_channels, ds.class_names) == (FS, MAINS, CH, CLASSES)
    days = ds.load_subject("S01")
    assert [Path(d.source).name for d in days] == ["day1.h5", "day2.npz", "day10.h5"]  # natural order
    assert [d.day for d in days] == [0, 1, 2]
    arrays = day_arrays(2, gain=1.2)
    np.testing.assert_array_equal(days[1].emg.numpy(), arrays["emg"].astype(np.float32))
    assert days[1].labels.tolist() == arrays["labels"].tolist()
    rep = days[1].repetitions.numpy()
    assert (rep[arrays["labels"] != UNLABELED] == arrays["repetitions"][arrays["labels"] != UNLABELED]).all()
    assert (rep >= 0).all()  # -1 on unlabeled samples is accepted and stored as 0
    assert all(d.repetitions_of(c) == list(range(REPS)) for d in days for c in range(3))
    assert all(len(s) == 1 for s in [days[0].run_starts]) and days[0].date is None
    dated = ds.load_subject("S02")
    assert [(Path(d.source).name, d.date) for d in dated] == [("b.npz", "2024-03-01"), ("a.h5", "2024-03-05")]


def test_optional_fields_defaults_and_variants(tmp_path):
    arrays = day_arrays(0)
    n = len(arrays["labels"])
    # class_names as a dataset of strings, run_starts, labels and repetitions as MATLAB doubles (n, 1)
    variant = {
        **arrays,
        "labels": arrays["labels"].astype(np.float64)[:, None],
        "repetitions": arrays["repetitions"].astype(np.float64)[None, :],
        "class_names": np.array(CLASSES, dtype=h5py.string_dtype()),
        "run_starts": np.array([0, n // 2]),
    }
    path = write_h5(tmp_path / "S" / "d.h5", variant, {"fs": FS, "powerline": MAINS, "date": "2024-01-02T10:30"})
    day = read_day_file(path)
    assert day.class_names == CLASSES and day.run_starts == (0, n // 2) and day.date == "2024-01-02T10:30"
    assert day.labels.dtype == np.int64 and day.labels.tolist() == arrays["labels"].tolist()
    plain = read_day_file(write_npz(tmp_path / "T" / "e.npz", arrays, {"fs": FS, "powerline": MAINS}))
    assert plain.class_names == ("c0", "c1", "c2") and plain.run_starts == (0,) and plain.date is None
    rec = FolderDataset(tmp_path, subjects=["S"]).load_subject("S")[0]
    assert rec.runs() == [(0, n // 2), (n // 2, n)]


def test_hidden_files_and_subfolders_are_ignored(tmp_path):
    root = write_study(tmp_path)
    (root / "S01" / ".DS_Store").write_bytes(b"\0")
    (root / "S01" / "notes").mkdir()
    (root / ".cache").mkdir()
    assert FolderDataset(root).subjects() == ["S01", "S02"]
    assert len(FolderDataset(root, subjects=["S01"]).load_subject("S01")) == 3


def test_full_study_runs_on_a_folder(tmp_path):
    from deltacl.learners.rlsc import RLSC
    from deltacl.scenarios.days import DaysScenario
    from deltacl.scenarios.runner import StudyConfig, run_study
    from deltacl.signal.chain import SignalChain

    root = write_study(tmp_path / "study")
    ds = FolderDataset(root, subjects=["S01"], fs=FS, powerline=MAINS)
    summary = run_study(ds, SignalChain(band_high=450.0), lambda: RLSC(lam=0.1), DaysScenario(), tmp_path / "run", StudyConfig(learner_cls=RLSC, progress=False, checkpoints=False))
    with open(tmp_path / "run" / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["day"] for r in rows} == {"0", "1", "2"}
    assert {r["subject"] for r in rows} == {"S01"}
    assert all(0.0 <= float(r["accuracy"]) <= 1.0 for r in rows)
    incremental = summary["settings"]["incremental"]["per_day"]
    assert len(incremental) == 3 and min(incremental) > 0.9  # the classes are easy to tell apart


def test_config_composes_and_requires_root(compose):
    from hydra.utils import instantiate

    cfg = compose(["dataset=folder", "dataset.root=/some/where", "dataset.fs=1000"])
    ds = instantiate(cfg.dataset)
    assert isinstance(ds, FolderDataset) and ds.root == Path("/some/where") and ds.fs == 1000.0
    assert cfg.dataset.powerline is None and cfg.dataset.subjects is None


# --------------------------------------------------------------------------- refusals


def load_all(root: Path) -> None:
    ds = FolderDataset(root)
    for subject in ds.subjects():
        ds.load_subject(subject)


def bad_day(tmp_path: Path, arrays: dict | None = None, attrs: dict | None = None, fmt: str = "h5") -> Path:
    """A subject with one good day and one day file built from ``arrays`` / ``attrs``."""
    write_h5(tmp_path / "S01" / "day1.h5", day_arrays(1), meta())
    arrays = day_arrays(2) if arrays is None else arrays
    writer = write_h5 if fmt == "h5" else write_npz
    return writer(tmp_path / "S01" / f"day2.{fmt}", arrays, meta() if attrs is None else attrs)


def without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


def with_(d: dict, **changes) -> dict:
    return {**d, **changes}


def skipped_repetition() -> dict:
    a = day_arrays(2)
    reps = a["repetitions"].copy()
    reps[(a["labels"] == 1) & (reps == 1)] = 3  # class 1: repetitions 0, 2, 3, 3 -> 1 is missing
    return with_(a, repetitions=reps)


def split_block() -> dict:
    a = day_arrays(2)
    reps = a["repetitions"].copy()
    reps[(a["labels"] == 2) & (reps == 3)] = 0  # class 2 repetition 0 now appears twice, apart
    return with_(a, repetitions=reps)


def nonfinite() -> dict:
    a = day_arrays(2)
    emg = a["emg"].copy()
    emg[17, 3] = np.inf
    return with_(a, emg=emg)


GOOD = day_arrays(2)
CASES = {
    "missing emg": (without(GOOD, "emg"), None, "emg"),
    "missing labels": (without(GOOD, "labels"), None, "labels"),
    "missing repetitions": (without(GOOD, "repetitions"), None, "repetitions"),
    "missing fs": (None, without(meta(), "fs"), "fs"),
    "missing powerline": (None, without(meta(), "powerline"), "powerline"),
    "labels too short": (with_(GOOD, labels=GOOD["labels"][:-5]), None, "labels"),
    "repetitions too long": (with_(GOOD, repetitions=np.concatenate([GOOD["repetitions"], [0]])), None, "repetitions"),
    "non-integer labels": (with_(GOOD, labels=GOOD["labels"] + 0.5), None, "labels"),
    "text labels": (with_(GOOD, labels=np.array(["a"] * len(GOOD["labels"]), dtype="S1")), None, "labels"),
    "labels below -1": (with_(GOOD, labels=np.where(GOOD["labels"] == UNLABELED, -2, GOOD["labels"])), None, "labels"),
    "label beyond class_names": (with_(GOOD, labels=np.where(GOOD["labels"] == 2, 3, GOOD["labels"])), None, "labels"),
    "negative repetition on a labeled sample": (with_(GOOD, repetitions=np.where(GOOD["labels"] == 0, -1, GOOD["repetitions"])), None, "repetitions"),
    "skipped repetition": (skipped_repetition(), None, "repetitions"),
    "repetition split in two blocks": (split_block(), None, "repetitions"),
    "non-finite emg": (nonfinite(), None, "emg"),
    "emg vector": (with_(GOOD, emg=GOOD["emg"][:, 0]), None, "emg"),
    "emg transposed": (with_(GOOD, emg=GOOD["emg"].T.copy()), None, "emg"),
    "fs zero": (None, meta(fs=0.0), "fs"),
    "fs negative": (None, meta(fs=-1000.0), "fs"),
    "fs text": (None, meta(fs="1000 Hz"), "fs"),
    "powerline above Nyquist": (None, meta(powerline=600.0), "powerline"),
    "bad date": (None, meta(date="March 1st"), "date"),
    "duplicate class names": (None, meta(class_names=["rest", "fist", "fist"]), "class_names"),
    "bad run_starts": (with_(GOOD, run_starts=np.array([5, 10])), None, "run_starts"),
}


@pytest.mark.parametrize("fmt", ["h5", "npz"])
@pytest.mark.parametrize("case", list(CASES))
def test_bad_day_file_is_refused(tmp_path, case, fmt):
    arrays, attrs, field = CASES[case]
    path = bad_day(tmp_path, arrays, attrs, fmt)
    with pytest.raises(DataFormatError) as exc:
        load_all(tmp_path)
    assert refused(exc, path, field), str(exc.value)


@pytest.mark.parametrize(
    ("attrs", "arrays", "field"),
    [
        (meta(fs=2000.0), None, "fs"),
        (meta(powerline=60.0), None, "powerline"),
        (meta(class_names=["rest", "close", "open"]), None, "class_names"),
        (None, with_(GOOD, emg=GOOD["emg"][:, :4]), "emg"),
    ],
    ids=["fs", "powerline", "class_names", "channels"],
)
def test_days_of_a_subject_must_agree(tmp_path, attrs, arrays, field):
    path = bad_day(tmp_path, arrays, attrs)
    with pytest.raises(DataFormatError) as exc:
        load_all(tmp_path)
    assert refused(exc, path, field), str(exc.value)
    assert str(tmp_path / "S01" / "day1.h5") in str(exc.value)  # both files are named


def test_configured_rate_must_match_the_files(tmp_path):
    path = bad_day(tmp_path)
    with pytest.raises(DataFormatError) as exc:
        FolderDataset(tmp_path, fs=2000.0).load_subject("S01")
    assert refused(exc, tmp_path / "S01" / "day1.h5", "fs") and "dataset.fs" in str(exc.value)
    with pytest.raises(DataFormatError) as exc:
        FolderDataset(tmp_path, powerline=60.0).load_subject("S01")
    assert "dataset.powerline" in str(exc.value)
    assert len(FolderDataset(tmp_path, fs=FS, powerline=MAINS).load_subject("S01")) == 2 and path.is_file()


def test_unknown_extension_is_refused(tmp_path):
    bad_day(tmp_path)
    path = tmp_path / "S01" / "day3.csv"
    path.write_text("1,2,3\n")
    with pytest.raises(DataFormatError) as exc:
        load_all(tmp_path)
    assert refused(exc, path, "extension")


@pytest.mark.parametrize("name", ["day3.h5", "day3.npz"])
def test_unreadable_file_is_refused(tmp_path, name):
    bad_day(tmp_path)
    path = tmp_path / "S01" / name
    path.write_bytes(b"garbage, not a real file" * 20)
    with pytest.raises(DataFormatError) as exc:
        load_all(tmp_path)
    assert refused(exc, path, "file")


def test_object_arrays_in_npz_are_refused(tmp_path):
    path = tmp_path / "S01" / "day1.npz"
    path.parent.mkdir(parents=True)
    np.savez(path, **GOOD, fs=FS, powerline=MAINS, class_names=np.array(list(CLASSES), dtype=object))
    with pytest.raises(DataFormatError) as exc:
        load_all(tmp_path)
    assert refused(exc, path, "class_names")


def test_folder_problems_are_refused(tmp_path):
    with pytest.raises(DataFormatError, match="field 'root'"):
        FolderDataset(tmp_path / "missing").subjects()
    with pytest.raises(DataFormatError, match="field 'root'"):
        FolderDataset(tmp_path).subjects()  # no subject folders
    (tmp_path / "S01").mkdir()
    with pytest.raises(DataFormatError, match="field 'days'"):
        FolderDataset(tmp_path).load_subject("S01")
    with pytest.raises(DataFormatError, match="field 'subjects'"):
        FolderDataset(tmp_path, subjects=["S09"]).subjects()
