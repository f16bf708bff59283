"""Per-channel min-max normalization with explicit statistics.

The statistics are data, not hidden state: which data they came from (the day's
calibration split, the whole day, or the first training day frozen) is chosen by the
scenario and written into every result row, because per-day statistics are themselves a
form of adaptation (SPEC §3.4).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch

#: The choices of where normalization statistics come from.
NORM_SOURCES = ("calibration", "day", "frozen")


def inverse_span(minimum: torch.Tensor, maximum: torch.Tensor) -> torch.Tensor:
    """``1 / (max - min)`` per channel, 1 where the range is zero (TorchScript-able)."""
    span = maximum - minimum
    ones = torch.ones_like(span)
    return torch.where(span > 0, ones / torch.where(span > 0, span, ones), ones)


@dataclass(frozen=True)
class MinMaxStats:
    """``minimum``, ``maximum``: ``(channels,)``; ``dead``: channels whose range is zero.

    Example:
        >>> stats = MinMaxStats.fit(torch.tensor([[0.0, 1.0], [2.0, 3.0]]))
        >>> stats.apply(torch.tensor([[1.0, 2.0]]))
        tensor([[0.5000, 0.5000]])
    """

    minimum: torch.Tensor
    maximum: torch.Tensor

    @classmethod
    def fit(cls, features: torch.Tensor, source: str = "<features>") -> "MinMaxStats":
        """Statistics of ``features: (n, channels)``."""
        if features.ndim != 2 or features.shape[0] == 0:
            raise ValueError(f"{source}: min-max statistics need a non-empty (n, channels) matrix, got {tuple(features.shape)}")
        stats = cls(features.min(dim=0).values, features.max(dim=0).values)
        dead = stats.dead_channels()
        if dead:
            warnings.warn(
                f"{source}: channels {dead} are constant over the normalization data; they map to 0 "
                "(scale 1) instead of dividing by zero",
                stacklevel=2,
            )
        return stats

    def dead_channels(self) -> list[int]:
        return torch.nonzero(self.maximum <= self.minimum).flatten().tolist()

    @property
    def scale(self) -> torch.Tensor:
        """``1 / (max - min)`` per channel; 1 where the range is zero (a dead channel)."""
        return inverse_span(self.minimum, self.maximum)

    def apply(self, features: torch.Tensor) -> torch.Tensor:
        """``(features - min) / (max - min)``; values outside the fitted range are kept, not clipped."""
        return (features - self.minimum) * self.scale
