"""TensorBoard logging of a days study: accuracy per day, the accuracy matrix, hparams.

Tags: ``accuracy/<learner>/<setting>/<subject>/<order>`` with the day position as step;
``matrix/<learner>/<setting>/<subject>/<order>`` is a heat-map image of ``R[i, j]`` (viridis,
one square per cell, white = not evaluated) and the same tag under the text plugin holds the
values as a Markdown table; the hparams plugin gets the learner's hyperparameters with ACC,
BWT and FWT per setting. Built from ``conf/logger/tensorboard.yaml`` (see :mod:`deltacl.loggers`).

The matrix image is drawn with numpy, not matplotlib: importing matplotlib and drawing one
figure per stream cost ~0.6 s + ~0.5 s per stream, most of a short run's time. The
model-selection figures (heat maps with log axes) are matplotlib
:class:`~matplotlib.figure.Figure` objects, imported only when a selection is logged; the
process's matplotlib backend is never changed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deltacl.loggers.base import Logger
from deltacl.metrics import AccuracyMatrix

#: viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's table), interpolated linearly in between
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64)


def matrix_image(values: np.ndarray, cell: int = 24) -> np.ndarray:
    """``values: (t, t)`` accuracies in [0, 1] (NaN = not evaluated) -> ``(t*cell, t*cell, 3)``
    uint8 RGB: row i = trained through day i, column j = tested on day j.

    >>> image = matrix_image(np.array([[1.0, np.nan], [0.0, 0.5]]), cell=2)
    >>> image.shape, image[0, 0].tolist(), image[0, 2].tolist(), image[2, 0].tolist(), image[2, 2].tolist()
    ((4, 4, 3), [253, 231, 37], [255, 255, 255], [68, 1, 84], [33, 145, 140])
    """
    v = np.asarray(values, dtype=np.float64)
    missing = ~np.isfinite(v)
    position = np.clip(np.nan_to_num(v), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    low = np.minimum(np.floor(position).astype(int), len(_VIRIDIS) - 2)
    frac = (position - low)[..., None]
    rgb = _VIRIDIS[low] * (1.0 - frac) + _VIRIDIS[low + 1] * frac
    rgb[missing] = 255.0
    return np.repeat(np.repeat(np.rint(rgb).astype(np.uint8), cell, axis=0), cell, axis=1)


def matrix_markdown(values: np.ndarray, day_labels: list[str]) -> str:
    """The accuracy matrix as a Markdown table (``-``: not evaluated).

    >>> print(matrix_markdown(np.array([[0.91, np.nan], [0.8, 0.75]]), ["1", "2"]))
    | trained through \\ tested on | 1 | 2 |
    | --- | --- | --- |
    | 1 | 0.910 | - |
    | 2 | 0.800 | 0.750 |
    """
    lines = ["| trained through \\ tested on | " + " | ".join(day_labels) + " |", "| --- |" + " --- |" * len(day_labels)]
    for label, row in zip(day_labels, np.asarray(values, dtype=np.float64)):
        lines.append(f"| {label} | " + " | ".join(f"{v:.3f}" if np.isfinite(v) else "-" for v in row) + " |")
    return "\n".join(lines)


def selection_heatmap(rows, cols, values, names, chosen):
    """CV score (mean - 2 std) over a 2-D grid, log axes, the choice marked."""
    from matplotlib.figure import Figure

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
    from matplotlib.figure import Figure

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
        self._writer.add_image(f"matrix/{tag}", matrix_image(matrix.values), dataformats="HWC")
        self._writer.add_text(f"matrix/{tag}", matrix_markdown(matrix.values, labels))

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
