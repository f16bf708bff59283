"""Bad-input cases of the flexemg loader (:class:`~deltacl.data.flexemg.FlexEMGDataset`).

Each case writes two valid subjects (:func:`~deltacl.testing.fixtures.write_flex_study`) and
rewrites or damages subject 002's last trial: truncated or garbled bytes (the MAT header and
the first variable's tag), ``raw`` / ``p`` / ``p.<field>`` missing or of the wrong shape or
type, NaN / Inf, labels outside the four gestures, inconsistent timing, fs / mains other than
the recordings', a window longer than a repetition. :data:`FAULTS` lists them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from deltacl.errors import ConfigError
from deltacl.testing.fault_case import Built, Fault, registrar
from deltacl.testing.fixtures import FLEX_ROWS, FLEX_T, flex_dataset, flex_p, flex_raw, flex_trial_path, garble, truncate, write_flex_study

FAULTS: list[Fault] = []
fault = registrar(FAULTS)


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

