"""The DELTA loader: layout, repetition derivation, and clear errors for bad files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from deltacl.data.delta import DeltaDataset, delta_path, write_delta_file
from deltacl.errors import DataFormatError

CH, REPS, ROWS = 3, 4, 10  # channels, repetitions per class, rows per repetition
CLASSES = ("rest", "fist", "open")


def day_matrix(seed: int = 0, classes=(0, 1, 2)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    blocks = []
    for c in classes:
        block = np.empty((REPS * ROWS, CH + 1), np.float32)
        block[:, :CH] = rng.standard_normal((REPS * ROWS, CH))
        block[:, CH] = c
        blocks.append(block)
    return np.concatenate(blocks)


def dataset(root, **kw) -> DeltaDataset:
    return DeltaDataset(root, n_channels=CH, n_repetitions=REPS, fs=1000.0, powerline=50.0, class_names=CLASSES, **kw)


def test_round_trip_layout(tmp_path):
    for subject in (1, 2):
        for day in range(3):
            write_delta_file(delta_path(tmp_path, subject, day), day_matrix(10 * subject + day))
    ds = dataset(tmp_path)
    assert ds.subjects() == ["P01", "P02"]
    assert delta_path(tmp_path, 2, 1) == tmp_path / "P02" / "1" / "P02_01.h5"
    days = ds.load_subject("P02")
    assert [r.day for r in days] == [0, 1, 2]
    rec = days[1]
    m = day_matrix(21)
    assert np.array_equal(rec.emg.numpy(), m[:, :CH])
    assert rec.labels.tolist() == m[:, CH].astype(int).tolist()
    assert rec.repetitions.tolist() == [r for _ in CLASSES for r in range(REPS) for _ in range(ROWS)]
    assert len(rec.segments()) == 3 * REPS and all(s.length == ROWS for s in rec.segments())
    assert len(rec.runs()) == 3 * REPS  # each DELTA repetition is its own clip
    assert rec.fs == 1000.0 and rec.class_names == CLASSES and rec.source.endswith("P02_01.h5")


def test_classes_in_any_block_order(tmp_path):
    write_delta_file(delta_path(tmp_path, 1, 0), day_matrix(classes=(2, 0, 1)))
    rec = dataset(tmp_path).load_subject("P01")[0]
    assert rec.labels[: REPS * ROWS].unique().tolist() == [2]


def test_subject_and_day_selection(tmp_path):
    for day in range(3):
        write_delta_file(delta_path(tmp_path, 1, day), day_matrix(day))
    assert [r.day for r in dataset(tmp_path, days=[0, 2]).load_subject("P01")] == [0, 1]
    with pytest.raises(DataFormatError, match="subjects"):
        dataset(tmp_path, subjects=["P09"]).subjects()


def write_raw(path, name, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        f.create_dataset(name, data=data)


def load(tmp_path):
    return dataset(tmp_path).load_subject("P01")


def test_missing_root(tmp_path):
    with pytest.raises(DataFormatError, match="no such folder"):
        dataset(tmp_path / "nowhere").subjects()


def test_missing_day_file(tmp_path):
    write_delta_file(delta_path(tmp_path, 1, 0), day_matrix())
    with pytest.raises(DataFormatError, match=r"P01_02\.h5.*no such file"):
        dataset(tmp_path, days=[0, 2]).load_subject("P01")


def test_wrong_dataset_name(tmp_path):
    write_raw(delta_path(tmp_path, 1, 0), "emg", day_matrix())
    with pytest.raises(DataFormatError, match=r"field 'P01_00': expected a dataset named 'P01_00'.*\['emg'\]"):
        load(tmp_path)


def test_wrong_column_count(tmp_path):
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", day_matrix()[:, :CH])
    with pytest.raises(DataFormatError, match=r"\(samples, 4\) matrix.*got \(120, 3\)"):
        load(tmp_path)


def test_transposed_matrix_gets_a_hint(tmp_path):
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", day_matrix().T)
    with pytest.raises(DataFormatError, match="transposed"):
        load(tmp_path)


def test_labels_outside_the_class_range(tmp_path):
    m = day_matrix()
    m[-ROWS * REPS :, CH] = 7
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", m)
    with pytest.raises(DataFormatError, match=r"labels in \[0, 2\].*\[0, 7\]"):
        load(tmp_path)


def test_non_integer_labels(tmp_path):
    m = day_matrix()
    m[5, CH] = 0.5
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", m)
    with pytest.raises(DataFormatError, match="integer class labels.*row 5"):
        load(tmp_path)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_samples(tmp_path, value):
    m = day_matrix()
    m[17, 1] = value
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", m)
    with pytest.raises(DataFormatError, match="non-finite value at row 17, EMG channel 1"):
        load(tmp_path)


def test_class_split_over_two_blocks(tmp_path):
    m = day_matrix()
    m = np.concatenate([m, m[:ROWS * REPS]])
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", m)
    with pytest.raises(DataFormatError, match="one contiguous block"):
        load(tmp_path)


def test_block_not_divisible_into_repetitions(tmp_path):
    m = day_matrix()[:-3]
    write_raw(delta_path(tmp_path, 1, 0), "P01_00", m)
    with pytest.raises(DataFormatError, match=f"{REPS} equal repetitions"):
        load(tmp_path)


def test_truncated_file(tmp_path):
    path = write_delta_file(delta_path(tmp_path, 1, 0), day_matrix())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(DataFormatError, match="P01_00.h5"):
        load(tmp_path)


def test_not_an_hdf5_file(tmp_path):
    path = delta_path(tmp_path, 1, 0)
    path.parent.mkdir(parents=True)
    path.write_text("not hdf5")
    with pytest.raises(DataFormatError, match="readable HDF5"):
        load(tmp_path)
