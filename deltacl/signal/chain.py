"""The offline signal chain: recording -> filtered EMG -> RMS feature windows.

Per run (continuous acquisition): notch at the recording's powerline frequency and
Butterworth band-pass, as one SOS cascade, either zero-phase (the paper's offline choice,
``scipy.signal.sosfiltfilt`` semantics) or causal (what a prosthesis can run; the filter
starts in the steady state of the run's first sample). Then RMS windows per segment, so a
window never straddles two repetitions. Normalization is a separate step
(:mod:`deltacl.signal.normalize`) because its statistics depend on the protocol.

Example:
    >>> from deltacl.data.recording import Recording
    >>> n = 2 * 4000
    >>> rec = Recording("S1", 0, torch.randn(n, 4), torch.tensor([0] * 4000 + [1] * 4000),
    ...                 torch.zeros(n, dtype=torch.int64), fs=2000.0, powerline=50.0,
    ...                 class_names=("rest", "fist"), run_starts=(0, 4000))
    >>> feats = SignalChain().features(rec)
    >>> feats.features.shape, feats.labels.unique().tolist()
    (torch.Size([74, 4]), [0, 1])
"""

from __future__ import annotations

import threading
import warnings
from collections import defaultdict
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from deltacl.data.recording import Recording
from deltacl.errors import ConfigError
from deltacl.signal.design import design_bandpass, design_notch
from deltacl.signal.sos import SOSFilter, cascade
from deltacl.signal.windows import RMSWindows, n_windows

FILTER_MODES = ("zero_phase", "causal")


@dataclass(frozen=True)
class WindowFeatures:
    """Feature windows of one recording.

    Attributes:
        features: ``(n, channels)`` float64 RMS values (not yet normalized).
        labels: ``(n,)`` int64 class of each window.
        repetitions: ``(n,)`` int64 repetition index of each window's segment.
        subject, day, class_names, source: copied from the recording.
    """

    features: torch.Tensor
    labels: torch.Tensor
    repetitions: torch.Tensor
    subject: str
    day: int
    class_names: tuple[str, ...]
    source: str

    def select(self, mask: torch.Tensor) -> "WindowFeatures":
        """The windows where ``mask: (n,)`` is true."""
        return WindowFeatures(
            self.features[mask], self.labels[mask], self.repetitions[mask], self.subject, self.day, self.class_names, self.source
        )

    def __len__(self) -> int:
        return int(self.labels.shape[0])


#: the config node of the chain (``conf/preprocessing/*.yaml``): every error names its keys
KEY = "preprocessing.chain"
#: ``band_high: auto``: ``min(AUTO_HIGH_HZ, AUTO_HIGH_NYQUIST * fs)``
AUTO_HIGH_HZ, AUTO_HIGH_NYQUIST = 500.0, 0.45
#: ``round_to_samples`` moves a length by at most this fraction (a 0.3 ms window at 2 kHz is refused, not made 0.5 ms)
MAX_ROUNDING = 0.05


