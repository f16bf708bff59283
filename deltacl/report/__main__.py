"""``python -m deltacl.report <run folder>... [--out DIR]``: figures and tables from stored results.

Reads ``results.csv``, ``summary.json`` and ``kpca/*.pt`` of every run folder given (or found
below a folder, e.g. a multirun sweep), merges them, and writes PNG figures, Markdown/CSV
tables and the same figures to TensorBoard under ``<out>/tensorboard``. Nothing is re-trained.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import torch

from deltacl.errors import DataFormatError, DeltaclError
from deltacl.learners import RFRLSC, RLSC
from deltacl.report import figures
from deltacl.report.results import load_results
from deltacl.report.stats import comparisons
from deltacl.tensorfile import load_tensors


def write_report(paths: list[str], out: Path, kpca_gamma: float = 0.05) -> list[Path]:
    """Write every figure and table the stored results allow; returns the files written."""
    results = load_results(paths)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    figs = {}
    per_day = results.per_day_rows()
    # figures are built lazily (name -> function) so that each one is closed before the next
    figs["accuracy_per_day"] = lambda: figures.per_day_boxplots(per_day, results.learners(), results.settings())
    if {RFRLSC.name, RLSC.name} <= set(results.learners()):
        diffs = figures.paired_difference(per_day, RFRLSC.name, RLSC.name)
        if diffs:
            figs[f"{RFRLSC.name}_minus_{RLSC.name}"] = lambda: figures.difference_figure(diffs, RFRLSC.name, RLSC.name)
    times = prediction_times(results.summaries)
    if times:
        figs["prediction_time"] = lambda: figures.prediction_time_figure(times)
    for run in results.runs:
        for sample_path in sorted((run / "kpca").glob("*.pt")):
            name = f"kpca_{sample_path.stem}"
            if name not in figs:
                figs[name] = lambda p=sample_path: kpca(p, kpca_gamma)
    for run in results.runs:
        for csv_path in sorted((run / "selection").glob("*.csv")):
            rows = figures.read_csv(csv_path)
            if not rows:
                continue
            if csv_path.stem.endswith("__m_study"):
                figs[f"m_study_{csv_path.stem[: -len('__m_study')]}"] = lambda r=rows, t=csv_path.stem: figures.m_study_figure(r, t)
            else:
                figs[f"selection_{csv_path.stem}"] = lambda r=rows, t=csv_path.stem: figures.selection_figure(r, t)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(out / "tensorboard"))
    for name, build in figs.items():
        fig = build()
        if fig is None:  # e.g. a search with nothing varying
            continue
        path = out / f"{name}.png"
        fig.savefig(path, dpi=130)
        writer.add_figure(f"report/{name}", fig, close=True)
        written.append(path)
    writer.close()
    written += write_tables(results, out)
    return written


KPCA_SAMPLE = "a kpca sample written by a run (features (n, d), labels (n,), days (n,))"


def kpca(sample_path: Path, gamma: float):
    sample = read_kpca_sample(sample_path)
    return figures.kpca_figure(sample, gamma, sample.get("class_names"), f"subject {sample_path.stem}")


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
    import json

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


def write_csv(path: Path, rows: list[dict], fields: list[str] | None = None) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields or list(rows[0]), restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_markdown(path: Path, header: str, lines: list[str]) -> Path:
    columns = header.count("|") - 1
    path.write_text("\n".join([header, "|" + " --- |" * columns, *lines]) + "\n")
    return path


def write_tables(results, out: Path) -> list[Path]:
    written = []
    hyper = hyperparameter_table(results.runs)
    if hyper:
        written.append(write_csv(out / "hyperparameters.csv", hyper))
        lines = [f"| {h['learner']} | {h['subject']} | {h['parameter']} | {h['median']:.4g} | {h['min']:.4g} .. {h['max']:.4g} | {h['n_first_days']} |" for h in hyper]
        written.append(write_markdown(out / "hyperparameters.md", "| learner | subject | parameter | chosen: median over first days | range | first days |", lines))
    stats = comparisons(results.rows)
    if stats:
        written.append(write_csv(out / "statistics.csv", stats, ["comparison", "n", "median_difference", "statistic", "p_value", "effect_size", "note"]))
        lines = [f"| {r['comparison']} | {r['n']} | {r['median_difference']:+.4f} | {r['statistic']:.1f} | {r['p_value']:.3g} | {r['effect_size']:+.2f} |" for r in stats]
        written.append(write_markdown(out / "statistics.md", "| comparison | n | median diff | W | p | effect size (rank-biserial) |", lines))
    written.append(write_csv(out / "accuracy_per_day.csv", per_day_table_rows(results)))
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
    args = parser.parse_args(argv)
    out = Path(args.out) if args.out else Path(args.runs[0]) / "report"
    try:
        written = write_report(args.runs, out, args.kpca_gamma)
    except DeltaclError as exc:
        print(f"deltacl.report: error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
