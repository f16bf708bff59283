"""Rendering the report's figures: independent jobs, serially or in a process pool.

A :class:`FigureJob` names a module-level function and plain arguments (rows, tensors), so it
can be sent to another process; :func:`render` builds the figure, writes ``<out>/<name>.png``
through matplotlib's Agg canvas and returns the PNG bytes, which the parent writes into
TensorBoard as they are (:class:`PngImages`: no second rendering). :func:`render_all` keeps
the jobs' order, so a parallel report writes the same files, with the same bytes, as a serial one.

TensorBoard from the PNG bytes, by measurement (25-subject sweep, 103 figures, busy 2 cores):
0.8-1.4 s for all images, where ``SummaryWriter.add_figure`` drew every figure a second time
(~0.25 s each, ~+40 % of the figures' time); so the images stay on by default.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp())
    >>> jobs = [FigureJob("times", "prediction_time", "prediction_time_figure", ({"rlsc": 11.0, "knn": 80.0},))]
    >>> [(r.name, r.kind, r.png[:4]) for r in render_all(jobs, out, workers=1)]
    [('times', 'prediction_time', b'\\x89PNG')]
    >>> (out / "times.png").is_file()
    True
"""

from __future__ import annotations

import multiprocessing
import os
import struct
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DPI = 130
START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


@dataclass(frozen=True)
class FigureJob:
    """One figure: ``name`` (the file stem), ``kind`` (what the timings group it under) and
    ``deltacl.report.figures.<function>(*args)``, which returns a Figure or ``None`` (nothing to draw)."""

    name: str
    kind: str
    function: str
    args: tuple[Any, ...]


@dataclass(frozen=True)
class Rendered:
    """What :func:`render` did: the PNG bytes (``None``: nothing drawn) and the seconds spent."""

    name: str
    kind: str
    png: bytes | None
    seconds: float


def render(job: FigureJob, out: Path) -> Rendered:
    """Build ``job``'s figure and write ``out/<name>.png`` (``dpi=130``)."""
    import io

    from deltacl.report import figures

    start = time.perf_counter()
    fig = getattr(figures, job.function)(*job.args)
    if fig is None:  # e.g. a search with nothing varying
        return Rendered(job.name, job.kind, None, time.perf_counter() - start)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    png = buffer.getvalue()
    (Path(out) / f"{job.name}.png").write_bytes(png)
    return Rendered(job.name, job.kind, png, time.perf_counter() - start)


def default_workers() -> int:
    """One worker per idle core: the cores this process may use (``sched_getaffinity`` where
    there is one) less the 1-minute load average, at least 1.

    Measured on 2 cores busy with other work (load 1.5-7.6): the pool gained nothing or lost
    (25-subject report, 2 workers vs 1: 50.1 / 47.0 s vs 67.4 / 47.0 s alternating; 74.5 vs
    43.4 s at load 6-7.6), because the other work already holds the cores.
    """
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    busy = int(os.getloadavg()[0]) if hasattr(os, "getloadavg") else 0
    return max(1, cores - busy)


def pool_size(workers: int | None, n_jobs: int) -> int:
    """Processes for ``n_jobs`` figures: ``workers`` (``None``: one per idle core), at most one per job.

    Example:
        >>> pool_size(4, 2), pool_size(1, 100), pool_size(3, 0)
        (2, 1, 1)
    """
    return max(1, min(default_workers() if workers is None else workers, n_jobs))


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)  # the workers share the cores: one thread each (kernel PCA)


def render_all(jobs: list[FigureJob], out: Path, workers: int | None = None) -> list[Rendered]:
    """Render every job, in order; ``workers > 1`` uses a process pool.

    The workers are forked where the platform can (Linux: no re-import of torch and matplotlib,
    and no re-run of the caller's ``__main__``, which ``spawn`` needs guarded), each with one
    torch thread (as DataLoader workers: no OpenMP pool inherited across the fork)."""
    workers = pool_size(workers, len(jobs))
    if workers == 1:
        return [render(job, out) for job in jobs]
    # the costly jobs first (kernel PCA), so no worker is left with one at the end
    order = sorted(range(len(jobs)), key=lambda i: jobs[i].kind != "kpca")
    done: dict[int, Rendered] = {}
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(START_METHOD), initializer=_one_thread) as pool:
        for i, result in zip(order, pool.map(render, [jobs[i] for i in order], [out] * len(order))):
            done[i] = result
    return [done[i] for i in range(len(jobs))]


def png_size(png: bytes) -> tuple[int, int]:
    """``(width, height)`` from a PNG's IHDR chunk."""
    return struct.unpack(">II", png[16:24])


class PngImages:
    """TensorBoard images written from encoded PNG bytes (what :func:`render` returns).

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> png = render(FigureJob("t", "prediction_time", "prediction_time_figure", ({"rlsc": 1.0},)), Path(tempfile.mkdtemp())).png
        >>> folder = tempfile.mkdtemp()
        >>> with PngImages(folder) as images:
        ...     images.add("report/t", png)
        >>> len(list(Path(folder).glob("events.out.tfevents.*")))
        1
    """

    def __init__(self, log_dir: str | Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(log_dir=str(log_dir))

    def add(self, tag: str, png: bytes) -> None:
        from tensorboard.compat.proto.summary_pb2 import Summary

        width, height = png_size(png)
        image = Summary.Image(height=height, width=width, colorspace=4, encoded_image_string=png)  # RGBA, as Agg writes
        self.writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]))

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> "PngImages":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
