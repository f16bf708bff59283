"""TensorBoard logging of a days study: accuracy per day, the accuracy matrix, hparams.

Tags: ``accuracy/<learner>/<setting>/<subject>/<order>`` with the day position as step;
``matrix/<learner>/<setting>/<subject>/<order>`` is a heat-map figure of ``R[i, j]``; the
hparams plugin gets the learner's hyperparameters with ACC, BWT and FWT per setting.
Built from ``conf/logger/tensorboard.yaml`` (see :mod:`deltacl.loggers`). The figures are
plain :class:`matplotlib.figure.Figure` objects (TensorBoard renders them with the Agg
canvas): the process's matplotlib backend is never changed.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from deltacl.loggers.base import Logger
from deltacl.metrics import AccuracyMatrix


def matrix_figure(matrix: AccuracyMatrix, day_labels: list[str], title: str):
    """A matplotlib heat map of the accuracy matrix (rows: trained through; columns: tested on)."""
    t = matrix.n_experiences
    fig = Figure(figsize=(1.0 + 0.7 * t, 0.8 + 0.6 * t))
    ax = fig.subplots()
    image = ax.imshow(matrix.values, vmin=0.0, vmax=1.0, cmap="viridis")
    for i in range(t):
        for j in range(t):
            value = matrix.values[i, j]
            if value != value:  # not evaluated
                continue
            ax.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=8, color="white" if value < 0.6 else "black")
    ax.set_xticks(range(t), day_labels)
    ax.set_yticks(range(t), day_labels)
    ax.set_xlabel("tested on day")
    ax.set_ylabel("trained through day")
    ax.set_title(title, fontsize=9)
    fig.colorbar(image, ax=ax, fraction=0.046)
    fig.tight_layout()
    return fig


def selection_heatmap(rows, cols, values, names, chosen):
    """CV score (mean - 2 std) over a 2-D grid, log axes, the choice marked."""
    import numpy as np

    fig = Figure(figsize=(5.2, 4.2))
    ax = fig.subplots()
    image = ax.pcolormesh(np.asarray(cols, float), np.asarray(rows, float), values, shading="nearest", cmap="viridis")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(names[1])
    ax.set_ylabel(names[0])
    if chosen:
        ax.plot([chosen[names[1]]], [chosen[names[0]]], "r*", ms=12, label="chosen")
        ax.legend(loc="lower left", fontsize=8)
    fig.colorbar(image, ax=ax, label="CV score (mean - 2 std)")
    fig.tight_layout()
    return fig


def selection_curve(axis, values, name, chosen):
    fig = Figure(figsize=(4.8, 3.2))
    ax = fig.subplots()
    ax.plot(axis, values, "o-", ms=3)
    if name in ("lam", "gamma", "C"):
        ax.set_xscale("log")
    if chosen:
        ax.axvline(chosen[name], color="red", lw=0.8)
    ax.set_xlabel(name)
    ax.set_ylabel("CV score (mean - 2 std)")
    fig.tight_layout()
    return fig


class TensorBoardLogger(Logger):
    """Writes event files under ``<run_dir>/tensorboard``; ``enabled=False`` writes nothing."""

    def __init__(self, run_dir: str | Path, enabled: bool = True) -> None:
        self.enabled = enabled
        self.log_dir = Path(run_dir) / "tensorboard"
        self._writer = None
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.log_dir))

    def log_stream(self, learner: str, setting: str, subject: str, order: str, matrix: AccuracyMatrix, days: list[int]) -> None:
        if self._writer is None:
            return
        tag = f"{learner}/{setting}/{subject}/{order}"
        for position, value in enumerate(matrix.per_day):
            self._writer.add_scalar(f"accuracy/{tag}", float(value), global_step=position)
        labels = [str(d + 1) for d in days]
        self._writer.add_figure(f"matrix/{tag}", matrix_figure(matrix, labels, f"{learner} {setting} {subject} order {order}"), close=True)

    def log_selection(self, tag: str, result) -> None:
        """Model-selection record: a heat map for 2-D grids (lambda x gamma, C x gamma), curves for 1-D ones."""
        if self._writer is None or not result.rows:
            return
        varying = [k for k, v in result.grid.items() if len(v) > 1]
        if len(varying) == 2:
            rows, cols, values = result.heatmap(*varying)
            self._writer.add_figure(f"selection/{tag}", selection_heatmap(rows, cols, values, varying, result.chosen), close=True)
        elif len(varying) == 1:
            axis, values = result.curve(varying[0])
            for x, y in zip(axis, values):
                self._writer.add_scalar(f"selection/{tag}/{varying[0]}", float(y), global_step=int(x) if float(x).is_integer() else 0)
            self._writer.add_figure(f"selection/{tag}", selection_curve(axis, values, varying[0], result.chosen), close=True)

    def log_hparams(self, hparams: dict, metrics: dict[str, float]) -> None:
        if self._writer is None:
            return
        clean = {k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in hparams.items()}
        self._writer.add_hparams(clean, metrics, run_name="hparams")

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
