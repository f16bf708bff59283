"""Model selection of RF-RLSC with ``selection=paper``: the fast path against the naive loop.

Data: one DELTA-size day's calibration split, 2 repetitions x 7 classes x 37 windows = 518
windows of 64 RMS features, min-max normalized to [0, 1] with the calibration statistics.
``--data synthetic`` (default) generates day 0 of subject P01 with
:class:`deltacl.data.synthetic.SyntheticDelta` (cached after the first run) and runs the
real signal chain (:class:`deltacl.signal.chain.SignalChain`, zero-phase) and split
(:class:`deltacl.scenarios.experiences.DaySplits`); ``--data random`` is a stand-in (class
centres plus noise, clipped to [0, 1]) that needs no generation.

Methods, on the same 50 x 50 (lambda x gamma) grid at M = 500, the same folds (the config's
fold rule, 10 folds) and the same tie rule:

* fast: :meth:`deltacl.selection.ModelSelection.select` (``conf/selection/paper.yaml``), i.e.
  :func:`deltacl.selection.rlsc_fast.rlsc_grid_search`: per gamma the random features of all
  windows once and one ``eigh`` per fold of the smaller Gram (here the ``n_tr x n_tr`` kernel),
  all 50 lambdas from it with batched matmuls;
* naive: :func:`deltacl.selection.search.grid_search`, ``RFRLSC(lam, gamma, 500, seed).fit`` per
  grid point and fold (25,000 fits). By default it runs on ``--naive-gammas`` (5) gammas
  spread over the grid and its full-grid time is *extrapolated* (x 50 / 5, printed as such);
  ``--naive-gammas 50`` runs the whole grid.

Both run with the same torch thread count (``--threads``, default 1 as in the config: on a
shared 2-core machine multi-threaded LAPACK at n ~ 400 mostly waits for its threads).
Printed: both times, the ratio, the largest CV-score difference over the compared rows,
and whether both choose the same (lambda, gamma) (over the compared gammas when the naive
run is a subset, and the fast full-grid choice). Targets: fast <= 30 s, scores equal to
1e-8, same choice. Also the accuracy-vs-M study at the chosen (lambda, gamma).

Run: ``python -m bench.selection [--quick] [--data random] [--naive-gammas 50] [--threads 2]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

from bench.contention import record
from deltacl.learners import RFRLSC
from deltacl.selection import ModelSelection, grid_search
from deltacl.threads import torch_threads
from deltacl.selection.search import choose

FAST_TARGET_S, SCORE_TOL = 30.0, 1e-8
BASE = {"lam": 0.01, "gamma": 0.5, "n_features": 500, "seed": 0, "forgetting": 1.0}


def paper_selection(threads: int | None) -> ModelSelection:
    """``conf/selection/paper.yaml`` through Hydra, with the thread count overridden."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from deltacl.app import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["selection=paper"])
    sel = instantiate(cfg.selection)
    sel.threads = threads
    return sel


def calibration_split(source: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, str]:
    """``x (518, 64)`` in [0, 1], ``y (518,)``, ``repetitions (518,)`` and a description."""
    if source == "synthetic":
        from deltacl.data.synthetic import SyntheticDelta
        from deltacl.scenarios.experiences import DaySplits
        from deltacl.signal.chain import SignalChain

        recording = SyntheticDelta(n_days=1).load_subject("P01")[0]
        splits = DaySplits.from_windows(SignalChain().features(recording), calibration_repetitions=2, n_classes=7)
        cal = splits.experience(splits.stats("calibration"), "calibration").calibration
        return cal.x, cal.y, cal.repetitions, "SyntheticDelta day 0 of P01, zero-phase chain, calibration min-max"
    g = torch.Generator().manual_seed(0)
    y = torch.arange(7).repeat_interleave(2 * 37)
    reps = torch.arange(2).repeat_interleave(37).repeat(7)
    centres = torch.rand(7, 64, generator=g, dtype=torch.float64)
    x = (centres[y] + 0.3 * torch.randn(y.numel(), 64, generator=g, dtype=torch.float64)).clamp(0, 1)
    return x, y, reps, "random stand-in: 7 class centres in [0, 1]^64 + N(0, 0.3^2), clipped"


def spread(n_total: int, n: int) -> list[int]:
    """``n`` indices spread evenly over ``range(n_total)``, ends included."""
    return sorted({int(round(i)) for i in np.linspace(0, n_total - 1, n)})


