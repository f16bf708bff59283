"""The controller's input checks: what it refuses, with messages that say what was wrong.

TorchScript functions (the scripted :class:`~deltacl.export.controller.Controller` calls
them on the device) that also serve the ``export`` / ``aoti`` packages' Python wrapper
(:class:`~deltacl.export.formats.ExportedController`), so every format refuses the same
input with the same message. Messages are built with ``+``: TorchScript has no f-strings,
and ``str(dtype)`` there is a number (:func:`dtype_name`).

Example:
    >>> check_windows("Controller.update", torch.tensor([[1.0, float("nan")]]), 2, 1e5)
    Traceback (most recent call last):
    ...
    ValueError: Controller.update: 1 RMS values are NaN or infinite, the first in window 0; nothing was changed
"""

from __future__ import annotations

import math

import torch

#: Dtypes of the tick: float16 overflows the squared filter output (NaN scores).
TICK_DTYPES = (torch.float32, torch.float64)


def shape_text(x: torch.Tensor) -> str:
    """``(2, 3)`` for a ``(2, 3)`` tensor (TorchScript-able)."""
    return "(" + ", ".join([str(s) for s in x.shape]) + ")"


def check_block(block: torch.Tensor, hop: int, n_channels: int) -> None:
    """One tick's raw samples: ``(hop, channels)``, real."""
    if block.dim() != 2 or block.size(0) != hop or block.size(1) != n_channels:
        raise ValueError(
            "Controller.step: expected a block of shape (hop, channels) = (" + str(hop) + ", " + str(n_channels)
            + "), got " + shape_text(block)
        )
    if block.dtype == torch.bool or block.is_complex():
        raise ValueError("Controller.step: expected real samples (a float or integer block), got " + dtype_name(block))


def check_segment(segment: torch.Tensor, window: int, n_channels: int, fault_limit: float) -> None:
    """A raw calibration recording ``(n >= window, channels)``, real, without a faulted sample."""
    if segment.dim() != 2 or segment.size(1) != n_channels or segment.size(0) < window:
        raise ValueError(
            "Controller.features: expected a raw segment of shape (n >= window = " + str(window) + ", channels = "
            + str(n_channels) + "), got " + shape_text(segment)
        )
    if segment.dtype == torch.bool or segment.is_complex():
        raise ValueError("Controller.features: expected real samples (float or integer), got " + dtype_name(segment))
    bad = ~(segment.double().abs() <= fault_limit)
    n_bad = int(bad.sum())
    if n_bad > 0:
        first = int(bad.any(1).to(torch.int64).argmax())
        raise ValueError(
            "Controller.features: the segment holds " + str(n_bad) + " faulted samples (NaN, Inf or |x| > fault_limit = "
            + str(fault_limit) + "), the first at sample " + str(first) + "; calibrate from a clean recording"
        )


def check_windows(where: str, features: torch.Tensor, n_channels: int, fault_limit: float) -> None:
    """Raw RMS windows ``(n >= 1, channels)``: floating point, finite, in ``[0, fault_limit]``."""
    if features.dim() != 2 or features.size(1) != n_channels or features.size(0) == 0:
        raise ValueError(
            where + ": expected non-empty (n, channels) RMS windows with channels = " + str(n_channels) + ", got "
            + shape_text(features)
        )
    if not features.is_floating_point():
        raise ValueError(where + ": expected floating-point RMS windows, got " + dtype_name(features))
    bad = ~torch.isfinite(features)
    n_bad = int(bad.sum())
    if n_bad > 0:
        first = int(bad.any(1).to(torch.int64).argmax())
        raise ValueError(
            where + ": " + str(n_bad) + " RMS values are NaN or infinite, the first in window " + str(first)
            + "; nothing was changed"
        )
    if bool(features.min() < 0) or bool(features.max() > fault_limit):
        raise ValueError(
            where + ": expected raw RMS windows in [0, fault_limit = " + str(fault_limit) + "] (features() of a clean "
            "recording), got values in [" + str(float(features.min())) + ", " + str(float(features.max())) + "]; nothing was changed"
        )


def check_labels(labels: torch.Tensor, n_windows: int, n_labels: int) -> None:
    """One integer label in ``[0, n_labels)`` per window."""
    if labels.is_floating_point() or labels.is_complex() or labels.dtype == torch.bool or labels.dtype == torch.uint8:
        raise ValueError(
            "Controller.update: expected integer labels (int64, int32, int16 or int8), got " + dtype_name(labels)
            + "; nothing was changed"
        )
    if labels.dim() != 1 or labels.size(0) != n_windows:
        raise ValueError("Controller.update: expected one label per window, (" + str(n_windows) + ",), got " + shape_text(labels))
    if int(labels.min()) < 0 or int(labels.max()) >= n_labels:
        raise ValueError(
            "Controller.update: labels must be in [0, " + str(n_labels - 1) + "], got [" + str(int(labels.min())) + ", "
            + str(int(labels.max())) + "]; nothing was changed"
        )


def check_selection(where: str, threshold: float, class_cap: float) -> None:
    """Self-training's selection settings: finite numbers (the ranges, ``threshold >= 0`` and
    ``class_cap > 0``, are refused by :func:`~deltacl.learners.pseudo_labels.select_confident`)."""
    if not (math.isfinite(threshold) and math.isfinite(class_cap)):
        raise ValueError(
            where + ": threshold and class_cap must be finite numbers, got threshold = " + str(threshold) + ", class_cap = "
            + str(class_cap) + "; nothing was changed"
        )


def check_settings(window: int, hop: int, n_vote: int, dtype: torch.dtype, fault_limit: float, safe_gesture: int, n_labels: int) -> None:
    """Refuse a controller that could not run or would give wrong results (plain Python)."""
    if hop < 1 or window < hop or window % hop != 0:
        raise ValueError(f"Controller: window ({window}) must be a positive multiple of hop ({hop}) to stream RMS by blocks")
    if n_vote < 1:
        raise ValueError(f"Controller: n_vote must be >= 1, got {n_vote}")
    if dtype not in TICK_DTYPES:
        raise ValueError(f"Controller: dtype must be torch.float32 or torch.float64, got {dtype} (float16 overflows the squared filter output)")
    if not (math.isfinite(fault_limit) and fault_limit > 0):
        raise ValueError(f"Controller: fault_limit must be a finite positive amplitude (recording units), got {fault_limit}")
    if not 0 <= safe_gesture < n_labels:
        raise ValueError(f"Controller: safe_gesture must be a label in [0, {n_labels - 1}], got {safe_gesture}")


def dtype_name(x: torch.Tensor) -> str:
    """The name of ``x.dtype`` (``str(dtype)`` in TorchScript is a number)."""
    dtype = x.dtype
    if dtype == torch.bool:
        return "bool"
    if dtype == torch.uint8:
        return "uint8"
    if dtype == torch.int8:
        return "int8"
    if dtype == torch.int16:
        return "int16"
    if dtype == torch.int32:
        return "int32"
    if dtype == torch.int64:
        return "int64"
    if dtype == torch.float16:
        return "float16"
    if dtype == torch.bfloat16:
        return "bfloat16"
    if dtype == torch.float32:
        return "float32"
    if dtype == torch.float64:
        return "float64"
    if dtype == torch.complex64:
        return "complex64"
    if dtype == torch.complex128:
        return "complex128"
    return "dtype code " + str(dtype)
