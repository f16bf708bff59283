"""Each hot path with 1 and 2 torch threads, idle and with a busy process on one core.

The evidence behind the ``threads:`` default (:mod:`deltacl.threads`). Paths (DELTA sizes:
518 calibration windows of 64 channels, M = 500, float64 unless said):

* daily update: ``RLSC.update`` with a day's 518 RF-feature rows (the Gram + one Cholesky);
* learn_one: ``RFRLSC.learn_one`` of one raw window (median over the stream);
* predict 1 / predict 2072: ``RFRLSC.predict`` of one window / of 8 test repetitions;
* selection: ``selection=fast`` for RF-RLSC (8 x 8 grid, 5 folds; ``--quick``: 8 x 3) on the fast path;
* filtering: the zero-phase chain on one 70 s block of 64 channels (a DELTA day has
  280,000 samples in 2 s clips; ``--quick``: 35 s);
* a subject's days: ``SignalChain.features_of`` on the 6 DELTA-size days of synthetic P01,
  where the count is ``threads.filtering`` (the recordings filtered at a
  time, each on one torch thread), not a torch count;
* MLP fit (20 epochs) and random forest fit (100 trees) on the 518 windows;
* controller tick: the scripted controller's ``step`` (float32, median of 300 ticks).

For each path: the median time with 1 thread and with 2, first as the machine is ("idle"),
then with :class:`bench.contention.Spinner` (a spin loop pinned to core 0). Printed: the four
times, 2-thread gain idle (t1 / t2) and the slowdown under contention of each count.

Run: ``python -m bench threads [--quick]``.
"""

from __future__ import annotations

import copy
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from bench.contention import Spinner, fmt_s, record
from deltacl.threads import torch_threads

Case = Callable[[], Callable[[], float]]  # builds its data once; returns a timer giving one sample's seconds


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "load n/a"


def _data(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    y = torch.arange(7).repeat_interleave(37).repeat(2)
    return torch.rand(y.numel(), 64, generator=g, dtype=torch.float64), y


def _timer(fn: Callable[[], object], setup: Callable[[], object] | None = None) -> Callable[[], float]:
    def once() -> float:
        arg = setup() if setup is not None else None
        start = time.perf_counter()
        fn() if setup is None else fn(arg)  # type: ignore[call-arg]
        return time.perf_counter() - start

    return once


def daily_update() -> Callable[[], float]:
    from deltacl.learners import RFRLSC, RLSC

    (x0, y0), (x1, y1) = _data(0), _data(1)
    rf = RFRLSC(lam=0.01, gamma=0.5, n_features=500, seed=0).fit(x0, y0)
    phi0, phi1 = rf.transform(x0), rf.transform(x1)
    base = RLSC(lam=0.01, fit_intercept=False).fit(phi0, y0)
    return _timer(lambda m: m.update(phi1, y1), lambda: copy.deepcopy(base))


def learn_one() -> Callable[[], float]:
    from deltacl.learners import RFRLSC

    (x0, y0), (x1, y1) = _data(0), _data(1)
    model = RFRLSC(lam=0.01, gamma=0.5, n_features=500, seed=0).fit(x0, y0)
    ys = y1.tolist()
    state = {"i": 0}

    def one() -> float:
        i = state["i"] = (state["i"] + 1) % len(ys)
        start = time.perf_counter()
        model.learn_one(x1[i], ys[i])
        return time.perf_counter() - start

    return one


def _fitted():
    from deltacl.learners import RFRLSC

    return RFRLSC(lam=0.01, gamma=0.5, n_features=500, seed=0).fit(*_data(0))


def predict_one() -> Callable[[], float]:
    model, x = _fitted(), _data(1)[0]
    return _timer(lambda: model.predict(x[3:4]))


def predict_batch() -> Callable[[], float]:
    model, x = _fitted(), torch.cat([_data(s)[0] for s in range(1, 5)])
    return _timer(lambda: model.predict(x))


def selection(quick: bool = False) -> Callable[[], float]:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from bench.selection import calibration_split
    from deltacl.learners import RFRLSC

    node = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "selection" / "fast.yaml")
    node.threads = None  # the count under test, not the config's
    if quick:  # 8 lambdas x 3 gammas
        node.grids.rf_rlsc.gamma = {"geomspace": [5.0e-4, 50.0, 3]}
    sel = instantiate(node)
    x, y, reps, _ = calibration_split("random")
    base = {"lam": 0.01, "gamma": 0.5, "n_features": 500, "seed": 0, "forgetting": 1.0}
    return _timer(lambda: sel.select(RFRLSC, base, x, y, reps))