def run(repeats: int | None = None, quick: bool = False, data: str = "synthetic", naive_gammas: int | None = None, threads: int | None = 1) -> bool:
    """Print the comparison; True when every target passed (the ``python -m bench`` API)."""
    naive_gammas = naive_gammas or (2 if quick else 5)
    t0 = time.perf_counter()
    x, y, reps, what = calibration_split(data)
    t_data = time.perf_counter() - t0
    sel = paper_selection(threads)
    grid = sel.grid_for(RFRLSC)
    gammas, lams = grid["gamma"], grid["lam"]
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"data: {what}; x {tuple(x.shape)} in [{float(x.min()):.2f}, {float(x.max()):.2f}], {len(torch.unique(y))} classes ({t_data:.1f} s to build)")
    print(f"grid: selection={sel.name}, M={grid['n_features']}, {len(lams)} lambdas x {len(gammas)} gammas, {sel.folds} folds ({sel.fold_rule}), ties by {sel.tie_break}; torch threads {threads if threads else torch.get_num_threads()}; load average {load[0]:.1f}")

    fast = sel.select(RFRLSC, BASE, x, y, reps)
    t_fast = fast.elapsed_s
    folds = sel.make_folds(y, reps)  # the folds select() used
    picked = [gammas[i] for i in spread(len(gammas), min(naive_gammas, len(gammas)))]
    sub_grid = {**grid, "gamma": picked}
    with torch_threads(threads):
        naive = grid_search(RFRLSC, BASE, sub_grid, x, y, folds, penalty=sel.penalty, ddof=sel.std_ddof, tol=sel.tie_tol, tie_break=sel.tie_break)
    full = len(picked) == len(gammas)
    t_naive = naive.elapsed_s * len(gammas) / len(picked)

    by_params = {tuple(sorted(r.params.items())): r for r in fast.rows}
    compared = [by_params[tuple(sorted(r.params.items()))] for r in naive.rows]
    diff = max(float(np.abs(np.subtract(a.fold_scores, b.fold_scores)).max()) for a, b in zip(compared, naive.rows))
    sub_choice = compared[choose(RFRLSC, compared, sel.tie_tol, sel.tie_break)].params
    same_sub = sub_choice == naive.chosen
    best = fast.best
    ties = sum(r.score >= best.score - sel.tie_tol for r in fast.rows)

    label = "naive (full grid)" if full else f"naive ({len(picked)} of {len(gammas)} gammas, EXTRAPOLATED x{len(gammas) / len(picked):g})"
    print(f"\n{'method':<48} | {'time':>9} | chosen (lambda, gamma) | score")
    print("-" * 100)
    print(f"{'fast (one eigh per gamma and fold)':<48} | {t_fast:8.2f}s | ({fast.chosen['lam']:.4g}, {fast.chosen['gamma']:.4g}) | {best.score:.4f} (mean {best.mean:.4f}, {ties} tied)")
    print(f"{label:<48} | {t_naive:8.2f}s | ({naive.chosen['lam']:.4g}, {naive.chosen['gamma']:.4g}) | {naive.best.score:.4f}  [measured {naive.elapsed_s:.2f} s]")
    record("fast path (selection=paper, RF-RLSC 50 x 50)", t_fast)  # for python -m bench --contended
    record(f"naive loop, {len(picked)} gammas measured", naive.elapsed_s)
    print(f"\nratio naive / fast: {t_naive / t_fast:.0f}x{'' if full else ' (naive extrapolated)'}")
    print(f"max |CV score difference| over the {len(naive.rows)} compared grid points x {sel.folds} folds: {diff:.1e}")
    scope = "the full grid" if full else f"the {len(picked)} compared gammas"
    print(f"same (lambda, gamma) on {scope}: {same_sub}" + ("" if full else f" (fast there: ({sub_choice['lam']:.4g}, {sub_choice['gamma']:.4g}); fast on the full grid: ({fast.chosen['lam']:.4g}, {fast.chosen['gamma']:.4g}))"))

    checks = {
        f"fast <= {FAST_TARGET_S:.0f} s": t_fast <= FAST_TARGET_S,
        f"scores equal to {SCORE_TOL:g}": diff <= SCORE_TOL,
        "same choice": same_sub,
    }
    if not quick:
        study = sel.m_study(RFRLSC, BASE, x, y, reps, lam=fast.chosen["lam"], gamma=fast.chosen["gamma"])
        print(f"\naccuracy vs M at the chosen (lambda, gamma) ({study.curve.elapsed_s:.1f} s for the RF rows):")
        print("  " + "  ".join(f"M={r['n_features']}: {r['mean']:.4f}" if r["model"] == RFRLSC.name else f"exact kernel: {r['mean']:.4f}" for r in study.to_rows()))
    print("\ntargets: " + ", ".join(f"{k}: {'PASS' if v else 'FAIL'}" for k, v in checks.items()))
    return all(checks.values())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.selection", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="naive loop on 2 gammas, no M study")
    parser.add_argument("--data", choices=("synthetic", "random"), default="synthetic")
    parser.add_argument("--naive-gammas", type=int, default=None, help="gammas the naive loop runs (default 5, quick 2; 50 = the full grid)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both methods (0 = leave torch's setting)")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 when a target fails")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.naive_gammas is not None and args.naive_gammas < 1:
        parser.error("--naive-gammas must be >= 1")
    passed = run(quick=args.quick, data=args.data, naive_gammas=args.naive_gammas, threads=args.threads or None)
    return 1 if args.strict and not passed else 0


if __name__ == "__main__":
    sys.exit(main())
