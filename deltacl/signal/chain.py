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

from collections import defaultdict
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


class SignalChain:
    """Notch + band-pass + RMS windows, configured in physical units.

    Args:
        mode: ``"zero_phase"`` (forward-backward, offline) or ``"causal"`` (device).
        notch_quality: Q of the powerline notch; ``None`` disables the notch.
        band_low, band_high, band_order: Butterworth band-pass edges (Hz) and order.
        window_ms, hop_ms: RMS window length and increment in milliseconds.
        block: block length of the filter recursion (speed only; results do not depend on it).
    """

    def __init__(
        self,
        mode: str = "zero_phase",
        notch_quality: float | None = 30.0,
        band_low: float = 20.0,
        band_high: float = 500.0,
        band_order: int = 4,
        window_ms: float = 200.0,
        hop_ms: float = 50.0,
        block: int = 32,
    ) -> None:
        if mode not in FILTER_MODES:
            raise ConfigError("preprocessing.mode", f"one of {FILTER_MODES}", mode)
        self.mode = mode
        self.notch_quality = notch_quality
        self.band_low = float(band_low)
        self.band_high = float(band_high)
        self.band_order = int(band_order)
        self.window_ms = float(window_ms)
        self.hop_ms = float(hop_ms)
        self.block = int(block)

    def describe(self) -> dict[str, object]:
        return {
            "filter_mode": self.mode,
            "notch_quality": self.notch_quality,
            "band": [self.band_low, self.band_high],
            "band_order": self.band_order,
            "window_ms": self.window_ms,
            "hop_ms": self.hop_ms,
        }

    def sos(self, fs: float, powerline: float) -> "torch.Tensor":
        """The ``(n_sections, 6)`` cascade for a sampling rate and mains frequency."""
        return torch.from_numpy(_design(self.notch_quality, self.band_low, self.band_high, self.band_order, float(fs), float(powerline)))

    def filter_for(self, fs: float, powerline: float) -> SOSFilter:
        return _cached_filter(self.notch_quality, self.band_low, self.band_high, self.band_order, float(fs), float(powerline), self.block)

    def window_samples(self, fs: float) -> tuple[int, int]:
        """``(window, hop)`` in samples; both must be whole numbers of samples at ``fs``."""
        out = []
        for key, ms in (("preprocessing.window_ms", self.window_ms), ("preprocessing.hop_ms", self.hop_ms)):
            samples = ms * fs / 1000.0
            if abs(samples - round(samples)) > 1e-9 or round(samples) < 1:
                raise ConfigError(key, f"a whole number (>= 1) of samples at fs = {fs} Hz", f"{ms} ms = {samples} samples")
            out.append(int(round(samples)))
        return out[0], out[1]

    def filtered(self, recording: Recording) -> torch.Tensor:
        """``(n, channels)`` float64 EMG filtered run by run."""
        filt = self.filter_for(recording.fs, recording.powerline)
        emg = recording.emg
        out = torch.empty(emg.shape, dtype=torch.float64)
        by_length: dict[int, list[int]] = defaultdict(list)
        runs = recording.runs()
        for index, (start, stop) in enumerate(runs):
            by_length[stop - start].append(index)
        channels = recording.n_channels
        for length, indices in by_length.items():
            # Runs of equal length are filtered together: (length, runs * channels).
            batch = torch.cat([emg[runs[i][0] : runs[i][1]] for i in indices], dim=1).to(torch.float64)
            if self.mode == "zero_phase":
                if length <= filt.padlen:
                    raise ConfigError(
                        "preprocessing.mode",
                        f"runs longer than the zero-phase edge padding ({filt.padlen} samples) in {recording.source}",
                        f"a run of {length} samples",
                    )
                result = filt.zero_phase(batch)
            else:
                result, _ = filt.causal(batch, filt.initial_state(batch[0]))
            for j, i in enumerate(indices):
                out[runs[i][0] : runs[i][1]] = result[:, j * channels : (j + 1) * channels]
        return out

    def features(self, recording: Recording) -> WindowFeatures:
        """RMS windows of every segment of ``recording``."""
        window, hop = self.window_samples(recording.fs)
        rms = RMSWindows(window, hop)
        segments = recording.segments()
        short = [s for s in segments if s.length < window]
        if short:
            s = short[0]
            raise ConfigError(
                "preprocessing.window_ms",
                f"a window no longer than every segment; {recording.source}: class {s.label} repetition {s.repetition} "
                f"has {s.length} samples",
                f"{self.window_ms} ms = {window} samples",
            )
        filtered = self.filtered(recording)
        feats, labels, reps = [], [], []
        for seg in segments:
            f = rms(filtered[seg.start : seg.stop])
            feats.append(f)
            count = n_windows(seg.length, window, hop)
            labels.append(torch.full((count,), seg.label, dtype=torch.int64))
            reps.append(torch.full((count,), seg.repetition, dtype=torch.int64))
        return WindowFeatures(
            torch.cat(feats), torch.cat(labels), torch.cat(reps), recording.subject, recording.day, recording.class_names, recording.source
        )


def _design(q: float | None, low: float, high: float, order: int, fs: float, powerline: float) -> np.ndarray:
    parts = [design_notch(powerline, q, fs)] if q is not None else []
    parts.append(design_bandpass(low, high, order, fs))
    return cascade(*parts)


@lru_cache(maxsize=16)
def _cached_filter(q, low, high, order, fs, powerline, block) -> SOSFilter:
    return SOSFilter(_design(q, low, high, order, fs, powerline), block=block)
