"""The report's table files: one CSV writer and one Markdown writer for every table.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> print(write_markdown(folder / "t.md", "| a | b |", ["| 1 | 2 |"]).read_text(), end="")
    | a | b |
    | --- | --- |
    | 1 | 2 |
    >>> print(write_csv(folder / "t.csv", [{"a": 1, "b": 2}]).read_text(), end="")
    a,b
    1,2
"""

from __future__ import annotations

import csv
from pathlib import Path


def write_csv(path: Path, rows: list[dict], fields: list[str] | None = None) -> Path:
    """``rows`` (dicts) as CSV under ``fields`` (default: the first row's keys; missing: empty)."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields or list(rows[0]), restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_markdown(path: Path, header: str, lines: list[str]) -> Path:
    """A Markdown table: ``header`` (``| a | b |``), its separator row, then ``lines``."""
    columns = header.count("|") - 1
    path.write_text("\n".join([header, "|" + " --- |" * columns, *lines]) + "\n")
    return path
