"""Checks of a learner's constructor values: finite, in range, integers where counts are meant.

Each raises a :class:`~deltacl.errors.ConfigError` keyed ``learner.<name>`` (the config key a
user sets), saying which learner refused and what it expects. ``inf`` and ``nan`` never pass:
``not lam > 0`` lets ``inf`` through, ``finite_number`` does not.

Example:
    >>> positive("RFSVM", "C", 10.0)
    10.0
    >>> positive("RFSVM", "C", float("inf"))
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: learner.C: expected a finite number > 0 (RFSVM), got inf
    >>> integer("KNN", "k", 0)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: learner.k: expected an integer >= 1 (KNN), got 0
"""

from __future__ import annotations

import math
import numbers

from deltacl.errors import ConfigError


def finite_number(owner: str, key: str, value: object, expected: str) -> float:
    """``value`` as a float when it is a finite real number (not a bool), else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise ConfigError(f"learner.{key}", f"{expected} ({owner})", value)
    return float(value)


def positive(owner: str, key: str, value: object) -> float:
    """A finite number > 0."""
    expected = "a finite number > 0"
    if finite_number(owner, key, value, expected) <= 0:
        raise ConfigError(f"learner.{key}", f"{expected} ({owner})", value)
    return float(value)  # type: ignore[arg-type]


def non_negative(owner: str, key: str, value: object) -> float:
    """A finite number >= 0."""
    expected = "a finite number >= 0"
    if finite_number(owner, key, value, expected) < 0:
        raise ConfigError(f"learner.{key}", f"{expected} ({owner})", value)
    return float(value)  # type: ignore[arg-type]


def in_interval(owner: str, key: str, value: object, low: float, high: float, *, closed_low: bool = True, closed_high: bool = True) -> float:
    """A finite number in ``[low, high]`` (``(`` / ``)`` where ``closed_*`` is False)."""
    expected = f"a number in {'[' if closed_low else '('}{low}, {high}{']' if closed_high else ')'}"
    v = finite_number(owner, key, value, expected)
    if (v < low if closed_low else v <= low) or (v > high if closed_high else v >= high):
        raise ConfigError(f"learner.{key}", f"{expected} ({owner})", value)
    return v


def integer(owner: str, key: str, value: object, minimum: int = 1) -> int:
    """An integer ``>= minimum`` (a float with an integer value, e.g. ``5.0``, is accepted)."""
    expected = f"an integer >= {minimum}"
    v = finite_number(owner, key, value, expected)
    if v != int(v) or v < minimum:
        raise ConfigError(f"learner.{key}", f"{expected} ({owner})", value)
    return int(v)


def optional_integer(owner: str, key: str, value: object, minimum: int = 1) -> int | None:
    """``None`` or :func:`integer`."""
    return None if value is None else integer(owner, key, value, minimum)
