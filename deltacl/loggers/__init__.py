"""Loggers of a study, built from ``conf/logger/`` (``logger=tensorboard`` | ``none``).

:class:`~deltacl.loggers.base.Logger` is the interface; a new logger is one module and one
YAML (see :mod:`deltacl.loggers.base`).
"""

from deltacl.loggers.base import Logger, NullLogger

__all__ = ["Logger", "NullLogger"]
