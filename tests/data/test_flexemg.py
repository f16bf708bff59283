"""The flexemg loader: the real recordings (when present) and clear refusals of malformed files.

Real data live beside the repository clone (``<clone>/../shared/data/flexemg``, never copied
into it); tests that need them are marked ``realdata`` and skipped when the folder is absent.
The malformed-file tests write small fake ``.mat`` files and need no real data.
"""

from __future__ import annotations

import csv
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from deltacl.data.flexemg import FLEXEMG_CLASSES, FLEXEMG_GESTURES, FlexEMGDataset, header_time, read_trial, trial_labels
from deltacl.data.recording import UNLABELED
from deltacl.errors import ConfigError, DataFormatError

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "flexemg"
needs_real = pytest.mark.skipif(not (REAL / "data").is_dir(), reason=f"real flexemg data not found at {REAL} (shared/ beside the repository clone)")

TRIAL = 28000
LSB = 0.0030517578125


def refused(excinfo: pytest.ExceptionInfo, path: Path, field: str) -> bool:
    """The error names the file and the field."""
    return f"{path}: field {field!r}" in str(excinfo.value)


# --------------------------------------------------------------------------- fake files


def fake_p(**overrides) -> dict:
    p = {
        "lsbmV": LSB,
        "labelnames": np.array(FLEXEMG_GESTURES, dtype=object),
        "numlabels": 4,
        "sequence": np.array([3, 4, 2, 1], np.uint8),
        "reps": 1,
        "timegest": 5000,
        "timerest": 5000,
    }
    p.update(overrides)
    return {k: v for k, v in p.items() if v is not None}


def fake_raw(rows: int = TRIAL, cols: int = 96, seed: int = 0) -> np.ndarray:
    raw = np.random.default_rng(seed).integers(9000, 15000, size=(rows, cols)).astype(np.uint16)
    raw[:, 64:] = 0
    return raw


def write_trial(path: Path, raw: np.ndarray | None = None, p: dict | None = None, **variables) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    content = {"raw": fake_raw() if raw is None else raw, "p": fake_p() if p is None else p, **variables}
    scipy.io.savemat(path, {k: v for k, v in content.items() if v is not None})
    return path


def fake_dataset(root: Path, sessions=((1, "Train", 2), (1, "Test", 1), (2, "Test", 3))) -> Path:
    seed = 0
    for session, kind, n in sessions:
        for i in range(1, n + 1):
            seed += 1
            write_trial(root / "data" / f"001-Session{session}{kind}" / f"001-{i:03d}.mat", fake_raw(seed=seed), fake_p(sequence=np.roll([1, 2, 3, 4], seed)))
    return root


def test_trial_labels_follow_the_timing():
    seq = [3, 4, 2, 1]
    lab = trial_labels(TRIAL, seq, 5000, 5000, trim=0.0)
    assert lab[100] == 0 and lab[4999] == 0
    for j, g in enumerate(seq):
        assert (lab[5000 + 5000 * j : 10000 + 5000 * j] == g).all()
    assert (lab[25000:] == UNLABELED).all()  # the final rest period is no class
    lab = trial_labels(TRIAL, seq, 5000, 5000, trim=0.2)
    assert lab[100] == UNLABELED and lab[999] == UNLABELED and lab[1000] == 0 and lab[3999] == 0 and lab[4000] == UNLABELED
    assert lab[5000 + 100] == UNLABELED and lab[5000 + 2500] == 3 and lab[5999] == UNLABELED and lab[6000] == 3 and lab[8999] == 3
    assert [int((lab == c).sum()) for c in range(5)] == [3000] * 5


def test_fake_dataset_days_repetitions_runs_and_scaling(tmp_path):
    root = fake_dataset(tmp_path)
    ds = FlexEMGDataset(root)
    assert ds.subjects() == ["001"] and (ds.fs, ds.powerline, ds.n_channels) == (1000.0, 60.0, 64)
    days = ds.load_subject("001")
    assert [d.day for d in days] == [0, 1]
    assert [d.n_samples for d in days] == [3 * TRIAL, 3 * TRIAL]
    assert days[0].run_starts == (0, TRIAL, 2 * TRIAL)
    assert days[0].class_names == FLEXEMG_CLASSES == ("rest", "fist", "raise", "lower", "open")
    assert all(d.repetitions_of(c) == [0, 1, 2] for d in days for c in range(5))
    # Train files first, then Test: repetition 2 of day 0 is Session1Test/001-001.
    test_file = root / "data" / "001-Session1Test" / "001-001.mat"
    raw = scipy.io.loadmat(test_file)["raw"]
    np.testing.assert_array_equal(days[0].emg[2 * TRIAL : 3 * TRIAL].numpy(), (raw[:, :64] * LSB).astype(np.float32))
    assert days[0].emg.dtype.is_floating_point and days[0].emg.shape[1] == 64
    assert days[0].date is not None and re.fullmatch(r"\d{4}-\d\d-\d\d", days[0].date)


