"""Per-tick latency, daily-update time and footprint of the exported controller.

At DELTA settings (fs 2000 Hz, 64 channels, 200 ms window / 50 ms hop = 400 / 100 samples,
M = 500 random features, 7 classes, float32 tick, majority vote over 5) on ONE thread::

    python -m bench.controller                 # the table
    python -m bench.controller --json out.json # also the numbers as JSON
    python -m bench.controller --profile       # plus a profile of the scripted step

(``run(repeats, quick)`` is the entry for the ``python -m bench`` harness.)

Three pipelines do the same work per tick on the same synthetic EMG, in the same run:

* ``scripted``: the Controller saved to .pt and loaded back with ``torch.jit.load``;
* ``eager``: the same Controller module unscripted (Python ``nn.Module``);
* ``reference``: the pipeline written with the project's offline pieces in plain Python
  (``SOSFilter.causal`` on the 100 new samples, RMS over the last 400 filtered samples,
  ``MinMaxStats.apply``, ``RandomFourierFeatures``, scores, a ``Counter`` majority vote).

A second table compares the deployment formats of the same controller side by side
(``torchscript``, ``export``: the torch.export package run by ``ep.module()``, ``aoti``: the
AOTInductor package, all through :func:`deltacl.export.formats.load_exported`): tick p50/p99,
the daily update, file size, load time (verify + load, in this process) and the first tick's
latency after loading. ``--formats`` picks which (``aoti`` compiles C++, ~40 s).

The model is synthetic: an RF-RLSC fitted on random normalized features (so the factor and
targets have the real shapes and conditioning), normalized with the min-max statistics of
the synthetic day's calibration windows. The garbage collector is off while timing, so the
percentiles measure the pipelines rather than the collector.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import subprocess
import sys
import tempfile
import time
from collections import Counter, deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from bench.contention import record
from deltacl.export.build import save_controller
from deltacl.export.formats import FORMATS, SUFFIX, load_exported, save_exported
from deltacl.export.controller import Controller
from deltacl.learners import RFRLSC
from deltacl.learners.random_features import RandomFourierFeatures
from deltacl.signal.chain import SignalChain
from deltacl.signal.normalize import MinMaxStats
from deltacl.signal.sos import SOSFilter

FS = 2000.0
POWERLINE = 50.0
N_CHANNELS = 64
N_CLASSES = 7
N_VOTE = 5
CLASS_NAMES = ["rest", "hand_closing", "hand_opening", "wrist_pronation", "wrist_supination", "wrist_flexion", "wrist_extension"]
N_CALIBRATION_WINDOWS = 518
TARGETS = {"tick_p50_us": 50.0, "tick_p99_us": 200.0, "update_ms": 50.0}  # issue 13: p50 <= 50 us, p99 <= 200 us
PROFILE_TICKS = 500

#: Run in a fresh interpreter: VmRSS around torch.jit.load (first load, then 10 ticks, then a second load).
RSS_PROBE = """
import sys, torch
def rss():
    with open('/proc/self/status') as f:
        return next(int(l.split()[1]) * 1024 for l in f if l.startswith('VmRSS:'))
torch.set_num_threads(1)
r0 = rss(); a = torch.jit.load(sys.argv[1]); r1 = rss()
for _ in range(10):
    a.step(torch.randn(a.hop, a.n_channels))
