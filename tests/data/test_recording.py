"""The Recording data model validates itself."""

from __future__ import annotations

import pytest
import torch

from deltacl.data.recording import UNLABELED, Recording
from deltacl.errors import DataFormatError


def rec(**over):
    n = 8
    base = dict(
        subject="S", day=0, emg=torch.zeros(n, 2), labels=torch.tensor([0, 0, 0, 0, 1, 1, 1, 1]),
        repetitions=torch.tensor([0, 0, 1, 1, 0, 0, 1, 1]), fs=1000.0, powerline=50.0, class_names=("a", "b"),
    )
    base.update(over)
    return Recording(**base)


def test_segments_and_runs():
    r = rec(run_starts=(0, 4))
    assert [(s.label, s.repetition, s.start, s.stop) for s in r.segments()] == [(0, 0, 0, 2), (0, 1, 2, 4), (1, 0, 4, 6), (1, 1, 6, 8)]
    assert r.runs() == [(0, 4), (4, 8)]
    assert r.repetitions_of(1) == [0, 1]


def test_unlabeled_samples_make_no_segment():
    r = rec(labels=torch.tensor([0, 0, UNLABELED, UNLABELED, 1, 1, 1, 1]))
    assert [s.label for s in r.segments()] == [0, 1, 1]


@pytest.mark.parametrize(
    "over, field",
    [
        (dict(emg=torch.zeros(8)), "emg"),
        (dict(emg=torch.zeros(8, 2, dtype=torch.int64)), "emg"),
        (dict(emg=torch.full((8, 2), float("nan"))), "emg"),
        (dict(labels=torch.zeros(7, dtype=torch.int64)), "labels"),
        (dict(labels=torch.tensor([0, 0, 0, 0, 1, 1, 1, 5])), "labels"),
        (dict(repetitions=torch.tensor([0, 0, 1, 1, 0, 0, 1, -1])), "repetitions"),
        (dict(repetitions=torch.tensor([0, 1, 0, 1, 0, 0, 1, 1])), "repetitions"),
        (dict(fs=0.0), "fs"),
        (dict(powerline=0.0), "powerline"),
        (dict(powerline=float("inf")), "powerline"),
        (dict(run_starts=(1,)), "run_starts"),
        (dict(run_starts=(0, 4, 4)), "run_starts"),
    ],
)
def test_invalid_recordings_name_the_field(over, field):
    with pytest.raises(DataFormatError, match=f"field '{field}'"):
        rec(**over)


def test_mains_above_nyquist_is_the_chains_to_refuse_and_only_with_a_notch(recording):
    """A 100 Hz lab on 50 Hz mains: the recording is valid; a notch at 50 Hz is impossible."""
    from dataclasses import replace

    from deltacl.errors import ConfigError
    from deltacl.signal.chain import SignalChain

    rec = replace(recording, fs=100.0, powerline=50.0)
    with pytest.raises(ConfigError, match=r"dataset\.powerline: .*or no notch \(preprocessing\.chain\.notch_quality=null\)"):
        SignalChain(band_low=5.0).check(rec.fs, rec.powerline)
    SignalChain(band_low=5.0, notch_quality=None).check(rec.fs, rec.powerline)
