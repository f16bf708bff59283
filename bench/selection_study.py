"""Which fold rule and tie rule pick hyperparameters that hold on *later* days?

Model selection only sees the first day's calibration split (SPEC §5), but what matters is
the accuracy on the days that follow. For every data source, learner (RLSC and RF-RLSC with
and without the bias feature), fold rule (``segments``, ``blocks``) and tie rule
(``squared_error``, ``margin``, ``simplicity``, ``least_regularized``) this runs the real
study pieces: the configured signal chain and normalization, one search per first day
(``selection=fast`` or ``paper`` grids and fold count), then batch and incremental streams
over the day orders that start on that day. Reported per row: the later-day accuracy
(mean of the diagonal ``R[j, j]``, ``j >= 1``, over the orders) for batch and incremental,
how often the search saturated (best score 1.0), the median number of grid points tied
with the winner, and the chosen values (median and range over the first days).

The search runs once per (learner, fold rule, first day); each tie rule then chooses from
the same scored grid. Orders: all permutations up to 4 days; with more days the rotations
(every day first once, then the others in chronological order).

``python -m bench selection_study [--data synthetic flexemg] [--learners rlsc rf_rlsc knn]
[--selection fast|paper] [--out FILE.csv]``; ``--quick``: RLSC-family only, fast grids.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import get_class, instantiate

from deltacl.app import config_dir
from deltacl.scenarios.days import DaysScenario
from deltacl.scenarios.experiences import DaySplits, experiences_for_order
from deltacl.scenarios.store import StreamFacts
from deltacl.scenarios.study import base_params, build_study
from deltacl.selection.search import TIE_BREAKS, choose
from deltacl.selection.folds import FOLD_RULES

DATA = {"synthetic": ["dataset=synthetic"], "flexemg": ["dataset=flexemg", "dataset.root=" + str(Path(__file__).resolve().parents[1].parent / "shared/data/flexemg")]}
#: (label, extra overrides) per learner config: the intercept is studied for the RLSC family
VARIANTS = {
    "rlsc": [("rlsc +bias", {"fit_intercept": True}), ("rlsc no bias", {"fit_intercept": False})],
    "rf_rlsc": [("rf_rlsc no bias", {"fit_intercept": False}), ("rf_rlsc +bias", {"fit_intercept": True})],
}


def load_days(data: str, selection: str):
    """The study (built and checked from the config), calibration/test splits of every subject's days, computed once."""
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        built = build_study(compose(config_name="config", overrides=[*DATA[data], f"selection={selection}", "+scenario=days"]))
    dataset, chain = built.make_dataset(), built.chain
    subjects = {}
    for subject in dataset.subjects():
        recordings = dataset.load_subject(subject)
        n_classes = recordings[0].n_classes
        subjects[subject] = (n_classes, [DaySplits.from_windows(chain.features(r), built.scenario.calibration_repetitions, n_classes) for r in recordings])
    return built, subjects


def day_orders(n_days: int) -> list[tuple[int, ...]]:
    if n_days <= 4:
        return list(itertools.permutations(range(n_days)))
    return [(first, *[d for d in range(n_days) if d != first]) for first in range(n_days)]


def later_day_accuracy(experiences, orders, setting, factory, n_classes) -> list[float]:
    """Mean diagonal accuracy over positions >= 1, one value per order."""
    scenario = DaysScenario(orders=[list(o) for o in orders], settings=[setting], evaluate="summary")
    facts = StreamFacts("-", "-", n_classes, "-", "-", 0.0, 0.0, 0)  # only the matrices are used
    return [float(np.mean(r.matrix.per_day[1:])) for r in scenario.run_orders(experiences, orders, setting, factory, facts)]


