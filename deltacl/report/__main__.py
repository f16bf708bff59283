"""``python -m deltacl.report <run folder>... [--out DIR]``: figures and tables from stored results.

Reads ``results.csv``, ``summary.json``, ``kpca/*.pt`` and ``selection/`` of every run folder
given (or found below a folder, e.g. a multirun sweep), merges them, and writes PNG figures,
Markdown/CSV tables and the same figures to TensorBoard under ``<out>/tensorboard``. Nothing
is re-trained. The figures are independent and rendered by a pool of processes (``--workers``,
default: one per idle core, i.e. the cores less the load average); the validation surface of every (subject, first day) search is drawn
only with ``--selection-figures`` (hundreds of figures on a large sweep).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from deltacl.errors import DataFormatError, DeltaclError
from deltacl.learners import RFRLSC, RLSC
from deltacl.report import adaptation, figures
from deltacl.report.budget import write_budget_report
from deltacl.report.files import write_csv, write_markdown
from deltacl.report.prequential import write_prequential
from deltacl.report.render import FigureJob, PngImages, pool_size, render_all
from deltacl.report.recency import write_recency
from deltacl.report.results import load_results
from deltacl.report.stats import comparisons
from deltacl.tensorfile import load_tensors

#: kPCA points per figure at most (the same number from every day): the eigendecomposition
#: costs n^3 (1200 points ~1 s, 2400 ~4-8 s); a run stores up to 400 windows per day
KPCA_MAX_POINTS = 1200


@dataclass
class ReportLog:
    """Where the report's time went: ``steps``: step -> ``[count, seconds]`` in the order they
    ran (``--timings FILE`` writes it as JSON), and the selection figures left out."""

    steps: dict[str, list] = field(default_factory=dict)
    selection_figures_skipped: int = 0

    def add(self, step: str, seconds: float, count: int = 1) -> None:
        entry = self.steps.setdefault(step, [0, 0.0])
        entry[0] += count
        entry[1] += seconds


def write_report(
    paths: list[str],
    out: Path,
    kpca_gamma: float = 0.05,
    *,
    selection_figures: bool = False,
    workers: int | None = None,
    tensorboard: bool = True,
    kpca_max_points: int = KPCA_MAX_POINTS,
    log: ReportLog | None = None,
) -> list[Path]:
    """Write every figure and table the stored results allow; returns the files written.

    ``selection_figures``: also one validation-surface figure per stored search; ``workers``:
    processes rendering figures (``None``: one per idle core, 1: in this process); ``tensorboard``:
    the figures also as TensorBoard images (the PNG bytes, not rendered again).
    """
    log = ReportLog() if log is None else log
    clock = time.perf_counter()
    results = load_results(paths)
    log.add("load results.csv + summaries", time.perf_counter() - clock)
    out.mkdir(parents=True, exist_ok=True)
    clock = time.perf_counter()
    jobs, skipped = plan_figures(results, kpca_gamma, kpca_max_points, selection_figures)
    log.add("read kpca samples + selection tables", time.perf_counter() - clock)
    log.selection_figures_skipped += skipped
    workers = pool_size(workers, len(jobs))
    clock = time.perf_counter()
    rendered = render_all(jobs, out, workers)
    log.add(f"figures (wall, {workers} process{'es' if workers > 1 else ''})", time.perf_counter() - clock, len(jobs))
    for r in rendered:
        log.add(f"  figure: {r.kind}", r.seconds)
    written = [out / f"{r.name}.png" for r in rendered if r.png is not None]
    if tensorboard:
        clock = time.perf_counter()
        with PngImages(out / "tensorboard") as images:
            for r in rendered:
                if r.png is not None:
                    images.add(f"report/{r.name}", r.png)
        log.add("tensorboard images", time.perf_counter() - clock, len(written))
    clock = time.perf_counter()
    tables = write_tables(results, out)
    tables += write_recency(results.columns, out)  # only when the forgetting factor or memory_days varies
    tables += write_prequential(results, out)  # the prequential setting's curves and table, when the rows hold it
    log.add("tables", time.perf_counter() - clock, len(tables))
    return written + tables


def plan_figures(results, kpca_gamma: float, kpca_max_points: int, selection_figures: bool) -> tuple[list[FigureJob], int]:
    """The figure jobs, every input read and checked here (a worker only draws), and the
    number of selection figures left out (``selection_figures=False``)."""
    jobs: dict[str, FigureJob] = {}
    per_day = results.per_day_rows()
    jobs["accuracy_per_day"] = FigureJob("accuracy_per_day", "accuracy_per_day", "per_day_boxplots", (per_day, results.learners(), results.settings()))
    if {RFRLSC.name, RLSC.name} <= set(results.learners()):
        diffs = figures.paired_difference(per_day, RFRLSC.name, RLSC.name)
        if diffs:
            name = f"{RFRLSC.name}_minus_{RLSC.name}"
            jobs[name] = FigureJob(name, "paired_difference", "difference_figure", (diffs, RFRLSC.name, RLSC.name))
    times = prediction_times(results.summaries)
    if times:
        jobs["prediction_time"] = FigureJob("prediction_time", "prediction_time", "prediction_time_figure", (times,))
    for run in results.runs:
        for sample_path in sorted((run / "kpca").glob("*.pt")):
            name = f"kpca_{sample_path.stem}"
            if name not in jobs:
                sample = figures.cap_sample(read_kpca_sample(sample_path), kpca_max_points)
                jobs[name] = FigureJob(name, "kpca", "kpca_figure", (sample, kpca_gamma, sample.get("class_names"), f"subject {sample_path.stem}"))
    skipped = 0
    for run in results.runs:
        for csv_path in sorted((run / "selection").glob("*.csv")):
            if csv_path.stem.endswith("__m_study"):
                rows = figures.read_csv(csv_path)
                if rows:
                    name = f"m_study_{csv_path.stem[: -len('__m_study')]}"
                    jobs[name] = FigureJob(name, "m_study", "m_study_figure", (rows, csv_path.stem))
            elif not selection_figures:
                skipped += 1
            else:
                rows = figures.read_csv(csv_path)
                if rows:
                    jobs[f"selection_{csv_path.stem}"] = FigureJob(f"selection_{csv_path.stem}", "selection", "selection_figure", (rows, csv_path.stem))
    return list(jobs.values()), skipped


def kpca(sample_path: Path, gamma: float, max_points: int = KPCA_MAX_POINTS):
    """The kPCA figure of one stored sample (read and checked by :func:`read_kpca_sample`)."""
    sample = figures.cap_sample(read_kpca_sample(sample_path), max_points)
    return figures.kpca_figure(sample, gamma, sample.get("class_names"), f"subject {sample_path.stem}")


KPCA_SAMPLE = "a kpca sample written by a run (features (n, d), labels (n,), days (n,))"


def read_kpca_sample(path: Path) -> dict:
    """A run's ``kpca/<subject>.pt``, checked: finite ``features (n, d)``, integer ``labels`` and
    ``days (n,)``, optional ``class_names``; anything else is one DataFormatError naming the file."""
    sample = load_tensors(path, KPCA_SAMPLE)
    if not isinstance(sample, dict):
        raise DataFormatError(path, "file", KPCA_SAMPLE, type(sample).__name__)
    x = sample.get("features")
    if not isinstance(x, torch.Tensor) or x.dim() != 2 or x.shape[0] < 2 or not x.is_floating_point() or not bool(torch.isfinite(x).all()):
        raise DataFormatError(path, "features", "a finite (n >= 2, d) float tensor", _describe(x))
    for key in ("labels", "days"):
        v = sample.get(key)
        if not isinstance(v, torch.Tensor) or v.shape != (x.shape[0],) or v.is_floating_point() or v.is_complex() or v.dtype == torch.bool or (v.numel() and int(v.min()) < 0):
            raise DataFormatError(path, key, f"({x.shape[0]},) non-negative integers, one per feature row", _describe(v))
    names = sample.get("class_names")
    if names is not None and (not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names)):
        raise DataFormatError(path, "class_names", "a list of class names", names)
    return sample


def _describe(value) -> str:
    if isinstance(value, torch.Tensor):
        return f"{str(value.dtype).replace('torch.', '')} {tuple(value.shape)}"
    return "missing" if value is None else type(value).__name__


def prediction_times(summaries: list[dict]) -> dict[str, float]:
    """Mean us per predicted window for each learner, from the runs' recorded timings."""
    totals: dict[str, list[float]] = {}
    for s in summaries:
        seconds = sum(t.get("predict_s", 0.0) for t in s.get("timings", {}).values())
        windows = sum(t.get("predicted_windows", 0) for t in s.get("timings", {}).values())
        if windows:
            totals.setdefault(s["learner"], []).append(1e6 * seconds / windows)
    return {k: sum(v) / len(v) for k, v in totals.items()}


