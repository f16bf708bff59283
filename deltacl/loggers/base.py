"""What a study tells its logger, and the logger that records nothing.

A logger receives, during :meth:`deltacl.scenarios.study.Study.run`: each finished stream's
accuracy matrix (:meth:`Logger.log_stream`), each model selection (:meth:`Logger.log_selection`),
the run's hyperparameters with ACC / BWT / FWT per setting at the end (:meth:`Logger.log_hparams`),
then :meth:`Logger.close`. The methods here do nothing, so a logger overrides only what it records.

A new logger is a module with a subclass and a YAML in ``conf/logger/`` naming it (the study
calls the configured target with ``run_dir=<run folder>``)::

    # conf/logger/stdout.yaml
    _target_: mypackage.StdoutLogger
    _partial_: true

Example:
    >>> logger = NullLogger(run_dir="unused")
    >>> logger.log_hparams({"learner": "rlsc"}, {"batch/average_accuracy": 0.9}); logger.close()
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from deltacl.metrics import AccuracyMatrix


class Logger:
    """The logging interface of a study (every method a no-op here)."""

    def log_stream(self, learner: str, setting: str, subject: str, order: str, matrix: AccuracyMatrix, days: list[int]) -> None:
        """One stream finished: ``matrix`` is its ``(T, T)`` accuracy matrix along ``days``."""

    def log_selection(self, tag: str, result: Any) -> None:
        """A model selection's :class:`~deltacl.selection.SearchResult` (``tag``: learner/subject/day)."""

    def log_hparams(self, hparams: dict[str, Any], metrics: dict[str, float]) -> None:
        """The run's hyperparameters and its ``<setting>/<metric>`` summary values."""

    def close(self) -> None:
        """Flush and release whatever the logger holds."""


class NullLogger(Logger):
    """Records nothing (``logger=none``)."""

    def __init__(self, run_dir: str | Path | None = None) -> None:
        self.run_dir = run_dir
