"""Data for the baseline tests: 64-d, 7-class Gaussian blobs shaped like a day of RMS features."""

from __future__ import annotations

import numpy as np
import torch

#: non-contiguous labels, to check that nothing assumes 0..c-1
LABELS = np.array([0, 2, 3, 5, 8, 9, 11])
CENTERS = np.random.default_rng(1234).uniform(0.2, 0.8, size=(len(LABELS), 64))  # one "subject"


def make_day(n: int = 400, seed: int = 0, noise: float = 0.3, labels: np.ndarray = LABELS) -> tuple[np.ndarray, np.ndarray]:
    """``x: (n, 64)`` around fixed class centers in [0.2, 0.8] and ``y: (n,)`` in ``labels``.

    Different ``seed`` values draw new windows of the same classes (a test set); the classes
    overlap (``noise``), so the decision boundaries are not trivial.
    """
    rng = np.random.default_rng(seed)
    cols = np.arange(n) % len(labels)
    x = CENTERS[cols] + noise * rng.standard_normal((n, CENTERS.shape[1]))
    return x, labels[cols]


def tensors(x: np.ndarray, y: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(x), torch.from_numpy(y).to(torch.int64)