def test_root_may_be_the_data_folder_and_sessions_select(tmp_path):
    root = fake_dataset(tmp_path)
    assert len(FlexEMGDataset(root / "data").load_subject("001")) == 2
    only = FlexEMGDataset(root, sessions=[2]).load_subject("001")
    assert len(only) == 1 and only[0].day == 0 and "Session2Test" in only[0].source
    with pytest.raises(DataFormatError, match="sessions"):
        FlexEMGDataset(root, sessions=[3]).load_subject("001")
    with pytest.raises(DataFormatError, match="subjects"):
        FlexEMGDataset(root, subjects=["002"]).subjects()


def test_missing_root_names_the_resolved_path(tmp_path):
    with pytest.raises(DataFormatError, match="field 'root'") as exc:
        FlexEMGDataset(tmp_path / "nowhere").subjects()
    assert str(tmp_path / "nowhere") in str(exc.value)


def test_any_length_when_n_samples_is_null(tmp_path):
    path = write_trial(tmp_path / "t.mat", fake_raw(rows=26000, cols=64))
    trial = read_trial(path, 1, "Train", FlexEMGDataset(n_samples=None).format)
    assert trial.n_samples == 26000 and trial.millivolts().shape == (26000, 64)
    short = write_trial(tmp_path / "short.mat", fake_raw(rows=24000))
    with pytest.raises(DataFormatError) as exc:
        read_trial(short, 1, "Train", FlexEMGDataset(n_samples=None).format)
    assert refused(exc, short, "raw") and ">= 25000" in str(exc.value)


