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

To see the controller's fault policy (held samples, the fault counter, the safe gesture),
write a copy with sensor faults injected -- per ``EVERY`` samples one NaN sample, one burst
of +Inf on three channels and one 1e30 sample (:func:`inject_faults`)::

    python examples/cpp/write_blocks.py emg.npy faulty.dclb --inject-faults 60000
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

MAGIC = b"DCLB"
HEADER = np.dtype([("magic", "S4"), ("n_samples", "<u4"), ("n_channels", "<u4"), ("reserved", "<u4")])


def write_blocks(path: str | Path, samples: np.ndarray, allow_faults: bool = False) -> Path:
    """Write ``samples: (n_samples, n_channels)`` (any real dtype; stored as float32).

    ``allow_faults``: keep NaN / Inf samples (a test stream for the fault policy).
    """
    samples = np.asarray(samples)
    if samples.ndim != 2 or samples.shape[1] == 0:
        raise ValueError(f"write_blocks: expected a (n_samples, n_channels) array, got shape {samples.shape}")
    if not allow_faults and not np.isfinite(samples).all():
        raise ValueError("write_blocks: samples must be finite (no NaN/Inf); pass allow_faults=True for a fault test stream")
    header = np.array([(MAGIC, samples.shape[0], samples.shape[1], 0)], dtype=HEADER)
    path = Path(path)
    with path.open("wb") as out:
        out.write(header.tobytes())
        out.write(np.ascontiguousarray(samples, dtype="<f4").tobytes())
    return path


def inject_faults(samples: np.ndarray, every: int, burst: int = 10) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """A float32 copy of ``samples: (n, channels)`` with sensor faults in every span of ``every`` samples.

    At 1/6 of each span one NaN (channel 0), at 1/2 a burst of ``burst`` samples of +Inf on
    channels 1-3, at 5/6 one sample of 1e30 (channel 4). Returns the copy and the
    ``(sample, channel)`` of every faulted value (what the controller's ``n_faults`` counts).
    """
    out = np.array(samples, dtype=np.float32)
    n, channels = out.shape
    if every < 6 * burst or channels < 5:
        raise ValueError(f"inject_faults: need every >= 6 * burst samples and >= 5 channels, got every {every}, {channels} channels")
    faulted: list[tuple[int, int]] = []
    for start in range(0, n - every + 1, every):
        nan_at, burst_at, huge_at = start + every // 6, start + every // 2, start + 5 * every // 6
        out[nan_at, 0] = np.nan
        out[burst_at : burst_at + burst, 1:4] = np.inf
        out[huge_at, 4] = 1e30
        faulted += [(nan_at, 0)] + [(t, c) for t in range(burst_at, burst_at + burst) for c in (1, 2, 3)] + [(huge_at, 4)]
    return out, faulted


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
    every = None
    if len(args) == 4 and args[2] == "--inject-faults" and args[3].isdigit():
        every, args = int(args[3]), args[:2]
    if len(args) != 2:
        print("usage: python write_blocks.py <samples.npy> <out.dclb> [--inject-faults EVERY]", file=sys.stderr)
        return 2
    samples = np.load(args[0])
    faulted: list[tuple[int, int]] = []
    if every is not None:
        samples, faulted = inject_faults(samples, every)
    out = write_blocks(args[1], samples, allow_faults=every is not None)
    print(f"wrote {out}" + (f" with {len(faulted)} faulted sample values" if every is not None else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
