"""What one bad-input case is (:class:`Fault`, :class:`Built`) and what a clean refusal is.

A case writes a small study with exactly one fault (see :mod:`deltacl.testing.fixtures`) and
says which :class:`~deltacl.errors.DeltaclError` must refuse it and which field the error must
name. The tables of cases live in one module per loader (:mod:`~deltacl.testing.bad_delta`,
:mod:`~deltacl.testing.bad_flexemg`, :mod:`~deltacl.testing.bad_folder`); each adds its cases
to its own list with the decorator :func:`registrar` returns.

Example:
    >>> table = []
    >>> fault = registrar(table)
    >>> @fault("delta", "an example", "names", "P02_02")
    ... def build(root):
    ...     return Built(lambda: None, root / "P02_02.h5")
    >>> table[0].id, table[0].error.__name__, table[0].level
    ('delta: an example', 'DataFormatError', 'file')
    >>> raised_cleanly(ValueError("not raised"))  # no traceback: not raised by deltacl
    False
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import deltacl
from deltacl.errors import DataFormatError, DeltaclError

#: the product package: a clean refusal's innermost frame lies under it
PACKAGE_DIR = Path(deltacl.__file__).resolve().parent


@dataclass(frozen=True)
class Built:
    """A written study with one fault: how to open it, where the fault is, what runs it."""

    make_dataset: Callable[[], Any]
    path: Path | None  # the file (or folder) the error must name; None for a config value
    chain: dict = field(default_factory=dict)
    scenario: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Fault:
    """One (loader, fault) case.

    Attributes:
        loader: ``delta``, ``flexemg``, ``folder-h5`` or ``folder-npz``.
        name: the fault.
        kind: the fault's family (the issue's list): truncated, corrupt, names, shape, dtype,
            nonfinite, labels, class_missing, repetitions, fs_powerline, window.
        field: what the error must name (a field of the file, or a config key).
        error: the expected :class:`DeltaclError` subclass.
        level: ``file`` (the loader refuses it) or ``study`` (only the study can tell, e.g. a
            class missing on a day); both run through ``run_study``.
        build: writes the study into a folder and returns :class:`Built`.
    """

    loader: str
    name: str
    kind: str
    field: str
    error: type[DeltaclError]
    level: str
    build: Callable[[Path], Built]

    @property
    def id(self) -> str:
        return f"{self.loader}: {self.name}"


def registrar(table: list[Fault]) -> Callable[..., Callable[[Callable[[Path], Built]], Callable[[Path], Built]]]:
    """``fault(loader, name, kind, field, error=DataFormatError, level="file")``: a decorator
    that appends the case built by the decorated function to ``table``."""

    def fault(loader: str, name: str, kind: str, field: str, error: type[DeltaclError] = DataFormatError, level: str = "file"):
        def register(build: Callable[[Path], Built]) -> Callable[[Path], Built]:
            table.append(Fault(loader, name, kind, field, error, level, build))
            return build

        return register

    return fault


def raised_cleanly(exc: BaseException) -> bool:
    """No chained exception shown, and the innermost frame is deltacl's own code."""
    if exc.__cause__ is not None or (exc.__context__ is not None and not exc.__suppress_context__):
        return False
    frames = traceback.extract_tb(exc.__traceback__)
    return bool(frames) and Path(frames[-1].filename).resolve().is_relative_to(PACKAGE_DIR)

