"""Write (and read back) DCLB block files for ``stream_controller`` -- numpy only.

Format (all little-endian)::

    offset  size  field
    0       4     magic b"DCLB"
    4       4     uint32 n_samples
    8       4     uint32 n_channels
    12      4     uint32 reserved, 0
    16      4*n*c float32 samples, row-major (n_samples, n_channels)

Example::

    from write_blocks import write_blocks
    write_blocks("day.dclb", recording.emg.numpy())

or from the command line, from a ``.npy`` array ``(n_samples, n_channels)``::

    python examples/cpp/write_blocks.py emg.npy day.dclb
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

MAGIC = b"DCLB"
HEADER = np.dtype([("magic", "S4"), ("n_samples", "<u4"), ("n_channels", "<u4"), ("reserved", "<u4")])


def write_blocks(path: str | Path, samples: np.ndarray) -> Path:
    """Write ``samples: (n_samples, n_channels)`` (any real dtype; stored as float32)."""
    samples = np.asarray(samples)
    if samples.ndim != 2 or samples.shape[1] == 0:
        raise ValueError(f"write_blocks: expected a (n_samples, n_channels) array, got shape {samples.shape}")
    if not np.isfinite(samples).all():
        raise ValueError("write_blocks: samples must be finite (no NaN/Inf)")
    header = np.array([(MAGIC, samples.shape[0], samples.shape[1], 0)], dtype=HEADER)
    path = Path(path)
    with path.open("wb") as out:
        out.write(header.tobytes())
        out.write(np.ascontiguousarray(samples, dtype="<f4").tobytes())
    return path


def read_blocks(path: str | Path) -> np.ndarray:
    """The ``(n_samples, n_channels)`` float32 samples of a DCLB file."""
    raw = Path(path).read_bytes()
    if len(raw) < HEADER.itemsize or raw[:4] != MAGIC:
        raise ValueError(f"{path}: not a DCLB block file")
    header = np.frombuffer(raw[: HEADER.itemsize], dtype=HEADER)[0]
    n, c = int(header["n_samples"]), int(header["n_channels"])
    if len(raw) != HEADER.itemsize + 4 * n * c:
        raise ValueError(f"{path}: header says {n} x {c} float32 samples, the file has {len(raw) - HEADER.itemsize} data bytes")
    return np.frombuffer(raw, dtype="<f4", offset=HEADER.itemsize).reshape(n, c).astype(np.float32)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python write_blocks.py <samples.npy> <out.dclb>", file=sys.stderr)
        return 2
    out = write_blocks(args[1], np.load(args[0]))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
