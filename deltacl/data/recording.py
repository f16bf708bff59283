"""The data model: one subject's recording of one day.

A :class:`Recording` is what every loader returns and what the signal chain consumes:
raw EMG (samples x channels) plus, per sample, the gesture label and the repetition
index of that gesture. A *segment* is a maximal run of samples that share (label,
repetition); feature windows never straddle two segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np
import torch

from deltacl.errors import DataFormatError

#: Rows per step of :func:`first_non_finite`: its boolean scratch (rows x channels bytes)
#: stays far below numpy's 4 MiB huge-page threshold. A whole-day mask (18 MB) is a fresh
#: huge-page allocation, and on a machine whose transparent huge pages defragment on fault
#: (``defrag=madvise``, a common default) each such fault can stall on memory compaction:
#: 200 ms per DELTA day measured here, against 9 ms for the chunked scan.
FINITE_SCAN_ROWS = 16384


def first_non_finite(values: np.ndarray) -> tuple[int, ...] | None:
    """The index of the first NaN or infinity of ``values: (n, ...)`` (row-major order), or ``None``.

    Example:
        >>> first_non_finite(np.array([[0.0, 1.0], [np.nan, 2.0]])), first_non_finite(np.zeros((3, 2)))
        ((1, 0), None)
    """
    for start in range(0, values.shape[0], FINITE_SCAN_ROWS):
        finite = np.isfinite(values[start : start + FINITE_SCAN_ROWS])
        if not finite.all():
            bad = np.argwhere(~finite)[0]
            return (start + int(bad[0]), *(int(i) for i in bad[1:]))
    return None

#: Label of samples that belong to no class (e.g. transitions a loader trims away). They
#: are kept so that filters run over continuous signal, but they yield no feature window.
UNLABELED = -1


@dataclass(frozen=True)
class Segment:
    """One contiguous hold of one gesture repetition: samples ``[start, stop)``."""

    label: int
    repetition: int
    start: int
    stop: int

    @property
    def length(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Recording:
    """One subject, one day.

    Attributes:
        subject: subject identifier, e.g. ``"P01"``.
        day: chronological day index of this subject, 0-based.
        emg: ``(n, channels)`` float tensor of raw EMG (the loader's unit, e.g. microvolts).
        labels: ``(n,)`` int64 class index per sample, in ``[0, len(class_names))``, or
            :data:`UNLABELED` (-1) for samples that belong to no class.
        repetitions: ``(n,)`` int64 repetition index of the sample's gesture, 0-based
            (the k-th hold of that class on that day).
        fs: sampling rate in Hz.
        powerline: mains frequency in Hz (50 in Europe, 60 in the USA); ``None`` when unknown
            (then the signal chain refuses a notch: ``notch_quality=null``).
        class_names: name of each class index.
        source: where the data came from (a file path), used in error messages.
        date: optional ISO date of the recording.
        run_starts: first sample of each continuous acquisition ("run"), starting with 0.
            Filters run over one run at a time and windows never cross a run boundary.
            DELTA stores each 2 s repetition as its own clip, so there every segment is a run.

    Example:
        >>> n = 8
        >>> rec = Recording("S1", 0, torch.zeros(n, 2), torch.tensor([0] * 4 + [1] * 4),
        ...                 torch.tensor([0, 0, 1, 1, 0, 0, 1, 1]), fs=1000.0, powerline=50.0,
        ...                 class_names=("rest", "fist"))
        >>> [(s.label, s.repetition, s.length) for s in rec.segments()]
        [(0, 0, 2), (0, 1, 2), (1, 0, 2), (1, 1, 2)]
    """

    subject: str
    day: int
    emg: torch.Tensor
    labels: torch.Tensor
    repetitions: torch.Tensor
    fs: float
    powerline: float | None
    class_names: tuple[str, ...]
    source: str = "<memory>"
    date: str | None = None
    run_starts: tuple[int, ...] = (0,)
    _segments: list[Segment] = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.validate()

    @property
    def n_samples(self) -> int:
        return int(self.emg.shape[0])

    @property
    def n_channels(self) -> int:
        return int(self.emg.shape[1])

    @property
    def n_classes(self) -> int:
        return len(self.class_names)

    def validate(self) -> None:
        """Check shapes, dtypes, ranges and finiteness; raise :class:`DataFormatError`."""
        src = self.source
        if self.emg.ndim != 2 or self.emg.shape[0] == 0 or self.emg.shape[1] == 0:
            raise DataFormatError(src, "emg", "a non-empty (samples, channels) matrix", tuple(self.emg.shape))
        if not torch.is_floating_point(self.emg):
            raise DataFormatError(src, "emg", "a floating-point tensor", self.emg.dtype)
        n = self.emg.shape[0]
        for name, values in (("labels", self.labels), ("repetitions", self.repetitions)):
            if values.shape != (n,):
                raise DataFormatError(src, name, f"shape ({n},), one value per EMG sample", tuple(values.shape))
            if values.dtype != torch.int64:
                raise DataFormatError(src, name, "int64 values", values.dtype)
        bad = _first_non_finite_sample(self.emg)
        if bad is not None:
            raise DataFormatError(src, "emg", "finite samples (no NaN/Inf)", f"a non-finite value at (sample, channel) = {bad}")
        if len(self.class_names) == 0:
            raise DataFormatError(src, "class_names", "at least one class name")
        lo, hi = int(self.labels.min()), int(self.labels.max())
        if lo < UNLABELED or hi >= len(self.class_names):
            raise DataFormatError(
                src, "labels", f"class indices in [0, {len(self.class_names) - 1}] (or {UNLABELED} = unlabeled)", f"range [{lo}, {hi}]"
            )
        if hi < 0:
            raise DataFormatError(src, "labels", "at least one labeled sample", "all samples unlabeled")
        if int(self.repetitions.min()) < 0:
            raise DataFormatError(src, "repetitions", "repetition indices >= 0", int(self.repetitions.min()))
        if not (self.fs > 0):
            raise DataFormatError(src, "fs", "a sampling rate > 0 Hz", self.fs)
        # > 0 only: whether a notch at it is possible (below fs/2) is the signal chain's to say
        if self.powerline is not None and not (0 < self.powerline < float("inf")):
            raise DataFormatError(src, "powerline", "a mains frequency > 0 Hz", self.powerline)
        starts = tuple(int(s) for s in self.run_starts)
        if not starts or starts[0] != 0 or any(b <= a for a, b in zip(starts, starts[1:])) or starts[-1] >= n:
            raise DataFormatError(src, "run_starts", f"strictly increasing sample indices starting at 0, below {n}", starts[:8])
        seen: set[tuple[int, int]] = set()
        for seg in _find_segments(self.labels, self.repetitions, (0,)):
            key = (seg.label, seg.repetition)
            if key in seen:
                raise DataFormatError(
                    src, "repetitions",
                    "each (label, repetition) to form one contiguous block",
                    f"class {seg.label} repetition {seg.repetition} split into several blocks (again at sample {seg.start})",
                )
            seen.add(key)
        self._segments.clear()
        self._segments.extend(_find_segments(self.labels, self.repetitions, starts))

    def segments(self) -> list[Segment]:
        """Contiguous labeled holds in sample order (unlabeled runs are not segments)."""
        return list(self._segments)

    def repetitions_of(self, label: int) -> list[int]:
        """Sorted repetition indices recorded for class ``label``."""
        return sorted({s.repetition for s in self._segments if s.label == label})

    def runs(self) -> list[tuple[int, int]]:
        """``[start, stop)`` of each continuous acquisition."""
        bounds = list(self.run_starts) + [self.n_samples]
        return list(zip(bounds[:-1], bounds[1:]))

    def iter_segments(self) -> Iterator[tuple[Segment, torch.Tensor]]:
        """Yield ``(segment, emg[start:stop])`` pairs."""
        for seg in self._segments:
            yield seg, self.emg[seg.start : seg.stop]


def _first_non_finite_sample(emg: torch.Tensor) -> tuple[int, ...] | None:
    """:func:`first_non_finite` of a tensor (numpy's scan when it can read the memory: torch's
    ``isfinite(...).all()`` takes 12x longer on a day of float32)."""
    if emg.device.type == "cpu" and emg.dtype in (torch.float16, torch.float32, torch.float64) and not emg.requires_grad:
        return first_non_finite(emg.numpy())
    if bool(torch.isfinite(emg).all()):
        return None
    return tuple(torch.nonzero(~torch.isfinite(emg))[0].tolist())


def _find_segments(labels: torch.Tensor, repetitions: torch.Tensor, run_starts: tuple[int, ...]) -> list[Segment]:
    """Maximal runs of equal (label, repetition), also cut at run boundaries."""
    lab = labels.numpy()
    rep = repetitions.numpy()
    cut = (lab[1:] != lab[:-1]) | (rep[1:] != rep[:-1])
    cut[np.asarray(run_starts[1:], dtype=np.int64) - 1] = True
    change = np.flatnonzero(cut) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(lab)]])
    return [Segment(int(lab[a]), int(rep[a]), int(a), int(b)) for a, b in zip(starts, stops) if lab[a] != UNLABELED]


def choose_subjects(root: object, found: list[str], wanted: list[str] | None, expected: str) -> list[str]:
    """``wanted`` (all of ``found`` when ``None``), checked against the subjects found in ``root``.

    ``expected`` says what a subject folder looks like, for the error when there is none.
    """
    if wanted is None:
        if not found:
            raise DataFormatError(root, "root", expected, "none found")
        return list(found)
    missing = [s for s in wanted if s not in found]
    if missing:
        raise DataFormatError(root, "subjects", f"subjects among {found}", missing)
    return list(wanted)
