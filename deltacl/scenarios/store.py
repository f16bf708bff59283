"""Tidy results written atomically, so an interrupted run resumes without loss or duplicates.

Each unit of work (one subject x order x setting x learner) writes its rows to its own
part file ``parts/<key>.csv`` through a temporary file and ``os.replace``: a part is either
complete or absent, even after SIGKILL. Re-running in the same run folder skips units whose
part exists. ``results.csv`` is the sorted union of the parts, rewritten atomically.

Every part is checked when a store opens a run folder (header, every row complete, numbers
that parse, accuracy in [0, 1], the rows belong to the part's unit, the file ends with a
newline): a part that fails (edited, truncated or damaged by hand or by a disk) is moved to
``parts/corrupt/`` with a warning naming it, and its unit is recomputed. A ``results.csv``
that fails the same checks is never appended to: it is rewritten from the parts, with a warning.

Example:
    >>> import tempfile
    >>> store = ResultStore(tempfile.mkdtemp())
    >>> key = UnitKey("P01", "0-1", "incremental", "rlsc")
    >>> store.done(key)
    False
    >>> facts = StreamFacts("P01", "rlsc", n_classes=7, norm_source="calibration", filter_mode="zero_phase",
    ...                     window_ms=200.0, hop_ms=50.0, seed=0)
    >>> row = facts.row(order="0-1", setting="incremental", update_rule="exact", step=1, trained_day=1, day=0,
    ...                 day_position=0, test_repetition=2, accuracy=0.9, n_windows=37, hyperparameters="{}")
    >>> store.write(key, [row])
    >>> store.done(key), store.rows() == [row]
    (True, True)
    >>> _ = (store.parts / key.filename()).write_text("subject,order\\nP01,0-")  # damaged by hand
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     store = ResultStore(store.run_dir)
    >>> store.done(key), [p.parent.name for p, _ in store.quarantined], "moved to" in str(caught[0].message)
    (False, ['corrupt'], True)
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import warnings
from dataclasses import MISSING, dataclass, field, fields, make_dataclass
from functools import lru_cache
from pathlib import Path
from typing import Iterable
from urllib.parse import quote

from deltacl.errors import DataFormatError
from deltacl.scenarios.run_folder import atomic_write_text, ensure_folder, remove_stale_temps

__all__ = [
    "COLUMNS", "DEFAULTS", "FACT_COLUMNS", "OrderGroup", "ResultRow", "ResultStore", "StreamFacts", "UnitKey",
    "atomic_write_text", "check_rows", "order_groups", "rows_to_csv", "unit_names",
]


@dataclass(frozen=True)
class ResultRow:
    """One row of ``results.csv``: one subject, order, setting, learner, trained-through step,
    evaluated day and test repetition. The field order is the column order (:data:`COLUMNS`).

    >>> row = ResultRow.from_csv_dict({"subject": "P01", "order": "0-1", "setting": "batch", "learner": "rlsc",
    ...     "update_rule": "none", "step": "1", "trained_day": "1", "day": "0", "day_position": "0",
    ...     "test_repetition": "2", "accuracy": "0.9", "n_windows": "37", "n_classes": "7",
    ...     "norm_source": "calibration", "filter_mode": "zero_phase", "window_ms": "200.0", "hop_ms": "50.0",
    ...     "seed": "0", "hyperparameters": "{}"})
    >>> row.step, row.accuracy, list(row.to_csv_dict())[:3]
    (1, 0.9, ['subject', 'order', 'setting'])
    """

    subject: str
    order: str
    setting: str
    learner: str
    update_rule: str
    step: int
    trained_day: int
    day: int
    day_position: int
    test_repetition: int
    accuracy: float
    n_windows: int
    n_classes: int
    norm_source: str
    filter_mode: str
    window_ms: float
    hop_ms: float
    seed: int
    hyperparameters: str
    # Columns appended later, each with a default, so part files and results.csv written before
    # them still load (:func:`check_rows` fills the default of a missing trailing column).
    #: the calibration repetitions per class of every later day of this unit (the budget axis,
    #: :mod:`deltacl.scenarios.budget`; an int budget ``k``: ``k``); -1: a row written before the column
    later_repetitions: int = -1
    #: labelled seconds recorded per later day: ``later_repetitions x n_classes x`` the mean
    #: span of one repetition's windows (:func:`deltacl.scenarios.budget.repetition_seconds`); -1.0: before the column
    labelled_s_per_day: float = -1.0
    #: ``self_training``: windows pseudo-labelled and added at this step (0 for every other
    #: setting and for the first day)
    pseudo_labelled: int = 0
    #: fraction of those windows whose pseudo-label equals the true label (analysis only: the
    #: learner never sees the labels); NaN when none were added
    pseudo_label_accuracy: float = math.nan
    #: ``scenario.memory_days``: the days the model keeps (:mod:`deltacl.scenarios.memory`);
    #: 0 = every day (the paper, and always for ``batch``). Files written before it lack it: 0.
    #: (The label-free settings keep every day: 0.)
    memory_days: int = 0
    #: ``prequential``: windows between a prediction and its label, and the share of test
    #: windows labelled (``scenario.prequential``); every other setting learns no test window: 0, 0.0
    label_delay: int = 0
    label_fraction: float = 0.0

    def to_csv_dict(self) -> dict[str, object]:
        """Column -> value, in :data:`COLUMNS` order (``csv`` writes each value's ``str``)."""
        return {name: getattr(self, name) for name in COLUMNS}

    @classmethod
    def from_csv_dict(cls, row: dict[str, str]) -> "ResultRow":
        """A text row (as :func:`check_rows` returns it) parsed into its types (a trailing
        defaulted column it lacks takes its default)."""
        return cls(**{f.name: _PARSE[f.type](row[f.name]) for f in fields(cls) if f.name in row or f.name not in DEFAULTS})


def _parse_float(text: str) -> float:
    """``float(text)``; NaN is always the one object ``math.nan`` (as the defaults), so that two
    rows holding NaN compare equal (tuples compare by identity first)."""
    value = float(text)
    return math.nan if math.isnan(value) else value


_PARSE = {"str": str, "int": int, "float": _parse_float}  # field annotations are strings here (``from __future__``)

#: Columns of results.csv, in order.
COLUMNS = tuple(f.name for f in fields(ResultRow))

#: The columns every row of one subject's streams shares (the run's facts, not a result).
FACT_COLUMNS = ("subject", "learner", "n_classes", "norm_source", "filter_mode", "window_ms", "hop_ms", "seed", "later_repetitions", "labelled_s_per_day")

#: Trailing columns with a default (absent from files written before them): name -> default.
DEFAULTS = {f.name: f.default for f in fields(ResultRow) if f.default is not MISSING}


class StreamFacts(make_dataclass(
    "StreamFacts", [(f.name, f.type, field(default=f.default)) if f.name in DEFAULTS else (f.name, f.type) for f in fields(ResultRow) if f.name in FACT_COLUMNS], frozen=True,
)):
    """The :data:`FACT_COLUMNS` of one subject's rows, typed as in :class:`ResultRow`
    (``window_ms`` / ``hop_ms``: the RMS window and hop actually used, rounded to whole
    samples at the recording's rate when configured)."""

    def row(self, **result: object) -> ResultRow:
        """The one place a result row is made: these facts plus one test repetition's result
        (``order, setting, update_rule, step, trained_day, day, day_position, test_repetition,
        accuracy, n_windows`` and ``hyperparameters``: the learner's constructor values, sorted JSON)."""
        return ResultRow(**{name: getattr(self, name) for name in FACT_COLUMNS}, **result)


@dataclass(frozen=True)
class OrderGroup:
    """Day orders that share their first day: one unit of work and one part file.

    A group of one order keeps that order's name (``0-1-2``), a larger one is named after its
    first day (:meth:`first_day_name`); :func:`unit_names` maps a row's order back to both.
    """

    name: str
    orders: tuple[tuple[int, ...], ...]

    @staticmethod
    def first_day_name(first: int) -> str:
        """``3 -> "first3"``."""
        return f"first{first}"


def order_groups(orders: list[tuple[int, ...]]) -> list[OrderGroup]:
    """Group orders by first day (a single order keeps its own name, e.g. ``0-1-2``).

    Orders of one group share the normalization of their first day (``frozen``) and their
    prefixes, which :meth:`DaysScenario.run_orders` computes once.

    >>> [g.name for g in order_groups([(0, 1, 2), (0, 2, 1), (1, 0, 2)])]
    ['first0', '1-0-2']
    """
    by_first: dict[int, list[tuple[int, ...]]] = {}
    for order in orders:
        by_first.setdefault(order[0], []).append(tuple(order))
    return [
        OrderGroup("-".join(map(str, group[0])) if len(group) == 1 else OrderGroup.first_day_name(first), tuple(group))
        for first, group in by_first.items()
    ]


def unit_names(order: str) -> tuple[str, str]:
    """The group names a row of ``order`` (e.g. ``"2-0-1"``) may be stored under: the order's
    own (a group of one) or its first day's.

    >>> unit_names("2-0-1")
    ('2-0-1', 'first2')
    """
    return order, OrderGroup.first_day_name(int(order.split("-")[0]))


@dataclass(frozen=True)
class UnitKey:
    subject: str
    order: str
    setting: str
    learner: str
    #: the unit's calibration budget tag (:meth:`deltacl.scenarios.budget.CalibrationBudget.unit_tag`):
    #: ``""`` for the int budget's units, else ``later<j>`` appended to the name
    budget: str = ""

    def filename(self) -> str:
        """``<subject>__<order>__<setting>__<learner>.csv``, one name per unit (injective).

        The subject id is percent-escaped (UTF-8, every byte outside ``[A-Za-z0-9.~-]``,
        ``_`` included), so ``Jörg``/``Jürg`` and ``P 1``/``P_1`` get their own parts and the
        first ``__`` always ends the subject; the rows keep the original id.

        >>> [UnitKey(s, "0-1", "batch", "rlsc").filename() for s in ("P01", "P 1", "P_1", "Jörg")]
        ['P01__0-1__batch__rlsc.csv', 'P%201__0-1__batch__rlsc.csv', 'P%5F1__0-1__batch__rlsc.csv', 'J%C3%B6rg__0-1__batch__rlsc.csv']
        """
        return f"{escape_id(self.subject)}__{self.order}__{self.setting}__{self.learner}" + (f"__{self.budget}" if self.budget else "") + ".csv"


def escape_id(raw: str) -> str:
    """A subject id as a file-name component: percent-escaped, no ``_`` (see :meth:`UnitKey.filename`)."""
    return quote(raw, safe="").replace("_", "%5F")


def rows_to_csv(rows: Iterable[ResultRow | dict[str, str]]) -> str:
    """``results.csv`` text: the header, then each row (a :class:`ResultRow`, or a checked text
    row of :func:`check_rows`, written back unchanged). Trailing defaulted columns that hold
    their default in every row (rows of a file written before them) are left out, so such a
    file writes back byte for byte."""
    dicts = [row.to_csv_dict() if isinstance(row, ResultRow) else row for row in rows]
    names = list(COLUMNS)
    while names[-1] in DEFAULTS and all(str(d[names[-1]]) == str(DEFAULTS[names[-1]]) for d in dicts):
        names.pop()
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=names, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(dicts)
    return buf.getvalue()


#: Columns that hold integers, columns that hold finite numbers (``pseudo_label_accuracy`` is NaN
#: when no window was added: :func:`_check_pseudo_labels`), those of them that are fractions in
#: [0, 1], and columns that must not be empty.
INT_COLUMNS = tuple(f.name for f in fields(ResultRow) if f.type == "int")
FLOAT_COLUMNS = tuple(f.name for f in fields(ResultRow) if f.type == "float" and f.name != "pseudo_label_accuracy")
FRACTION_COLUMNS = ("accuracy", "label_fraction")
TEXT_COLUMNS = ("subject", "order", "setting", "learner", "update_rule", "norm_source", "filter_mode")


def check_rows(path: Path, unit: str | None = None) -> list[dict[str, str]]:
    """The rows of a part file or ``results.csv``, checked; a :class:`DataFormatError` naming
    the file, the line and the column otherwise.

    Args:
        unit: the part's file name: every row must belong to that unit (``None``: any unit).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, "file", "UTF-8 CSV text", f"undecodable bytes ({exc.reason} at byte {exc.start})") from None
    if not text:
        raise DataFormatError(path, "file", "a results CSV (header, then rows)", "an empty file")
    if not text.endswith("\n"):
        raise DataFormatError(path, "rows", "complete rows, the last one ending with a newline", "a truncated last row")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = tuple(reader.fieldnames or ())
        missing = COLUMNS[len(header):]
        if header != COLUMNS[: len(header)] or not all(name in DEFAULTS for name in missing):  # older files lack trailing defaulted columns
            raise DataFormatError(path, "header", f"the results header {list(COLUMNS)}", list(header))
        rows = list(reader)
        later = {name: str(DEFAULTS[name]) for name in missing}  # what a file written before these columns means
    except csv.Error as exc:
        raise DataFormatError(path, "rows", "valid CSV", f"{exc}") from None
    if unit is not None and not rows:
        raise DataFormatError(path, "rows", "at least one result row", "none")
    for line, row in enumerate(rows, start=2):
        if None in row or any(v is None for v in row.values()):
            raise DataFormatError(path, f"line {line}", f"{len(header)} values", f"{len(row) - (None in row) + len(row.get(None) or [])} values")
        row.update(later)
        for name in TEXT_COLUMNS:
            if not row[name]:
                raise DataFormatError(path, f"line {line}: {name}", "a value", "empty")
        for name in INT_COLUMNS:
            try:
                int(row[name])
            except ValueError:
                raise DataFormatError(path, f"line {line}: {name}", "an integer", repr(row[name])) from None
        for name in FLOAT_COLUMNS:
            try:
                value = float(row[name])
            except ValueError:
                value = math.nan
            fraction = name in FRACTION_COLUMNS
            if not math.isfinite(value) or (fraction and not 0.0 <= value <= 1.0):
                raise DataFormatError(path, f"line {line}: {name}", "a number in [0, 1]" if fraction else "a finite number", repr(row[name]))
        _check_pseudo_labels(path, line, row)
        try:
            params = json.loads(row["hyperparameters"])
        except ValueError:
            params = None
        if not isinstance(params, dict):
            raise DataFormatError(path, f"line {line}: hyperparameters", "a JSON object", repr(row["hyperparameters"][:80]))
        if unit is not None and unit not in _units_of(row):
            raise DataFormatError(path, f"line {line}", f"a row of the unit {unit}", f"{row['subject']}, {row['order']}, {row['setting']}, {row['learner']}")
    return rows


def _check_pseudo_labels(path: Path, line: int, row: dict[str, str]) -> None:
    """``pseudo_labelled >= 0``; ``pseudo_label_accuracy`` in [0, 1], NaN (or empty) when none were added."""
    if int(row["pseudo_labelled"]) < 0:
        raise DataFormatError(path, f"line {line}: pseudo_labelled", "an integer >= 0", row["pseudo_labelled"])
    text = row["pseudo_label_accuracy"]
    try:
        value = float(text) if text else math.nan
    except ValueError:
        value = -1.0
    if not (0.0 <= value <= 1.0 or (math.isnan(value) and int(row["pseudo_labelled"]) == 0)):
        raise DataFormatError(path, f"line {line}: pseudo_label_accuracy", "a number in [0, 1] (NaN when no window was pseudo-labelled)", repr(text))
    if not text:  # empty reads as NaN: written back as such
        row["pseudo_label_accuracy"] = "nan"


def _units_of(row: dict[str, str]) -> tuple[str, ...]:
    """Part file names a row may live in: its order's own, or its first day's group (``first<d>``),
    each plain or with the row's later budget (``later<j>``)."""
    return _unit_names_of(row["subject"], row["order"], row["setting"], row["learner"], row["later_repetitions"])


@lru_cache(maxsize=4096)  # a part's rows share their unit: one escape and format per unit, not per row
def _unit_names_of(subject: str, order: str, setting: str, learner: str, later: str) -> tuple[str, ...]:
    from deltacl.scenarios.budget import tag

    own, group = unit_names(order)
    budgets = ("", tag(int(later)))
    return tuple(UnitKey(subject, name, setting, learner, b).filename() for name in (own, group) for b in budgets)


class ResultStore:
    """Part files under ``<run_dir>/parts`` and their union ``<run_dir>/results.csv``.

    Attributes:
        quarantined: parts found invalid when the store opened, as ``(moved-to path, reason)``.
    """

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self.run_dir = Path(run_dir)
        self.parts = self.run_dir / "parts"
        ensure_folder(self.parts)
        remove_stale_temps(self.parts)  # left by killed writers (never a live one's); never a result
        self.quarantined: list[tuple[Path, str]] = []
        for part in sorted(self.parts.glob("*.csv")):
            try:
                check_rows(part, part.name)
            except DataFormatError as exc:
                self.quarantined.append((self._quarantine(part, exc), str(exc)))

    def _quarantine(self, part: Path, reason: DataFormatError) -> Path:
        """Move a bad part to ``parts/corrupt/`` (never overwriting an earlier one), with a warning."""
        folder = self.parts / "corrupt"
        folder.mkdir(exist_ok=True)
        dest, n = folder / part.name, 1
        while dest.exists():
            dest, n = folder / f"{part.name}.{n}", n + 1
        os.replace(part, dest)
        warnings.warn(f"corrupt result part ({reason}): moved to {dest}; its unit is recomputed", stacklevel=3)
        return dest

    def done(self, key: UnitKey) -> bool:
        return (self.parts / key.filename()).is_file()

    def write(self, key: UnitKey, rows: list[ResultRow]) -> None:
        atomic_write_text(self.parts / key.filename(), rows_to_csv(rows))

    def rows(self) -> list[ResultRow]:
        """Rows of every part, checked and typed (a part damaged since the store opened is refused)."""
        return [ResultRow.from_csv_dict(row) for row in self._checked_rows()]

    def _checked_rows(self) -> list[dict[str, str]]:
        out: list[dict[str, str]] = []
        for part in sorted(self.parts.glob("*.csv")):
            out.extend(check_rows(part, part.name))
        return out

    def consolidate(self) -> Path:
        """Rewrite ``results.csv`` as the union of all parts; returns its path.

        An existing ``results.csv`` that fails :func:`check_rows` is reported (a warning) and
        replaced, never appended to.
        """
        return self._consolidate(self._checked_rows())

    def consolidate_and_rows(self) -> tuple[Path, list[ResultRow]]:
        """:meth:`consolidate` and :meth:`rows` from one read of the parts (what a finished run needs)."""
        checked = self._checked_rows()
        return self._consolidate(checked), [ResultRow.from_csv_dict(row) for row in checked]

    def _consolidate(self, rows: list[dict[str, str]]) -> Path:
        """``results.csv`` from the parts' checked text rows (their exact values)."""
        path = self.run_dir / "results.csv"
        if path.is_file():
            try:
                check_rows(path)
            except DataFormatError as exc:
                warnings.warn(f"{exc}; rewritten from the {len(list(self.parts.glob('*.csv')))} parts in {self.parts}", stacklevel=3)
        atomic_write_text(path, rows_to_csv(rows))
        return path
