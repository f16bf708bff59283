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
import itertools
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from deltacl.errors import DataFormatError
from deltacl.scenarios.store import DEFAULTS  # columns appended to results.csv later, and what a file without one means

#: What makes a row unique across runs.
ROW_KEY = ("subject", "order", "setting", "learner", "step", "day", "test_repetition")
#: ... together with these, where a file has them (the value a file without one means): the
#: calibration budget of later days, the ``prequential`` setting's label fraction and delay, and
#: runs of a sweep over a hyperparameter (e.g. ``learner.forgetting``) or ``scenario.memory_days``,
#: which share every :data:`ROW_KEY` and differ here.
OPTIONAL_KEY = {"hyperparameters": "{}", **{k: str(DEFAULTS[k]) for k in ("later_repetitions", "memory_days", "label_fraction", "label_delay")}}


#: numeric columns, converted once per file
INT_COLUMNS = ("step", "day", "day_position", "test_repetition", "n_windows", "n_classes")


@dataclass
class StoredResults:
    """Every ``results.csv`` found, merged, as columns (``columns[name]``: one list per column,
    one entry per unique row, in file order), and each run's folder and summary.

    The figures and tables need only the rows of ``R[j, j]`` (:meth:`per_day_rows`): those
    alone become dicts; :attr:`rows` builds all of them (on a large ``evaluate=matrix`` sweep,
    most rows are off the diagonal).
    """

    columns: dict[str, list] = field(default_factory=dict)
    runs: list[Path] = field(default_factory=list)
    summaries: list[dict] = field(default_factory=list)

    @property
    def rows(self) -> list[dict]:
        """Every row as a dict (column -> value)."""
        return self._dicts(range(self.n_rows))

    @property
    def n_rows(self) -> int:
        return len(next(iter(self.columns.values()), []))

    def learners(self) -> list[str]:
        return sorted(set(self.columns.get("learner", [])))

    def settings(self) -> list[str]:
        from deltacl.scenarios.days import SETTINGS

        present = set(self.columns.get("setting", []))
        return [s for s in SETTINGS if s in present]

    def per_day_rows(self) -> list[dict]:
        """Rows of ``R[j, j]``: each day tested right after its own experience."""
        if not self.columns:
            return []
        return self._dicts([i for i, (s, p) in enumerate(zip(self.columns["step"], self.columns["day_position"])) if s == p])

    def _dicts(self, index) -> list[dict]:
        names, columns = list(self.columns), list(self.columns.values())
        return [dict(zip(names, [c[i] for c in columns])) for i in index]


def find_runs(paths: list[str | Path]) -> list[Path]:
    runs: list[Path] = []
    for p in map(Path, paths):
        if (p / "results.csv").is_file():
            runs.append(p)
        elif p.is_dir():
            runs.extend(sorted(q.parent for q in p.rglob("results.csv")))
    return runs


def read_columns(path: Path) -> dict[str, list]:
    """One ``results.csv`` as columns, the numeric ones converted (a short or long row, a
    missing column or a number that does not parse is a DataFormatError naming the file)."""
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        body = list(reader)
    missing = [k for k in (*ROW_KEY, *INT_COLUMNS, "accuracy") if k not in header and k not in OPTIONAL_KEY]
    if missing:
        raise DataFormatError(path, "header", f"the results.csv columns {list(ROW_KEY)} and accuracy", f"no {missing}")
    bad = next((n for n, row in enumerate(body, start=2) if len(row) != len(header)), None)
    if bad is not None:
        raise DataFormatError(path, f"line {bad}", f"{len(header)} fields as in the header", len(body[bad - 2]))
    columns = {name: list(values) for name, values in zip(header, zip(*body))} if body else {name: [] for name in header}
    for name, default in {**OPTIONAL_KEY, **{k: str(v) for k, v in DEFAULTS.items()}}.items():  # a file written before the column
        columns.setdefault(name, [default] * len(body))
    for name, convert in [*((k, int) for k in INT_COLUMNS), ("accuracy", float)]:
        try:
            columns[name] = list(map(convert, columns[name]))
        except ValueError as exc:
            raise DataFormatError(path, name, f"{convert.__name__} values", str(exc)) from None
    return columns


def load_results(paths: list[str | Path]) -> StoredResults:
    """Merge the results of every run under ``paths``; identical keys from two runs must agree."""
    runs = find_runs(paths)
    if not runs:
        raise DataFormatError(", ".join(map(str, paths)), "results.csv", "a run folder (or a folder of run folders) holding results.csv", "none found")
    out = StoredResults(runs=runs)
    seen: dict[tuple, tuple[float, Path]] = {}
    for run in runs:
        columns = read_columns(run / "results.csv")
        n = len(columns["accuracy"])
        keys = list(zip(*(columns[k] for k in ROW_KEY), *(columns.get(k, [v] * n) for k, v in OPTIONAL_KEY.items())))
        fresh = dict(zip(keys, zip(columns["accuracy"], itertools.repeat(run))))
        if len(fresh) == len(keys) and seen.keys().isdisjoint(fresh):  # the common case: no key seen twice
            seen.update(fresh)
            keep = range(len(keys))
        else:
            keep = []
            for i, (key, accuracy) in enumerate(zip(keys, columns["accuracy"])):
                if key in seen:
                    if repr(seen[key][0]) != repr(accuracy):
                        raise DataFormatError(run / "results.csv", "accuracy", f"the same value as {seen[key][1]} for {dict(zip((*ROW_KEY, *OPTIONAL_KEY), key))}", accuracy)
                    continue
                seen[key] = (accuracy, run)
                keep.append(i)
        before = out.n_rows
        for name in [n for n in columns if n not in out.columns]:  # a column earlier runs did not have
            out.columns[name] = [None] * before
        for name, merged in out.columns.items():
            values = columns.get(name)
            if values is None:  # a column this run does not have
                merged.extend([None] * len(keep))
            else:
                merged.extend(values if len(keep) == len(values) else [values[i] for i in keep])
        summary = run / "summary.json"
        if summary.is_file():
            out.summaries.append({**json.loads(summary.read_text()), "run": str(run)})
        else:
            warnings.warn(f"{run}: no summary.json (an interrupted run?); its timings are missing from the report", stacklevel=2)
    return out
