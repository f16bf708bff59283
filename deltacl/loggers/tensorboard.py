"""TensorBoard logging of a days study: accuracy per day, the accuracy matrix, hparams.

Tags: ``accuracy/<learner>/<setting>/<subject>/<order>`` with the day position as step;
``matrix/<learner>/<setting>/<subject>/<order>`` is a heat-map figure of ``R[i, j]``; the
hparams plugin gets the learner's hyperparameters with ACC, BWT and FWT per setting.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from deltacl.metrics import AccuracyMatrix  # noqa: E402


def matrix_figure(matrix: AccuracyMatrix, day_labels: list[str], title: str):
    """A matplotlib heat map of the accuracy matrix (rows: trained through; columns: tested on)."""
    t = matrix.n_experiences
    fig, ax = plt.subplots(figsize=(1.0 + 0.7 * t, 0.8 + 0.6 * t))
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


class TensorBoardLogger:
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

    def log_hparams(self, hparams: dict, metrics: dict[str, float]) -> None:
        if self._writer is None:
            return
        clean = {k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in hparams.items()}
        self._writer.add_hparams(clean, metrics, run_name="hparams")

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
