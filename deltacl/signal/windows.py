"""Root-mean-square features over sliding windows: offline frames and the streaming block form.

RMS is ``sqrt(sum of squares / window)``. Offline (:meth:`RMSWindows.forward`) the sums are
taken over frames of the filtered signal; a streaming device keeps the sum of squares of each
``hop``-long block (:meth:`RMSWindows.block_power`) and adds the last ``window / hop`` of
them (:meth:`RMSWindows.of_blocks`). Both end in :func:`rms_of_power`.

Example (the two forms agree):
    >>> rms = RMSWindows(window=4, hop=2)
    >>> x = torch.arange(8.0).reshape(8, 1)
    >>> blocks = torch.stack([rms.block_power(x[i : i + 2]) for i in range(0, 8, 2)])
    >>> rms(x)[-1], rms.of_blocks(blocks[-2:])
    (tensor([5.6125]), tensor([5.6125]))
"""

from __future__ import annotations

import torch
from torch import nn

from deltacl.errors import ConfigError


def rms_of_power(power: torch.Tensor, window: int) -> torch.Tensor:
    """RMS from the sum of squares ``power`` of ``window`` samples (TorchScript-able)."""
    return torch.sqrt(power / float(window))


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
        if not torch.jit.is_scripting():
            self._check_length(x)
        if self.window % self.hop == 0:  # as the device: hop-block powers, then window sums (each sample squared once)
            per_window = self.window // self.hop
            blocks = (x.shape[0] - self.window) // self.hop + per_window
            power = x[: blocks * self.hop].square().reshape(blocks, self.hop, x.shape[1]).sum(1)  # (blocks, channels)
            return rms_of_power(power.unfold(0, per_window, 1).sum(-1), self.window)
        frames = x.unfold(0, self.window, self.hop)  # (n_windows, channels, window)
        return rms_of_power(frames.square().sum(dim=-1), self.window)

    @torch.jit.export
    def block_power(self, y: torch.Tensor) -> torch.Tensor:
        """Sum of squares per channel of one block ``y: (hop, channels)`` -> ``(channels,)``."""
        return (y * y).sum(0)

    @torch.jit.export
    def of_blocks(self, powers: torch.Tensor) -> torch.Tensor:
        """RMS of the window made of the blocks ``powers: (window / hop, channels)`` -> ``(channels,)``."""
        return rms_of_power(powers.sum(0), self.window)

    @torch.jit.unused
    def _check_length(self, x: torch.Tensor) -> None:
        if x.shape[0] < self.window:
            raise ConfigError("preprocessing.chain.window_ms", f"a window no longer than the signal piece ({x.shape[0]} samples)", self.window)
