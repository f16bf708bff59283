"""The full day-order study: prefix tree + selection once per first day, against the naive loop.

1. Full case: one synthetic DELTA-size subject (6 days, 2 kHz, 64 channels), every one of the
   720 day orders, batch + incremental, RLSC and RF-RLSC with ``selection=paper`` (50 lambdas;
   50 x 50 lambda x gamma at M = 500 plus the accuracy-vs-M study), as ``python -m deltacl``
   runs it (``scenario.evaluate=summary``). Target: <= 5 minutes on a 2-core machine.
2. Reduced case (4 days = 24 orders, ``selection=fast``): the same study, tree against the
   naive loop (every order from scratch, selection repeated for every order), with the
   ratio and a check that both give identical rows.

``python -m bench study`` (or ``python -m bench.study``; ``--quick`` runs only the reduced case).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from deltacl.app import config_dir
from deltacl.scenarios.experiences import DaySplits, experiences_for_order
from deltacl.scenarios.store import ResultRow, StreamFacts
from deltacl.scenarios.study import Study, build_study

LEARNERS = ("rlsc", "rf_rlsc")
TARGET_S = 300.0


def studies(selection: str, cache: Path, n_days: int = 6, settings=("batch", "incremental")) -> dict[str, Study]:
    """One :class:`Study` per learner: every day order, ``scenario.evaluate=summary``, as
    ``python -m deltacl`` runs it (no checkpoints, no logger)."""
    overrides = [
        "+scenario=days", "scenario.orders=all", f"scenario.settings=[{','.join(settings)}]", "scenario.evaluate=summary",
        f"selection={selection}", f"dataset.cache_dir={cache}", f"dataset.n_days={n_days}",
        "checkpoints=false", "progress=false", "logger=none",
    ]
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return {name: build_study(compose(config_name="config", overrides=[*overrides, f"learner={name}"])) for name in LEARNERS}


def tree_study(built: dict[str, Study], run_root: Path) -> float:
    """Both learners through :meth:`Study.run` (prefix tree, one selection per first day)."""
    start = time.perf_counter()
    for name, study in built.items():
        study.run(run_root / name, verbose=False)
    return time.perf_counter() - start


def naive_study(built: dict[str, Study]) -> tuple[float, dict[str, list[ResultRow]]]:
    """Every order from scratch, selection repeated per order; returns time and rows by learner."""
    start = time.perf_counter()
    rows: dict[str, list[ResultRow]] = {}
    for name, study in built.items():
        dataset, chain, scenario = study.make_dataset(), study.chain, study.scenario
        for subject in dataset.subjects():
            recordings = dataset.load_subject(subject)
            days = [DaySplits.from_windows(chain.features(r), scenario.calibration_repetitions, r.n_classes) for r in recordings]
            facts = StreamFacts(subject, name, recordings[0].n_classes, str(study.norm_source), chain.mode, 0.0, 0.0, study.seed)
            for order in scenario.orders_for(len(days)):
                experiences = experiences_for_order(days, order, study.norm_source)
                cal = experiences[0].calibration
                chosen = study.selection.select(study.learner_cls, study.base_params, cal.x, cal.y, cal.repetitions).chosen
                for setting in scenario.settings:
                    result = scenario.run_stream(experiences, setting, lambda: study.make_learner(**chosen), facts)
                    rows.setdefault(name, []).extend(result.rows)
    return time.perf_counter() - start, rows


def same_rows(run_root: Path, naive_rows: dict[str, list[ResultRow]]) -> bool:
    import csv

    for name, rows in naive_rows.items():
        with open(run_root / name / "results.csv") as f:
            stored = {(r["order"], r["setting"], r["step"], r["day"], r["test_repetition"]): float(r["accuracy"]) for r in csv.DictReader(f)}
        naive = {(r.order, r.setting, str(r.step), str(r.day), str(r.test_repetition)): r.accuracy for r in rows}
        if stored != naive:
            return False
    return True


def run(repeats: int | None = None, quick: bool = False) -> bool:
    passed = True
    lines = [f"{'case':58s} {'time':>10s} {'target':>10s} {'result':>8s}"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fast = studies("fast", tmp / "cache", n_days=4)
        t_tree = tree_study(fast, tmp / "reduced")
        t_naive, naive_rows = naive_study(fast)
        equal = same_rows(tmp / "reduced", naive_rows)
        passed &= equal
        lines.append(f"{'reduced (4 days, 24 orders, fast): prefix tree':58s} {t_tree:>9.1f}s {'':>10s} {'':>8s}")
        lines.append(f"{'reduced: naive loop (every order, selection per order)':58s} {t_naive:>9.1f}s {'':>10s} {'':>8s}")
        lines.append(f"{'reduced: naive / tree':58s} {t_naive / t_tree:>9.1f}x {'':>10s} {'same rows' if equal else 'DIFFERENT':>8s}")
        if not quick:
            paper = studies("paper", tmp / "cache")
            full = paper["rlsc"].make_dataset()
            full.load_subject(full.subjects()[0])  # generate outside the timing
            t_full = tree_study(paper, tmp / "full")
            ok = t_full <= TARGET_S
            passed &= ok
            lines.append(f"{'full (6 days, 720 orders, paper): rlsc + rf_rlsc':58s} {t_full:>9.1f}s {TARGET_S:>9.0f}s {'PASS' if ok else 'FAIL':>8s}")
    print("\n".join(lines))
    return passed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.study", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the reduced case only")
    args = parser.parse_args(argv)
    run(quick=args.quick)


if __name__ == "__main__":
    main()
