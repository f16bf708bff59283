"""Cross-validation folds that never let overlapping windows leak between training and validation.

The fold rule (SPEC §5), used by every model selection in deltacl:

* A *segment* is one (class, repetition): a run of consecutive windows in the given order.
  Consecutive windows overlap by ``window - hop`` (75 % for 200 ms windows and a 50 ms hop),
  so windows ``gap = ceil(window / hop) - 1`` (= 3) or fewer positions apart share samples;
  windows of different segments never do (a window never straddles two repetitions).
* Each segment of length ``L`` is cut into ``K`` contiguous blocks of ``L // K`` or
  ``L // K + 1`` windows (the longer blocks first, as ``numpy.array_split``).
* Fold ``k`` validates on block ``k`` of *every* segment. Its training set is every other
  window of every segment except the ``gap`` windows on each side of the validation block
  (those share samples with a validation window and are left out of both sets).

So every fold has every class in both its training and its validation set, the validation
sets of the ``K`` folds partition the data, and no training window shares a sample with a
validation window. (Grouping by repetition would leave only 2 groups with 2 calibration
repetitions per class; grouping by segment would validate on classes absent from training.)

Example:
    >>> labels = torch.tensor([0] * 12 + [1] * 12); reps = torch.tensor(([0] * 6 + [1] * 6) * 2)
    >>> folds = segment_block_folds(labels, reps, n_folds=3, gap=1)
    >>> train, val = folds[1]
    >>> val[:2].tolist(), train[:4].tolist()
    ([2, 3], [0, 5, 6, 11])
"""

from __future__ import annotations

import math

import numpy as np
import torch

from deltacl.data.recording import Segment  # (label, repetition, start, stop): here over windows
from deltacl.errors import ConfigError

Fold = tuple[torch.Tensor, torch.Tensor]


def overlap_gap(window: float, hop: float) -> int:
    """Windows to leave out on each side of a validation block: ``ceil(window / hop) - 1``.

    Example:
        >>> overlap_gap(200, 50), overlap_gap(200, 60), overlap_gap(50, 50)
        (3, 3, 0)
    """
    if not window > 0 or not hop > 0:
        raise ConfigError("selection.gap", "window and hop > 0", (window, hop))
    return max(0, math.ceil(window / hop - 1e-9) - 1)


def segments(labels: torch.Tensor, repetitions: torch.Tensor) -> list[Segment]:
    """The runs of equal ``(label, repetition)`` in ``labels, repetitions: (n,)``, in order.

    Raises ``ValueError`` if one (label, repetition) occurs in two separate runs (the windows
    of a segment must be consecutive for the gap to mean anything).
    """
    labels, repetitions = _as_long(labels, "labels"), _as_long(repetitions, "repetitions")
    if labels.shape != repetitions.shape:
        raise ValueError(f"folds: labels {tuple(labels.shape)} and repetitions {tuple(repetitions.shape)} must have the same shape (n,)")
    if labels.numel() == 0:
        raise ValueError("folds: no windows (n = 0)")
    lab, rep = labels.numpy(), repetitions.numpy()
    change = np.flatnonzero((lab[1:] != lab[:-1]) | (rep[1:] != rep[:-1])) + 1
    bounds = [0, *change.tolist(), len(lab)]
    out, seen = [], {}
    for start, stop in zip(bounds[:-1], bounds[1:]):
        key = (int(lab[start]), int(rep[start]))
        if key in seen:
            raise ValueError(
                f"folds: class {key[0]} repetition {key[1]} occurs in two separate runs (windows {seen[key]} and "
                f"{start}..{stop - 1}); the windows of one segment must be consecutive"
            )
        seen[key] = f"{start}..{stop - 1}"
        out.append(Segment(key[0], key[1], start, stop))
    return out


def block_bounds(length: int, n_blocks: int) -> list[int]:
    """``n_blocks + 1`` boundaries of contiguous blocks of ``length`` (longer blocks first).

    Example:
        >>> block_bounds(37, 10)
        [0, 4, 8, 12, 16, 20, 24, 28, 31, 34, 37]
    """
    base, extra = divmod(length, n_blocks)
    sizes = [base + 1] * extra + [base] * (n_blocks - extra)
    return np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist()


def segment_block_folds(labels: torch.Tensor, repetitions: torch.Tensor, n_folds: int = 10, gap: int = 3) -> list[Fold]:
    """``n_folds`` folds by the module's rule: block ``k`` of every segment validates fold ``k``.

    Args:
        labels, repetitions: ``(n,)`` integer class and repetition of each window, windows
            in recording order (the windows of one segment consecutive).
        n_folds: ``K`` blocks per segment (10 in the paper).
        gap: windows left out of training on each side of a validation block
            (``window / hop - 1`` = 3 for 200 ms windows with a 50 ms hop; see :func:`overlap_gap`).

    Returns:
        ``[(train_idx, val_idx)] * n_folds``, sorted int64 index tensors into the windows.

    Raises:
        ValueError: a segment with fewer windows than ``n_folds``, or a fold whose training
            set would lack a class (segments too short for the gap), naming class, repetition
            and sizes.
    """
    if int(n_folds) != n_folds or n_folds < 2:
        raise ConfigError("selection.folds", "an integer >= 2", n_folds)
    if int(gap) != gap or gap < 0:
        raise ConfigError("selection.gap", "an integer >= 0", gap)
    n_folds, gap = int(n_folds), int(gap)
    labels = _as_long(labels, "labels")
    segs = segments(labels, repetitions)
    short = [s for s in segs if s.length < n_folds]
    if short:
        s = short[0]
        raise ValueError(
            f"folds: class {s.label} repetition {s.repetition} has {s.length} windows, fewer than the {n_folds} "
            f"blocks of {n_folds}-fold CV ({len(short)} segment(s) too short); use fewer folds"
        )
    n = int(segs[-1].stop)
    train_masks = np.zeros((n_folds, n), dtype=bool)
    val_masks = np.zeros((n_folds, n), dtype=bool)
    for s in segs:
        bounds = block_bounds(s.length, n_folds)
        for k in range(n_folds):
            lo, hi = s.start + bounds[k], s.start + bounds[k + 1]
            val_masks[k, lo:hi] = True
            train_masks[k, s.start : max(s.start, lo - gap)] = True
            train_masks[k, min(s.stop, hi + gap) : s.stop] = True
    lab = labels.numpy()
    classes = np.unique(lab)
    for k in range(n_folds):
        missing = np.setdiff1d(classes, np.unique(lab[train_masks[k]]))
        if missing.size:
            sizes = {f"rep {s.repetition}": s.length for s in segs if s.label == int(missing[0])}
            raise ValueError(
                f"folds: fold {k} has no training window of class {int(missing[0])} (segment lengths {sizes}, "
                f"{n_folds} blocks, gap {gap}); segments are too short for this fold rule, use fewer folds or a smaller gap"
            )
    return [
        (torch.from_numpy(np.flatnonzero(train_masks[k])), torch.from_numpy(np.flatnonzero(val_masks[k])))
        for k in range(n_folds)
    ]


def _as_long(t: torch.Tensor, what: str) -> torch.Tensor:
    t = torch.as_tensor(t)
    if t.ndim != 1:
        raise ValueError(f"folds: {what} must be a 1-D (n,) tensor, got shape {tuple(t.shape)}")
    if t.dtype.is_floating_point or t.dtype == torch.bool or t.is_complex():
        raise TypeError(f"folds: {what} must hold integers, got {t.dtype}")
    return t.to(torch.int64).cpu()
