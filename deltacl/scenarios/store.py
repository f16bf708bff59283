"""Tidy results written atomically, so an interrupted run resumes without loss or duplicates.

Each unit of work (one subject x order x setting x learner) writes its rows to its own
part file ``parts/<key>.csv`` through a temporary file and ``os.replace``: a part is either
complete or absent, even after SIGKILL. Re-running in the same run folder skips units whose
part exists. ``results.csv`` is the sorted union of the parts, rewritten atomically.

Example:
    >>> import tempfile
    >>> store = ResultStore(tempfile.mkdtemp())
    >>> key = UnitKey("P01", "0-1", "incremental", "rlsc")
    >>> store.done(key)
    False
    >>> store.write(key, [{"subject": "P01", "accuracy": 0.9}])
    >>> store.done(key), len(store.rows())
    (True, 1)
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

#: Columns of results.csv, in order (one row per subject, order, setting, learner,
#: trained-through step, evaluated day and test repetition).
COLUMNS = (
    "subject",
    "order",
    "setting",
    "learner",
    "update_rule",
    "step",
    "trained_day",
    "day",
    "day_position",
    "test_repetition",
    "accuracy",
    "n_windows",
    "n_classes",
    "norm_source",
    "filter_mode",
    "seed",
    "hyperparameters",
)


@dataclass(frozen=True)
class UnitKey:
    subject: str
    order: str
    setting: str
    learner: str

    def filename(self) -> str:
        raw = f"{self.subject}__{self.order}__{self.setting}__{self.learner}"
        return re.sub(r"[^A-Za-z0-9_.=-]", "_", raw) + ".csv"


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def rows_to_csv(rows: Iterable[dict], columns: tuple[str, ...] = COLUMNS) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="raise", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    return buf.getvalue()


class ResultStore:
    """Part files under ``<run_dir>/parts`` and their union ``<run_dir>/results.csv``."""

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self.run_dir = Path(run_dir)
        self.parts = self.run_dir / "parts"
        self.parts.mkdir(parents=True, exist_ok=True)
        for stale in self.parts.glob(".*.tmp"):  # left by a killed writer; never a result
            stale.unlink()

    def done(self, key: UnitKey) -> bool:
        return (self.parts / key.filename()).is_file()

    def write(self, key: UnitKey, rows: list[dict]) -> None:
        atomic_write_text(self.parts / key.filename(), rows_to_csv(rows))

    def rows(self) -> list[dict[str, str]]:
        out: list[dict[str, str]] = []
        for part in sorted(self.parts.glob("*.csv")):
            with open(part, encoding="utf-8", newline="") as f:
                reader = csv.DictReader(f)
                if tuple(reader.fieldnames or ()) != COLUMNS:
                    raise ValueError(f"{part}: header {reader.fieldnames} is not the results header {list(COLUMNS)}")
                out.extend(reader)
        return out

    def consolidate(self) -> Path:
        """Rewrite ``results.csv`` as the union of all parts; returns its path."""
        path = self.run_dir / "results.csv"
        atomic_write_text(path, rows_to_csv(self.rows()))
        return path
