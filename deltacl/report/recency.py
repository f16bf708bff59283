"""The recency study: accuracy against the forgetting factor and against ``scenario.memory_days``.

Drawn when the merged rows (usually several run folders of a sweep such as
``python -m deltacl -m +scenario=days learner.forgetting=1.0,0.9,0.7,0.5`` or
``scenario.memory_days=1,2,3,null``) hold more than one forgetting value
(``learner.forgetting``, read from each row's ``hyperparameters`` JSON) or more than one
``memory_days`` value (0 = every day, drawn as "all"). Two axes, each its own slice of the rows:

* *forgetting*: the rows without a window (``memory_days = 0``), by forgetting value;
* *memory days*: the rows without forgetting (``forgetting = 1``), by ``memory_days``.

Per learner, setting and value, over every stream (subject x order): the later-day accuracy
(the mean of ``R[j, j]`` over the days after the first: each day right after its own
calibration), the final model's ACC (mean of the last row of ``R``) and BWT (mean of
``R[T-1, j] - R[j, j]``, ``j < T-1``): the mean over the streams and their standard deviation
(the band). ``incremental`` is the studied line; ``batch`` (the day-1 model, which neither axis
changes) and ``joint`` (the refit on the kept days: the window's batch reference; the fit
ignores the forgetting factor) are the reference lines.

Writes ``recency.png`` (dpi 100), ``recency.csv`` and ``recency.md``.

Example:
    >>> rows = {"subject": ["S"] * 4, "order": ["0-1"] * 4, "setting": ["incremental"] * 4, "learner": ["rlsc"] * 4,
    ...         "step": [0, 1, 1, 0], "day_position": [0, 1, 0, 0], "accuracy": [0.9, 0.8, 0.7, 0.9],
    ...         "hyperparameters": ['{"forgetting": 1.0}'] * 3 + ['{"forgetting": 0.5}'], "memory_days": ["0"] * 4}
    >>> cells = stream_metrics(rows)
    >>> sorted(cells), cells[("rlsc", "incremental", 1.0, 0)][0]
    ([('rlsc', 'incremental', 0.5, 0), ('rlsc', 'incremental', 1.0, 0)], {'later_day': 0.8, 'acc': 0.75, 'bwt': -0.20000000000000007})
"""

from __future__ import annotations

import io
import json
from collections import defaultdict
from pathlib import Path

from deltacl.report.files import write_csv, write_markdown
from deltacl.scenarios.memory import WINDOWED

import numpy as np

#: the metrics of a stream, in the table's and the figure's order, with their labels
METRICS = {"later_day": "later-day accuracy", "acc": "final ACC", "bwt": "final BWT"}
SETTING_STYLE = {"incremental": ("#1b9e77", "-"), "joint": ("#7570b3", "--"), "batch": ("#d95f02", ":")}
#: a cell: (learner, setting, forgetting, memory_days)
Cell = tuple[str, str, float, int]


def stream_metrics(columns: dict[str, list]) -> dict[Cell, list[dict[str, float]]]:
    """Per (learner, setting, forgetting, memory_days): the metrics of each stream (subject x order).

    ``columns``: results columns (:class:`deltacl.report.results.StoredResults` ``.columns``);
    a file without ``memory_days`` means 0, a learner without a forgetting factor 1.0.
    """
    n = len(columns["accuracy"])
    memory = columns.get("memory_days") or ["0"] * n
    parsed: dict[str, float] = {}
    cells: dict[tuple, dict[tuple[int, int], list[float]]] = defaultdict(lambda: defaultdict(list))
    for subject, order, setting, learner, step, position, accuracy, params, days in zip(
        columns["subject"], columns["order"], columns["setting"], columns["learner"], columns["step"],
        columns["day_position"], columns["accuracy"], columns["hyperparameters"], memory,
    ):
        beta = parsed.get(params)
        if beta is None:
            value = json.loads(params).get("forgetting", 1.0) if params else 1.0
            beta = parsed[params] = float(1.0 if value is None else value)
        cells[(learner, setting, beta, int(days or 0), subject, order)][(int(step), int(position))].append(float(accuracy))
    out: dict[Cell, list[dict[str, float]]] = defaultdict(list)
    for (learner, setting, beta, days, _, _), grid in sorted(cells.items()):
        t = 1 + max(i for i, _ in grid)
        r = np.full((t, t), np.nan)
        for (i, j), values in grid.items():
            r[i, j] = np.mean(values)
        diagonal = np.diag(r)
        out[(learner, setting, beta, days)].append({
            "later_day": float(np.mean(diagonal[1:])) if t > 1 else float("nan"),
            "acc": float(np.mean(r[-1])),
            "bwt": float(np.mean(r[-1, :-1] - diagonal[:-1])) if t > 1 else float("nan"),
        })
    return dict(out)


def axes_of(cells: dict[Cell, list]) -> dict[str, dict[tuple[str, str], dict[float, list]]]:
    """The axes with more than one value: ``{"forgetting" | "memory_days": {(learner, setting): {value: streams}}}``."""
    betas = {beta for _, _, beta, days in cells if days == 0}
    windows = {days for _, setting, beta, days in cells if beta == 1.0 and setting in WINDOWED}  # one run's batch rows (0) do not make an axis
    out: dict[str, dict] = {}
    if len(betas) > 1:
        out["forgetting"] = _slice(cells, lambda beta, days: days == 0, lambda beta, days: beta)
    if len(windows) > 1:
        out["memory_days"] = _slice(cells, lambda beta, days: beta == 1.0, lambda beta, days: days)
    return out


