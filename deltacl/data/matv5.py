"""Structure check of MAT v5 files, run before ``scipy.io.loadmat`` parses them.

``scipy.io.loadmat`` (1.17) crashes the interpreter (a segmentation fault, not an exception) on
some damaged files: an invalid data type code inside a matrix, or the "complex" flag set on a
matrix without an imaginary part (both found by byte fuzzing, ``tests/reliability/test_fuzz.py``).
So :func:`check_mat_structure` walks the file's data elements first: every element must have a
valid type and fit in its parent, and every matrix must hold what its header says (array flags,
dimensions, name, then the parts its class needs: real / imaginary data of ``prod(dims)`` items,
the cells, the struct fields), at any depth; compressed variables are inflated and checked too.
Files without a v5 header (v4, v7.3 = HDF5, garbage) are left to scipy, which refuses them with
an exception. The flexemg loader (:mod:`deltacl.data.flexemg`) calls it on every trial.

Layout checked (MATLAB's "MAT-File Format", level 5): a 128-byte header (text, version, the
endian indicator ``IM`` / ``MI`` at bytes 126-127), then data elements: an 8-byte tag (type,
byte count; a *small* element packs both in 4 bytes and its data in the other 4) and the data,
padded to 8 bytes inside a matrix.

Example:
    >>> import numpy as np, scipy.io, tempfile
    >>> path = Path(tempfile.mkdtemp()) / "ok.mat"
    >>> scipy.io.savemat(path, {"raw": np.arange(6.0).reshape(2, 3), "p": {"lsbmV": 0.5}})
    >>> check_mat_structure(path)  # a valid file passes silently
    >>> data = bytearray(path.read_bytes()); data[128] = 99  # the first variable's type: 99
    >>> check_mat_structure(path, bytes(data))
    Traceback (most recent call last):
    ...
    deltacl.errors.DataFormatError: ...ok.mat: field 'file': expected a well-formed MAT v5 file, got a broken data element at byte 128: data type 99
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

from deltacl.errors import DataFormatError

#: MAT v5 data types (miINT8 .. miUTF32; 8, 10 and 11 are reserved) with their item size.
_MI_ITEMSIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
_MI_INT8, _MI_INT32, _MI_UINT32, _MI_MATRIX, _MI_COMPRESSED = 1, 5, 6, 14, 15
#: MATLAB array classes: 1 cell, 2 struct, 3 object, 4 char, 5 sparse, 6..15 numeric
_MX_CELL, _MX_STRUCT, _MX_OBJECT, _MX_CHAR, _MX_SPARSE = 1, 2, 3, 4, 5


def check_mat_structure(path: Path, data: bytes | None = None) -> None:
    """Refuse a MAT v5 file whose data elements do not fit together (see the module docstring).

    Args:
        path: the file (named in the error); read unless ``data`` holds its bytes.

    Raises:
        DataFormatError: naming the file, field ``file``, and the byte of the broken element.
    """
    data = path.read_bytes() if data is None else data
    if len(data) < 128 or data[126:128] not in (b"IM", b"MI"):
        return
    order = "<" if data[126:128] == b"IM" else ">"

    def bad(offset: int, why: str) -> DataFormatError:
        return DataFormatError(path, "file", "a well-formed MAT v5 file", f"a broken data element at byte {offset}: {why}")

    def elements(buf: bytes, start: int, stop: int, top: bool) -> list[tuple[int, int, int, int]]:
        """``(offset, type, body start, byte count)`` of the tags in ``buf[start:stop]``."""
        out, offset = [], start
        while offset < stop:
            if stop - offset < 8:
                raise bad(offset, f"{stop - offset} stray bytes, not a tag")
            word, count = struct.unpack(order + "II", buf[offset : offset + 8])
            if word >> 16:  # small element: type and size share the first word, data in the second
                kind, count, body, after = word & 0xFFFF, word >> 16, offset + 4, offset + 8
                if count > 4:
                    raise bad(offset, f"a small element of {count} bytes (at most 4)")
            else:
                kind, body = word, offset + 8
                after = body + count + (0 if top else (-count) % 8)
            if body + count > stop:
                raise bad(offset, f"claims {count} bytes, {stop - body} left")
            if kind not in _MI_ITEMSIZE and kind not in (_MI_MATRIX, _MI_COMPRESSED):
                raise bad(offset, f"data type {kind}")
            out.append((offset, kind, body, count))
            offset = after
        return out

    def number(buf: bytes, body: int, fmt: str) -> int:
        return struct.unpack(order + fmt, buf[body : body + struct.calcsize(fmt)])[0]

    def matrix(buf: bytes, offset: int, body: int, count: int, depth: int) -> None:
        if depth > 64:
            raise bad(offset, "matrices nested more than 64 levels deep")
        if count == 0:  # an empty placeholder matrix
            return
        parts = elements(buf, body, body + count, top=False)
        if len(parts) < 3 or [k for _, k, _, _ in parts[:3]] != [_MI_UINT32, _MI_INT32, _MI_INT8] or parts[0][3] != 8:
            raise bad(offset, "a matrix without array flags, dimensions and name")
        flags = number(buf, parts[0][2], "I")
        cls, is_complex = flags & 0xFF, bool(flags >> 11 & 1)
        _, _, dims_at, dims_bytes = parts[1]
        if dims_bytes < 8 or dims_bytes % 4:
            raise bad(parts[1][0], f"{dims_bytes} bytes of dimensions")
        dims = struct.unpack(order + f"{dims_bytes // 4}i", buf[dims_at : dims_at + dims_bytes])
        if min(dims) < 0:
            raise bad(parts[1][0], f"negative dimensions {dims}")
        n = math.prod(dims)
        rest = parts[3:]
        if cls == _MX_CHAR or 6 <= cls <= 15 or cls == _MX_SPARSE:
            need = (3 if cls == _MX_SPARSE else 1) + is_complex
            if len(rest) < need:
                raise bad(offset, f"a {'complex ' if is_complex else ''}matrix with {len(rest)} data part(s), {need} needed")
            for at, kind, _, size in rest[:need]:
                if kind in (_MI_MATRIX, _MI_COMPRESSED):
                    raise bad(at, f"data of type {kind}")
                if cls != _MX_SPARSE and kind not in (16, 17, 18) and size != n * _MI_ITEMSIZE[kind]:
                    raise bad(at, f"{size} bytes of data for dimensions {dims}")
            return
        if cls == _MX_CELL:
            cells = rest
        elif cls in (_MX_STRUCT, _MX_OBJECT):
            if cls == _MX_OBJECT:
                if not rest or rest[0][1] != _MI_INT8:
                    raise bad(offset, "an object without a class name")
                rest = rest[1:]
            if len(rest) < 2 or rest[0][1] != _MI_INT32 or rest[0][3] != 4 or rest[1][1] != _MI_INT8:
                raise bad(offset, "a struct without field name length and field names")
            length = number(buf, rest[0][2], "i")
            if length < 1 or rest[1][3] % length:
                raise bad(rest[0][0], f"field name length {length} for {rest[1][3]} bytes of names")
            cells = rest[2:]
            n *= rest[1][3] // length
        else:
            raise bad(offset, f"MATLAB class {cls} (not read here)")
        if len(cells) != n or any(kind != _MI_MATRIX for _, kind, _, _ in cells):
            raise bad(offset, f"{len(cells)} nested matrices where the dimensions {dims} need {n}")
        for at, _, cell_body, size in cells:
            matrix(buf, at, cell_body, size, depth + 1)

    def variables(buf: bytes, depth: int) -> None:
        for offset, kind, body, count in elements(buf, 0 if depth else 128, len(buf), top=True):
            if kind == _MI_COMPRESSED and depth == 0:
                try:
                    inflated = zlib.decompressobj().decompress(buf[body : body + count])
                except zlib.error as exc:
                    raise bad(offset, f"compressed data that do not inflate ({exc})") from None
                variables(inflated, 1)
            elif kind == _MI_MATRIX:
                matrix(buf, offset, body, count, 0)
            else:
                raise bad(offset, f"a variable of type {kind} (expected a matrix)")

    variables(data, 0)

