"""Errors that name what was wrong, where, and what was expected.

Every error raised for bad input derives from :class:`DeltaclError`, so callers can
catch the whole family, and carries the offending *source* (a file path or a config key),
the *field* inside it and what was *expected*, so that the message alone tells a user
what to fix.
"""

from __future__ import annotations


class DeltaclError(Exception):
    """Base class of every error deltacl raises for bad input or configuration."""


class DataFormatError(DeltaclError, ValueError):
    """A recording file (or an in-memory recording) is not in the documented format.

    Example:
        >>> raise DataFormatError("P01/0/P01_00.h5", "P01_00", "a (n, 65) matrix", "(10, 3)")
        Traceback (most recent call last):
        ...
        deltacl.errors.DataFormatError: P01/0/P01_00.h5: field 'P01_00': expected a (n, 65) matrix, got (10, 3)
    """

    def __init__(self, source: object, field: str, expected: str, got: object | None = None):
        self.source = str(source)
        self.field = field
        self.expected = expected
        self.got = got
        message = f"{self.source}: field {field!r}: expected {expected}"
        if got is not None:
            message += f", got {got}"
        super().__init__(message)


class ConfigError(DeltaclError, ValueError):
    """A configuration value is impossible; raised before any work starts.

    Example:
        >>> raise ConfigError("preprocessing.chain.band_high", "< fs/2 = 500.0 Hz", 500.0)
        Traceback (most recent call last):
        ...
        deltacl.errors.ConfigError: preprocessing.chain.band_high: expected < fs/2 = 500.0 Hz, got 500.0
    """

    def __init__(self, key: str, expected: str, got: object | None = None):
        self.key = key
        self.expected = expected
        self.got = got
        message = f"{key}: expected {expected}"
        if got is not None:
            message += f", got {got!r}"
        super().__init__(message)


class UnsupportedSetting(DeltaclError, ValueError):
    """A hyperparameter value the data at hand cannot support (e.g. kNN's ``k`` above the
    number of reference windows): model selection skips that grid point with a note."""
