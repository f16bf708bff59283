"""The exported controller under sensor faults and bad daily calibrations (the prosthesis side).

A small stream checkpoint (:func:`controller_checkpoint`: RF-RLSC on the causal features of
:func:`controller_emg`, 8 channels at 1 kHz) becomes a TorchScript controller; then
:func:`stream_fault_cases` stream NaN / Inf / 1e30 samples, bursts and dead channels through it
(:func:`stream_fault_outcome` compares with the clean stream) and :func:`calibration_cases`
feed the daily path bad windows, segments and labels (:func:`refusal_outcome`). Every case ends
as one of :data:`CONTROLLER_OUTCOMES`:

* ``clean``: the designed behaviour: faults held and counted, the safe gesture, recovery; a
  refusal with the controller's one-line error and the state bit-identical;
* ``traceback``: another exception (a torch error where a one-line refusal was due);
* ``silent wrong``: accepted: NaN scores, decisions off the clean stream, a changed model.

Tampered controller files and untrusted checkpoints are :mod:`deltacl.testing.controller_files`.
``tests/reliability/test_controller_faults.py`` requires every case clean.

Example:
    >>> sorted(fault_window_ticks([(120, 0)], hop=50, n_blocks=2))  # sample 120 is in tick 2's block
    [2, 3]
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from deltacl.testing.fixtures import MAINS, chain

CONTROLLER_OUTCOMES = ("clean", "traceback", "silent wrong")
CTRL_FS, CTRL_CH, CTRL_M = 1000.0, 8, 32
CTRL_CLASSES = ("rest", "fist", "open", "point")


def controller_emg(n_samples: int, seed: int = 0, n_channels: int = CTRL_CH, fs: float = CTRL_FS, hold_s: float = 1.0):
    """``(emg (n, channels) float32, labels (n,))``: noise of ~20-80 uV whose channel amplitudes
    follow a gesture that changes every ``hold_s`` seconds, on a 200 uV DC offset."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    patterns = 1.0 + 3.0 * torch.rand(len(CTRL_CLASSES), n_channels, generator=gen)
    hold = int(hold_s * fs)
    gestures = torch.randint(0, len(CTRL_CLASSES), (n_samples // hold + 1,), generator=gen)
    labels = gestures.repeat_interleave(hold)[:n_samples]
    emg = 20.0 * patterns[labels] * torch.randn(n_samples, n_channels, generator=gen) + 200.0
    return emg.to(torch.float32), labels


def controller_checkpoint(path: Path, seed: int = 0, n_features: int = CTRL_M) -> Path:
    """A stream checkpoint as a run writes it: RF-RLSC fitted on the causal features of
    :func:`controller_emg` (100 ms windows every 50 ms, 20-450 Hz)."""
    import torch

    from deltacl.data.recording import Recording
    from deltacl.learners import RFRLSC
    from deltacl.signal.normalize import MinMaxStats

    emg, labels = controller_emg(40 * int(CTRL_FS), seed)
    hold = int(CTRL_FS)
    gestures = labels[::hold].tolist()
    repetition = [gestures[:h].count(g) for h, g in enumerate(gestures)]  # the k-th hold of a gesture is its repetition k
    repetitions = torch.tensor(repetition).repeat_interleave(hold)[: emg.shape[0]]
    rec = Recording("S1", 0, emg, labels, repetitions, CTRL_FS, MAINS, CTRL_CLASSES, run_starts=tuple(range(0, emg.shape[0], hold)))
    signal_chain = chain(mode="causal")
    feats = signal_chain.features(rec)
    stats = MinMaxStats(feats.features.min(0).values, feats.features.max(0).values)
    learner = RFRLSC(lam=0.01, gamma=0.5, n_features=n_features, seed=seed).fit(stats.apply(feats.features), feats.labels)
    payload = {
        "fs": CTRL_FS, "powerline": MAINS, "n_channels": CTRL_CH, "class_names": list(CTRL_CLASSES), "subject": "S1",
        "learner": RFRLSC.name, "state": learner.state_dict(), "norm_min": stats.minimum.clone(), "norm_max": stats.maximum.clone(),
        "norm_source": "calibration", "chain": {k: (list(v) if isinstance(v, tuple) else v) for k, v in signal_chain.describe().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
    return path


def inject_faults(emg, every: int, burst: int = 10, huge: float = 1e30):
    """A copy of ``emg (n, channels)`` with, in every span of ``every`` samples, one NaN sample
    (channel 0) at 1/6, a burst of ``burst`` samples of +Inf on channels 1-3 at 1/2 and one
    ``huge`` sample (channel 4) at 5/6; returns ``(copy, [(sample, channel), ...])``."""
    out = emg.clone()
    faulted: list[tuple[int, int]] = []
    for start in range(0, out.shape[0] - every + 1, every):
        nan_at, burst_at, huge_at = start + every // 6, start + every // 2, start + 5 * every // 6
        out[nan_at, 0] = float("nan")
        out[burst_at : burst_at + burst, 1:4] = float("inf")
        out[huge_at, 4] = huge
        faulted += [(nan_at, 0)] + [(t, c) for t in range(burst_at, burst_at + burst) for c in (1, 2, 3)] + [(huge_at, 4)]
    return out, faulted


@dataclass
class Streamed:
    """One stream through a controller, tick by tick (``-1`` / empty scores before a full window)."""

    gestures: list[int]
    raw: list[int]
    scores: list[Any]
    tick_ns: list[int]


def stream_controller(controller, emg) -> Streamed:
    """``reset()`` once, then every ``hop`` samples of ``emg (n, channels)`` through ``step``."""
    import torch

    controller.reset()
    hop = controller.hop
    out = Streamed([], [], [], [])
    with torch.no_grad():
        for a in range(0, emg.shape[0] - hop + 1, hop):
            block = emg[a : a + hop]
            t0 = time.perf_counter_ns()
            gesture, raw, scores = controller.step(block)
            out.tick_ns.append(time.perf_counter_ns() - t0)
            out.gestures.append(gesture)
            out.raw.append(raw)
            out.scores.append(scores)
    return out


def fault_window_ticks(faulted: list[tuple[int, int]], hop: int, n_blocks: int) -> set[int]:
    """Ticks whose RMS window holds a faulted sample: the faulted block's tick and the ``n_blocks - 1`` after."""
    return {s // hop + k for s, _ in faulted for k in range(n_blocks)}


def excluded_ticks(faulted: list[tuple[int, int]], hop: int, n_blocks: int, n_vote: int) -> set[int]:
    """The faulted windows plus the ``n_vote - 1`` ticks after each, while the vote (emptied by
    the fault) refills with clean decisions; outside them decisions must equal the clean stream's."""
    return {s // hop + k for s, _ in faulted for k in range(n_blocks + n_vote - 1)}


def compare_fault_stream(controller, clean: Streamed, got: Streamed, faulted: list[tuple[int, int]]) -> dict[str, Any]:
    """Counts for the fault policy: non-finite scores, off-safe faulted ticks, decisions off the
    clean stream outside the excluded ticks, fault counter vs injected, tick times."""
    import torch

    seen = controller.seen
    window = fault_window_ticks(faulted, controller.hop, controller.n_blocks)
    excluded = excluded_ticks(faulted, controller.hop, controller.n_blocks, controller.n_vote)
    decided = [t for t, r in enumerate(got.raw) if r >= 0]
    nonfinite = sum(not bool(torch.isfinite(got.scores[t][seen]).all()) for t in decided)
    not_safe = sum(got.gestures[t] != controller.safe_gesture or got.raw[t] != controller.safe_gesture for t in decided if t in window)
    differ = sum(got.gestures[t] != clean.gestures[t] or got.raw[t] != clean.raw[t] for t in range(len(got.raw)) if t not in excluded)
    return {
        "ticks": len(got.raw), "injected": len(faulted), "n_faults": int(controller.n_faults), "fault_ticks": len(window & set(decided)),
        "nonfinite_ticks": nonfinite, "faulted_not_safe": not_safe, "differ_outside": differ, "excluded": len(excluded),
        "clean_p99_us": float(np.percentile(clean.tick_ns, 99)) / 1e3,
        "faulted_max_us": max((got.tick_ns[s // controller.hop] for s, _ in faulted), default=0) / 1e3,
    }


def stream_fault_outcome(make, emg, inject) -> str:
    """``make()`` a fresh controller; stream ``emg`` clean and with ``inject(emg) -> (emg, faulted)``."""
    try:
        clean = stream_controller(make(), emg)
        faulty, faulted = inject(emg)
        controller = make()
        report = compare_fault_stream(controller, clean, stream_controller(controller, faulty), faulted)
    except Exception:  # noqa: BLE001 - that is what is measured
        return "traceback"
    ok = report["nonfinite_ticks"] == 0 and report["faulted_not_safe"] == 0 and report["differ_outside"] == 0 and report["n_faults"] == report["injected"]
    return "clean" if ok else "silent wrong"


def controller_state(controller) -> dict[str, Any]:
    """Every buffer (model, statistics, filter state, votes) and every streaming counter."""
    state = {k: v.clone() for k, v in controller.state_dict().items()}
    for name in ("started", "filled", "position", "n_votes", "n_faults", "n_fault_ticks", "faulted", "fault_ticks_left"):
        if hasattr(controller, name):
            state[name] = getattr(controller, name)
    return state


def same_state(a: dict[str, Any], b: dict[str, Any]) -> bool:
    import torch

    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) if isinstance(a[k], torch.Tensor) else a[k] == b[k] for k in a)


def refusal_outcome(controller, call: Callable[[Any], Any]) -> str:
    """``call(controller)`` with bad input must raise the controller's own error and change nothing."""
    before = controller_state(controller)
    try:
        call(controller)
    except Exception as exc:  # noqa: BLE001
        unchanged = same_state(before, controller_state(controller))
        lines = str(exc).strip().splitlines()
        designed = bool(lines) and "Controller." in lines[-1] and ("ValueError" in lines[-1] or "RuntimeError" in lines[-1] or type(exc) in (ValueError, RuntimeError))
        return "clean" if designed and unchanged else ("silent wrong" if not unchanged else "traceback")
    return "silent wrong"

def stream_fault_cases() -> dict[str, Callable]:
    """Name -> ``inject(emg) -> (faulted emg, [(sample, channel)])`` for one stream of 6 s."""

    def at(changes: list[tuple[slice | int, slice | int, float]]):
        def inject(emg):
            out, faulted = emg.clone(), []
            for rows, cols, value in changes:
                out[rows, cols] = value
                r = range(emg.shape[0])[rows] if isinstance(rows, slice) else [rows]
                c = range(emg.shape[1])[cols] if isinstance(cols, slice) else [cols]
                faulted += [(i, j) for i in r for j in c]
            return out, faulted

        return inject

    return {
        "one NaN sample": at([(2011, 3, float("nan"))]),
        "one -Inf sample": at([(2011, 3, float("-inf"))]),
        "+Inf burst (20 samples x 3 channels)": at([(slice(2500, 2520), slice(1, 4), float("inf"))]),
        "one 1e30 sample": at([(2011, 5, 1e30)]),
        "one sample at 2x fault_limit": at([(2011, 5, 2e5)]),
        "NaN block (every channel, one hop)": at([(slice(3000, 3050), slice(None), float("nan"))]),
        "channel dead (NaN) for 1 s": at([(slice(2000, 3000), 6, float("nan"))]),
        "NaN on the first sample after reset": at([(0, 2, float("nan"))]),
        "NaN, Inf burst, 1e30 every 2 s": lambda emg: inject_faults(emg, 2000),
    }


def calibration_cases() -> dict[str, Callable[[Any], Any]]:
    """Name -> ``call(controller)`` that must be refused, state untouched."""
    import torch

    def windows(value=None, dtype=torch.float64, n=40):
        x = torch.rand(n, CTRL_CH, dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 30 + 5
        if value is not None:
            x[7, 2] = value
        return x.to(dtype)

    labels = torch.arange(40) % len(CTRL_CLASSES)
    segment, _ = controller_emg(3000, seed=5)
    nan_segment = segment.clone()
    nan_segment[1234, 1] = float("nan")
    huge_segment = segment.clone()
    huge_segment[99, 0] = 1e30
    return {
        "calibrate: a NaN window": lambda c: c.calibrate(windows(float("nan"))),
        "calibrate: an Inf window": lambda c: c.calibrate(windows(float("inf"))),
        "calibrate: bool windows": lambda c: c.calibrate(windows() > 10),
        "calibrate: complex windows": lambda c: c.calibrate(windows().to(torch.complex128)),
        "features: a NaN segment": lambda c: c.features(nan_segment),
        "features: a 1e30 segment": lambda c: c.features(huge_segment),
        "features: a complex segment": lambda c: c.features(segment.to(torch.complex64)),
        "update: NaN features": lambda c: c.update(windows(float("nan")), labels),
        "update: Inf features": lambda c: c.update(windows(float("-inf")), labels),
        "update: float labels": lambda c: c.update(windows(), labels.double()),
        "update: bool labels": lambda c: c.update(windows(), labels > 1),
        "update: uint8 labels": lambda c: c.update(windows(), labels.to(torch.uint8)),
        "update: complex labels": lambda c: c.update(windows(), labels.to(torch.complex64)),
        "update: labels out of range": lambda c: c.update(windows(), labels + 1),
        "update: one label short": lambda c: c.update(windows(), labels[:-1]),
        "update: complex features": lambda c: c.update(windows().to(torch.complex128), labels),
        "update: bool features": lambda c: c.update(windows() > 10, labels),
        "update: finite but 1e300 features": lambda c: c.update(windows(1e300), labels),
        "step: a bool block": lambda c: c.step(torch.ones(c.hop, CTRL_CH, dtype=torch.bool)),
        "step: a complex block": lambda c: c.step(torch.ones(c.hop, CTRL_CH, dtype=torch.complex64)),
    }