@pytest.mark.parametrize(
    ("case", "field"),
    [
        ("rows", "raw"),
        ("columns", "raw"),
        ("transposed", "raw"),
        ("vector", "raw"),
        ("no_raw", "raw"),
        ("no_p", "p"),
        ("p_not_struct", "p"),
        ("nan", "raw"),
        ("text_raw", "raw"),
        ("sequence_repeat", "p.sequence"),
        ("sequence_short", "p.sequence"),
        ("sequence_range", "p.sequence"),
        ("no_sequence", "p.sequence"),
        ("timerest", "p.timerest"),
        ("timegest", "p.timegest"),
        ("no_timegest", "p.timegest"),
        ("timerest_text", "p.timerest"),
        ("labelnames", "p.labelnames"),
        ("labelnames_order", "p.labelnames"),
        ("no_labelnames", "p.labelnames"),
        ("lsb_negative", "p.lsbmV"),
        ("no_lsb", "p.lsbmV"),
        ("reps", "p.reps"),
    ],
)
def test_malformed_files_are_refused(tmp_path, case, field):
    path = tmp_path / "001-Session1Train" / "001-001.mat"
    raw_nan = fake_raw().astype(np.float64)
    raw_nan[123, 5] = np.nan
    writers = {
        "rows": lambda: write_trial(path, fake_raw(rows=27000)),
        "columns": lambda: write_trial(path, fake_raw(cols=32)),
        "transposed": lambda: write_trial(path, fake_raw().T),
        "vector": lambda: write_trial(path, np.zeros(TRIAL, np.uint16)),
        "no_raw": lambda: scipy.io.savemat(path, {"data": fake_raw(), "p": fake_p()}),
        "no_p": lambda: scipy.io.savemat(path, {"raw": fake_raw()}),
        "p_not_struct": lambda: scipy.io.savemat(path, {"raw": fake_raw(), "p": np.arange(3)}),
        "nan": lambda: write_trial(path, raw_nan),
        "text_raw": lambda: scipy.io.savemat(path, {"raw": "not numbers", "p": fake_p()}),
        "sequence_repeat": lambda: write_trial(path, p=fake_p(sequence=np.array([1, 1, 2, 3]))),
        "sequence_short": lambda: write_trial(path, p=fake_p(sequence=np.array([1, 2, 3]))),
        "sequence_range": lambda: write_trial(path, p=fake_p(sequence=np.array([0, 1, 2, 3]))),
        "no_sequence": lambda: write_trial(path, p=fake_p(sequence=None)),
        "timerest": lambda: write_trial(path, p=fake_p(timerest=4000)),
        "timegest": lambda: write_trial(path, p=fake_p(timegest=2500)),
        "no_timegest": lambda: write_trial(path, p=fake_p(timegest=None)),
        "timerest_text": lambda: write_trial(path, p=fake_p(timerest="5000")),
        "labelnames": lambda: write_trial(path, p=fake_p(labelnames=np.array(["Fist", "Raise", "Lower", "Point"], dtype=object))),
        "labelnames_order": lambda: write_trial(path, p=fake_p(labelnames=np.array(["Raise", "Fist", "Lower", "Open"], dtype=object))),
        "no_labelnames": lambda: write_trial(path, p=fake_p(labelnames=None)),
        "lsb_negative": lambda: write_trial(path, p=fake_p(lsbmV=-LSB)),
        "no_lsb": lambda: write_trial(path, p=fake_p(lsbmV=None)),
        "reps": lambda: write_trial(path, p=fake_p(reps=2)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    writers[case]()
    with pytest.raises(DataFormatError) as exc:
        FlexEMGDataset(tmp_path).load_subject("001")
    assert refused(exc, path, field), str(exc.value)


def test_unreadable_mat_file_is_refused(tmp_path):
    path = tmp_path / "001-Session1Train" / "001-001.mat"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"this is not a MAT file at all" * 10)
    with pytest.raises(DataFormatError) as exc:
        FlexEMGDataset(tmp_path).load_subject("001")
    assert refused(exc, path, "file")


def test_empty_session_folder_is_refused(tmp_path):
    (tmp_path / "001-Session1Train").mkdir()
    with pytest.raises(DataFormatError, match="trials"):
        FlexEMGDataset(tmp_path).load_subject("001")


def test_nonzero_extra_columns_warn_by_default_or_refuse(tmp_path):
    raw = fake_raw()
    raw[127, 82] = 6144
    path = write_trial(tmp_path / "001-Session1Train" / "001-001.mat", raw)
    with pytest.warns(UserWarning, match=re.escape(f"{path}: field 'raw[:, 64:]'")):
        rec = FlexEMGDataset(tmp_path).load_subject("001")[0]
    assert rec.emg.shape == (TRIAL, 64)
    with pytest.raises(DataFormatError) as exc:
        FlexEMGDataset(tmp_path, extra_columns="error").load_subject("001")
    assert refused(exc, path, "raw[:, 64:]")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        FlexEMGDataset(tmp_path, extra_columns="ignore").load_subject("001")


def test_configured_timing_is_what_files_must_match(tmp_path):
    raw = fake_raw(rows=3 * 1000 + 4 * 2000)
    write_trial(tmp_path / "001-Session1Test" / "001-001.mat", raw, fake_p(timerest=3000, timegest=2000))
    rec = FlexEMGDataset(tmp_path, timerest=3000, timegest=2000, n_samples=11000, trim=0.0).load_subject("001")[0]
    assert rec.labels[2999] == 0 and rec.labels[3000] == 3 and rec.labels[10999] == 1


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [({"fs": 2000.0}, "dataset.fs"), ({"powerline": 50.0}, "dataset.powerline"), ({"trim": 0.5}, "dataset.trim"), ({"trim": -0.1}, "dataset.trim"),
     ({"extra_columns": "drop"}, "dataset.extra_columns"), ({"n_samples": 1000}, "dataset.n_samples")],
)
def test_impossible_settings_are_config_errors(kwargs, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        FlexEMGDataset(**kwargs)


def test_header_time_parsing():
    assert header_time(b"MATLAB 5.0 MAT-file, Platform: PCWIN, Created on: Sat Oct 28 15:57:06 2017").isoformat() == "2017-10-28T15:57:06"
    assert header_time(b"MATLAB 5.0 MAT-file, Created on: Mon Foo 28 15:57:06 2017") is None
    assert header_time(None) is None


# --------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def real_days():
    if not (REAL / "data").is_dir():
        pytest.skip(f"real flexemg data not found at {REAL}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the two known stray values in columns 64..95
        return FlexEMGDataset(REAL).load_subject("001")


def real_sequence(folder: str, name: str) -> list[int]:
    p = scipy.io.loadmat(REAL / "data" / folder / name, squeeze_me=True, struct_as_record=False)["p"]
    return [int(v) for v in p.sequence]


@pytest.mark.realdata
@needs_real
def test_real_three_days_in_date_order(real_days):
    assert FlexEMGDataset(REAL).subjects() == ["001"]
    assert [d.day for d in real_days] == [0, 1, 2]
    assert [d.date for d in real_days] == ["2017-10-27", "2017-10-28", "2017-11-17"]
    assert [d.n_samples // TRIAL for d in real_days] == [20, 10, 20]
    for d in real_days:
        n = d.n_samples // TRIAL
        assert d.n_samples == n * TRIAL and d.run_starts == tuple(range(0, n * TRIAL, TRIAL))
        assert all(d.repetitions_of(c) == list(range(n)) for c in range(5))
        assert d.fs == 1000.0 and d.powerline == 60.0 and d.n_channels == 64 and d.class_names == FLEXEMG_CLASSES


@pytest.mark.realdata
@needs_real
def test_real_labels_on_known_trials(real_days):
    day0 = real_days[0]
    seq = real_sequence("001-Session1Train", "001-001.mat")  # repetition 0 of day 0
    lab = day0.labels
    assert lab[2500] == 0 and lab[100] == UNLABELED  # rest, trimmed start of the first rest period
    assert lab[5000 + 100] == UNLABELED and lab[5000 + 2500] == seq[0]
    for j, g in enumerate(seq):
        assert lab[5000 + 5000 * j + 2500] == g and lab[5000 + 5000 * j + 4100] == UNLABELED
    assert lab[26000] == UNLABELED and (day0.repetitions[:TRIAL] == 0).all()
    # Session1Test/001-003 is repetition 10 + 2 = 12 of day 0 (Train files first).
    seq = real_sequence("001-Session1Test", "001-003.mat")
    start = 12 * TRIAL
    assert [int(lab[start + 5000 + 5000 * j + 2500]) for j in range(4)] == seq
    assert (day0.repetitions[start : start + TRIAL] == 12).all()
    day2_seq = real_sequence("001-Session3Train", "001-010.mat")
    assert int(real_days[2].labels[9 * TRIAL + 7500]) == day2_seq[0]
    untrimmed = FlexEMGDataset(REAL, sessions=[2], trim=0.0).load_subject("001")[0]
    assert untrimmed.labels[100] == 0 and untrimmed.labels[5100] == real_sequence("001-Session2Test", "001-001.mat")[0]


@pytest.mark.realdata
@needs_real
def test_real_millivolt_scaling(real_days):
    mat = scipy.io.loadmat(REAL / "data" / "001-Session2Test" / "001-004.mat", squeeze_me=True, struct_as_record=False)
    expected = mat["raw"][:, :64].astype(np.float64) * mat["p"].lsbmV
    got = real_days[1].emg[3 * TRIAL : 4 * TRIAL].numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=0)
    assert 20.0 < float(np.median(got)) < 50.0  # the ~30 mV DC offset is kept


@pytest.mark.realdata
@needs_real
def test_real_stray_values_in_unused_columns_warn():
    with pytest.warns(UserWarning) as record:
        FlexEMGDataset(REAL, sessions=[1]).load_subject("001")
    messages = [str(w.message) for w in record if "raw[:, 64:]" in str(w.message)]
    assert len(messages) == 2
    assert any("001-Session1Train/001-010.mat" in m for m in messages) and any("001-Session1Test/001-008.mat" in m for m in messages)


@pytest.mark.realdata
@needs_real
def test_real_repetition_order_is_the_recording_order():
    """Train files then Test files, each by name: the MAT-header times increase along it."""
    ds = FlexEMGDataset(REAL)
    for session, files in ds.trial_files("001").items():
        times = [header_time(scipy.io.loadmat(path)["__header__"]) for _, path in files]
        assert None not in times and times == sorted(times), session
        assert [kind for kind, _ in files] == sorted((kind for kind, _ in files), key=["Train", "Test"].index)


@pytest.mark.realdata
@pytest.mark.slow
@needs_real
def test_real_days_study_end_to_end(tmp_path, capsys):
    from deltacl.learners.rlsc import RLSC
    from deltacl.scenarios.days import DaysScenario
    from deltacl.scenarios.runner import StudyConfig, run_study
    from deltacl.signal.chain import SignalChain

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        summary = run_study(FlexEMGDataset(REAL), SignalChain(band_high=450.0), lambda: RLSC(lam=1.0), DaysScenario(), tmp_path, StudyConfig(learner_cls=RLSC, progress=False))
    with open(tmp_path / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["day"] for r in rows} == {"0", "1", "2"}
    assert all(0.0 <= float(r["accuracy"]) <= 1.0 for r in rows)
    per_day = {s: [round(a, 3) for a in v["per_day"]] for s, v in summary["settings"].items()}
    with capsys.disabled():
        print(f"\nflexemg days study (RLSC lam=1, 20-450 Hz, calibration norm): per-day accuracy {per_day}")
    assert set(per_day) == {"batch", "incremental", "joint"} and all(len(v) == 3 for v in per_day.values())
    assert per_day["batch"][0] == pytest.approx(per_day["incremental"][0])


def test_labelnames_holding_arrays_are_refused_not_crashed():
    """A damaged trial file whose p.labelnames holds empty arrays (found by byte fuzzing):
    one DataFormatError, not numpy's 'truth value of an empty array is ambiguous'."""
    from types import SimpleNamespace

    import numpy as np

    from deltacl.data.flexemg.trial import _check_labelnames
    from deltacl.errors import DataFormatError

    names = np.empty(4, dtype=object)
    for i in range(4):
        names[i] = np.array([])
    with pytest.raises(DataFormatError, match="p.labelnames"):
        _check_labelnames(Path("trial.mat"), SimpleNamespace(labelnames=names, _fieldnames=["labelnames"]))
