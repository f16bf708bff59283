"""The fold rule: blocks inside each (class, repetition) segment, a gap around validation blocks."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from deltacl.selection.folds import block_bounds, overlap_gap, segment_block_folds, segments


def calibration_layout(n_classes: int = 7, n_reps: int = 2, windows: int | list[int] = 37) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels and repetitions ``(n,)`` in DELTA order: class blocks, repetitions inside."""
    labels, reps = [], []
    for c in range(n_classes):
        for r in range(n_reps):
            w = windows if isinstance(windows, int) else windows[(c * n_reps + r) % len(windows)]
            labels += [c] * w
            reps += [r] * w
    return torch.tensor(labels), torch.tensor(reps)


def positions(labels: torch.Tensor, reps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Segment id and position inside the segment of every window."""
    seg_id, pos = torch.empty_like(labels), torch.empty_like(labels)
    for i, s in enumerate(segments(labels, reps)):
        seg_id[s.start : s.stop] = i
        pos[s.start : s.stop] = torch.arange(s.length)
    return seg_id, pos


def check_rule(labels: torch.Tensor, reps: torch.Tensor, n_folds: int, gap: int) -> None:
    folds = segment_block_folds(labels, reps, n_folds, gap)
    assert len(folds) == n_folds
    seg_id, pos = positions(labels, reps)
    classes = set(labels.tolist())
    all_val = torch.cat([v for _, v in folds])
    # the validation sets partition the windows
    assert sorted(all_val.tolist()) == list(range(labels.numel()))
    for k, (train, val) in enumerate(folds):
        assert train.dtype == torch.int64 and val.dtype == torch.int64
        assert not set(train.tolist()) & set(val.tolist())
        assert set(labels[train].tolist()) == classes and set(labels[val].tolist()) == classes
        for s, seg in enumerate(segments(labels, reps)):
            bounds = block_bounds(seg.length, n_folds)
            v = pos[val][seg_id[val] == s]
            t = pos[train][seg_id[train] == s]
            assert v.tolist() == list(range(bounds[k], bounds[k + 1]))  # block k of every segment
            if t.numel():
                # no training window within `gap` windows of (or in the block of) a validation window
                assert int((t[:, None] - v[None, :]).abs().min()) > gap
                in_block = (t >= bounds[k]) & (t < bounds[k + 1])
                assert not bool(in_block.any())
            # everything else of the segment is training
            assert t.numel() == seg.length - v.numel() - min(gap, bounds[k]) - min(gap, seg.length - bounds[k + 1])


def test_delta_calibration_split_10_folds_gap_3():
    labels, reps = calibration_layout()  # 518 windows
    check_rule(labels, reps, 10, 3)
    folds = segment_block_folds(labels, reps)
    assert [v.numel() for _, v in folds] == [56] * 7 + [42] * 3  # blocks of 4,4,...,3 per segment
    assert folds[0][0].numel() == 14 * (37 - 4 - 3)


@settings(max_examples=40, deadline=None)
@given(
    n_classes=st.integers(2, 5),
    n_reps=st.integers(1, 3),
    windows=st.lists(st.integers(12, 30), min_size=1, max_size=4),
    n_folds=st.integers(2, 6),
    gap=st.integers(0, 3),
)
def test_rule_holds_for_any_layout(n_classes, n_reps, windows, n_folds, gap):
    labels, reps = calibration_layout(n_classes, n_reps, windows)
    check_rule(labels, reps, n_folds, gap)


def test_repetition_numbers_may_differ_between_classes_and_be_interleaved_orderly():
    labels = torch.tensor([0] * 12 + [1] * 12 + [0] * 12)
    reps = torch.tensor([3] * 12 + [0] * 12 + [5] * 12)
    check_rule(labels, reps, 3, 1)


def test_segment_too_short_names_class_repetition_and_sizes():
    labels, reps = calibration_layout(3, 2, [37, 37, 37, 6, 37, 37])
    with pytest.raises(ValueError, match=r"class 1 repetition 1 has 6 windows, fewer than the 10 blocks"):
        segment_block_folds(labels, reps, 10, 3)


def test_gap_that_empties_a_class_is_refused_with_sizes():
    labels, reps = calibration_layout(2, 1, 10)  # 10 windows, 5 blocks of 2, a gap of 8
    with pytest.raises(ValueError, match=r"no training window of class 0 \(segment lengths \{'rep 0': 10\}"):
        segment_block_folds(labels, reps, 5, 8)


def test_split_segment_and_bad_inputs_are_refused():
    labels = torch.tensor([0] * 10 + [1] * 10 + [0] * 10)
    reps = torch.zeros(30, dtype=torch.int64)
    with pytest.raises(ValueError, match="class 0 repetition 0 occurs in two separate runs"):
        segment_block_folds(labels, reps, 2, 1)
    with pytest.raises(ValueError, match="same shape"):
        segment_block_folds(labels, reps[:5], 2, 1)
    with pytest.raises(TypeError, match="integers"):
        segment_block_folds(labels.double(), reps, 2, 1)
    with pytest.raises(ValueError, match="folds"):
        segment_block_folds(labels, reps, 1, 1)


def test_overlap_gap_is_window_over_hop_minus_one():
    assert overlap_gap(200, 50) == 3 and overlap_gap(400, 100) == 3 and overlap_gap(100, 100) == 0 and overlap_gap(200, 75) == 2


# -- segment-out folds -------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(n_classes=st.integers(2, 7), n_reps=st.integers(2, 4), n_folds=st.integers(2, 10), windows=st.lists(st.integers(1, 12), min_size=1, max_size=5))
def test_segment_out_folds_hold_whole_segments_and_keep_every_class(n_classes: int, n_reps: int, n_folds: int, windows: list[int]) -> None:
    from deltacl.selection.folds import segment_out_folds

    labels, reps = calibration_layout(n_classes, n_reps, windows)
    n_segments = n_classes * n_reps
    if n_folds > n_segments:
        with pytest.raises(ValueError, match="segments cannot fill"):
            segment_out_folds(labels, reps, n_folds)
        return
    folds = segment_out_folds(labels, reps, n_folds)
    seg_id, _ = positions(labels, reps)
    assert sorted(torch.cat([v for _, v in folds]).tolist()) == list(range(labels.numel()))  # a partition
    for train, val in folds:
        assert val.numel() and not set(train.tolist()) & set(val.tolist())
        assert sorted(train.tolist() + val.tolist()) == list(range(labels.numel()))  # nothing left out: no gap needed
        assert set(labels[train].tolist()) == set(range(n_classes))  # every class trains in every fold
        # a segment is validated whole or not at all
        assert not set(seg_id[train].tolist()) & set(seg_id[val].tolist())


def test_segment_out_folds_refuse_a_class_with_one_repetition() -> None:
    from deltacl.selection.folds import segment_out_folds

    labels, reps = calibration_layout(3, 2, 5)
    keep = ~((labels == 2) & (reps == 1))
    with pytest.raises(ValueError, match="class 2 has a single repetition"):
        segment_out_folds(labels[keep], reps[keep], 2)


def test_make_folds_adapts_to_short_data_and_says_so() -> None:
    from deltacl.errors import DeltaclError
    from deltacl.selection.folds import make_folds

    # 200 Hz-like calibration: 7 classes x 2 repetitions of 4 windows
    labels, reps = calibration_layout(7, 2, 4)
    plan = make_folds("blocks", labels, reps, n_folds=5, gap=3)
    assert (plan.n_folds, plan.gap) == (4, 1) and "5 -> 4 folds" in plan.note and "gap 3 -> 1" in plan.note
    check_rule(labels, reps, plan.n_folds, plan.gap)
    plan = make_folds("segments", labels, reps, n_folds=20)
    assert plan.n_folds == 14 and "only 14 segments" in plan.note and len(plan.folds) == 14
    assert make_folds("segments", labels, reps, n_folds=5).note == ""
    one = calibration_layout(2, 2, 1)
    with pytest.raises(DeltaclError, match="block folds need 2"):
        make_folds("blocks", *one, n_folds=5)
    with pytest.raises(Exception, match="selection.folds"):
        make_folds("random", labels, reps, 5)