def study(data: str, learners: list[str], selection: str) -> list[dict]:
    built, subjects = load_days(data, selection)
    sel_cfg = built.config.selection
    norm_source = built.norm_source
    rows = []
    for learner in learners:
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            lcfg = compose(config_name="config", overrides=[f"learner={learner}"]).learner
        for label, extra in VARIANTS.get(learner, [(learner, {})]):
            cls = get_class(lcfg._target_)
            base = {**base_params(lcfg), **extra}
            for fold_rule in FOLD_RULES:
                sel = instantiate(sel_cfg, folds=fold_rule)
                acc = {(t, s): [] for t in TIE_BREAKS for s in ("batch", "incremental")}
                chosen = {t: [] for t in TIE_BREAKS}
                saturated, tied, started = [], [], time.perf_counter()
                for subject, (n_classes, days) in subjects.items():
                    orders = day_orders(len(days))
                    for first in sorted({o[0] for o in orders}):
                        group = [o for o in orders if o[0] == first]
                        experiences = {e.day: e for e in experiences_for_order(days, group[0], norm_source)}
                        cal = experiences[first].calibration
                        result = sel.select(cls, base, cal.x, cal.y, cal.repetitions)
                        if not result.rows:
                            continue
                        saturated.append(result.best.score >= 1.0 - 1e-12)
                        tied.append(result.n_tied)
                        done: dict[tuple, dict[str, list[float]]] = {}
                        for tie in TIE_BREAKS:
                            params = {**base, **result.rows[choose(cls, result.rows, sel.tie_tol, tie)].params}
                            key = tuple(sorted(params.items()))
                            if key not in done:
                                done[key] = {s: later_day_accuracy(experiences, group, s, lambda p=params: cls(**p), n_classes) for s in ("batch", "incremental")}
                            for s in ("batch", "incremental"):
                                acc[(tie, s)].extend(done[key][s])
                            chosen[tie].append({k: params[k] for k in result.grid})
                for tie in TIE_BREAKS:
                    rows.append(
                        {
                            "data": data, "learner": label, "folds": fold_rule, "tie_break": tie,
                            "incremental_later": float(np.mean(acc[(tie, "incremental")])) if acc[(tie, "incremental")] else float("nan"),
                            "batch_later": float(np.mean(acc[(tie, "batch")])) if acc[(tie, "batch")] else float("nan"),
                            "saturated": f"{sum(saturated)}/{len(saturated)}",
                            "median_tied": statistics.median(tied) if tied else 0,
                            "chosen": describe_choices(chosen[tie]),
                            "seconds": round(time.perf_counter() - started, 1),
                        }
                    )
                print_rows(rows[-len(TIE_BREAKS):])
    return rows


def describe_choices(choices: list[dict]) -> str:
    """``lam 0.01 [1e-4..1]`` per parameter: median and range over the first days."""
    if not choices:
        return "-"
    parts = []
    for key in choices[0]:
        values = sorted(float(c[key]) for c in choices)
        if len(set(values)) == 1 and key == "n_features":
            continue
        parts.append(f"{key} {statistics.median(values):.3g} [{values[0]:.3g}..{values[-1]:.3g}]")
    return ", ".join(parts)


COLUMNS = ("data", "learner", "folds", "tie_break", "incremental_later", "batch_later", "saturated", "median_tied", "chosen")


def print_rows(rows: list[dict]) -> None:
    for r in rows:
        print(
            f"{r['data']:<9} {r['learner']:<16} {r['folds']:<8} {r['tie_break']:<17} incr {r['incremental_later']:.3f}  batch {r['batch_later']:.3f}  "
            f"saturated {r['saturated']:>5}  tied {r['median_tied']:>4}  {r['chosen']}",
            flush=True,
        )


def markdown(rows: list[dict]) -> str:
    head = "| data | learner | folds | tie rule | incremental, later days | batch, later days | CV saturated | median tied | chosen (median [range]) |"
    lines = [head, "|" + " --- |" * 9]
    for r in rows:
        lines.append(
            f"| {r['data']} | {r['learner']} | {r['folds']} | {r['tie_break']} | {r['incremental_later']:.3f} | {r['batch_later']:.3f} | {r['saturated']} | {r['median_tied']} | {r['chosen']} |"
        )
    return "\n".join(lines)


def run(repeats: int | None = None, quick: bool = False, argv: list[str] | None = None) -> bool:
    parser = argparse.ArgumentParser(prog="python -m bench selection_study")
    parser.add_argument("--data", nargs="+", default=list(DATA), choices=list(DATA))
    parser.add_argument("--learners", nargs="+", default=["rlsc", "rf_rlsc", "knn"])
    parser.add_argument("--selection", default="fast", choices=["fast", "paper"])
    parser.add_argument("--out", type=Path, default=None, help="write the rows as CSV (and a .md table beside it)")
    args = parser.parse_args([] if argv is None else argv)
    learners = ["rlsc", "rf_rlsc"] if quick else args.learners
    torch.set_num_threads(1)
    print(f"selection study: data {args.data}, learners {learners}, selection={args.selection}, torch threads 1")
    rows = []
    for data in args.data:
        rows += study(data, learners, args.selection)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=[*COLUMNS, "seconds"])
            writer.writeheader()
            writer.writerows(rows)
        args.out.with_suffix(".md").write_text(markdown(rows) + "\n")
        print(f"wrote {args.out} and {args.out.with_suffix('.md')}")
    return True


if __name__ == "__main__":
    run(argv=sys.argv[1:])
