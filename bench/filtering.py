"""Zero-phase filtering of a DELTA-size day: ``SOSFilter.zero_phase`` vs ``scipy.signal.sosfiltfilt``.

One day of HD-sEMG: 280,000 samples x 64 channels float64 (140 s at 2 kHz), the default chain's
cascade (50 Hz notch Q = 30 + 4th-order Butterworth band-pass 20-500 Hz: 5 sections), filtered
cold (no cache) by

* ours: :meth:`deltacl.signal.sos.SOSFilter.zero_phase` compiled by TorchScript (what
  ``SignalChain.features`` runs in zero-phase mode; block = 32, the chain's default) with 1
  and 2 torch threads, and the same module eager (Python) on 1 thread;
* scipy: ``scipy.signal.sosfiltfilt(sos, x, axis=0)`` on the same array (single-threaded C);
* the limit: one ``clone`` of the array (a read and a write of 143 MB) times the passes the
  method makes over it (odd extension, two filter passes, two flips, the final slice: ~6),
  the memory traffic no forward-backward filter written with whole-array steps avoids.

Target: ours within 2x of scipy (``ratio = ours / scipy <= 2``), with exact parity (max
relative difference printed; the tests in ``tests/signal/`` hold it to 1e-6). The cases are
interleaved (ours, scipy, ours, ...) so that load on a shared machine hits both alike.

``python -m bench filtering [--quick]`` (quick: 70,000 samples, 2 rounds).
"""

from __future__ import annotations

import os
import time

import numpy as np
import scipy.signal
import torch

from deltacl.signal.chain import SignalChain

FS, POWERLINE, CHANNELS, SAMPLES = 2000.0, 50.0, 64, 280_000
TARGET_RATIO = 2.0
MEMORY_PASSES = 6


def _best(times: list[float]) -> float:
    return float(np.median(times))


def run(repeats: int | None = None, quick: bool = False) -> bool:
    """Print the table; True when ours is within :data:`TARGET_RATIO` of scipy at one thread."""
    rounds = repeats or (2 if quick else 5)
    n = SAMPLES // 4 if quick else SAMPLES
    chain = SignalChain()
    eager = chain.filter_for(FS, POWERLINE)
    filt = chain._compiled_filter_for(FS, POWERLINE)  # what the chain runs
    sos = eager.sos.numpy()
    x = torch.randn(n, CHANNELS, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    xn = x.numpy()
    saved = torch.get_num_threads()
    times: dict[str, list[float]] = {"ours, 1 thread": [], "ours, 2 threads": [], "ours eager, 1 thread": [], "scipy.signal.sosfiltfilt": [], "clone": []}
    ours = ref = None
    for _ in range(2):  # TorchScript's first calls (of a shape) profile and optimize the graph
        filt.zero_phase(x)
    try:
        for _ in range(rounds):
            torch.set_num_threads(1)
            start = time.perf_counter()
            eager.zero_phase(x)
            times["ours eager, 1 thread"].append(time.perf_counter() - start)
            for threads in (1, 2):
                torch.set_num_threads(threads)
                start = time.perf_counter()
                ours = filt.zero_phase(x)
                times[f"ours, {threads} thread{'s' if threads > 1 else ''}"].append(time.perf_counter() - start)
            torch.set_num_threads(1)
            start = time.perf_counter()
            ref = scipy.signal.sosfiltfilt(sos, xn, axis=0)
            times["scipy.signal.sosfiltfilt"].append(time.perf_counter() - start)
            start = time.perf_counter()
            x.clone()
            times["clone"].append(time.perf_counter() - start)
    finally:
        torch.set_num_threads(saved)
    error = float(np.abs(ours.numpy() - ref).max() / np.abs(ref).max())
    t_scipy = _best(times["scipy.signal.sosfiltfilt"])
    floor = MEMORY_PASSES * _best(times["clone"])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"zero-phase filtering, {n:,} x {CHANNELS} float64, {eager.n_sections} sections (notch + band-pass {chain.band_edges(FS)}), "
        f"block {eager.block}, padlen {eager.padlen}; median of {rounds} interleaved rounds; load {load:.2f}"
    )
    head = ("method", "time", "vs scipy", "vs memory floor", "max rel diff", "target")
    rows = []
    passed = True
    for name in ("ours, 1 thread", "ours, 2 threads", "ours eager, 1 thread", "scipy.signal.sosfiltfilt"):
        t = _best(times[name])
        target = ""
        if name == "ours, 1 thread":
            passed = t / t_scipy <= TARGET_RATIO
            target = f"{'PASS' if passed else 'FAIL'} (<= {TARGET_RATIO:g}x scipy)"
        rows.append((name, f"{t * 1e3:.0f} ms", f"{t / t_scipy:.2f}x", f"{t / floor:.1f}x", f"{error:.1e}" if name.startswith("ours") else "-", target))
    rows.append((f"memory floor: {MEMORY_PASSES} x clone of the array", f"{floor * 1e3:.0f} ms", f"{floor / t_scipy:.2f}x", "1.0x", "-", ""))
    widths = [max(len(str(c)) for c in col) for col in zip(head, *rows)]
    print(" | ".join(h.ljust(w) for h, w in zip(head, widths)))
    print("-+-".join("-" * w for w in widths))
    for row in rows:
        print(" | ".join(str(c).ljust(w) for c, w in zip(row, widths)))
    return passed
