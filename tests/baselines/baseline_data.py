"""Data and fixtures for the baseline tests: 64-d, 7-class Gaussian blobs like a day of RMS features.

(A ``conftest.py`` here would clash with ``tests/conftest.py``: the test folders are not
packages. Test modules import the fixtures ``day`` and ``one_thread`` from this module.)
"""

from __future__ import annotations

import numpy as np
import pytest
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


@pytest.fixture
def day() -> tuple[np.ndarray, np.ndarray]:
    """The training day: 400 windows."""
    return make_day()


@pytest.fixture(autouse=True)
def one_thread():
    """Single-threaded torch: these problems are tiny, and spare cores are often busy."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