r2 = rss(); b = torch.jit.load(sys.argv[1]); r3 = rss()
print(r1 - r0, r2 - r0, r3 - r2)
"""


@dataclass
class Row:
    """One line of the table; ``target`` is an upper bound (``None``: informational)."""

    measure: str
    value: float
    unit: str
    target: float | None = None
    ratio: str = ""

    @property
    def status(self) -> str:
        if self.target is None:
            return "-"
        return "PASS" if self.value <= self.target else "FAIL"


# -- the synthetic model and data ----------------------------------------------------------
def synthetic_emg(n_samples: int, seed: int, hop: int = 100, hold_ticks: int = 20) -> torch.Tensor:
    """``(n_samples, 64)`` float32 noise whose channel amplitudes change with the gesture every second."""
    gen = torch.Generator().manual_seed(seed)
    patterns = 1.0 + 3.0 * torch.rand(N_CLASSES, N_CHANNELS, generator=gen)
    n_holds = math.ceil(n_samples / (hop * hold_ticks))
    gestures = torch.randint(0, N_CLASSES, (n_holds,), generator=gen)
    amplitude = patterns[gestures].repeat_interleave(hop * hold_ticks, dim=0)[:n_samples]
    return (20.0 * amplitude * torch.randn(n_samples, N_CHANNELS, generator=gen)).to(torch.float32)


def fitted_state(n_features: int, seed: int) -> dict[str, torch.Tensor]:
    """RF-RLSC state (omega, phase, factor, targets, classes, ...) fitted on random [0, 1] features."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(4 * n_features, N_CHANNELS, generator=gen, dtype=torch.float64)
    y = torch.arange(x.shape[0]) % N_CLASSES
    return RFRLSC(lam=0.01, gamma=0.5, n_features=n_features, seed=seed).fit(x, y).state_dict()


def build_controller(state: dict[str, torch.Tensor], norm_min: torch.Tensor, norm_max: torch.Tensor, chain: SignalChain) -> Controller:
    window, hop = chain.window_samples(FS)
    return Controller(
        sos=chain.sos(FS, POWERLINE), fs=FS, n_channels=N_CHANNELS, window=window, hop=hop,
        norm_min=norm_min, norm_max=norm_max, omega=state["omega"], phase=state["phase"],
        factor=state["factor"], targets=state["targets"], classes=state["classes"], class_names=CLASS_NAMES,
        forgetting=float(state["forgetting"]), n_vote=N_VOTE, version="bench", dtype=torch.float32,
    )


def calibration_recording(window: int, hop: int, seed: int) -> torch.Tensor:
    """Raw EMG that yields exactly N_CALIBRATION_WINDOWS full windows."""
    return synthetic_emg(window + (N_CALIBRATION_WINDOWS - 1) * hop, seed)


def calibrated_controller(n_features: int, seed: int) -> tuple[Controller, torch.Tensor]:
    """The eager Controller normalized with its own calibration windows; also returns them."""
    chain = SignalChain(mode="causal")
    state = fitted_state(n_features, seed)
    probe = build_controller(state, torch.zeros(N_CHANNELS), torch.ones(N_CHANNELS), chain)
    features = probe.features(calibration_recording(probe.window, probe.hop, seed + 1))
    assert features.shape == (N_CALIBRATION_WINDOWS, N_CHANNELS)
    controller = build_controller(state, features.min(0).values, features.max(0).values, chain)
    return controller, features


# -- the plain-Python reference pipeline --------------------------------------------------
class ReferencePipeline:
    """The tick with the offline pieces, no ring of block sums, no TorchScript.

    Filtering with the offline :class:`SOSFilter` (its default 32-sample blocks: 100 samples
    are 3 full blocks and one of 4), RMS over a sliding buffer of the last ``window``
    filtered samples, :class:`MinMaxStats`, :class:`RandomFourierFeatures`, then scores and a
    :class:`collections.Counter` vote (ties go to the most recent decision).
    """

    def __init__(self, controller: Controller, chain: SignalChain) -> None:
        # the offline chain's filter for the same cascade, its default block, in float32
        self.filter = SOSFilter(controller.filter.sos.numpy(), block=chain.block).to(torch.float32)
        self.window, self.hop = controller.window, controller.hop
        minimum = controller.norm_min64.float()
        self.stats = MinMaxStats(minimum, minimum + 1.0 / controller.norm_scale64.float())
        self.rff = RandomFourierFeatures.from_buffers(controller.omega64.float(), controller.phase64.float())
        self.weights = controller.weights.float()
        self.unseen = ~controller.seen
        self.state: torch.Tensor | None = None
        self.history = torch.zeros(self.window, controller.n_channels)
        self.filled = 0
        self.votes: deque[int] = deque(maxlen=controller.n_vote)

    def step(self, block: torch.Tensor) -> tuple[int, int, torch.Tensor]:
        if self.state is None:
            self.state = self.filter.initial_state(block[0])
        y, self.state = self.filter.causal(block, self.state)
        self.history = torch.cat([self.history[self.hop :], y])
        self.filled = min(self.filled + self.hop, self.window)
        if self.filled < self.window:
            return -1, -1, torch.empty(0)
        rms = self.history.square().mean(0).sqrt()
        phi = self.rff(self.stats.apply(rms).unsqueeze(0))
        scores = (phi @ self.weights)[0].masked_fill(self.unseen, float("-inf"))
        raw = int(scores.argmax())
        self.votes.append(raw)
        counts = Counter(self.votes)
        best = max(counts.values())
        return next(v for v in reversed(self.votes) if counts[v] == best), raw, scores


