"""Shared fixtures: small in-memory recordings shaped like DELTA, and composed configs."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import pytest
import torch
from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from omegaconf import DictConfig

from deltacl.app import config_dir
from deltacl.data.recording import Recording

#: A tiny synthetic study: 3 days, 4 repetitions of 0.5 s at 1 kHz, so a run takes seconds.
TINY = (
    "dataset.fs=1000.0",
    "dataset.repetition_s=0.5",
    "dataset.n_repetitions=4",
    "dataset.n_days=3",
    "preprocessing.chain.band_high=450.0",
    "learner.n_features=64",
)


def compose_config(overrides: Sequence[str] = ()) -> DictConfig:
    """``conf/config.yaml`` composed with ``overrides`` (as on the command line)."""
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=list(overrides))


@pytest.fixture
def compose() -> Callable[[Sequence[str]], DictConfig]:
    """``compose(["+scenario=days", *TINY])`` -> the composed config (:func:`compose_config`)."""
    return compose_config


def make_recording(
    n_classes: int = 3,
    n_repetitions: int = 4,
    rep_samples: int = 1000,
    n_channels: int = 4,
    fs: float = 1000.0,
    day: int = 0,
    seed: int = 0,
    gain: float = 1.0,
) -> Recording:
    """Noise whose per-channel amplitude depends on the class, DELTA block order, one run per clip."""
    rng = np.random.default_rng(seed)
    blocks, labels, reps = [], [], []
    for c in range(n_classes):
        amplitude = 1.0 + 3.0 * np.roll(np.eye(n_channels)[0], c) * (c > 0)
        for r in range(n_repetitions):
            blocks.append(rng.standard_normal((rep_samples, n_channels)) * amplitude * gain)
            labels += [c] * rep_samples
            reps += [r] * rep_samples
    starts = tuple(range(0, n_classes * n_repetitions * rep_samples, rep_samples))
    return Recording(
        subject="S1",
        day=day,
        emg=torch.from_numpy(np.concatenate(blocks).astype(np.float32)),
        labels=torch.tensor(labels),
        repetitions=torch.tensor(reps),
        fs=fs,
        powerline=50.0,
        class_names=tuple(f"c{i}" for i in range(n_classes)),
        source=f"<test day {day}>",
        run_starts=starts,
    )


@pytest.fixture
def recording() -> Recording:
    return make_recording()