def _slice(cells, keep, value) -> dict[tuple[str, str], dict[float, list]]:
    """The cells ``keep`` selects, by ``(learner, setting)`` and axis value; a learner with one
    value only on this axis (not swept along it, e.g. LDA has no forgetting factor) is left out."""
    out: dict[tuple[str, str], dict[float, list]] = defaultdict(dict)
    for (learner, setting, beta, days), streams in cells.items():
        if keep(beta, days):
            out[(learner, setting)][value(beta, days)] = streams
    swept = {l for l in {l for l, _ in out} if len({v for (k, _), by in out.items() if k == l for v in by}) > 1}
    return {key: by_value for key, by_value in out.items() if key[0] in swept}


def summary_rows(axes: dict) -> list[dict]:
    """The table: one row per axis, learner, setting and value (mean, std over the streams)."""
    rows = []
    for axis, lines in axes.items():
        for (learner, setting), by_value in sorted(lines.items()):
            for value in sorted(by_value, key=_memory_key if axis == "memory_days" else float):
                streams = by_value[value]
                row = {"axis": axis, "learner": learner, "setting": setting, "value": _label(axis, value), "streams": len(streams)}
                for key in METRICS:
                    values = np.array([s[key] for s in streams], dtype=np.float64)
                    row[f"{key}_mean"], row[f"{key}_std"] = float(np.nanmean(values)), float(np.nanstd(values))
                rows.append(row)
    return rows


def _memory_key(days: int) -> float:
    return float("inf") if days == 0 else float(days)


def _label(axis: str, value) -> str:
    if axis == "memory_days":
        return "all" if value == 0 else str(int(value))
    return f"{float(value):g}"


def recency_figure(axes: dict, title: str = ""):
    """Rows: learners; columns: each metric against each axis; ``incremental`` with its band."""
    from matplotlib.figure import Figure

    learners = sorted({learner for lines in axes.values() for learner, _ in lines})
    panels = [(axis, metric) for axis in axes for metric in METRICS]
    fig = Figure(figsize=(2.4 * len(panels), 2.2 * len(learners) + 0.4), layout="constrained")
    grid = fig.subplots(len(learners), len(panels), squeeze=False)
    legend = False
    for row, learner in enumerate(learners):
        for col, (axis, metric) in enumerate(panels):
            ax = grid[row, col]
            lines = {s: v for (l, s), v in axes[axis].items() if l == learner}
            if not lines:  # this learner was not swept along this axis
                ax.set_visible(False)
                continue
            values = sorted({v for by_value in lines.values() for v in by_value}, key=_memory_key if axis == "memory_days" else float)
            where = {v: i for i, v in enumerate(values)} if axis == "memory_days" else {v: float(v) for v in values}
            for setting in ("batch", "joint", "incremental"):
                by_value = lines.get(setting)
                if not by_value:
                    continue
                color, style = SETTING_STYLE.get(setting, ("grey", "-"))
                if len(by_value) == 1 and len(values) > 1:  # one value (batch on the memory axis): a level line
                    (streams,) = by_value.values()
                    ax.axhline(np.nanmean([s[metric] for s in streams]), color=color, ls=style, label=setting)
                    continue
                xs = sorted(by_value, key=lambda v: where[v])
                mean = np.array([np.nanmean([s[metric] for s in by_value[v]]) for v in xs])
                std = np.array([np.nanstd([s[metric] for s in by_value[v]]) for v in xs])
                x = np.array([where[v] for v in xs], dtype=np.float64)
                ax.plot(x, mean, style, color=color, marker="o", ms=3, label=setting)
                if setting == "incremental":
                    ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, lw=0)
            if axis == "memory_days":
                ax.set_xticks(range(len(values)), [_label(axis, v) for v in values])
            ax.set_xlabel("forgetting factor" if axis == "forgetting" else "memory days")
            ax.set_title(f"{learner}: {METRICS[metric]}", fontsize=9)
            ax.grid(alpha=0.3)
            if not legend:
                ax.legend(fontsize=7)
                legend = True
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def palette_png(data: bytes, colors: int = 128) -> bytes:
    """A PNG re-encoded with a ``colors``-entry palette (the figure's few line colours survive;
    a third of the RGBA file's size, e.g. 170 -> 53 KB for three learners)."""
    from PIL import Image

    out = io.BytesIO()
    Image.open(io.BytesIO(data)).convert("RGB").quantize(colors, method=Image.Quantize.MEDIANCUT).save(out, format="PNG", optimize=True)
    return out.getvalue()


def write_recency(columns: dict[str, list], out: Path, title: str = "") -> list[Path]:
    """``recency.png``, ``recency.csv``, ``recency.md`` when an axis varies; ``[]`` otherwise."""
    if not columns or "hyperparameters" not in columns:
        return []
    axes = axes_of(stream_metrics(columns))
    if not axes:
        return []
    rows = summary_rows(axes)
    png = out / "recency.png"
    buffer = io.BytesIO()
    recency_figure(axes, title).savefig(buffer, format="png", dpi=100)
    png.write_bytes(palette_png(buffer.getvalue()))
    table = write_csv(out / "recency.csv", rows)
    lines = [
        f"| {r['axis']} | {r['learner']} | {r['setting']} | {r['value']} | "
        + " | ".join(f"{r[f'{k}_mean']:.3f} ± {r[f'{k}_std']:.3f}" for k in METRICS)
        + f" | {r['streams']} |"
        for r in rows
    ]
    markdown = write_markdown(out / "recency.md", "| axis | learner | setting | value | later-day acc | final ACC | final BWT | streams |", lines)
    return [png, table, markdown]
