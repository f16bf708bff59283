"""Fuzzing the loaders: valid files mutated at random, loaded, and the outcome classified.

Three kinds of damage, each applied to a small valid file of every format (:data:`FUZZ_KINDS`):
byte edits and cuts (:func:`fuzz_bytes`: flips near the HDF5 superblock and object headers, the
MAT header and struct tags, the zip headers), random folder-format fields of any dtype and
shape (:func:`fuzz_folder_fields`) and random label / repetition runs (:func:`fuzz_labels`).
The only outcomes allowed (:func:`load_outcome`) are ``valid`` (a list of recordings that pass
:meth:`~deltacl.data.recording.Recording.validate`) or ``refused`` (a DeltaclError); anything
else is ``escaped``: a bug. ``tests/reliability/test_fuzz.py`` draws the mutations with
hypothesis; :func:`run_fuzz` draws them from a seeded generator for the reliability table.

Example:
    >>> mutate_bytes(b"abcdef", [(1, ord("X")), (-1, ord("Z"))], cut=4)
    b'aXcd'
"""

from __future__ import annotations

import traceback
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from deltacl.errors import DeltaclError
from deltacl.testing.fixtures import (
    CH,
    delta_dataset,
    delta_matrix,
    flex_dataset,
    flex_p,
    flex_raw,
    flex_trial_path,
    folder_arrays,
    folder_dataset,
    folder_meta,
    write_flex_trial,
    write_folder_day,
    write_h5,
)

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

