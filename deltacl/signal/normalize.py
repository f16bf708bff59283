"""Per-channel min-max normalization with explicit statistics.

The statistics are data, not hidden state: which data they came from (the day's
calibration split, the whole day, or the first training day frozen) is chosen by the
scenario and written into every result row, because per-day statistics are themselves a
form of adaptation (SPEC §3.4).

The maths is two TorchScript functions, :func:`min_max_fit` and :func:`min_max_apply`,
used by :class:`MinMaxStats` (offline) and by the exported controller, which keeps the
statistics as its own state (its ``calibrate`` is :func:`min_max_fit` on the device).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Tuple

import torch

#: The choices of where normalization statistics come from.
NORM_SOURCES = ("calibration", "day", "frozen")


def inverse_span(minimum: torch.Tensor, maximum: torch.Tensor) -> torch.Tensor:
    """``1 / (max - min)`` per channel, 1 where the range is zero (TorchScript-able)."""
    span = maximum - minimum
    ones = torch.ones_like(span)
    return torch.where(span > 0, ones / torch.where(span > 0, span, ones), ones)


def min_max_fit(features: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(minimum, maximum, scale)`` per channel of ``features: (n, channels)``, ``n >= 1``.

    Example:
        >>> min_max_fit(torch.tensor([[0.0, 1.0], [2.0, 1.0]]))
        (tensor([0., 1.]), tensor([2., 1.]), tensor([0.5000, 1.0000]))
    """
    minimum = features.min(0).values
    maximum = features.max(0).values
    return minimum, maximum, inverse_span(minimum, maximum)


def min_max_apply(features: torch.Tensor, minimum: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """``(features - min) * scale`` for ``features: (n, channels)``; nothing clipped (TorchScript-able)."""
    return (features - minimum) * scale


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
        minimum, maximum, _ = min_max_fit(features)
        stats = cls(minimum, maximum)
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
        return min_max_apply(features, self.minimum, self.scale)
