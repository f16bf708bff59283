"""Random Fourier features for the Gaussian kernel (Rahimi & Recht, 2007).

``phi(x) = sqrt(2 / M) cos(x Omega + beta)`` with ``Omega ~ N(0, 2 gamma I)`` and
``beta ~ U[0, 2 pi)`` gives ``phi(x) . phi(x') ~= exp(-gamma ||x - x'||^2)``.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class RandomFourierFeatures(nn.Module):
    """Seeded random feature map ``(n, d) -> (n, M)``; the draw lives in buffers (saved state).

    Example:
        >>> rff = RandomFourierFeatures(n_inputs=3, n_features=20000, gamma=0.5, seed=0)
        >>> x = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
        >>> phi = rff(x)
        >>> round(float(phi[0] @ phi[1]), 1), round(math.exp(-0.5), 1)
        (0.6, 0.6)
    """

    def __init__(self, n_inputs: int, n_features: int = 500, gamma: float = 0.5, seed: int = 0, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        if n_features < 1:
            raise ValueError(f"RandomFourierFeatures: n_features (M) must be >= 1, got {n_features}")
        if not gamma > 0:
            raise ValueError(f"RandomFourierFeatures: gamma must be > 0, got {gamma}")
        generator = torch.Generator().manual_seed(int(seed))
        omega = torch.randn(n_inputs, n_features, generator=generator, dtype=torch.float64) * math.sqrt(2.0 * gamma)
        phase = torch.rand(n_features, generator=generator, dtype=torch.float64) * (2.0 * math.pi)
        self.register_buffer("omega", omega.to(dtype))
        self.register_buffer("phase", phase.to(dtype))
        self.scale = math.sqrt(2.0 / n_features)

    @classmethod
    def from_buffers(cls, omega: torch.Tensor, phase: torch.Tensor) -> "RandomFourierFeatures":
        """Rebuild from saved ``omega (d, M)`` and ``phase (M,)``."""
        rff = cls.__new__(cls)
        nn.Module.__init__(rff)
        rff.register_buffer("omega", omega.clone())
        rff.register_buffer("phase", phase.clone())
        rff.scale = math.sqrt(2.0 / omega.shape[1])
        return rff

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cos(torch.addmm(self.phase, x, self.omega)) * self.scale

    @torch.jit.unused
    def one(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` of one sample ``x: (d,)`` -> ``(M,)``: a mat-vec and two in-place
        ops (the per-sample path of ``learn_one``; the same values up to rounding)."""
        return torch.addmv(self.phase, self.omega.t(), x).cos_().mul_(self.scale)
