"""The ``prequential`` setting's report: moving accuracy curves and a table against ``incremental``.

Reads the per-window curves every run folder wrote (``prequential/<unit>.csv``, see
:mod:`deltacl.scenarios.prequential`) and the merged result rows. Run folders of a sweep over
``scenario.prequential.fraction`` / ``delay`` merge: each (learner, fraction, delay) is one line.

* ``prequential.png``: one panel per learner (rows) and later day position (columns: the
  second day of the orders onwards); each line is the moving mean (``scenario.prequential.smoothing``
  windows, trailing) of the 0/1 correctness of the streamed windows, in stream order,
  averaged over the streams (orders, subjects) at that position; the dashed line is the
  ``incremental`` setting's balanced accuracy at that position (mean over its streams).
* ``prequential.md`` / ``.csv``: mean prequential balanced accuracy per later day position
  (the rows' ``R[j, j]``, mean over streams and test repetitions) for each learner, fraction and
  delay, against ``incremental`` at the same positions, and the next day's accuracy before its
  calibration (``R[j-1, j]``: what the within-day learning carried into the next day); then the
  same per stream, mean ± std over the streams (:func:`order_statistics`), with the learner-free
  "last label" reference (:func:`last_label_accuracy`: consecutive windows share their label).

Example:
    >>> moving_mean(np.array([1, 0, 1, 1]), 2).tolist()
    [1.0, 0.5, 0.5, 1.0]
"""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

from deltacl.report.files import write_csv

#: the figure's and the tables' file stem under the report folder
NAME = "prequential"
DPI = 100
#: points drawn per curve at most (the moving mean is smooth over ``smoothing`` windows)
POINTS = 300


def moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean of ``values (n,)`` over the last ``window`` entries (fewer at the start)."""
    x = np.asarray(values, dtype=np.float64)
    total = np.concatenate([[0.0], np.cumsum(x)])
    stop = np.arange(1, x.size + 1)
    start = np.maximum(0, stop - int(window))
    return (total[stop] - total[start]) / (stop - start)


def read_curves(runs: list[Path]) -> dict[tuple[str, float, int], dict[int, list[np.ndarray]]]:
    """``(learner, fraction, delay) -> step -> [correct (n,) per streamed day]`` from every run's
    ``prequential/*.csv`` (a prefix streamed by two runs of the same key counts once)."""
    out: dict[tuple[str, float, int], dict[int, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
    seen: set[tuple] = set()
    for run in runs:
        for path in sorted((Path(run) / "prequential").glob("*.csv")):
            streams: dict[tuple, list[int]] = defaultdict(list)
            with open(path, encoding="utf-8", newline="") as f:
                for row in csv.DictReader(f):
                    key = (row["learner"], float(row["label_fraction"]), int(row["label_delay"]), row["subject"], row["prefix"], int(row["step"]))
                    streams[key].append(int(row["correct"]))
            for key, correct in streams.items():
                if key not in seen:
                    seen.add(key)
                    out[key[:3]][key[5]].append(np.asarray(correct))
    return out


def smoothing_of(runs: list[Path], default: int = 50) -> int:
    """``scenario.prequential.smoothing`` of the first run folder whose ``config.yaml`` has it."""
    from omegaconf import OmegaConf

    for run in runs:
        path = Path(run) / "config.yaml"
        if path.is_file():
            value = OmegaConf.select(OmegaConf.load(path), "scenario.prequential.smoothing")
            if isinstance(value, int) and value >= 1:
                return value
    return default


def mean_curve(curves: list[np.ndarray], window: int) -> np.ndarray:
    """The moving means of ``curves`` (different lengths allowed), averaged window by window."""
    smoothed = [moving_mean(c, window) for c in curves]
    grid = np.full((len(smoothed), max(s.size for s in smoothed)), np.nan)
    for i, s in enumerate(smoothed):
        grid[i, : s.size] = s
    return np.nanmean(grid, axis=0)


def per_position(rows: list[dict], lag: int = 0) -> dict[tuple, dict[int, float]]:
    """``(learner, setting, fraction, delay) -> day position -> mean accuracy`` over the rows of
    ``incremental`` and ``prequential`` at positions >= 1 with ``step == day_position - lag``
    (0: the per-day rows ``R[j, j]``; 1: the next day before its calibration, ``R[j-1, j]``)."""
    cells: dict[tuple, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r["setting"] in ("incremental", "prequential") and r["day_position"] >= 1 and r["step"] == r["day_position"] - lag:
            key = (r["learner"], r["setting"], float(r.get("label_fraction") or 0.0), int(r.get("label_delay") or 0))
            cells[key][r["day_position"]].append(r["accuracy"])
    return {k: {p: float(np.mean(v)) for p, v in sorted(d.items())} for k, d in cells.items()}


def order_statistics(rows: list[dict], lag: int = 0) -> dict[tuple, tuple[float, float, int]]:
    """``(learner, setting, fraction, delay) -> (mean, std, orders)`` over the streams (subject,
    order) of each stream's later-day accuracy: per stream the mean over its later day positions
    of each day's mean over its test repetitions (so a day with more repetitions does not weigh
    more), rows as in :func:`per_position` (``lag`` 0: ``R[j, j]``; 1: ``R[j-1, j]``).

    >>> rows = [dict(learner="rlsc", setting="prequential", label_fraction=1.0, label_delay=0, subject="S", order=o,
    ...              step=p, day_position=p, accuracy=a) for o, p, a in [("0-1-2", 1, 1.0), ("0-1-2", 2, 0.5), ("0-1-2", 2, 0.5), ("1-0-2", 1, 0.5), ("1-0-2", 2, 0.5)]]
    >>> order_statistics(rows)[("rlsc", "prequential", 1.0, 0)]
    (0.625, 0.125, 2)
    """
    cells: dict[tuple, dict[tuple, dict[int, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        if r["setting"] in ("incremental", "prequential") and r["day_position"] >= 1 and r["step"] == r["day_position"] - lag:
            key = (r["learner"], r["setting"], float(r.get("label_fraction") or 0.0), int(r.get("label_delay") or 0))
            cells[key][(r["subject"], r["order"])][r["day_position"]].append(r["accuracy"])
    out = {}
    for key, streams in cells.items():
        values = np.array([np.mean([np.mean(v) for v in by_pos.values()]) for by_pos in streams.values()])
        out[key] = (float(values.mean()), float(values.std()), int(values.size))
    return out


def last_label_accuracy(labels: np.ndarray, labelled: np.ndarray, delay: int) -> float:
    """Plain accuracy of the learner-free reference on one streamed day: predict each window's
    label as the label of the newest window whose label has arrived (window ``j``'s label arrives
    after window ``j + delay`` is predicted; none yet: wrong). Windows in recording order share
    their label with their neighbours, so this is what "following the corrections" alone scores.

    >>> last_label_accuracy(np.array([0, 0, 0, 1, 1, 1]), np.ones(6, bool), 0)  # wrong at the start and at the switch
    0.6666666666666666
    >>> last_label_accuracy(np.array([0, 0, 0, 0, 1, 1, 1, 1]), np.ones(8, bool), 2)  # window 3 knows window 0's label, 7 knows 4's
    0.25
    """
    n = int(labels.size)
    arrived = np.flatnonzero(labelled)  # window j's label is known from window j + delay + 1 on
    newest = np.full(n, -1)
    known_from = arrived + int(delay) + 1
    keep = known_from < n
    newest[known_from[keep]] = arrived[keep]
    newest = np.maximum.accumulate(newest)
    guess = np.where(newest >= 0, labels[np.maximum(newest, 0)], -1)
    return float((guess == labels).mean())


def last_label_references(runs: list[Path]) -> dict[tuple[float, int], float]:
    """``(fraction, delay) -> `` the mean over the streamed later days (each subject and day once:
    the labels and the labelled draw depend on the day only) of :func:`last_label_accuracy`."""
    days: dict[tuple[float, int], dict[tuple[str, int], float]] = defaultdict(dict)
    for run in runs:
        for path in sorted((Path(run) / "prequential").glob("*.csv")):
            streams: dict[tuple, list[tuple[int, int]]] = defaultdict(list)
            with open(path, encoding="utf-8", newline="") as f:
                for row in csv.DictReader(f):
                    if int(row["step"]) >= 1:
                        key = (float(row["label_fraction"]), int(row["label_delay"]), row["subject"], int(row["day"]), row["learner"], row["prefix"])
                        streams[key].append((int(row["label"]), int(row["labelled"])))
            for (fraction, delay, subject, day, _, _), windows in streams.items():
                if (subject, day) not in days[(fraction, delay)]:
                    values = np.array(windows)
                    days[(fraction, delay)][(subject, day)] = last_label_accuracy(values[:, 0], values[:, 1].astype(bool), delay)
    return {key: float(np.mean(list(by_day.values()))) for key, by_day in days.items()}


def table_rows(rows: list[dict]) -> list[dict]:
    """One row per (learner, fraction, delay) of ``prequential``: the mean accuracy per later
    day position, their mean, and ``incremental``'s (and the difference) at the same positions;
    ``next_day``: the mean ``R[j-1, j]`` (the model after day ``j-1``, within-day learning
    included, on day ``j`` before its calibration), and ``incremental``'s."""
    means, ahead = per_position(rows), per_position(rows, lag=1)
    over_orders, ahead_orders = order_statistics(rows), order_statistics(rows, lag=1)
    out = []
    for (learner, setting, fraction, delay), by_pos in sorted(means.items()):
        if setting != "prequential":
            continue
        incremental = next((v for (l, s, _, _), v in means.items() if l == learner and s == "incremental"), {})
        shared = [p for p in by_pos if p in incremental]
        row = {"learner": learner, "fraction": fraction, "delay": delay, **{f"day_position_{p}": by_pos[p] for p in by_pos}}
        row["later_days"] = float(np.mean(list(by_pos.values())))
        row["incremental"] = float(np.mean([incremental[p] for p in shared])) if shared else float("nan")
        row["difference"] = float(np.mean([by_pos[p] - incremental[p] for p in shared])) if shared else float("nan")
        mine = ahead.get((learner, setting, fraction, delay), {})
        theirs = next((v for (l, s, _, _), v in ahead.items() if l == learner and s == "incremental"), {})
        row["next_day"] = float(np.mean(list(mine.values()))) if mine else float("nan")
        row["next_day_incremental"] = float(np.mean(list(theirs.values()))) if theirs else float("nan")
        incremental_key = next((k for k in over_orders if k[0] == learner and k[1] == "incremental"), None)
        for name, stats, key in (("orders", over_orders, (learner, setting, fraction, delay)), ("orders_incremental", over_orders, incremental_key),
                                 ("next_day_orders", ahead_orders, (learner, setting, fraction, delay)),
                                 ("next_day_orders_incremental", ahead_orders, incremental_key and (learner, "incremental", *incremental_key[2:]))):
            mean, std, n = stats.get(key, (float("nan"), float("nan"), 0)) if key else (float("nan"), float("nan"), 0)
            row[f"{name}_mean"], row[f"{name}_std"] = mean, std
            if name == "orders":
                row["orders"] = n
        out.append(row)
    return out


def prequential_figure(curves: dict, reference: dict, window: int):
    """The figure (see the module docstring); ``reference``: ``learner -> position -> accuracy``."""
    from matplotlib.figure import Figure

    learners = sorted({k[0] for k in curves})
    steps = sorted({s for by_step in curves.values() for s in by_step if s >= 1})
    if not learners or not steps:
        return None
    width = max(2.1 * len(steps) + 0.8, 6.4)
    fig = Figure(figsize=(width, 1.8 * len(learners) + 0.8))
    axes = fig.subplots(len(learners), len(steps), squeeze=False, sharey=True)
    fractions = sorted({k[1] for k in curves})
    colors = {f: c for f, c in zip(fractions, ["tab:gray", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"] * 4)}
    styles = {d: s for d, s in zip(sorted({k[2] for k in curves}), ["-", "--", ":", "-."] * 4)}
    for row, learner in enumerate(learners):
        for col, step in enumerate(steps):
            ax = axes[row, col]
            for (l, fraction, delay), by_step in sorted(curves.items()):
                if l == learner and by_step.get(step):
                    curve = mean_curve(by_step[step], window)
                    every = max(1, -(-curve.size // POINTS))  # at most POINTS points per line (a small PNG)
                    ax.plot(np.arange(curve.size)[::every], curve[::every], color=colors[fraction], linestyle=styles[delay], linewidth=1.0, label=f"p={fraction:g}, d={delay}")
            if step in reference.get(learner, {}):
                ax.axhline(reference[learner][step], color="black", linestyle=(0, (4, 2)), linewidth=1.0, label="incremental")
            ax.set_title(f"{learner}: day position {step + 1}", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if row == len(learners) - 1:
                ax.set_xlabel("test window of the day (stream order)", fontsize=7)
        axes[row, 0].set_ylabel(f"accuracy, moving mean of {window}", fontsize=7)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), int(width / 1.35)), fontsize=6.5, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


def write_prequential(results, out: Path) -> list[Path]:
    """Figure and tables when the rows hold the ``prequential`` setting; the files written."""
    if "prequential" not in results.settings():
        return []
    rows = [r for r in results.rows if r["setting"] in ("incremental", "prequential") and r["step"] in (r["day_position"], r["day_position"] - 1)]
    written = []
    table = table_rows(rows)
    if table:
        positions = sorted({k for t in table for k in t if k.startswith("day_position_")}, key=lambda k: int(k.rsplit("_", 1)[1]))
        references = last_label_references(results.runs)
        for t in table:
            t["last_label"] = references.get((t["fraction"], t["delay"]), float("nan"))
        stats = [f"{n}_{m}" for n in ("orders", "orders_incremental", "next_day_orders", "next_day_orders_incremental") for m in ("mean", "std")]
        fields = ["learner", "fraction", "delay", *positions, "later_days", "incremental", "difference", "next_day", "next_day_incremental", "orders", *stats, "last_label"]
        written.append(write_csv(out / f"{NAME}.csv", table, fields))
        header = "| learner | fraction | delay | " + " | ".join(f"day {int(p.rsplit('_', 1)[1]) + 1}" for p in positions) + " | later days | incremental | prequential - incremental | next day before calibration: prequential | incremental |"
        lines = [
            f"| {t['learner']} | {t['fraction']:g} | {t['delay']} | " + " | ".join(f"{t[p]:.3f}" if p in t else "" for p in positions)
            + f" | {t['later_days']:.3f} | {t['incremental']:.3f} | {t['difference']:+.3f} | {t['next_day']:.3f} | {t['next_day_incremental']:.3f} |"
            for t in table
        ]
        orders_header = "| learner | fraction | delay | later days, mean ± std over orders | incremental | next day before calibration | incremental | last label | orders |"
        order_lines = [
            f"| {t['learner']} | {t['fraction']:g} | {t['delay']} | {t['orders_mean']:.3f} ± {t['orders_std']:.3f} | {t['orders_incremental_mean']:.3f} ± {t['orders_incremental_std']:.3f}"
            f" | {t['next_day_orders_mean']:.3f} ± {t['next_day_orders_std']:.3f} | {t['next_day_orders_incremental_mean']:.3f} ± {t['next_day_orders_incremental_std']:.3f} | {t['last_label']:.3f} | {t['orders']} |"
            for t in table
        ]
        path = out / f"{NAME}.md"
        path.write_text("\n".join([
            "Pooled over the streams per day position (mean of every test repetition at that position):", "", header, "|" + " --- |" * (header.count("|") - 1), *lines, "",
            "Per stream (subject x order: the mean over its later days of each day's mean over its test repetitions), mean ± std over the streams;"
            " last label: the learner-free reference (predict the newest arrived label, plain accuracy, mean over the streamed later days):", "",
            orders_header, "|" + " --- |" * (orders_header.count("|") - 1), *order_lines,
        ]) + "\n")
        written.append(path)
    curves = read_curves(results.runs)
    reference = {l: by_pos for (l, s, _, _), by_pos in per_position(rows).items() if s == "incremental"}
    fig = prequential_figure(curves, reference, smoothing_of(results.runs)) if curves else None
    if fig is not None:
        path = out / f"{NAME}.png"
        fig.savefig(path, format="png", dpi=DPI, pil_kwargs={"optimize": True})
        written.append(path)
    return written
