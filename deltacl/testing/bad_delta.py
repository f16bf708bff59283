"""Bad-input cases of the DELTA loader (:class:`~deltacl.data.delta.DeltaDataset`).

Each case writes a valid two-subject study (:func:`~deltacl.testing.fixtures.write_delta_study`)
and replaces subject 2's day 2 (``P02/2/P02_02.h5``) with a damaged file or matrix: truncated
or corrupt bytes, a missing file or dataset, wrong shapes and dtypes, NaN / Inf, labels outside
the classes, a class missing on a day, too few repetitions, fs / mains missing or impossible,
a window longer than a repetition. :data:`FAULTS` lists them;
:func:`deltacl.testing.faults.run_fault` runs one.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from deltacl.errors import ConfigError
from deltacl.testing.fault_case import Built, Fault, registrar
from deltacl.testing.fixtures import CH, REPS, ROWS, delta_dataset, delta_matrix, garble, h5_data_offset, truncate, write_delta_study, write_h5

FAULTS: list[Fault] = []
fault = registrar(FAULTS)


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

