"""Fuzzing the loaders: mutated valid files either load as valid recordings or raise a DeltaclError.

Hypothesis draws the mutations; :mod:`deltacl.testing.fuzz` applies them and loads the result
through the real loader (DELTA, flexemg, folder HDF5 / NPZ):

* byte damage of a small valid file: byte flips anywhere or in the first 4 KiB (HDF5
  superblock and object headers, the MAT header and the struct tags, the zip headers), and
  truncation;
* the folder format's fields with random presence, dtypes, shapes and values;
* random label / repetition arrays (DELTA's label column, the folder format's two vectors).

The only outcomes allowed are ``valid`` (a list of :class:`~deltacl.data.recording.Recording`
that pass their own validation and have labeled segments) and ``refused`` (a DeltaclError).
Anything else (an ``IndexError`` from numpy, an ``OSError`` from h5py, ...) is a loader bug.
Before this suite, the fuzzer found: h5py ``RuntimeError`` / ``KeyError`` / ``ValueError`` /
``OSError`` escaping from damaged HDF5 metadata, a ``MemoryError`` (and a machine-filling
loop) from a huge repetition index, and ``scipy.io.loadmat`` *crashing the interpreter*
(segmentation fault) on MAT files with an invalid data type or a spurious complex flag: now
refused by :func:`deltacl.data.matv5.check_mat_structure` before scipy reads the file.

The default tests run ~100 examples each (a few seconds, derandomized so CI is repeatable);
the ``slow`` ones 2000 each with fresh randomness.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from deltacl.testing.fixtures import CH, folder_arrays, folder_meta
from deltacl.testing.fuzz import FUZZ_KINDS, fuzz_bytes, fuzz_folder_fields, fuzz_labels, fuzz_template

FAST, SLOW = 100, 2000


def fuzz_settings(examples: int):
    return settings(
        max_examples=examples,
        deadline=None,
        database=None,
        derandomize=examples == FAST,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
    )


class Work(tuple):
    """``(folder, {kind: template bytes})`` with a short repr (hypothesis prints its arguments)."""

    def __repr__(self) -> str:
        return f"Work({self[0]})"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz")
    return Work((path, {kind: fuzz_template(path, kind) for kind in FUZZ_KINDS}))


def allowed(outcome: str | None) -> None:
    assert outcome is None or outcome in ("valid", "refused"), outcome


# --------------------------------------------------------------------------- byte damage

POSITIONS = st.one_of(st.integers(0, 4095), st.integers(0, 2**20))
EDITS = st.lists(st.tuples(POSITIONS, st.integers(0, 255)), min_size=1, max_size=12)
CUTS = st.one_of(st.none(), st.none(), st.integers(0, 2**16))


def damage(work, kind, edits, cut):
    root, templates = work
    allowed(fuzz_bytes(kind, root, templates[kind], edits, cut))


@pytest.mark.parametrize("kind", FUZZ_KINDS)
@fuzz_settings(FAST)
@given(edits=EDITS, cut=CUTS)
def test_byte_damage(work, kind, edits, cut):
    damage(work, kind, edits, cut)


@pytest.mark.slow
@pytest.mark.parametrize("kind", FUZZ_KINDS)
@fuzz_settings(SLOW)
@given(edits=EDITS, cut=CUTS)
def test_byte_damage_long(work, kind, edits, cut):
    damage(work, kind, edits, cut)


# --------------------------------------------------------------------------- the folder format's fields

GOOD = folder_arrays(7, reps=2, hold=20)
DTYPES = st.sampled_from(["float16", "float32", "float64", "int8", "int16", "int64", "uint8", "uint64", "bool", "complex64", "S3", "U3"])
POKES = st.sampled_from([np.nan, np.inf, -np.inf, -2.0, -1.0, 0.5, 3.0, 7.0, 1e12, 2.0**63, -(2.0**63), 1e39])
ABSENT = object()


@st.composite
def field_value(draw, good: np.ndarray):
    """The valid array, or it with poked values / another dtype / another shape, or random, or absent."""
    how = draw(st.sampled_from(["good", "good", "absent", "poke", "dtype", "shape", "random"]))
    if how == "good":
        return good
    if how == "absent":
        return ABSENT
    if how == "poke":
        out = good.astype(np.float64)
        for index, value in draw(st.lists(st.tuples(st.integers(0, good.size - 1), POKES), min_size=1, max_size=4)):
            out.flat[index] = value
        return out
    if how == "dtype":
        with np.errstate(all="ignore"):
            return good.astype(draw(DTYPES))
    if how == "shape":
        change = draw(st.sampled_from(["T", "drop", "extra", "flat", "empty", "column"]))
        return {"T": lambda a: a.T.copy(), "drop": lambda a: a[:-1], "extra": lambda a: a[..., None], "flat": lambda a: a.reshape(-1), "empty": lambda a: a[:0], "column": lambda a: a.reshape(-1, 1)}[change](good)
    return draw(hnp.arrays(DTYPES, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=6)))


SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.text(max_size=6),
    hnp.arrays(DTYPES, hnp.array_shapes(min_dims=0, max_dims=2, max_side=3)),
)
META = {
    "fs": st.one_of(st.just(1000.0), st.just(1000.0), SCALARS),
    "powerline": st.one_of(st.just(50.0), st.just(50.0), SCALARS),
    "class_names": st.one_of(st.just(["rest", "fist", "open"]), st.lists(st.text(min_size=1, max_size=5), min_size=1, max_size=5), SCALARS),
    "date": st.one_of(st.just("2024-03-01"), st.text(max_size=20), SCALARS),
}


@st.composite
def folder_fields(draw):
    fields = {}
    for name in ("emg", "labels", "repetitions"):
        value = draw(field_value(GOOD[name]))
        if value is not ABSENT:
            fields[name] = value
    if draw(st.booleans()):
        fields["run_starts"] = draw(field_value(np.array([0, 60])))
    attrs = {}
    for name, strategy in META.items():
        if draw(st.integers(0, 4)):  # present 4 times in 5
            attrs[name] = draw(strategy)
    if "date" in attrs and draw(st.booleans()):
        del attrs["date"]
    return fields, attrs


def fields_case(work, fmt, drawn):
    root, _ = work
    fields, attrs = drawn
    allowed(fuzz_folder_fields(fmt, root, fields, attrs))


@pytest.mark.parametrize("fmt", ["h5", "npz"])
@fuzz_settings(FAST)
@given(drawn=folder_fields())
def test_folder_fields(work, fmt, drawn):
    fields_case(work, fmt, drawn)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["h5", "npz"])
@fuzz_settings(SLOW)
@given(drawn=folder_fields())
def test_folder_fields_long(work, fmt, drawn):
    fields_case(work, fmt, drawn)


# --------------------------------------------------------------------------- label and repetition arrays

LABEL = st.one_of(st.integers(-3, 4), st.sampled_from([-1, 0, 1, 2, 7, 2**40]))
REPETITION = st.one_of(st.integers(-2, 4), st.sampled_from([0, 1, 2**40]))
RUNS = st.lists(st.tuples(LABEL, REPETITION, st.integers(1, 40)), min_size=1, max_size=14)


def expand(runs):
    labels = np.concatenate([np.full(n, label, np.int64) for label, _, n in runs])
    reps = np.concatenate([np.full(n, rep, np.int64) for _, rep, n in runs])
    return labels, reps


def labels_case(work, kind, runs, fraction):
    root, _ = work
    labels, reps = expand(runs)
    if kind == "delta" and fraction is not None:
        labels = labels.astype(np.float64)
        labels[len(labels) // 2] += fraction
    allowed(fuzz_labels(kind, root, labels, reps))


@pytest.mark.parametrize("kind", ["delta", "folder-h5", "folder-npz"])
@fuzz_settings(FAST)
@given(runs=RUNS, fraction=st.one_of(st.none(), st.floats(-1, 1), st.just(np.nan)))
def test_label_arrays(work, kind, runs, fraction):
    labels_case(work, kind, runs, fraction)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["delta", "folder-h5", "folder-npz"])
@fuzz_settings(SLOW)
@given(runs=RUNS, fraction=st.one_of(st.none(), st.floats(-1, 1), st.just(np.nan)))
def test_label_arrays_long(work, kind, runs, fraction):
    labels_case(work, kind, runs, fraction)


def test_the_templates_are_valid_and_the_fuzzer_reaches_both_outcomes(work):
    """The fuzz starts from files that load, and mutations are refused, not all silently accepted."""
    root, templates = work
    outcomes = {kind: set() for kind in FUZZ_KINDS}
    for kind in FUZZ_KINDS:
        outcomes[kind].add(fuzz_bytes(kind, root, templates[kind], []))
        outcomes[kind].add(fuzz_bytes(kind, root, templates[kind], [], cut=len(templates[kind]) // 2))
    assert all(o == {"valid", "refused"} for o in outcomes.values()), outcomes
    assert fuzz_labels("folder-h5", root, np.repeat([0, 1], 30), np.zeros(60, np.int64)) == "valid"
    assert fuzz_folder_fields("npz", root, {"emg": GOOD["emg"][:, :CH]}, folder_meta()) == "refused"
