"""The calibration budget study: later-day accuracy against the labelled seconds recorded per day.

Drawn when the rows hold more than one later budget (``scenario.calibration_repetitions=
{first:k,later:[...]}``, :mod:`deltacl.scenarios.budget`). *Later-day accuracy* of a stream
(subject, order, setting, learner, later budget) is the accuracy of each later day right after
it was trained, ``R[j, j]`` for positions ``j >= 1`` (each cell the mean over its test
repetitions), averaged over those days; the table and the figure give its mean and standard
deviation over the streams (the orders, and subjects when several), one line per learner x
setting, against ``labelled_s_per_day`` (later repetitions x classes x the measured seconds of
one repetition).

Example:
    >>> rows = [dict(subject="P01", order=o, setting=s, learner="rlsc", step=j, day_position=j, day=j, accuracy=a,
    ...              later_repetitions=str(b), labelled_s_per_day=str(14.0 * b))
    ...         for o in ("0-1", "1-0") for s in ("batch", "incremental") for b in (0, 1) for j, a in ((0, 0.9), (1, 0.5 + 0.2 * b * (s == "incremental")))]
    >>> [(t["setting"], t["later_repetitions"], t["labelled_s_per_day"], t["mean"]) for t in budget_table(rows)]
    [('batch', 0, 0.0, 0.5), ('batch', 1, 14.0, 0.5), ('incremental', 0, 0.0, 0.5), ('incremental', 1, 14.0, 0.7)]
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

#: the figure's resolution (a small PNG for the README)
DPI = 100
SETTING_ORDER = ("batch", "incremental", "joint")
TABLE_FIELDS = ["learner", "setting", "later_repetitions", "labelled_s_per_day", "mean", "std", "streams", "minus_batch"]


def later_of(row: dict) -> int:
    """A row's later budget; -1 for a row written before the column."""
    value = row.get("later_repetitions")
    return -1 if value is None or value == "" else int(value)


def later_budgets(rows: list[dict]) -> list[int]:
    """The later budgets the rows hold (rows written before the budget axis, -1, left out)."""
    return sorted({later_of(r) for r in rows} - {-1})


def budget_table(per_day_rows: list[dict]) -> list[dict]:
    """Later-day accuracy per (learner, setting, later budget): mean, std over streams, their
    number and the mean minus batch's at the same budget (NaN without batch rows).

    ``per_day_rows``: rows of ``R[j, j]`` (``step == day_position``), as
    :meth:`deltacl.report.results.StoredResults.per_day_rows` gives them.
    """
    cells: dict[tuple, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    seconds: dict[tuple, list[float]] = defaultdict(list)
    for r in per_day_rows:
        later = later_of(r)
        if int(r["day_position"]) < 1 or later < 0:
            continue
        stream = (r["learner"], r["setting"], later, r["subject"], r["order"])
        cells[stream][int(r["day_position"])].append(float(r["accuracy"]))
        seconds[stream[:3]].append(float(r["labelled_s_per_day"]))
    by_line: dict[tuple, list[float]] = defaultdict(list)
    for (learner, setting, later, _, _), days in cells.items():
        by_line[(learner, setting, later)].append(float(np.mean([np.mean(v) for v in days.values()])))
    rank = {s: i for i, s in enumerate(SETTING_ORDER)}
    table = []
    for key in sorted(by_line, key=lambda k: (k[0], rank.get(k[1], len(rank)), k[1], k[2])):
        learner, setting, later = key
        values, batch = by_line[key], by_line.get((learner, "batch", later))
        table.append({
            "learner": learner, "setting": setting, "later_repetitions": later,
            "labelled_s_per_day": round(float(np.mean(seconds[key])), 3),
            "mean": float(np.mean(values)), "std": float(np.std(values)), "streams": len(values),
            "minus_batch": float(np.mean(values) - np.mean(batch)) if batch else float("nan"),
        })
    return table


def budget_figure(table: list[dict], title: str = ""):
    """Later-day accuracy against labelled seconds per day: one panel per learner, one line per
    setting, mean +- std over the streams as a band (``joint`` dashed, without a band: with an
    exact update it is incremental's line); ticks name the repetitions per class."""
    from deltacl.report.figures import SETTING_COLORS

    learners = sorted({t["learner"] for t in table})
    fig = Figure(figsize=(3.6 * len(learners), 3.2))
    axes = fig.subplots(1, len(learners), sharey=True, squeeze=False)[0]
    for ax, learner in zip(axes, learners):
        mine = [t for t in table if t["learner"] == learner]
        for setting in dict.fromkeys(t["setting"] for t in mine):
            line = sorted((t for t in mine if t["setting"] == setting), key=lambda t: t["labelled_s_per_day"])
            x = np.array([t["labelled_s_per_day"] for t in line])
            m, s = np.array([t["mean"] for t in line]), np.array([t["std"] for t in line])
            color = SETTING_COLORS.get(setting, "grey")
            if setting == "joint":  # dashed, under the others: with an exact update it is incremental's line
                ax.plot(x, m, "s--", color=color, label=setting, lw=2.4, ms=6, zorder=1, mfc="none")
                continue
            ax.plot(x, m, "o-", color=color, label=setting, lw=1.6, ms=4, zorder=2)
            ax.fill_between(x, m - s, m + s, color=color, alpha=0.18, lw=0)
        ticks = sorted({(t["labelled_s_per_day"], t["later_repetitions"]) for t in mine})
        ax.set_xticks([x for x, _ in ticks], [f"{x:g} s\n{j} rep" for x, j in ticks], fontsize=8)
        ax.set_xlabel("labelled seconds per later day (repetitions per class)", fontsize=8)
        ax.set_title(learner, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("later-day accuracy R[j, j], j >= 1")
    axes[-1].legend(loc="center right", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def write_budget_report(results, out: Path) -> list[Path]:
    """``budget.png``, ``budget.md`` and ``budget.csv`` in ``out`` when the rows hold more than
    one later budget (else nothing); returns the files written."""
    from deltacl.report.files import write_csv, write_markdown

    per_day = results.per_day_rows()
    if len(later_budgets(per_day)) < 2:
        return []
    table = budget_table(per_day)
    subjects = sorted({r["subject"] for r in per_day})
    fig = budget_figure(table, f"calibration budget: later-day accuracy, mean +- std over {table[0]['streams']} streams ({', '.join(subjects)})")
    fig.savefig(out / "budget.png", format="png", dpi=DPI)
    lines = [
        f"| {t['learner']} | {t['setting']} | {t['later_repetitions']} | {t['labelled_s_per_day']:g} | {t['mean']:.3f} +- {t['std']:.3f} | {t['streams']} | {t['minus_batch']:+.3f} |"
        for t in table
    ]
    return [
        out / "budget.png",
        write_csv(out / "budget.csv", table, TABLE_FIELDS),
        write_markdown(out / "budget.md", "| learner | setting | later reps/class | labelled s/day | later-day accuracy (mean +- std) | streams | minus batch |", lines),
    ]
