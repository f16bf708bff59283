"""The label-free adaptation study: ``renormalize`` / ``self_training`` against ``batch`` and ``incremental``.

Written by ``python -m deltacl.report`` when the rows hold a label-free setting
(:mod:`deltacl.scenarios.adaptation`), from the per-day rows (``R[j, j]``) only:

* ``adaptation.md`` / ``.csv``: later-day accuracy (day positions 1.., each day right after its
  own experience) per learner and setting: the mean over orders of each order's mean (the mean
  over its later days of each day's mean over its test repetitions), its
  standard deviation, minimum and maximum over orders, and the number of orders;
* ``adaptation_pseudo_labels.md`` / ``.csv``: per learner and day position, the windows
  self-training added (mean over orders), their pseudo-label accuracy (pooled: correct / added),
  and the accuracy change self-training made over ``renormalize`` (the same statistics without
  the pseudo-labels): the mean, and how often it hurt, with the pooled pseudo-label accuracy of
  the steps that hurt and of those that helped (confirmation bias in numbers);
* ``adaptation.png``: the later-day accuracy per setting (a box over orders per learner), and
  each self-training step's accuracy over ``renormalize`` on its day (the two models' difference, so it
  carries the earlier steps' pseudo-labels too) against its pseudo-label accuracy.

Example:
    >>> rows = [dict(subject="S", learner="rlsc", setting=s, order=o, step=p, day_position=p, day=p, test_repetition=2,
    ...              accuracy=a, pseudo_labelled=str(n), pseudo_label_accuracy=str(q))
    ...         for s, o, p, a, n, q in [("renormalize", "0-1", 1, 0.6, 0, "nan"), ("self_training", "0-1", 1, 0.7, 40, 0.9),
    ...                                  ("renormalize", "1-0", 1, 0.8, 0, "nan"), ("self_training", "1-0", 1, 0.7, 50, 0.5)]]
    >>> [(r["setting"], r["mean"], r["orders"]) for r in later_day_rows(rows)]
    [('renormalize', 0.7, 2), ('self_training', 0.7, 2)]
    >>> (p,) = pseudo_label_rows(rows)
    >>> p["added_mean"], round(p["pseudo_label_accuracy"], 3), abs(round(p["gain_mean"], 3)), p["hurt"], p["accuracy_when_hurt"], p["accuracy_when_helped"]
    (45.0, 0.678, 0.0, 1, 0.5, 0.9)
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from deltacl.scenarios.adaptation import LABEL_FREE  # the settings that never see a later day's labels

#: the settings of the study, in the report's order (lower bound -> upper bound)
STUDY_SETTINGS = ("batch", "renormalize", "self_training", "incremental")


def holds_study(settings: list[str]) -> bool:
    """Whether the rows hold a label-free setting (then the study's tables and figure are written)."""
    return any(s in settings for s in LABEL_FREE)


def _later(rows: list[dict]) -> list[dict]:
    return [r for r in rows if int(r["day_position"]) >= 1 and r["setting"] in STUDY_SETTINGS]


def order_means(rows: list[dict]) -> dict[tuple[str, str], dict[tuple[str, str], float]]:
    """``(learner, setting) -> {(subject, order): mean later-day accuracy}`` (per-day rows):
    each day's accuracy is the mean over its test repetitions, and an order's the mean over its
    later days, so a day with more test repetitions does not weigh more (as in the budget table
    and the run's summary).

    >>> rows = [dict(subject="S", learner="rlsc", setting="batch", order="0-1-2", day_position=p, accuracy=a)
    ...         for p, a in [(1, 1.0), (2, 0.0), (2, 0.0), (2, 0.0)]]
    >>> dict(order_means(rows))  # (1.0 + 0.0) / 2, not 1 / 4
    {('rlsc', 'batch'): {('S', '0-1-2'): 0.5}}
    """
    cells: dict[tuple, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in _later(rows):
        cells[(r["learner"], r["setting"], r["subject"], r["order"])][int(r["day_position"])].append(float(r["accuracy"]))
    out: dict[tuple[str, str], dict[tuple[str, str], float]] = defaultdict(dict)
    for (learner, setting, subject, order), days in cells.items():
        out[(learner, setting)][(subject, order)] = float(np.mean([np.mean(v) for v in days.values()]))
    return out


def later_day_rows(rows: list[dict]) -> list[dict]:
    """Later-day accuracy per learner and setting, spread over orders (module docstring)."""
    means = order_means(rows)
    rank = {s: i for i, s in enumerate(STUDY_SETTINGS)}
    out = []
    for (learner, setting), per_order in sorted(means.items(), key=lambda kv: (kv[0][0], rank[kv[0][1]])):
        v = np.array(list(per_order.values()))
        out.append({"learner": learner, "setting": setting, "mean": round(float(v.mean()), 12), "std": float(v.std()), "min": float(v.min()), "max": float(v.max()), "orders": int(v.size)})
    return out


def step_records(rows: list[dict]) -> list[dict]:
    """One record per self-training step (learner, subject, order, day position): the windows
    added, their pseudo-label accuracy, and the mean accuracy change over ``renormalize``."""
    renormalize = {(r["learner"], r["subject"], r["order"], int(r["step"]), int(r["day"]), int(r["test_repetition"])): float(r["accuracy"]) for r in rows if r["setting"] == "renormalize"}
    steps: dict[tuple, dict] = {}
    for r in _later(rows):
        if r["setting"] != "self_training":
            continue
        key = (r["learner"], r["subject"], r["order"], int(r["day_position"]))
        record = steps.setdefault(key, {"learner": key[0], "day_position": key[3], "added": int(r.get("pseudo_labelled") or 0), "pseudo_label_accuracy": _number(r.get("pseudo_label_accuracy")), "gains": []})
        base = renormalize.get((r["learner"], r["subject"], r["order"], int(r["step"]), int(r["day"]), int(r["test_repetition"])))
        if base is not None:
            record["gains"].append(float(r["accuracy"]) - base)
    return [{**rec, "gain": float(np.mean(rec.pop("gains"))) if rec["gains"] else math.nan} for rec in steps.values()]


def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _pooled(records: list[dict]) -> float:
    added = sum(r["added"] for r in records if r["added"] > 0)
    correct = sum(r["added"] * r["pseudo_label_accuracy"] for r in records if r["added"] > 0)
    return correct / added if added else math.nan


def pseudo_label_rows(rows: list[dict]) -> list[dict]:
    """Per learner and day position, what self-training added and what it did (module docstring)."""
    groups: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for rec in step_records(rows):
        groups[(rec["learner"], rec["day_position"])].append(rec)
    out = []
    for (learner, position), recs in sorted(groups.items()):
        gains = [r for r in recs if not math.isnan(r["gain"])]
        hurt, helped = [r for r in gains if r["gain"] < 0], [r for r in gains if r["gain"] > 0]
        out.append({
            "learner": learner, "day_position": position, "steps": len(recs),
            "added_mean": float(np.mean([r["added"] for r in recs])), "no_window_added": sum(r["added"] == 0 for r in recs),
            "pseudo_label_accuracy": _pooled(recs),
            "gain_mean": float(np.mean([r["gain"] for r in gains])) if gains else math.nan,
            "hurt": len(hurt), "helped": len(helped),
            "accuracy_when_hurt": _pooled(hurt), "accuracy_when_helped": _pooled(helped),
        })
    return out


def adaptation_figure(rows: list[dict], title: str = ""):
    """Left: later-day accuracy per learner and setting (a box over orders); right: each
    self-training step's accuracy change over ``renormalize`` against its pseudo-label accuracy."""
    from matplotlib.figure import Figure

    from deltacl.report.figures import SETTING_COLORS

    means = order_means(rows)
    learners = sorted({learner for learner, _ in means})
    fig = Figure(figsize=(11, 4.2))
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.3, 1]})
    width = 0.8 / len(STUDY_SETTINGS)
    for k, setting in enumerate(STUDY_SETTINGS):
        data = [list(means.get((learner, setting), {}).values()) for learner in learners]
        keep = [i for i, d in enumerate(data) if d]
        if not keep:
            continue
        positions = np.arange(len(learners))[keep] + (k - (len(STUDY_SETTINGS) - 1) / 2) * width
        boxes = left.boxplot([data[i] for i in keep], positions=positions, widths=width * 0.9, patch_artist=True, showfliers=True, flierprops={"markersize": 2})
        for box in boxes["boxes"]:
            box.set_facecolor(SETTING_COLORS.get(setting, "grey"))
            box.set_alpha(0.75)
        left.plot([], [], color=SETTING_COLORS.get(setting, "grey"), lw=6, alpha=0.75, label=setting)
    left.set_xticks(np.arange(len(learners)), learners)
    left.set_ylabel("later-day balanced accuracy (mean per order)")
    left.set_title("later days, spread over orders", fontsize=10)
    left.legend(fontsize=8, loc="lower left")
    left.grid(axis="y", alpha=0.3)
    records = [r for r in step_records(rows) if r["added"] > 0 and not math.isnan(r["gain"])]
    markers = "osD^v<>"
    for i, learner in enumerate(learners):
        mine = [r for r in records if r["learner"] == learner]
        if mine:
            right.scatter([r["pseudo_label_accuracy"] for r in mine], [r["gain"] for r in mine], s=8, alpha=0.5, marker=markers[i % len(markers)], label=learner)
    right.axhline(0.0, color="black", lw=0.8)
    right.set_xlabel("pseudo-label accuracy of the windows added (analysis only)")
    right.set_ylabel("self_training - renormalize (accuracy)")
    right.set_title("each self-training step: where it fails", fontsize=10)
    if records:
        right.legend(fontsize=8, loc="best")
    right.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def write_adaptation_report(per_day: list[dict], out: Path, title: str = "") -> list[Path]:
    """The study's tables and figure (``adaptation.png``, dpi 100) in ``out``; returns the files."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from deltacl.report.files import write_csv, write_markdown

    written = []
    later = later_day_rows(per_day)
    if not later:
        return written
    out.mkdir(parents=True, exist_ok=True)
    written.append(write_csv(out / "adaptation.csv", later))
    lines = [f"| {r['learner']} | {r['setting']} | {r['mean']:.3f} | {r['std']:.3f} | {r['min']:.3f} .. {r['max']:.3f} | {r['orders']} |" for r in later]
    written.append(write_markdown(out / "adaptation.md", "| learner | setting | later-day accuracy (mean over orders) | std over orders | min .. max | orders |", lines))
    pseudo = pseudo_label_rows(per_day)
    if pseudo:
        written.append(write_csv(out / "adaptation_pseudo_labels.csv", pseudo))
        lines = [
            f"| {r['learner']} | {r['day_position']} | {r['added_mean']:.1f} | {r['no_window_added']} | {r['pseudo_label_accuracy']:.3f} | {r['gain_mean']:+.3f} | "
            f"{r['hurt']} / {r['helped']} of {r['steps']} | {r['accuracy_when_hurt']:.3f} / {r['accuracy_when_helped']:.3f} |"
            for r in pseudo
        ]
        header = "| learner | day position | windows added (mean) | steps adding none | pseudo-label accuracy | self_training - renormalize | steps hurt / helped | pseudo-label accuracy when hurt / helped |"
        written.append(write_markdown(out / "adaptation_pseudo_labels.md", header, lines))
    fig = adaptation_figure(per_day, title)
    FigureCanvasAgg(fig)
    fig.savefig(out / "adaptation.png", format="png", dpi=100)
    written.append(out / "adaptation.png")
    return written