class SignalChain:
    """Notch + band-pass + RMS windows, configured in physical units.

    Args:
        mode: ``"zero_phase"`` (forward-backward, offline) or ``"causal"`` (device).
        notch_quality: Q of the powerline notch; ``None`` disables the notch (and then the
            recordings need not declare a mains frequency).
        band_low, band_high, band_order: Butterworth edges (Hz) and order. ``band_high``:
            a number, ``"auto"`` (``min(500, 0.45 fs)``: 500 Hz at 2 kHz, 450 Hz at 1 kHz,
            90 Hz at 200 Hz; resolved per recording) or ``None`` (high-pass only).
        window_ms, hop_ms: RMS window length and increment in milliseconds.
        round_to_samples: round ``window_ms``/``hop_ms`` to whole samples at the recording's
            rate (e.g. at 512 Hz the hop 25.6 -> 26 samples, the window 102.4 -> 104 = 4 hops); the values used
            are in every result row (:meth:`effective_ms`); see :meth:`window_samples`.
            ``False``: refuse such a rate.
        block: block length of the filter recursion (speed only; results do not depend on it).

    Example:
        >>> chain = SignalChain(band_high="auto")
        >>> chain.band_edges(2000.0), chain.band_edges(200.0)
        ((20.0, 500.0), (20.0, 90.0))
        >>> chain.window_samples(512.0), chain.effective_ms(512.0)  # the window a whole number of hops
        ((104, 26), (203.125, 50.78125))
        >>> SignalChain(round_to_samples=False).window_samples(512.0)
        Traceback (most recent call last):
        ...
        deltacl.errors.ConfigError: preprocessing.chain.hop_ms: expected a whole number (>= 1) of samples at fs = 512.0 Hz (or preprocessing.chain.round_to_samples=true), got '50.0 ms = 25.6 samples'
    """

    def __init__(
        self,
        mode: str = "zero_phase",
        notch_quality: float | None = 30.0,
        band_low: float = 20.0,
        band_high: float | str | None = "auto",
        band_order: int = 4,
        window_ms: float = 200.0,
        hop_ms: float = 50.0,
        round_to_samples: bool = True,
        block: int = 32,
    ) -> None:
        if mode not in FILTER_MODES:
            raise ConfigError(f"{KEY}.mode", f"one of {FILTER_MODES}", mode)
        self.mode = mode
        self.notch_quality = None if notch_quality is None else _finite_positive("notch_quality", notch_quality, "a quality factor > 0, or null (no notch)")
        self.band_low = _finite_positive("band_low", band_low, "a lower band edge > 0 Hz")
        if band_high is None or band_high == "auto":
            self.band_high: float | str | None = band_high
        else:
            self.band_high = _finite_positive("band_high", band_high, "an upper band edge > 0 Hz, 'auto' (min(500, 0.45 fs)) or null (high-pass only)")
        if isinstance(band_order, bool) or not isinstance(band_order, (int, float)) or int(band_order) != band_order or band_order < 1:
            raise ConfigError(f"{KEY}.band_order", "an integer filter order >= 1", band_order)
        self.band_order = int(band_order)
        self.window_ms = _finite_positive("window_ms", window_ms, "a window length > 0 ms")
        self.hop_ms = _finite_positive("hop_ms", hop_ms, "a window increment > 0 ms")
        if not isinstance(round_to_samples, bool):
            raise ConfigError(f"{KEY}.round_to_samples", "true or false", round_to_samples)
        self.round_to_samples = round_to_samples
        self.block = int(block)

    def describe(self) -> dict[str, object]:
        """The settings as plain data (checkpoints, result rows); :meth:`from_description` inverts it.

        Example:
            >>> chain = SignalChain(mode="causal", band_high=450.0, window_ms=150.0)
            >>> chain.describe()["band"]
            [20.0, 450.0]
            >>> SignalChain.from_description(chain.describe()).describe() == chain.describe()
            True
        """
        return {
            "filter_mode": self.mode,
            "notch_quality": self.notch_quality,
            "band": [self.band_low, self.band_high],
            "band_order": self.band_order,
            "window_ms": self.window_ms,
            "hop_ms": self.hop_ms,
            "round_to_samples": self.round_to_samples,
        }

    @classmethod
    def from_description(cls, description: dict[str, object], block: int = 32) -> "SignalChain":
        """The chain :meth:`describe` described; its values are checked as the constructor checks them.

        ``round_to_samples`` absent: a description of deltacl 0.1, which never rounded. A
        description without these keys raises ``KeyError``, a malformed band ``TypeError``, a bad
        value the constructor's :class:`ConfigError`.
        """
        band = description["band"]
        if not isinstance(band, (list, tuple)) or len(band) != 2:
            raise TypeError(f"band: expected [low, high], got {band!r}")
        return cls(
            mode=description["filter_mode"],
            notch_quality=description["notch_quality"],
            band_low=band[0],
            band_high=band[1],
            band_order=description["band_order"],
            window_ms=description["window_ms"],
            hop_ms=description["hop_ms"],
            round_to_samples=description.get("round_to_samples", False),
            block=block,
        )

    def band_edges(self, fs: float) -> tuple[float, float | None]:
        """``(low, high)`` in Hz at ``fs`` (``high`` resolved from ``"auto"``; ``None``: high-pass)."""
        high = self.band_high
        if high == "auto":
            high = min(AUTO_HIGH_HZ, AUTO_HIGH_NYQUIST * float(fs))
        return self.band_low, high

    def sos(self, fs: float, powerline: float | None) -> "torch.Tensor":
        """The ``(n_sections, 6)`` cascade for a sampling rate and mains frequency (``None``: unknown)."""
        return torch.from_numpy(_design(self.notch_quality, *self.band_edges(fs), self.band_order, float(fs), self._mains(powerline)))

    def filter_for(self, fs: float, powerline: float | None) -> SOSFilter:
        return _cached_filter(*self._filter_key(fs, powerline))

    def _filter_key(self, fs: float, powerline: float | None) -> tuple:
        """What the filter at ``fs`` / ``powerline`` depends on: the key of both filter caches."""
        return (self.notch_quality, *self.band_edges(fs), self.band_order, float(fs), self._mains(powerline), self.block)

    def _compiled_filter_for(self, fs: float, powerline: float | None) -> SOSFilter:
        """:meth:`filter_for`, compiled by TorchScript: what the offline chain runs. The compiled
        block loop releases the GIL for a whole filter call (the eager one takes it at every
        block), so recordings filtered in threads (:meth:`features_of`) run side by side; it is
        also ~1.4x faster alone. It runs the eager module's ops one for one (one product a block:
        an ``addmm`` there would be split by TorchScript into two products and an add, and
        round differently), so its numbers are the eager module's, bit for bit. Without
        TorchScript (a torch that lacks it) the eager module runs, with a warning: the same
        numbers, with the GIL held between blocks (recordings in threads then gain ~5 %)."""
        key = self._filter_key(fs, powerline)
        with _COMPILE_LOCK:  # one compilation per filter, whichever thread asks first
            return _compiled_filter(*key)

    def check(self, fs: float, powerline: float | None) -> None:
        """Raise the :class:`ConfigError` a recording at ``fs`` / ``powerline`` would meet, before any work."""
        _design(self.notch_quality, *self.band_edges(fs), self.band_order, float(fs), self._mains(powerline), check_only=True)  # no scipy
        self.window_samples(fs)

    def _mains(self, powerline: float | None) -> float | None:
        if self.notch_quality is not None and powerline is None:
            raise ConfigError(
                f"{KEY}.notch_quality",
                "null (no notch) for recordings that declare no mains frequency ('powerline'), or a powerline value in the data",
                self.notch_quality,
            )
        return None if powerline is None else float(powerline)

    def window_samples(self, fs: float) -> tuple[int, int]:
        """``(window, hop)`` in samples at ``fs``: whole numbers, or rounded with ``round_to_samples``.

        Rounding rounds the hop, then the window to the nearest whole number of hops when that
        is within :data:`MAX_ROUNDING` (the device streams RMS by hop-long blocks, so the
        exported controller needs ``window % hop == 0``; e.g. 512 Hz: 26 and 104 samples), else
        to the nearest sample. Lengths already whole at ``fs`` are kept as they are, unless
        the hop was rounded (250 Hz: hop 12.5 -> 12, window 50 -> 48 samples).
        """
        out = []
        for name, ms in (("hop_ms", self.hop_ms), ("window_ms", self.window_ms)):
            samples = ms * fs / 1000.0
            whole = int(round(samples))
            off = abs(samples - whole)
            if whole < 1 or (off > 1e-9 and not self.round_to_samples) or off > MAX_ROUNDING * samples:
                hint = f" (or {KEY}.round_to_samples=true)" if not self.round_to_samples else f" (rounding would change it by more than {MAX_ROUNDING:.0%})"
                raise ConfigError(f"{KEY}.{name}", f"a whole number (>= 1) of samples at fs = {fs} Hz{hint}", f"{ms} ms = {samples:.6g} samples")
            if name == "window_ms" and (off > 1e-9 or hop_rounded):
                hop = out[0]
                multiple = max(1, int(round(samples / hop))) * hop
                if abs(samples - multiple) <= MAX_ROUNDING * samples:
                    whole = multiple
            if name == "hop_ms":
                hop_rounded = off > 1e-9
            out.append(whole)
        hop, window = out
        return window, hop

    def effective_ms(self, fs: float) -> tuple[float, float]:
        """``(window_ms, hop_ms)`` actually used at ``fs`` (after rounding to whole samples)."""
        window, hop = self.window_samples(fs)
        return window * 1000.0 / float(fs), hop * 1000.0 / float(fs)

    def filtered(self, recording: Recording) -> torch.Tensor:
        """``(n, channels)`` float64 EMG filtered run by run."""
        out = torch.empty(recording.emg.shape, dtype=torch.float64)
        runs, channels = recording.runs(), recording.n_channels
        for batch_runs, result in self._filtered_batches(recording):
            for j, i in enumerate(batch_runs):
                out[runs[i][0] : runs[i][1]] = result[:, j * channels : (j + 1) * channels]
        return out

    def _filtered_batches(self, recording: Recording) -> Iterator[tuple[list[int], torch.Tensor]]:
        """Yield ``(run indices, y)``: ``y: (length, runs * channels)`` float64 is the filtered
        EMG of those runs (all of one length) side by side.

        Runs of equal length are filtered together, as many as fit in :data:`BATCH_BYTES` of
        float64 (at least one). Small batches keep the recursion in the cache and let the
        allocator reuse the same memory for every batch: one batch of a whole DELTA day
        (146 MB) faulted in fresh pages at every step, and the page faults took more time than
        the arithmetic. A run is never split by channel: the recursion's Python loop runs once
        per block of samples, whatever the batch's width.
        """
        filt = self._compiled_filter_for(recording.fs, recording.powerline)
        emg = recording.emg
        by_length: dict[int, list[int]] = defaultdict(list)
        runs = recording.runs()
        for index, (start, stop) in enumerate(runs):
            by_length[stop - start].append(index)
        channels = recording.n_channels
        for length, indices in by_length.items():
            if self.mode == "zero_phase" and length <= filt.padlen:
                raise ConfigError(
                    f"{KEY}.mode",
                    f"runs longer than the zero-phase edge padding ({filt.padlen} samples) in {recording.source}",
                    f"a run of {length} samples",
                )
            per_batch = max(1, BATCH_BYTES // (8 * (length + 2 * filt.padlen) * channels))
            for k in range(0, len(indices), per_batch):
                batch_runs = indices[k : k + per_batch]
                batch = torch.empty(length, len(batch_runs) * channels, dtype=torch.float64)
                for j, i in enumerate(batch_runs):
                    batch[:, j * channels : (j + 1) * channels] = emg[runs[i][0] : runs[i][1]]
                if self.mode == "zero_phase":
                    yield batch_runs, filt.zero_phase(batch)
                else:
                    yield batch_runs, filt.causal(batch, filt.initial_state(batch[0]))[0]

    def features_of(self, recordings: Sequence[Recording], workers: int = 1) -> list[WindowFeatures]:
        """:meth:`features` of every recording, in order, up to ``workers`` of them at a time.

        The recordings are independent, so with ``workers > 1`` they are filtered in that many
        threads, each on ONE torch thread: the parallelism is the workers', and ``workers``
        threads each running a torch team of their own would oversubscribe the cores (each sets
        its count: a new thread would otherwise take OpenMP's default, one thread per core).
        ``workers = 1`` runs here on the caller's count. The windows are the same whatever
        ``workers``; the first recording (in order) that fails raises its error, the recordings
        not yet started are cancelled, and those already running are waited for (a Ctrl-C too
        waits for them: at most one recording each). A run takes ``workers`` from
        ``threads.filtering`` (:mod:`deltacl.threads`); a DELTA subject's 6 days take 1.95x less
        wall time with 2 on a quiet 2-core machine, and less than one at a time beside a busy
        process (``python -m bench threads``).

        >>> from deltacl.data.recording import Recording
        >>> labels, reps = torch.tensor([0] * 4000 + [1] * 4000), torch.zeros(8000, dtype=torch.int64)
        >>> recs = [Recording("S1", d, torch.randn(8000, 4), labels, reps, fs=2000.0, powerline=50.0,
        ...                   class_names=("rest", "fist"), run_starts=(0, 4000)) for d in range(3)]
        >>> chain = SignalChain()
        >>> together = chain.features_of(recs, workers=2)
        >>> all(torch.equal(a.features, chain.features(r).features) for a, r in zip(together, recs))
        True
        """
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"SignalChain.features_of: workers must be an integer >= 1, got {workers!r}")
        if workers == 1 or len(recordings) <= 1:
            return [self.features(rec) for rec in recordings]
        pool = ThreadPoolExecutor(min(workers, len(recordings)), thread_name_prefix=WORKER_PREFIX, initializer=torch.set_num_threads, initargs=(1,))
        try:
            futures = [pool.submit(self.features, rec) for rec in recordings]
            return [f.result() for f in futures]
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def features(self, recording: Recording) -> WindowFeatures:
        """RMS windows of every segment of ``recording``, in segment order: ``(n_windows, channels)``."""
        window, hop = self.window_samples(recording.fs)
        rms = RMSWindows(window, hop)
        segments = recording.segments()
        short = [s for s in segments if s.length < window]
        if short:
            s = short[0]
            raise ConfigError(
                f"{KEY}.window_ms",
                f"a window no longer than every segment; {recording.source}: class {s.label} repetition {s.repetition} "
                f"has {s.length} samples",
                f"{self.window_ms} ms = {window} samples",
            )
        runs = recording.runs()
        counts = [n_windows(seg.length, window, hop) for seg in segments]
        first_row = np.concatenate([[0], np.cumsum(counts)]).astype(int).tolist()
        in_run: list[list[int]] = [[] for _ in runs]  # segments never straddle runs (Recording cuts them)
        run_of = np.searchsorted(np.asarray([a for a, _ in runs]), [seg.start for seg in segments], side="right") - 1
        for index, run in enumerate(run_of.tolist()):
            in_run[run].append(index)
        channels = recording.n_channels
        feats = torch.empty(first_row[-1], channels, dtype=torch.float64)
        for batch_runs, result in self._filtered_batches(recording):
            for j, i in enumerate(batch_runs):
                begin = runs[i][0]
                for index in in_run[i]:
                    seg = segments[index]
                    piece = result[seg.start - begin : seg.stop - begin, j * channels : (j + 1) * channels]
                    feats[first_row[index] : first_row[index + 1]] = rms(piece)
        labels = torch.repeat_interleave(torch.tensor([seg.label for seg in segments], dtype=torch.int64), torch.tensor(counts, dtype=torch.int64))
        reps = torch.repeat_interleave(torch.tensor([seg.repetition for seg in segments], dtype=torch.int64), torch.tensor(counts, dtype=torch.int64))
        return WindowFeatures(feats, labels, reps, recording.subject, recording.day, recording.class_names, recording.source)