def filtering(seconds: float) -> Callable[[], float]:
    from deltacl.signal.chain import SignalChain

    chain = SignalChain()
    filt = chain._compiled_filter_for(2000.0, 50.0)  # what the chain runs
    x = torch.randn(int(2000 * seconds), 64, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    return _timer(lambda: filt.zero_phase(x))


def subject_days() -> Callable[[], float]:
    """``threads.filtering`` = the count under test (read inside ``torch_threads``), one torch thread each."""
    from deltacl.data.synthetic import SyntheticDelta
    from deltacl.signal.chain import SignalChain

    recordings = SyntheticDelta().load_subject("P01")
    chain = SignalChain()

    def once() -> float:
        workers = torch.get_num_threads()
        with torch_threads(1):
            start = time.perf_counter()
            chain.features_of(recordings, workers)
            return time.perf_counter() - start

    return once


def mlp_fit() -> Callable[[], float]:
    from baselines.mlp import MLP

    x, y = _data(0)
    return _timer(lambda: MLP(max_epochs=20, patience=100).fit(x, y))


def forest_fit() -> Callable[[], float]:
    from baselines.random_forest import RandomForest

    x, y = _data(0)
    return _timer(lambda: RandomForest(n_trees=100).fit(x, y))


def controller_tick() -> Callable[[], float]:
    from bench.controller import calibrated_controller, synthetic_emg
    from deltacl.export.build import save_controller

    eager, _ = calibrated_controller(500, 0)
    with tempfile.TemporaryDirectory() as tmp:
        scripted = torch.jit.load(str(save_controller(eager, Path(tmp) / "controller.pt")))
    blocks = list(synthetic_emg(400 * eager.hop, 3).split(eager.hop))
    state = {"i": 0}

    def one() -> float:
        block = blocks[state["i"] % len(blocks)]
        state["i"] += 1
        start = time.perf_counter()
        with torch.no_grad():
            scripted.step(block)
        return time.perf_counter() - start

    return one


def cases(quick: bool) -> dict[str, tuple[Case, int]]:
    """``name: (builder, samples per median)``."""
    few = 3 if quick else 5
    return {
        "daily update (RLSC.update, 518 rows, M=500)": (daily_update, 3 * few),
        "learn_one (RF-RLSC, one window)": (learn_one, 300),
        "predict 1 window (RF-RLSC)": (predict_one, 300),
        "predict 2072 windows (RF-RLSC)": (predict_batch, 5 * few),
        f"selection=fast (RF-RLSC 8x{3 if quick else 8}, 5 folds)": (lambda: selection(quick), 1),  # 2 threads on a busy machine: ~80 s each
        f"zero-phase filter ({35 if quick else 70} s x 64 ch)": (lambda: filtering(35.0 if quick else 70.0), few),
        "a subject's 6 days' features (count = threads.filtering)": (subject_days, 1 if quick else 3),
        "MLP fit (20 epochs)": (mlp_fit, 1 if quick else 2),
        "random forest fit (100 trees)": (forest_fit, 1 if quick else 3),
        "controller tick (scripted, float32)": (controller_tick, 300),
    }


def medians(timers: dict[str, tuple[Callable[[], float], int]]) -> dict[tuple[str, int], float]:
    """Median seconds per (path, threads); 1 and 2 threads alternate per path, one warm-up each."""
    out: dict[tuple[str, int], float] = {}
    for name, (timer, n) in timers.items():
        for threads in (1, 2):
            with torch_threads(threads):
                timer()
                out[name, threads] = float(np.median([timer() for _ in range(n)]))
    return out


def table(idle: dict[tuple[str, int], float], busy: dict[tuple[str, int], float], names: list[str]) -> str:
    head = ("path", "1 thr idle", "2 thr idle", "1 thr busy", "2 thr busy", "2-thr gain idle", "busy/idle 1 thr", "busy/idle 2 thr")
    lines = [
        (n, fmt_s(idle[n, 1]), fmt_s(idle[n, 2]), fmt_s(busy[n, 1]), fmt_s(busy[n, 2]),
         f"{idle[n, 1] / idle[n, 2]:.2f}x", f"{busy[n, 1] / idle[n, 1]:.2f}x", f"{busy[n, 2] / idle[n, 2]:.2f}x")
        for n in names
    ]
    widths = [max(len(str(c)) for c in col) for col in zip(head, *lines)]
    out = [" | ".join(str(c).ljust(w) for c, w in zip(head, widths)).rstrip(), "-+-".join("-" * w for w in widths)]
    return "\n".join(out + [" | ".join(str(c).ljust(w) for c, w in zip(line, widths)).rstrip() for line in lines])


def run(repeats: int | None = None, quick: bool = False) -> bool:
    """Print the table (the ``python -m bench`` entry); informative, no targets."""
    if not Spinner.available(0):
        print("threads bench: needs os.sched_setaffinity to pin the busy process; skipped")
        return True
    start = time.perf_counter()
    built = {name: (make(), repeats or n) for name, (make, n) in cases(quick).items()}
    print(f"built the cases in {time.perf_counter() - start:.1f} s; {_load()}; os.cpu_count()={os.cpu_count()}")
    idle = medians(built)
    print(f"idle done; {_load()}")
    with Spinner(0):
        busy = medians(built)
    print(f"contended done (spin loop pinned to core 0); {_load()}")
    print(table(idle, busy, list(built)))
    for (name, threads), seconds in idle.items():
        record(f"{name}, {threads} thr", seconds)
    return True
