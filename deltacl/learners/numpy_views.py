"""numpy views of torch tensors kept across calls, for the per-sample paths (``learn_one``).

On a 2.25 GHz core a torch op on a 500-vector costs ~5 us of dispatch, a numpy call ~2 us and
making a numpy view (``tensor.numpy()``) 2.5 us, so the streaming update works on views made
once. A view is only valid while its tensor is the one the object holds: :func:`views` re-makes
them whenever a tensor behind them is another one (a different data pointer or shape: a copy,
a refit, a class added), and :func:`without_views` drops them from a pickled or deep-copied
state, so that a copy never writes through the original's memory.

Example:
    >>> import torch
    >>> class Holder:
    ...     def __init__(self): self.w = torch.zeros(3, dtype=torch.float64)
    >>> h = Holder()
    >>> (w,) = views(h, "w", h.w)
    >>> w += 1.0
    >>> h.w.tolist()
    [1.0, 1.0, 1.0]
    >>> h.w = torch.ones(3, dtype=torch.float64) * 5  # another tensor: new views
    >>> views(h, "w", h.w)[0].tolist()
    [5.0, 5.0, 5.0]
    >>> VIEWS in without_views(h.__dict__)
    False
"""

from __future__ import annotations

import numpy as np
import torch

#: the attribute that holds an object's views (:func:`views`)
VIEWS = "_numpy_views"


def viewable(t: torch.Tensor, *dtypes: torch.dtype) -> bool:
    """Whether ``t.numpy()`` is a view numpy code may read (and write in place of ``t``): a plain
    tensor (no subclass, e.g. ``torch.export``'s fake tensors), of one of ``dtypes``, on the CPU,
    outside autograd, without a lazy negation or conjugation (``numpy()`` refuses those).

    >>> x = torch.zeros(3, dtype=torch.float64)
    >>> viewable(x, torch.float64), viewable(x, torch.float32), viewable(torch._neg_view(x), torch.float64)
    (True, False, False)
    """
    return type(t) is torch.Tensor and t.dtype in dtypes and t.device.type == "cpu" and not t.requires_grad and not t.is_neg() and not t.is_conj()


def views(owner: object, name: str, *tensors: torch.Tensor) -> tuple[np.ndarray, ...]:
    """numpy views of ``tensors`` (CPU, no autograd), cached on ``owner`` under ``name`` and
    re-made when any tensor is not the one they were made of (by data pointer and shape)."""
    key = tuple((t.data_ptr(), t.shape) for t in tensors)
    slots = owner.__dict__.get(VIEWS)
    if slots is None:
        slots = owner.__dict__[VIEWS] = {}
    cache = slots.get(name)
    if cache is None or cache[0] != key:
        cache = slots[name] = (key, tuple(t.numpy() for t in tensors))
    return cache[1]


def without_views(state: dict) -> dict:
    """``state`` (an object's ``__dict__``) without its views: for ``__getstate__``."""
    state = dict(state)
    state.pop(VIEWS, None)
    return state
