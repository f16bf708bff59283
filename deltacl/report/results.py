"""Reading stored results: one or many run folders (a multirun sweep too), merged.

Example:
    >>> import tempfile
    >>> load_results([tempfile.mkdtemp()])
    Traceback (most recent call last):
    ...
    deltacl.errors.DataFormatError: ...: field 'results.csv': expected a run folder (or a folder of run folders) holding results.csv, got none found
"""

from __future__ import annotations

import csv
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from deltacl.errors import DataFormatError

#: What makes a row unique across runs.
ROW_KEY = ("subject", "order", "setting", "learner", "step", "day", "test_repetition")


@dataclass
class StoredResults:
    """Rows of every ``results.csv`` found, and each run's folder and summary."""

    rows: list[dict] = field(default_factory=list)
    runs: list[Path] = field(default_factory=list)
    summaries: list[dict] = field(default_factory=list)

    def learners(self) -> list[str]:
        return sorted({r["learner"] for r in self.rows})

    def settings(self) -> list[str]:
        present = {r["setting"] for r in self.rows}
        return [s for s in ("batch", "incremental", "joint") if s in present]

    def per_day_rows(self) -> list[dict]:
        """Rows of ``R[j, j]``: each day tested right after its own experience."""
        return [r for r in self.rows if r["step"] == r["day_position"]]


def find_runs(paths: list[str | Path]) -> list[Path]:
    runs: list[Path] = []
    for p in map(Path, paths):
        if (p / "results.csv").is_file():
            runs.append(p)
        elif p.is_dir():
            runs.extend(sorted(q.parent for q in p.rglob("results.csv")))
    return runs


def load_results(paths: list[str | Path]) -> StoredResults:
    """Merge the results of every run under ``paths``; identical keys from two runs must agree."""
    runs = find_runs(paths)
    if not runs:
        raise DataFormatError(", ".join(map(str, paths)), "results.csv", "a run folder (or a folder of run folders) holding results.csv", "none found")
    out = StoredResults(runs=runs)
    seen: dict[tuple, tuple[str, Path]] = {}
    for run in runs:
        with open(run / "results.csv", encoding="utf-8", newline="") as f:
            for row in csv.DictReader(f):
                for k in ("step", "day", "day_position", "test_repetition", "n_windows", "n_classes"):
                    row[k] = int(row[k])
                row["accuracy"] = float(row["accuracy"])
                key = tuple(row[k] for k in ROW_KEY)
                if key in seen:
                    if seen[key][0] != repr(row["accuracy"]):
                        raise DataFormatError(run / "results.csv", "accuracy", f"the same value as {seen[key][1]} for {dict(zip(ROW_KEY, key))}", row["accuracy"])
                    continue
                seen[key] = (repr(row["accuracy"]), run)
                out.rows.append(row)
        summary = run / "summary.json"
        if summary.is_file():
            out.summaries.append({**json.loads(summary.read_text()), "run": str(run)})
        else:
            warnings.warn(f"{run}: no summary.json (an interrupted run?); its timings are missing from the report", stacklevel=2)
    return out