#: float64 bytes filtered at a time (:meth:`SignalChain._filtered_batches`). Measured on a
#: DELTA day (70 runs of 4000 x 64, one thread, median ms a day in a warm process): 2 MiB
#: 328, 4 MiB 261, 8 MiB 215, 16 MiB 207, 30 MiB 246, the whole day at once 353 (and 677 in
#: a fresh process, whose every large allocation faults in new pages). 8 MiB stays below
#: glibc's 32 MiB mmap threshold, so a freed batch's memory is reused, not given back.
BATCH_BYTES = 8 << 20


def _finite_positive(name: str, value: object, expected: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < float(value) < float("inf"):
        raise ConfigError(f"{KEY}.{name}", f"{expected} (finite)", value)
    return float(value)


def _design(q: float | None, low: float, high: float | None, order: int, fs: float, powerline: float | None, check_only: bool = False) -> np.ndarray | None:
    """The cascade; ``check_only``: raise what designing it would, design nothing."""
    parts = [design_notch(powerline, q, fs, check_only=check_only)] if q is not None else []
    parts.append(design_bandpass(low, high, order, fs, check_only=check_only))
    return None if check_only else cascade(*parts)


@lru_cache(maxsize=16)
def _cached_filter(q, low, high, order, fs, powerline, block) -> SOSFilter:
    return SOSFilter(_design(q, low, high, order, fs, powerline), block=block)


_COMPILE_LOCK = threading.Lock()


#: the name prefix of :meth:`SignalChain.features_of`'s worker threads
WORKER_PREFIX = "deltacl-filter"


@lru_cache(maxsize=16)
def _compiled_filter(q, low, high, order, fs, powerline, block) -> SOSFilter:
    eager = _cached_filter(q, low, high, order, fs, powerline, block)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "`torch.jit.script` is deprecated", DeprecationWarning)
            return torch.jit.script(eager)
    except Exception as exc:  # noqa: BLE001 - any TorchScript failure: the eager module is the same arithmetic
        warnings.warn(f"the offline filter runs eagerly (TorchScript could not compile it: {exc}); same numbers, slower in threads", RuntimeWarning, stacklevel=2)
        return eager