# -- measurements ---------------------------------------------------------------------------
def tick_latencies(step: Callable[[torch.Tensor], object], blocks: Sequence[torch.Tensor], warmup: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Wall and thread-CPU nanoseconds per ``step`` call after ``warmup`` calls, and the raw decisions.

    The thread CPU time leaves out the time the thread was preempted, which separates the
    pipeline's own tail from the machine's scheduling on a loaded host.
    """
    for block in blocks[:warmup]:
        step(block)
    measured = blocks[warmup:]
    wall = np.empty(len(measured))
    cpu = np.empty(len(measured))
    decisions = []
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    gc.disable()
    try:
        for i, block in enumerate(measured):
            c0 = cpu_clock()
            t0 = clock()
            out = step(block)
            t1 = clock()
            cpu[i] = cpu_clock() - c0
            wall[i] = t1 - t0
            decisions.append(out[1])
    finally:
        gc.enable()
    return wall, cpu, decisions


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` in milliseconds (one untimed warm-up call first)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def buffer_bytes(module: torch.nn.Module) -> int:
    return sum(b.numel() * b.element_size() for b in module.buffers())


def rss_growth(path: Path) -> tuple[int, int, int] | None:
    """VmRSS growth (bytes) of a fresh interpreter: first load, +10 ticks, a second load."""
    if not Path("/proc/self/status").is_file():
        return None
    out = subprocess.run([sys.executable, "-c", RSS_PROBE, str(path)], capture_output=True, text=True, timeout=300, check=True)
    first, with_ticks, second = (int(v) for v in out.stdout.split())
    return first, with_ticks, second


def profile_scripted(scripted, blocks: Sequence[torch.Tensor], rows: int = 20) -> str:
    """Where the scripted step spends its time (torch.autograd.profiler, self CPU time)."""
    with torch.autograd.profiler.profile() as prof:
        for block in blocks:
            scripted.step(block)
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows)


# -- the benchmark --------------------------------------------------------------------------
def percentiles_us(times_ns: np.ndarray) -> tuple[float, float]:
    p50, p99 = np.percentile(times_ns, [50, 99]) / 1e3
    return float(p50), float(p99)


def tick_rows(latencies: dict[str, np.ndarray], cpu: dict[str, np.ndarray]) -> list[Row]:
    s50, s99 = percentiles_us(latencies["scripted"])
    c50, c99 = percentiles_us(cpu["scripted"])
    rows = [
        Row("tick p50, scripted .pt", s50, "us", TARGETS["tick_p50_us"]),
        Row("tick p99, scripted .pt", s99, "us", TARGETS["tick_p99_us"]),
        Row("tick p50, scripted .pt, thread CPU time", c50, "us"),
        Row("tick p99, scripted .pt, thread CPU time", c99, "us"),
        Row("tick max, scripted .pt", float(latencies["scripted"].max()) / 1e3, "us"),
    ]
    labels = {"eager": "eager Controller", "reference": "plain-Python reference"}
    for key, label in labels.items():
        e50, e99 = percentiles_us(latencies[key])
        rows.append(Row(f"tick p50, {label}", e50, "us", ratio=f"{s50 / e50:.2f}"))
        rows.append(Row(f"tick p99, {label}", e99, "us", ratio=f"{s99 / e99:.2f}"))
    return rows


def faulty_blocks(blocks: Sequence[torch.Tensor], every: int = 100) -> tuple[list[torch.Tensor], list[int]]:
    """Copies of ``blocks`` with a fault every ``every`` ticks, in turn a NaN sample, a 10-sample
    burst of +Inf on 3 channels and one 1e30 sample; returns them and the faulted tick indices."""
    out, faulted = [b.clone() for b in blocks], []
    for k, tick in enumerate(range(every // 2, len(out), every)):
        kind = k % 3
        if kind == 0:
            out[tick][17, 3] = float("nan")
        elif kind == 1:
            out[tick][40:50, 1:4] = float("inf")
        else:
            out[tick][63, 5] = 1e30
        faulted.append(tick)
    return out, faulted


def fault_rows(scripted, blocks: Sequence[torch.Tensor], warmup: int, clean_wall: np.ndarray) -> list[Row]:
    """The same stream with faults (fault policy: held, counted, safe gesture): tick times."""
    faulty, faulted = faulty_blocks(blocks)
    scripted.reset()
    wall, _, _ = tick_latencies(scripted.step, faulty, warmup)
    on_fault = np.array([wall[t - warmup] for t in faulted if t >= warmup])
    _, clean99 = percentiles_us(clean_wall)
    _, faulty99 = percentiles_us(wall)
    return [
        Row(f"tick p99, scripted, stream with a fault every 100 ticks ({len(on_fault)} faulted)", faulty99, "us"),
        Row("tick max of the faulted ticks (held samples)", float(on_fault.max()) / 1e3, "us", 2 * clean99, ratio=f"{on_fault.max() / 1e3 / clean99:.2f} x clean p99"),
    ]


def update_rows(scripted, eager: Controller, features: torch.Tensor, labels: torch.Tensor, recording: torch.Tensor, repeats: int) -> list[Row]:
    """The daily update (the target), its eager twin, and the whole daily calibration path."""
    with torch.no_grad():
        scripted_ms = median_ms(lambda: scripted.update(features, labels), repeats)
        eager_ms = median_ms(lambda: eager.update(features, labels), repeats)
        daily_ms = median_ms(lambda: daily_calibration(scripted, recording, labels), repeats)
    return [
        Row(f"daily update, scripted ({features.shape[0]} windows, median of {repeats})", scripted_ms, "ms", TARGETS["update_ms"]),
        Row("daily update, eager Controller", eager_ms, "ms", ratio=f"{scripted_ms / eager_ms:.2f}"),
        Row("features + calibrate + update, scripted", daily_ms, "ms"),
    ]


def daily_calibration(scripted, recording: torch.Tensor, labels: torch.Tensor) -> None:
    """The device's daily path: features of the calibration recording, min-max, exact update."""
    features = scripted.features(recording)
    scripted.calibrate(features)
    scripted.update(features, labels)


def footprint_rows(path: Path, scripted) -> list[Row]:
    rows = [Row("model file size", path.stat().st_size, "bytes"), Row("loaded module buffers (sum of nbytes)", buffer_bytes(scripted), "bytes")]
    rss = rss_growth(path)
    if rss is not None:
        rows += [
            Row("RSS growth, first torch.jit.load (fresh process)", rss[0], "bytes"),
            Row("RSS growth, first load + 10 ticks", rss[1], "bytes"),
            Row("RSS growth, second load (same process)", rss[2], "bytes"),
        ]
    return rows


@dataclass
class FormatRow:
    """One deployment format, measured on the same controller, blocks and calibration data."""

    format: str
    tick_p50_us: float
    tick_p99_us: float
    update_ms: float
    file_bytes: int
    load_ms: float
    first_tick_us: float
    export_s: float
    agreement: float


def format_rows(eager: Controller, blocks: Sequence[torch.Tensor], warmup: int, features: torch.Tensor, labels: torch.Tensor,
                repeats: int, formats: Sequence[str] = FORMATS) -> list[FormatRow]:
    """Export ``eager`` in each format, load it with ``load_exported`` and time it like the scripted rows."""
    rows, reference = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in formats:
            t0 = time.perf_counter()
            path = save_exported(eager, Path(tmp) / f"controller_{fmt}{SUFFIX[fmt]}", fmt)
            export_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            controller = load_exported(path)
            load_ms = 1e3 * (time.perf_counter() - t0)
            with torch.no_grad():
                t0 = time.perf_counter_ns()
                controller.step(blocks[0])
                first_us = (time.perf_counter_ns() - t0) / 1e3
                controller.reset()
                wall, _, decisions = tick_latencies(controller.step, blocks, warmup)
                update_ms = median_ms(lambda: controller.update(features, labels), repeats)
            reference = decisions if reference is None else reference
            p50, p99 = percentiles_us(wall)
            rows.append(FormatRow(fmt, p50, p99, update_ms, path.stat().st_size, load_ms, first_us, export_s,
                                  float(np.mean(np.array(decisions) == np.array(reference)))))
    return rows


def format_format_table(rows: list[FormatRow]) -> str:
    header = ("format", "tick p50", "tick p99", "daily update", "file size", "load", "first tick", "export", "same decisions")
    body = [(r.format, f"{r.tick_p50_us:.1f} us", f"{r.tick_p99_us:.1f} us", f"{r.update_ms:.2f} ms", f"{r.file_bytes / 1e6:.2f} MB",
             f"{r.load_ms:.0f} ms", f"{r.first_tick_us:.0f} us", f"{r.export_s:.1f} s", f"{r.agreement:.1%}") for r in rows]
    widths = [max(len(line[i]) for line in [header, *body]) for i in range(len(header))]
    fmt = "  ".join(f"{{:{'<' if i == 0 else '>'}{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header), "  ".join("-" * w for w in widths)] + [fmt.format(*line) for line in body])


def run_benchmark(n_features: int = 500, ticks: int = 2000, warmup: int = 200, repeats: int = 20, seed: int = 0, profile: bool = False,
                  formats: Sequence[str] = FORMATS) -> tuple[list[Row], dict]:
    """All measurements; returns the table rows and extra facts (agreement, load, profile text)."""
    torch.set_num_threads(1)
    eager, cal_features = calibrated_controller(n_features, seed)
    reference = ReferencePipeline(eager, SignalChain(mode="causal"))
    cal_labels = torch.randint(0, N_CLASSES, (N_CALIBRATION_WINDOWS,), generator=torch.Generator().manual_seed(seed + 2))
    blocks = list(synthetic_emg((warmup + ticks) * eager.hop, seed + 3).split(eager.hop))
    with tempfile.TemporaryDirectory() as tmp:
        path = save_controller(eager, Path(tmp) / "controller.pt")
        scripted = torch.jit.load(str(path))
        footprint = footprint_rows(path, scripted)
    latencies, cpu, decisions = {}, {}, {}
    with torch.no_grad():
        for name, pipeline in (("scripted", scripted), ("eager", eager), ("reference", reference)):
            latencies[name], cpu[name], decisions[name] = tick_latencies(pipeline.step, blocks, warmup)
    rows = tick_rows(latencies, cpu)
    with torch.no_grad():
        rows += fault_rows(scripted, blocks, warmup, latencies["scripted"])
    recording = calibration_recording(eager.window, eager.hop, seed + 1)
    rows += update_rows(scripted, eager, cal_features, cal_labels, recording, repeats) + footprint
    if formats:  # a fresh copy: the scripted rows above ran the daily update on `scripted`, not on `eager`
        fresh, _ = calibrated_controller(n_features, seed)
        formats_table = format_rows(fresh, blocks, warmup, cal_features, cal_labels, repeats, formats)
    facts = {
        "agreement_with_scripted": {k: float(np.mean(np.array(decisions["scripted"]) == np.array(v))) for k, v in decisions.items() if k != "scripted"},
        "load_average": _load_average(), "ticks": ticks, "warmup": warmup, "n_features": n_features,
        "threads": torch.get_num_threads(), "torch": torch.__version__,
    }
    if formats:
        facts["formats"] = [asdict(r) for r in formats_table]
    if profile or any(r.status == "FAIL" for r in rows if r.measure.startswith("tick")):
        with torch.no_grad():  # after the daily calibration above: other statistics, the same work per tick
            facts["profile"] = profile_scripted(scripted, blocks[:PROFILE_TICKS])
    return rows, facts


def _load_average() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def format_value(row: Row) -> str:
    if row.unit == "bytes":
        return f"{int(row.value):,} B"
    return f"{row.value:.1f} {row.unit}" if row.value >= 100 else f"{row.value:.2f} {row.unit}"


def format_table(rows: list[Row]) -> str:
    header = ("measure", "value", "target", "PASS/FAIL", "scripted/eager")
    body = [(r.measure, format_value(r), "-" if r.target is None else f"<= {r.target:g} {r.unit}", r.status, r.ratio or "-") for r in rows]
    widths = [max(len(line[i]) for line in [header, *body]) for i in range(len(header))]
    fmt = "  ".join(f"{{:{'<' if i == 0 else '>'}{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*header), "  ".join("-" * w for w in widths)]
    return "\n".join(lines + [fmt.format(*line) for line in body])


def print_report(rows: list[Row], facts: dict) -> None:
    """The header line, the table, and the agreement (and profile, when there is one)."""
    print(f"controller bench: fs {FS:g} Hz, {N_CHANNELS} channels, window 400 / hop 100 samples, M = {facts['n_features']}, "
          f"{N_CLASSES} classes, float32, vote {N_VOTE}; {facts['threads']} thread, {facts['ticks']} ticks after {facts['warmup']} warm-up, "
          f"torch {facts['torch']}, load average {facts['load_average']}")
    print(format_table(rows))
    print("scripted/eager: scripted value / that row's value (< 1: the scripted controller is faster)")
    print("decision agreement with the scripted controller: " + ", ".join(f"{k} {v:.1%}" for k, v in facts["agreement_with_scripted"].items()))
    if facts.get("formats"):
        print("\ndeployment formats (same controller, blocks and daily update; one thread; same decisions: vs the first row):")
        print(format_format_table([FormatRow(**r) for r in facts["formats"]]))
    if "profile" in facts:
        print(f"\nprofile of the scripted step ({min(PROFILE_TICKS, facts['warmup'] + facts['ticks'])} ticks):\n" + facts["profile"])


def run(repeats: int | None = None, quick: bool = False) -> bool:
    """The ``python -m bench`` entry: print the table; True when every target passed."""
    ticks, warmup = (300, 50) if quick else (2000, 200)
    rows, facts = run_benchmark(ticks=ticks, warmup=warmup, repeats=repeats or (3 if quick else 20))
    print_report(rows, facts)
    for r in rows:  # the timed rows, for python -m bench --contended
        if r.unit in ("us", "ms") and not r.measure.startswith("tick max"):
            record(r.measure, r.value * (1e-6 if r.unit == "us" else 1e-3))
    return not any(r.status == "FAIL" for r in rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.controller", description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=2000, help="measured ticks per pipeline (after warm-up)")
    parser.add_argument("--warmup", type=int, default=200, help="untimed ticks first (TorchScript profiling runs, caches)")
    parser.add_argument("--repeats", type=int, default=20, help="repeats of the daily update (median)")
    parser.add_argument("--n-features", type=int, default=500, help="M, random features")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="print a profile of the scripted step (also printed when a tick target fails)")
    parser.add_argument("--formats", default=",".join(FORMATS), help="deployment formats to compare, comma-separated ('' for none; aoti compiles C++)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows and facts here")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a target fails")
    args = parser.parse_args(argv)
    formats = [f for f in args.formats.split(",") if f]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        parser.error(f"--formats: unknown {unknown}; choose from {list(FORMATS)}")
    rows, facts = run_benchmark(args.n_features, args.ticks, args.warmup, args.repeats, args.seed, args.profile, formats)
    print_report(rows, facts)
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": [asdict(r) | {"status": r.status} for r in rows], "facts": facts}, indent=2))
    failed = any(r.status == "FAIL" for r in rows)
    return 1 if failed and args.strict else 0


if __name__ == "__main__":
    sys.exit(main())