def hyperparameter_table(runs: list[Path]) -> list[dict]:
    """Chosen values, median and range over the first days of each (learner, subject)."""
    import numpy as np

    chosen: dict[tuple[str, str, str], list[float]] = {}
    for run in runs:
        for path in sorted((run / "selection").glob("*.json")):
            record = json.loads(path.read_text())
            for name, value in record["chosen"].items():
                chosen.setdefault((record["learner"], record["subject"], name), []).append(float(value))
    # median and range: grids of lambda, gamma and C are log-spaced, where a mean +- std says little
    return [
        {"learner": l, "subject": s, "parameter": p, "median": float(np.median(v)), "min": float(np.min(v)), "max": float(np.max(v)), "n_first_days": len(v)}
        for (l, s, p), v in sorted(chosen.items())
    ]


def write_tables(results, out: Path) -> list[Path]:
    written = []
    hyper = hyperparameter_table(results.runs)
    if hyper:
        written.append(write_csv(out / "hyperparameters.csv", hyper))
        lines = [f"| {h['learner']} | {h['subject']} | {h['parameter']} | {h['median']:.4g} | {h['min']:.4g} .. {h['max']:.4g} | {h['n_first_days']} |" for h in hyper]
        written.append(write_markdown(out / "hyperparameters.md", "| learner | subject | parameter | chosen: median over first days | range | first days |", lines))
    stats = comparisons(results.per_day_rows())  # the streams' means use the R[j, j] rows only
    if stats:
        written.append(write_csv(out / "statistics.csv", stats, ["comparison", "n", "median_difference", "statistic", "p_value", "effect_size", "note"]))
        lines = [f"| {r['comparison']} | {r['n']} | {r['median_difference']:+.4f} | {r['statistic']:.1f} | {r['p_value']:.3g} | {r['effect_size']:+.2f} |" for r in stats]
        written.append(write_markdown(out / "statistics.md", "| comparison | n | median diff | W | p | effect size (rank-biserial) |", lines))
    written.append(write_csv(out / "accuracy_per_day.csv", per_day_table_rows(results)))
    written.extend(write_budget_report(results, out))  # the calibration budget study, when the rows hold one
    if adaptation.holds_study(results.settings()):  # renormalize / self_training rows: the label-free adaptation study
        written.extend(adaptation.write_adaptation_report(results.per_day_rows(), out, f"label-free adaptation - subject(s) {', '.join(sorted(set(results.columns['subject'])))}"))
    return written


