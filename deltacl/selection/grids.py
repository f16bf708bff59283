"""Hyperparameter grids written as small generators, so the YAML stays readable.

A grid is a mapping ``{parameter: values}``; each ``values`` entry is one of

* a list (or a single scalar, meaning a one-value list): taken as written;
* ``{range: [start, stop]}`` or ``{range: [start, stop, step]}``: Python's ``range``
  (``stop`` excluded), e.g. ``k: {range: [1, 50]}`` is 1..49;
* ``{linspace: [lo, hi, n]}``: ``n`` evenly spaced floats, both ends included;
* ``{intspace: [lo, hi, n]}``: ``n`` evenly spaced values rounded to integers (an error if
  rounding merges two of them), e.g. 50 tree counts between 1 and 120;
* ``{logspace: [a, b, n]}``: ``n`` log-spaced floats from ``10**a`` to ``10**b``
  (``numpy.logspace``), e.g. ``lam: {logspace: [-4, 3, 50]}``;
* ``{geomspace: [lo, hi, n]}``: ``n`` log-spaced floats from ``lo`` to ``hi``, computed as
  ``numpy.logspace(log10(lo), log10(hi), n)`` (the learners' own grids use the same
  expression), e.g. ``gamma: {geomspace: [5.0e-4, 50, 50]}``.

Example:
    >>> g = expand_grid({"k": {"range": [1, 4]}, "lam": {"logspace": [-1, 1, 3]}, "seed": 0})
    >>> g["k"], [round(v, 6) for v in g["lam"]], g["seed"]
    ([1, 2, 3], [0.1, 1.0, 10.0], [0])
    >>> grid_size(g)
    9
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from deltacl.errors import ConfigError

GENERATORS = ("range", "linspace", "intspace", "logspace", "geomspace")


def expand_values(spec: Any, key: str = "grid") -> list[Any]:
    """The list of values one grid entry stands for (see the module docstring)."""
    if isinstance(spec, Mapping):
        if len(spec) != 1 or next(iter(spec)) not in GENERATORS:
            raise ConfigError(key, f"a list or one generator of {GENERATORS}", dict(spec))
        kind, args = next(iter(spec.items()))
        args = list(args) if isinstance(args, (list, tuple)) else args
        values = _generate(kind, args, key)
    elif isinstance(spec, (list, tuple)):
        values = [_plain(v) for v in spec]
    elif isinstance(spec, str) or spec is None or isinstance(spec, (int, float, bool)):
        values = [_plain(spec)]
    else:
        values = [_plain(v) for v in spec]  # other sequences (e.g. OmegaConf ListConfig)
    if not values:
        raise ConfigError(key, "at least one value", spec)
    return values


def expand_grid(spec: Mapping[str, Any] | None, where: str = "grid") -> dict[str, list[Any]]:
    """``{parameter: [values]}`` from a grid spec; ``None`` or ``{}`` is the empty grid."""
    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise ConfigError(where, "a mapping {parameter: values}", spec)
    return {str(k): expand_values(v, f"{where}.{k}") for k, v in spec.items()}


def grid_points(grid: Mapping[str, list[Any]]) -> list[dict[str, Any]]:
    """Every combination, in grid order (the last key varies fastest); ``[{}]`` for ``{}``."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def grid_size(grid: Mapping[str, list[Any]]) -> int:
    """Number of grid points (1 for the empty grid)."""
    return math.prod(len(v) for v in grid.values())


def _generate(kind: str, args: Any, key: str) -> list[Any]:
    where = f"{key}.{kind}"
    if kind == "range":
        if not isinstance(args, list) or len(args) not in (2, 3) or not all(_is_int(a) for a in args):
            raise ConfigError(where, "[start, stop] or [start, stop, step] integers", args)
        return list(range(*(int(a) for a in args)))
    if not isinstance(args, list) or len(args) != 3 or not all(_is_number(a) for a in args[:2]) or not _is_int(args[2]) or int(args[2]) < 1:
        raise ConfigError(where, "[lo, hi, n] with numbers lo, hi and an integer n >= 1", args)
    lo, hi, n = float(args[0]), float(args[1]), int(args[2])
    if kind == "linspace":
        return np.linspace(lo, hi, n).tolist()
    if kind == "intspace":
        values = np.rint(np.linspace(lo, hi, n)).astype(np.int64)
        if np.unique(values).size != n:
            raise ConfigError(where, f"{n} distinct integers between {lo} and {hi}", args)
        return values.tolist()
    if kind == "logspace":
        return np.logspace(lo, hi, n).tolist()
    if lo <= 0 or hi <= 0:
        raise ConfigError(where, "lo, hi > 0", args)
    return np.logspace(np.log10(lo), np.log10(hi), n).tolist()


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _plain(v: Any) -> Any:
    """NumPy scalars as Python scalars (for YAML/CSV/JSON round trips)."""
    return v.item() if isinstance(v, np.generic) else v
