"""Fixtures of the baseline tests."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from baseline_data import make_day


@pytest.fixture
def day() -> tuple[np.ndarray, np.ndarray]:
    return make_day()


@pytest.fixture(autouse=True)
def one_thread():
    """Single-threaded torch: these problems are tiny, and spare cores are often busy."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
