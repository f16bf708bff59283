"""Will a learner fit in memory? Checked before the data are loaded, and again with their sizes.

:meth:`Learner.estimated_memory_bytes` gives the learner's own estimate; the check compares it
with the memory the system has free now (``MemAvailable`` of ``/proc/meminfo``, else the
physical memory) and refuses a setting that cannot fit with the figure, instead of an
allocator traceback after the data are read.

Example:
    >>> from deltacl.baselines.rf_svm import RFSVM
    >>> check_memory(RFSVM(n_features=10_000_000), n_inputs=64, n_train=3108, available=16 * 2**30)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: learner.n_features: expected a size whose estimated memory fits the 16.0 GiB available (RFSVM needs ~... GiB for 3108 training windows of 64 features), got 10000000
"""

from __future__ import annotations

import os

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner

GIB = 2**30


def available_memory_bytes() -> int:
    """Bytes the system can give now: ``MemAvailable`` (Linux), else the physical memory."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def check_memory(learner: Learner, n_inputs: int, n_train: int, available: int | None = None, key: str | None = None) -> int:
    """Raise :class:`ConfigError` naming the learner's size key when its estimate exceeds
    ``available`` (default: :func:`available_memory_bytes`); returns the estimate in bytes.

    Args:
        key: the config key to name (default ``learner.<memory_key>``, ``learner.n_features``
            when the learner has that hyperparameter, else ``learner``).
    """
    needed = int(learner.estimated_memory_bytes(int(n_inputs), int(n_train)))
    available = available_memory_bytes() if available is None else int(available)
    if needed > available:
        params = learner.hyperparameters()
        size_key = learner.memory_key or ("n_features" if "n_features" in params else None)
        value = params.get(size_key) if size_key else None
        raise ConfigError(
            key or (f"learner.{size_key}" if size_key else "learner"),
            f"a size whose estimated memory fits the {available / GIB:.1f} GiB available ({type(learner).__name__} needs ~{needed / GIB:.1f} GiB "
            f"for {n_train} training windows of {n_inputs} features)",
            value,
        )
    return needed
