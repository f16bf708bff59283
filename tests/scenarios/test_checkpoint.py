"""The checkpoint module: names, the setting's glob, atomic save, find and the checked read."""

from __future__ import annotations

import pytest
import torch

from deltacl.errors import DataFormatError
from deltacl.learners import RLSC
from deltacl.scenarios.checkpoint import checkpoint_name, checkpoints_of, find_checkpoint, read_checkpoint, save_checkpoint
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats

META = {"fs": 1000.0, "powerline": 50.0, "n_channels": 3, "class_names": ["rest", "fist"]}


def saved(folder, subject="P01", order="0-1", setting="incremental"):
    x = torch.rand(20, 3, dtype=torch.float64)
    model = RLSC(lam=0.1).fit(x, (x[:, 0] > 0.5).long())
    path = folder / "checkpoints" / checkpoint_name(subject, order, setting)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, model, subject=subject, stats=MinMaxStats.fit(x), norm_source="calibration", chain=SignalChain(mode="causal"), signal_meta=META)
    return path, model


def test_a_saved_checkpoint_reads_back_checked_with_plain_tensors(tmp_path):
    path, model = saved(tmp_path)
    ckpt = read_checkpoint(path)
    assert ckpt["learner"] == "rlsc" and ckpt["norm_source"] == "calibration" and ckpt["subject"] == "P01"
    assert SignalChain.from_description(ckpt["chain"]).describe() == SignalChain(mode="causal").describe()
    assert torch.equal(RLSC().load_state_dict(ckpt["state"]).weights, model.weights)
    assert not list(path.parent.glob(".*.tmp"))  # the temp file was renamed away
    torch.save({**ckpt, "norm_max": torch.zeros(2)}, path)
    with pytest.raises(DataFormatError, match=r"field 'norm_max': expected a finite floating-point tensor of shape \(3\)"):
        read_checkpoint(path)


def test_find_checkpoint_takes_the_setting_and_subject(tmp_path):
    a, _ = saved(tmp_path, "P01")
    b, _ = saved(tmp_path, "P02")
    saved(tmp_path, "P01", setting="batch")
    assert checkpoints_of(tmp_path, "incremental") == [a, b]
    assert find_checkpoint(tmp_path, "incremental", "P02") == b and find_checkpoint(a) == a
    with pytest.raises(DataFormatError, match="exactly one match"):
        find_checkpoint(tmp_path, "incremental")
    with pytest.raises(DataFormatError, match="a checkpoint of setting 'cumulative'"):
        find_checkpoint(tmp_path, "cumulative")
