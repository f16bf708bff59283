"""The paper's figures, from stored results only (no re-training).

Each function takes what the run stored and returns a matplotlib figure; the report command
writes them as PNG and into TensorBoard. The figures are :class:`matplotlib.figure.Figure`
objects, not pyplot's: nothing here selects or changes the process's matplotlib backend.
"""

from __future__ import annotations

from collections import defaultdict

import matplotlib
import numpy as np
import torch
from matplotlib.figure import Figure

SETTING_COLORS = {"batch": "#d95f02", "renormalize": "#e6ab02", "self_training": "#e7298a", "incremental": "#1b9e77", "joint": "#7570b3"}


def per_day_boxplots(rows: list[dict], learners: list[str], settings: list[str]):
    """Per-day balanced accuracy, one panel per learner, settings side by side.

    ``rows``: per-day rows (step == day position); each box spans subjects x orders x test
    repetitions at one day position.
    """
    n_days = 1 + max(r["day_position"] for r in rows)
    ncols = min(4, len(learners))
    nrows = -(-len(learners) // ncols)
    fig = Figure(figsize=(4.2 * ncols, 3.4 * nrows))
    axes = fig.subplots(nrows, ncols, sharey=True, squeeze=False)
    for ax in axes.flat[len(learners) :]:
        ax.set_visible(False)
    width = 0.8 / len(settings)
    for ax, learner in zip(axes.flat, learners):
        for k, setting in enumerate(settings):
            data = [[r["accuracy"] for r in rows if r["learner"] == learner and r["setting"] == setting and r["day_position"] == d] for d in range(n_days)]
            positions = np.arange(n_days) + (k - (len(settings) - 1) / 2) * width
            keep = [i for i, values in enumerate(data) if values]
            if not keep:
                continue
            parts = ax.boxplot([data[i] for i in keep], positions=positions[keep], widths=width * 0.9, patch_artist=True, showfliers=False)
            for box in parts["boxes"]:
                box.set_facecolor(SETTING_COLORS.get(setting, "grey"))
                box.set_alpha(0.75)
            ax.plot([], [], color=SETTING_COLORS.get(setting, "grey"), lw=6, alpha=0.75, label=setting)
        ax.set_xticks(range(n_days), [str(d + 1) for d in range(n_days)])
        ax.set_xlabel("day (position in the order)")
        ax.set_title(learner)
        ax.grid(axis="y", alpha=0.3)
    for row in axes:
        row[0].set_ylabel("balanced accuracy")
    axes.flat[0].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig


def paired_difference(rows: list[dict], a: str, b: str, setting: str = "incremental") -> dict[int, list[float]]:
    """``accuracy(a) - accuracy(b)`` per day position, paired on subject, order, day and repetition."""
    by_key: dict[tuple, dict[str, float]] = defaultdict(dict)
    for r in rows:
        if r["setting"] == setting and r["learner"] in (a, b):
            by_key[(r["subject"], r["order"], r["day_position"], r["test_repetition"])][r["learner"]] = r["accuracy"]
    out: dict[int, list[float]] = defaultdict(list)
    for (_, _, position, _), pair in by_key.items():
        if len(pair) == 2:
            out[position].append(pair[a] - pair[b])
    return dict(sorted(out.items()))


def difference_figure(diffs: dict[int, list[float]], a: str, b: str):
    fig = Figure(figsize=(5.5, 3.4))
    ax = fig.subplots()
    positions = list(diffs)
    ax.boxplot([diffs[p] for p in positions], positions=positions, patch_artist=True, showfliers=True)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xticks(positions, [str(p + 1) for p in positions])
    ax.set_xlabel("day (position in the order)")
    ax.set_ylabel(f"{a} - {b} (balanced accuracy)")
    ax.set_title(f"incremental {a} minus {b}", fontsize=10)
    fig.tight_layout()
    return fig


def prediction_time_figure(times_us: dict[str, float]):
    """Mean prediction time per window (batched, as measured during the run), log scale."""
    names = sorted(times_us, key=times_us.get)
    fig = Figure(figsize=(1.2 + 0.9 * len(names), 3.2))
    ax = fig.subplots()
    ax.bar(names, [times_us[n] for n in names], color="#4c72b0")
    ax.set_yscale("log")
    ax.set_ylabel("us per window (batched)")
    ax.set_title("prediction time per learner", fontsize=10)
    matplotlib.artist.setp(ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout()
    return fig


def gaussian_kpca(x: torch.Tensor, gamma: float, n_components: int = 2):
    """Kernel PCA with ``k(x, x') = exp(-gamma ||x - x'||^2)``, fitted on ``x: (n, d)``.

    Returns a function projecting new points ``(k, d) -> (k, n_components)``.
    """
    x = x.double()
    kernel = torch.exp(-gamma * torch.cdist(x, x).square())
    # double centering (I - 1/n) K (I - 1/n) as row, column and total means: O(n^2), not 4 n^3 products
    row_mean = kernel.mean(1, keepdim=True)
    centered = kernel - row_mean - kernel.mean(0, keepdim=True) + row_mean.mean()
    values, vectors = torch.linalg.eigh(centered)
    values, vectors = values.flip(0)[:n_components], vectors.flip(1)[:, :n_components]
    alphas = vectors / values.clamp_min(1e-12).sqrt()
    col_mean = kernel.mean(0)
    total_mean = kernel.mean()

    def project(z: torch.Tensor) -> torch.Tensor:
        k = torch.exp(-gamma * torch.cdist(z.double(), x).square())
        k = k - k.mean(1, keepdim=True) - col_mean[None, :] + total_mean
        return k @ alphas

    return project


def cap_sample(sample: dict, max_points: int) -> dict:
    """At most ``max_points`` rows of a kPCA sample, the same number from every day (evenly
    spaced, as the run subsampled them); a sample within the cap is returned as it is.

    Example:
        >>> s = {"features": torch.rand(12, 3), "labels": torch.zeros(12, dtype=torch.long), "days": torch.arange(3).repeat_interleave(4)}
        >>> capped = cap_sample(s, 6)
        >>> capped["days"].tolist(), cap_sample(s, 12) is s
        ([0, 0, 1, 1, 2, 2], True)
    """
    days = sample["days"]
    if days.numel() <= max_points:
        return sample
    ids = sorted(set(days.tolist()))
    per_day = max(1, max_points // len(ids))
    keep = []
    for day in ids:
        rows = torch.nonzero(days == day).flatten()
        keep.append(rows[torch.linspace(0, rows.numel() - 1, min(per_day, rows.numel())).round().long()])
    keep = torch.cat(keep)
    return {**sample, **{k: sample[k][keep] for k in ("features", "labels", "days")}}


def kpca_figure(sample: dict, gamma: float, class_names: list[str] | None, title: str):
    """2-D Gaussian-kernel PCA fitted on all days: one panel per day, plus all days by day."""
    x, labels, days = sample["features"], sample["labels"], sample["days"]
    project = gaussian_kpca(x, gamma)
    z = project(x).numpy()
    day_ids = sorted(set(days.tolist()))
    fig = Figure(figsize=(2.8 * (len(day_ids) + 1), 3.0))
    axes = fig.subplots(1, len(day_ids) + 1, sharex=True, sharey=True)
    cmap = matplotlib.colormaps["tab10"]
    for ax, day in zip(axes, day_ids):
        mask = (days == day).numpy()
        for c in sorted(set(labels[mask].tolist())):
            sel = mask & (labels.numpy() == c)
            name = class_names[c] if class_names and c < len(class_names) else str(c)
            ax.scatter(z[sel, 0], z[sel, 1], s=4, color=cmap(c % 10), label=name)
        ax.set_title(f"day {day + 1}", fontsize=9)
    for day in day_ids:
        sel = (days == day).numpy()
        axes[-1].scatter(z[sel, 0], z[sel, 1], s=3, color=matplotlib.colormaps["viridis"](day / max(1, len(day_ids) - 1)), label=f"day {day + 1}")
    axes[-1].set_title("all days (colour = day)", fontsize=9)
    axes[0].legend(fontsize=6, markerscale=2, loc="best")
    axes[-1].legend(fontsize=6, markerscale=2, loc="best")
    fig.suptitle(f"{title} - Gaussian kernel PCA, gamma = {gamma}", fontsize=10)
    fig.tight_layout()
    return fig


def read_csv(path) -> list[dict]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def selection_figure(rows: list[dict], title: str):
    """The validation surface of a stored search: a heat map (2 varying parameters) or a curve (1)."""
    from deltacl.loggers.tensorboard import selection_curve, selection_heatmap

    keys = list(rows[0])
    params = keys[keys.index("method") + 1 : keys.index("mean")]
    varying = [k for k in params if len({r[k] for r in rows}) > 1]
    chosen_row = next((r for r in rows if r["chosen"] == "True"), None)
    chosen = {k: float(chosen_row[k]) for k in varying} if chosen_row else {}
    if len(varying) == 2:
        a = sorted({float(r[varying[0]]) for r in rows})
        b = sorted({float(r[varying[1]]) for r in rows})
        values = np.full((len(a), len(b)), np.nan)
        for r in rows:
            values[a.index(float(r[varying[0]])), b.index(float(r[varying[1]]))] = float(r["score"])
        fig = selection_heatmap(a, b, values, varying, chosen)
    elif len(varying) == 1:
        pts = sorted((float(r[varying[0]]), float(r["score"])) for r in rows)
        fig = selection_curve([p[0] for p in pts], [p[1] for p in pts], varying[0], chosen)
    else:
        return None
    fig.axes[0].set_title(title, fontsize=9)
    return fig


def m_study_figure(rows: list[dict], title: str):
    """CV accuracy vs the number of random features M, with the exact Gaussian kernel as bound."""
    rf = sorted((int(float(r["n_features"])), float(r["mean"]), float(r["std"])) for r in rows if r["model"] != "kernel_rlsc")  # the learner's own rows
    kernel = next((float(r["mean"]) for r in rows if r["model"] == "kernel_rlsc"), None)
    fig = Figure(figsize=(4.8, 3.2))
    ax = fig.subplots()
    m, mean, std = (np.array(v) for v in zip(*rf))
    ax.errorbar(m, mean, yerr=std, fmt="o-", ms=3, capsize=2, label="RF-RLSC (CV mean +- std)")
    if kernel is not None:
        ax.axhline(kernel, color="black", ls="--", lw=0.8, label="exact Gaussian kernel")
    ax.set_xscale("log")
    ax.set_xlabel("M (random features)")
    ax.set_ylabel("CV balanced accuracy")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
