"""The MAT v5 structure check (:mod:`deltacl.data.matv5`): valid files pass, each damage is refused.

Valid files come from ``scipy.io.savemat`` (numeric, char, cell, struct, compressed) and from
the small element writer below; each damaged file breaks one rule of the check and must be
refused with a :class:`DataFormatError` naming the file, the field ``file`` and the byte of the
broken element (before scipy, which crashes the interpreter on some of them).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
import scipy.io

from deltacl.data.matv5 import check_mat_structure
from deltacl.errors import DataFormatError

# MAT v5 codes: data types and array classes
INT8, INT32, UINT32, DOUBLE, MATRIX, COMPRESSED = 1, 5, 6, 9, 14, 15
CELL, STRUCT, OBJECT, CHAR, NUMERIC_DOUBLE = 1, 2, 3, 4, 6
COMPLEX = 1 << 11
#: where the parts of the first variable's matrix start: header 128, matrix tag 8, array flags
#: 16, two dimensions 16, a one-byte name padded to 16
FIRST, FLAGS_AT, DIMS_AT, DATA_AT = 128, 136, 152, 184


def tag(kind: int, body: bytes) -> bytes:
    """A data element: 8-byte tag, the body, padding to 8 bytes."""
    return struct.pack("<II", kind, len(body)) + body + b"\0" * (-len(body) % 8)


def unpadded(kind: int, body: bytes) -> bytes:
    """A top-level element as MATLAB writes a compressed variable: no padding after it."""
    return struct.pack("<II", kind, len(body)) + body


def small(kind: int, body: bytes) -> bytes:
    """A small data element: type and size in the first 4 bytes, at most 4 bytes of data."""
    return struct.pack("<HH", kind, len(body)) + body.ljust(4, b"\0")


def matrix(cls: int, dims=(1, 1), parts=(), flags: int = 0, name: bytes = b"x") -> bytes:
    """A miMATRIX element: array flags, dimensions, name, then ``parts``."""
    head = tag(UINT32, struct.pack("<II", cls | flags, 0)) + tag(INT32, struct.pack(f"<{len(dims)}i", *dims)) + tag(INT8, name)
    return tag(MATRIX, head + b"".join(parts))


def doubles(n: int) -> bytes:
    return tag(DOUBLE, np.arange(n, dtype="<f8").tobytes())


def mat_file(*variables: bytes, endian: bytes = b"IM") -> bytes:
    """The 128-byte header (text, subsystem offset, version 0x0100, endian indicator), then the variables."""
    version = struct.pack("<H" if endian == b"IM" else ">H", 0x0100)
    return b"MATLAB 5.0 MAT-file, written by the deltacl tests".ljust(116) + b"\0" * 8 + version + endian + b"".join(variables)


def nested_cells(depth: int) -> bytes:
    inner = matrix(NUMERIC_DOUBLE, parts=[doubles(1)])
    for _ in range(depth):
        inner = matrix(CELL, parts=[inner])
    return inner


def test_files_written_by_scipy_pass(tmp_path):
    content = {
        "raw": np.arange(12, dtype=np.uint16).reshape(3, 4),
        "z": np.array([1 + 2j, 3 - 1j]),
        "text": "a char array",
        "cells": np.array([np.arange(3.0), "x"], dtype=object),
        "p": {"lsbmV": 0.5, "sequence": np.array([3, 4, 2, 1]), "labelnames": np.array(["Fist", "Open"], dtype=object)},
        "empty": np.zeros((0, 3)),
    }
    for compress in (False, True):
        path = tmp_path / f"scipy-{compress}.mat"
        scipy.io.savemat(path, content, do_compression=compress)
        check_mat_structure(path)


def test_handmade_files_pass_in_either_byte_order(tmp_path):
    path = tmp_path / "ok.mat"
    check_mat_structure(path, mat_file(matrix(NUMERIC_DOUBLE, (2, 3), [doubles(6)]), matrix(CELL, (1, 2), [nested_cells(1), nested_cells(0)])))
    big = mat_file(endian=b"MI") + struct.pack(">II", MATRIX, 0)  # an empty placeholder matrix
    check_mat_structure(path, big)
    compressed = matrix(NUMERIC_DOUBLE, (1, 2), [doubles(2)])
    check_mat_structure(path, mat_file(unpadded(COMPRESSED, zlib.compress(compressed))))


@pytest.mark.parametrize("data", [b"", b"MATLAB 4 file" * 3, b"\x89HDF\r\n\x1a\n" + b"\0" * 600], ids=["empty", "short", "hdf5 (v7.3)"])
def test_files_without_a_v5_header_are_left_to_scipy(tmp_path, data):
    assert check_mat_structure(tmp_path / "other.mat", data) is None


#: damage -> (the file's bytes, the byte the error names, words of the reason)
DAMAGES = {
    "stray bytes after the last element": (mat_file(matrix(NUMERIC_DOUBLE, parts=[doubles(1)])) + b"\0" * 4, None, "stray bytes"),
    "a small element of more than 4 bytes": (mat_file(matrix(NUMERIC_DOUBLE, parts=[struct.pack("<HH", DOUBLE, 6) + b"\0" * 4])), DATA_AT, "small element of 6 bytes"),
    "an element longer than the file": (mat_file(struct.pack("<II", MATRIX, 1000) + b"\0" * 16), FIRST, "claims 1000 bytes"),
    "an invalid data type": (mat_file(matrix(NUMERIC_DOUBLE, parts=[tag(8, b"\0" * 8)])), DATA_AT, "data type 8"),
    "matrices nested too deep": (mat_file(nested_cells(70)), None, "nested more than 64"),
    "a matrix without flags, dimensions and name": (mat_file(tag(MATRIX, doubles(1))), FIRST, "without array flags"),
    "one dimension only": (mat_file(tag(MATRIX, tag(UINT32, struct.pack("<II", NUMERIC_DOUBLE, 0)) + tag(INT32, struct.pack("<i", 1)) + tag(INT8, b"x") + doubles(1))), DIMS_AT, "4 bytes of dimensions"),
    "negative dimensions": (mat_file(matrix(NUMERIC_DOUBLE, (-1, 1), [doubles(1)])), DIMS_AT, "negative dimensions"),
    "complex flag without an imaginary part": (mat_file(matrix(NUMERIC_DOUBLE, (1, 2), [doubles(2)], flags=COMPLEX)), FIRST, "complex matrix with 1 data part(s), 2 needed"),
    "a matrix as numeric data": (mat_file(matrix(NUMERIC_DOUBLE, parts=[matrix(NUMERIC_DOUBLE, parts=[doubles(1)])])), DATA_AT, "data of type 14"),
    "data of the wrong size for the dimensions": (mat_file(matrix(NUMERIC_DOUBLE, (2, 3), [doubles(5)])), DATA_AT, "40 bytes of data for dimensions (2, 3)"),
    "an object without a class name": (mat_file(matrix(OBJECT)), FIRST, "object without a class name"),
    "a struct without field names": (mat_file(matrix(STRUCT)), FIRST, "struct without field name length"),
    "a struct field name length that does not divide the names": (mat_file(matrix(STRUCT, parts=[small(INT32, struct.pack("<i", 3)), tag(INT8, b"abcdefgh")])), DATA_AT, "field name length 3"),
    "an unknown array class": (mat_file(matrix(17, parts=[doubles(1)])), FIRST, "MATLAB class 17"),
    "fewer cells than the dimensions": (mat_file(matrix(CELL, (1, 2), [nested_cells(0)])), FIRST, "1 nested matrices where the dimensions (1, 2) need 2"),
    "compressed data that do not inflate": (mat_file(unpadded(COMPRESSED, b"not zlib at all")), FIRST, "do not inflate"),
    "a variable that is not a matrix": (mat_file(doubles(1)), FIRST, "a variable of type 9"),
    # a compressed variable is checked once inflated: the byte counts from the start of the inflated data
    "damage inside a compressed variable": (mat_file(unpadded(COMPRESSED, zlib.compress(matrix(NUMERIC_DOUBLE, (1, 2), [doubles(2)], flags=COMPLEX)))), 0, "complex matrix"),
}


@pytest.mark.parametrize("name", DAMAGES)
def test_each_damage_is_refused_naming_the_file_and_the_byte(tmp_path, name):
    data, offset, reason = DAMAGES[name]
    path = tmp_path / "trial.mat"
    with pytest.raises(DataFormatError) as caught:
        check_mat_structure(path, data)
    message = str(caught.value)
    assert caught.value.field == "file" and caught.value.source == str(path)
    assert reason in message, message
    assert f"at byte {offset}: " in message if offset is not None else "at byte " in message


def test_the_file_is_read_when_no_bytes_are_given(tmp_path):
    path = tmp_path / "trial.mat"
    path.write_bytes(DAMAGES["an invalid data type"][0])
    with pytest.raises(DataFormatError, match="data type 8"):
        check_mat_structure(path)