def per_day_table_rows(results) -> list[dict]:
    import numpy as np

    """Accuracy per (learner, setting, day_position): over every real day at that position
    (``day = "all"``) and for each real day. Both indices are 0-based, as in results.csv
    (position 0 is the training day of each order)."""
    cells: dict[tuple, list[float]] = {}
    for r in results.per_day_rows():
        for day in ("all", int(r["day"])):
            cells.setdefault((r["learner"], r["setting"], int(r["day_position"]), day), []).append(r["accuracy"])
    return [
        {"learner": l, "setting": s, "day_position": p, "day": d, "mean": float(np.mean(v)), "std": float(np.std(v)), "n": len(v)}
        for (l, s, p, d), v in sorted(cells.items(), key=lambda item: (*item[0][:3], -1 if item[0][3] == "all" else item[0][3]))
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deltacl.report", description=__doc__)
    parser.add_argument("runs", nargs="+", help="run folders, or folders holding run folders (a multirun sweep)")
    parser.add_argument("--out", default=None, help="output folder (default: <first run>/report)")
    parser.add_argument("--kpca-gamma", type=float, default=0.05, help="Gaussian kernel width of the KPCA panels")
    parser.add_argument("--kpca-max-points", type=int, default=KPCA_MAX_POINTS, help=f"points per KPCA figure at most, the same number per day (default {KPCA_MAX_POINTS})")
    parser.add_argument("--selection-figures", action="store_true", help="also draw the validation surface of every stored search (one figure per subject, first day and learner; off by default)")
    parser.add_argument("--workers", type=int, default=None, help="processes rendering figures (default: one per idle core = cores - 1-min load average, at least 1; 1: no pool)")
    parser.add_argument("--no-tensorboard", action="store_true", help="skip the TensorBoard copy of the figures")
    parser.add_argument("--timings", default=None, metavar="FILE", help="write where the time went (JSON: step -> [count, seconds])")
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be >= 1")
    if args.kpca_max_points < 2:
        parser.error("--kpca-max-points must be >= 2")
    out = Path(args.out) if args.out else Path(args.runs[0]) / "report"
    log = ReportLog()
    start = time.perf_counter()
    try:
        written = write_report(
            args.runs, out, args.kpca_gamma, selection_figures=args.selection_figures, workers=args.workers,
            tensorboard=not args.no_tensorboard, kpca_max_points=args.kpca_max_points, log=log,
        )
    except DeltaclError as exc:
        print(f"deltacl.report: error: {exc}", file=sys.stderr)
        return 2
    log.add("total (in write_report)", time.perf_counter() - start)
    for path in written:
        print(path)
    if log.selection_figures_skipped:
        print(f"deltacl.report: {log.selection_figures_skipped} selection figures not drawn (one per stored search; --selection-figures draws them)", file=sys.stderr)
    if args.timings:
        Path(args.timings).write_text(json.dumps(log.steps, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
