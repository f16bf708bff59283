"""Cross-validation folds that never let overlapping windows leak between training and validation.

Two fold rules (``selection.folds``), both leak-free; :func:`make_folds` picks one and adapts
it to short data (fewer folds, a smaller gap), saying what it used.

``segments`` (the default, :func:`segment_out_folds`): whole (class, repetition) segments are
validated, the segments dealt to the ``K`` folds class-major (class 0's repetitions, then
class 1's, ...; segment ``i`` in that order goes to fold ``i mod K``). A class's repetitions
land in different folds, so with 2+ repetitions of a class every training fold keeps that
class, and every fold validates on repetitions the model never saw, which is what the next
day asks of it. Segments share no samples, so no gap is needed.

``blocks`` (:func:`segment_block_folds`, the rule of deltacl 0.1):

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
repetitions per class.) Validating on a block of a repetition the model also trains on is
easier than the next day: on real recordings most grid points score 1.0 and the tie-break
decides (README "Model selection that generalizes").

Example:
    >>> labels = torch.tensor([0] * 12 + [1] * 12); reps = torch.tensor(([0] * 6 + [1] * 6) * 2)
    >>> folds = segment_block_folds(labels, reps, n_folds=3, gap=1)
    >>> train, val = folds[1]
    >>> val[:2].tolist(), train[:4].tolist()
    ([2, 3], [0, 5, 6, 11])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from deltacl.data.recording import Segment  # (label, repetition, start, stop): here over windows
from deltacl.errors import ConfigError, DeltaclError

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
        raise ConfigError("selection.n_folds", "an integer >= 2", n_folds)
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


def segment_out_folds(labels: torch.Tensor, repetitions: torch.Tensor, n_folds: int = 10) -> list[Fold]:
    """``n_folds`` folds of whole (class, repetition) segments, dealt class-major (module docstring).

    Args:
        labels, repetitions: ``(n,)`` integer class and repetition of each window, the windows
            of one segment consecutive.
        n_folds: ``K``; at most the number of segments (see :func:`make_folds` to adapt).

    Returns:
        ``[(train_idx, val_idx)] * n_folds``, sorted int64 index tensors.

    Raises:
        ValueError: a class with a single segment (a fold validating on it would train
            without that class), or fewer segments than ``n_folds``.

    Example:
        >>> labels = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1]); reps = torch.tensor([0, 0, 1, 1, 0, 0, 1, 1])
        >>> [(t.tolist(), v.tolist()) for t, v in segment_out_folds(labels, reps, n_folds=2)]
        [([2, 3, 6, 7], [0, 1, 4, 5]), ([0, 1, 4, 5], [2, 3, 6, 7])]
        >>> segment_out_folds(labels[:6], reps[:6], n_folds=2)
        Traceback (most recent call last):
        ...
        ValueError: folds: class 1 has a single repetition (1 segment); segment-out folds need 2+ per class (use selection.folds=blocks)
    """
    if int(n_folds) != n_folds or n_folds < 2:
        raise ConfigError("selection.n_folds", "an integer >= 2", n_folds)
    n_folds = int(n_folds)
    segs = sorted(segments(labels, repetitions), key=lambda s: (s.label, s.repetition))
    per_class: dict[int, int] = {}
    for s in segs:
        per_class[s.label] = per_class.get(s.label, 0) + 1
    single = [c for c, count in per_class.items() if count < 2]
    if single:
        raise ValueError(f"folds: class {single[0]} has a single repetition (1 segment); segment-out folds need 2+ per class (use selection.folds=blocks)")
    if len(segs) < n_folds:
        raise ValueError(f"folds: {len(segs)} segments cannot fill {n_folds} segment-out folds; use fewer folds")
    n = max(int(s.stop) for s in segs)
    fold_of = np.empty(n, dtype=np.int64)
    for i, s in enumerate(segs):
        fold_of[s.start : s.stop] = i % n_folds
    return [(torch.from_numpy(np.flatnonzero(fold_of != k)), torch.from_numpy(np.flatnonzero(fold_of == k))) for k in range(n_folds)]


FOLD_RULES = ("segments", "blocks")


@dataclass(frozen=True)
class FoldPlan:
    """The folds :func:`make_folds` built and what it used (recorded with every selection).

    Attributes:
        rule: ``"segments"`` or ``"blocks"``; n_folds, gap: the values used; note: why they
            differ from the configured ones (``""`` when they do not).
    """

    folds: list[Fold]
    rule: str
    n_folds: int
    gap: int
    note: str = ""


def make_folds(rule: str, labels: torch.Tensor, repetitions: torch.Tensor, n_folds: int, gap: int = 0) -> FoldPlan:
    """The folds of ``rule``, adapted to short calibration data rather than crashing.

    ``segments``: ``K`` is lowered to the number of segments when there are fewer. ``blocks``:
    ``K`` is lowered to the shortest segment's window count, then the gap is lowered until
    every training fold keeps every class. A plan that needs fewer than 2 folds raises a
    :class:`~deltacl.errors.DeltaclError` naming the segment sizes.

    Example:
        >>> labels = torch.tensor([0] * 6 + [1] * 6); reps = torch.tensor(([0] * 3 + [1] * 3) * 2)
        >>> plan = make_folds("blocks", labels, reps, n_folds=5, gap=3)
        >>> plan.n_folds, plan.gap, plan.note
        (3, 0, 'blocks: 5 -> 3 folds (shortest segment: 3 windows); gap 3 -> 0 (every training fold keeps every class)')
        >>> make_folds("segments", labels, reps, n_folds=10).n_folds
        4
    """
    if rule not in FOLD_RULES:
        raise ConfigError("selection.folds", f"one of {list(FOLD_RULES)}", rule)
    if int(n_folds) != n_folds or n_folds < 2:
        raise ConfigError("selection.n_folds", "an integer >= 2", n_folds)
    segs = segments(labels, repetitions)
    notes = []
    if rule == "segments":
        k = min(int(n_folds), len(segs))
        if k < n_folds:
            notes.append(f"segments: {n_folds} -> {k} folds (only {len(segs)} segments)")
        if k < 2:
            raise DeltaclError(f"selection: {len(segs)} calibration segment(s) cannot make 2 segment-out folds")
        try:
            folds = segment_out_folds(labels, repetitions, k)
        except ValueError as exc:
            raise DeltaclError(f"selection: {exc}") from None
        return FoldPlan(folds, rule, k, 0, "; ".join(notes))
    shortest = min(s.length for s in segs)
    k = min(int(n_folds), shortest)
    if k < n_folds:
        notes.append(f"blocks: {n_folds} -> {k} folds (shortest segment: {shortest} windows)")
    if k < 2:
        raise DeltaclError(f"selection: a calibration segment has {shortest} window(s); block folds need 2+ (use selection.folds=segments)")
    for g in range(int(gap), -1, -1):
        try:
            folds = segment_block_folds(labels, repetitions, k, g)
        except ValueError:
            continue
        if g < gap:
            notes.append(f"gap {gap} -> {g} (every training fold keeps every class)")
        return FoldPlan(folds, rule, k, g, "; ".join(notes))
    raise DeltaclError(f"selection: block folds leave a class out of training even with gap 0 ({k} folds, shortest segment {shortest} windows)")


def _as_long(t: torch.Tensor, what: str) -> torch.Tensor:
    t = torch.as_tensor(t)
    if t.ndim != 1:
        raise ValueError(f"folds: {what} must be a 1-D (n,) tensor, got shape {tuple(t.shape)}")
    if t.dtype.is_floating_point or t.dtype == torch.bool or t.is_complex():
        raise TypeError(f"folds: {what} must hold integers, got {t.dtype}")
    return t.to(torch.int64).cpu()
