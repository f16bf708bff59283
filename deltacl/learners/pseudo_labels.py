"""Pseudo-labels for self-training: which unlabelled windows a model may teach itself.

A window is *confident* when the margin between its two best class scores is above a
threshold (for the RLSC family the scores are the regression outputs of one-hot targets, so
the margin is in the units of those targets: 1.0 = one full class apart). Among the
confident windows each class keeps at most ``ceil(class_cap * n / c)`` of them (``n``
windows scored, ``c`` classes), the largest margins first, so that one class cannot take
over the update when the model drifts towards it (confirmation bias). The selected windows
are returned in their original (time) order with the predicted class *positions* (columns
of ``scores``); the labelled data is never touched.

One implementation, scriptable, used by the scenario's ``self_training`` setting and by the
exported controller (:mod:`deltacl.export.controller`).

Example:
    >>> import torch
    >>> scores = torch.tensor([[0.9, 0.1], [0.2, 0.7], [0.5, 0.45], [0.95, 0.0], [0.8, 0.0]])
    >>> index, positions = select_confident(scores, threshold=0.3, class_cap=1.0)
    >>> index.tolist(), positions.tolist()  # window 2 is not confident; class 0 keeps its 3 best of 3 allowed
    ([0, 1, 3, 4], [0, 1, 0, 0])
    >>> select_confident(scores, threshold=0.3, class_cap=0.4)[0].tolist()  # at most ceil(0.4 * 5 / 2) = 1 per class
    [1, 3]
    >>> select_confident(scores, threshold=-1.0, class_cap=1.0)
    Traceback (most recent call last):
    ...
    ValueError: select_confident: threshold must be >= 0 (a margin), got -1.0
"""

from __future__ import annotations

import math
from typing import Tuple

import torch


def score_margins(scores: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """``scores: (n, c)`` -> ``(margin (n,), best position (n,))``: best minus second-best score
    (``inf`` with a single class)."""
    if scores.shape[1] < 2:
        return torch.full((scores.shape[0],), math.inf, dtype=scores.dtype), torch.zeros(scores.shape[0], dtype=torch.int64)
    top = torch.topk(scores, 2, dim=1)
    return top.values[:, 0] - top.values[:, 1], top.indices[:, 0]


def select_confident(scores: torch.Tensor, threshold: float, class_cap: float) -> Tuple[torch.Tensor, torch.Tensor]:
    """The windows to self-train on and their pseudo-labels.

    Args:
        scores: ``(n, c)`` class scores of ``n`` unlabelled windows, columns in class order.
        threshold: minimum margin (best minus second-best score), ``>= 0``; a window is kept
            only when its margin is strictly above it.
        class_cap: finite, ``> 0``; each class keeps at most ``ceil(class_cap * n / c)``
            windows (1.0 = a class's share of a balanced recording), the largest margins first.

    Returns:
        ``(index (k,), positions (k,))``: increasing window indices and the predicted class
        position (column of ``scores``) of each.
    """
    if scores.dim() != 2 or scores.shape[1] < 1:
        raise ValueError(f"select_confident: scores must have shape (n, c) with c >= 1, got {list(scores.shape)}")
    if not threshold >= 0.0:
        raise ValueError(f"select_confident: threshold must be >= 0 (a margin), got {threshold}")
    if not (class_cap > 0.0 and math.isfinite(class_cap)):
        raise ValueError(f"select_confident: class_cap must be finite and > 0, got {class_cap}")
    if not bool(torch.isfinite(scores).all()):
        raise ValueError("select_confident: scores contain NaN or Inf")
    n, c = scores.shape[0], scores.shape[1]
    margin, best = score_margins(scores)
    cap = int(math.ceil(class_cap * n / c))
    keep = torch.zeros(n, dtype=torch.bool)
    for position in range(c):
        candidates = torch.nonzero((best == position) & (margin > threshold)).flatten()
        if candidates.numel() > cap:
            order = torch.argsort(margin[candidates], descending=True, stable=True)
            candidates = candidates[order[:cap]]
        keep[candidates] = True
    index = torch.nonzero(keep).flatten()
    return index, best[index]
