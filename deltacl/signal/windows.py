"""Root-mean-square features over sliding windows."""

from __future__ import annotations

import torch
from torch import nn

from deltacl.errors import ConfigError


def n_windows(length: int, window: int, hop: int) -> int:
    """Number of full windows in ``length`` samples: ``(length - window) // hop + 1`` (0 if too short)."""
    return 0 if length < window else (length - window) // hop + 1


class RMSWindows(nn.Module):
    """Per-channel RMS over windows of ``window`` samples every ``hop`` samples.

    Only full windows are taken, so a window never reaches past the end of the piece of
    signal it is given; the chain calls it once per segment so that windows never straddle
    two repetitions. A 2 s repetition at 2 kHz with 400/100 gives 37 windows.

    Example:
        >>> rms = RMSWindows(window=400, hop=100)
        >>> rms(torch.ones(4000, 64)).shape
        torch.Size([37, 64])
    """

    def __init__(self, window: int, hop: int) -> None:
        super().__init__()
        if int(window) != window or window < 1:
            raise ConfigError("preprocessing.chain.window_ms", "a window of >= 1 sample", window)
        if int(hop) != hop or hop < 1:
            raise ConfigError("preprocessing.chain.hop_ms", "a hop of >= 1 sample", hop)
        self.window = int(window)
        self.hop = int(hop)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x: (n, channels)`` -> ``(n_windows, channels)``; ``n`` must be >= ``window``."""
        if x.shape[0] < self.window:
            raise ConfigError("preprocessing.chain.window_ms", f"a window no longer than the signal piece ({x.shape[0]} samples)", self.window)
        frames = x.unfold(0, self.window, self.hop)  # (n_windows, channels, window)
        return frames.square().mean(dim=-1).sqrt()
