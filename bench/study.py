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
from hydra.utils import get_class, instantiate

from deltacl.app import base_params, config_dir
from deltacl.data.synthetic import SyntheticDelta
from deltacl.scenarios.days import DaysScenario, order_name
from deltacl.scenarios.experiences import DaySplits, experiences_for_order
from deltacl.scenarios.runner import StudyConfig, run_study
from deltacl.signal.chain import SignalChain

LEARNERS = ("rlsc", "rf_rlsc")
TARGET_S = 300.0


def configs(selection: str):
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return {name: compose(config_name="config", overrides=[f"learner={name}", f"selection={selection}"]) for name in LEARNERS}


def tree_study(dataset, cfgs, run_root: Path, settings=("batch", "incremental")) -> float:
    """Both learners through :func:`run_study` (prefix tree, one selection per first day)."""
    start = time.perf_counter()
    for name, cfg in cfgs.items():
        run_study(
            dataset,
            SignalChain(),
            lambda cfg=cfg, **params: instantiate(cfg.learner, **params),
            DaysScenario(orders="all", settings=list(settings), evaluate="summary"),
            run_root / name,
            StudyConfig(learner_cls=get_class(cfg.learner._target_), progress=False, checkpoints=False, selection=instantiate(cfg.selection), base_params=base_params(cfg.learner)),
        )
    return time.perf_counter() - start


def naive_study(dataset, cfgs, settings=("batch", "incremental")) -> tuple[float, dict[str, list[dict]]]:
    """Every order from scratch, selection repeated per order; returns time and rows by learner."""
    start = time.perf_counter()
    chain = SignalChain()
    rows: dict[str, list[dict]] = {}
    for name, cfg in cfgs.items():
        selection, base = instantiate(cfg.selection), base_params(cfg.learner)
        for subject in dataset.subjects():
            recordings = dataset.load_subject(subject)
            days = [DaySplits.from_windows(chain.features(r), 2, r.n_classes) for r in recordings]
            scenario = DaysScenario(orders="all", settings=list(settings), evaluate="summary")
            for order in scenario.orders_for(len(days)):
                experiences = experiences_for_order(days, order, "calibration")
                cal = experiences[0].calibration
                chosen = selection.select(get_class(cfg.learner._target_), base, cal.x, cal.y, cal.repetitions).chosen
                meta = {"n_classes": recordings[0].n_classes, "norm_source": "calibration", "row": {"subject": subject, "learner": name}}
                for setting in settings:
                    result = scenario.run_stream(experiences, setting, lambda: instantiate(cfg.learner, **chosen), order_name(order), meta)
                    rows.setdefault(name, []).extend(result.rows)
    return time.perf_counter() - start, rows


def same_rows(run_root: Path, naive_rows: dict[str, list[dict]]) -> bool:
    import csv

    for name, rows in naive_rows.items():
        with open(run_root / name / "results.csv") as f:
            stored = {(r["order"], r["setting"], r["step"], r["day"], r["test_repetition"]): float(r["accuracy"]) for r in csv.DictReader(f)}
        naive = {(r["order"], r["setting"], str(r["step"]), str(r["day"]), str(r["test_repetition"])): r["accuracy"] for r in rows}
        if stored != naive:
            return False
    return True


def run(repeats: int | None = None, quick: bool = False) -> bool:
    passed = True
    lines = [f"{'case':58s} {'time':>10s} {'target':>10s} {'result':>8s}"]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        reduced = SyntheticDelta(cache_dir=tmp / "cache", n_days=4)
        fast = configs("fast")
        t_tree = tree_study(reduced, fast, tmp / "reduced")
        t_naive, naive_rows = naive_study(reduced, fast)
        equal = same_rows(tmp / "reduced", naive_rows)
        passed &= equal
        lines.append(f"{'reduced (4 days, 24 orders, fast): prefix tree':58s} {t_tree:>9.1f}s {'':>10s} {'':>8s}")
        lines.append(f"{'reduced: naive loop (every order, selection per order)':58s} {t_naive:>9.1f}s {'':>10s} {'':>8s}")
        lines.append(f"{'reduced: naive / tree':58s} {t_naive / t_tree:>9.1f}x {'':>10s} {'same rows' if equal else 'DIFFERENT':>8s}")
        if not quick:
            full = SyntheticDelta(cache_dir=tmp / "cache")
            full.load_subject(full.subjects()[0])  # generate outside the timing
            t_full = tree_study(full, configs("paper"), tmp / "full")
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
