"""Daily and per-sample updates of incremental RF-RLSC at M = 500 (float64).

One DELTA day's calibration set: 2 repetitions x 7 classes x 37 windows = 518 windows of 64
channels (uniform [0, 1] stand-ins), RF features with gamma = 0.5, lambda = 0.01, a model
first fitted on a previous day's 518 windows. Methods:

* daily update — ours: :meth:`RLSC.update` with the day's 518 feature rows (the Gram kept
  since ``fit`` plus ``X^T X`` by one ``dsyrk``, one ``dpotrf``: :meth:`DeferredFactor.add_block`);
  (a) batch re-fit on all 1036 windows; (b) the original study's
  per-sample rank-1 update ``choldate.cholupdate(R, x)`` followed by two triangular solves
  (``scipy.linalg.solve_triangular``, BLAS on one thread: its fastest setting here) per
  sample for ``W``.
* streaming — ours: :meth:`RFRLSC.learn_one` per raw window (feature map included); the
  previous semiseparable :func:`rank_one_update` step (no longer in the package: its
  reference implementation lives in this file); and (b) per sample, on precomputed features. Median and p99
  over all streamed samples (repeats interleaved).

Daily-update times exclude the RF feature map (common to every method; printed on its own
row); streaming times for ``learn_one`` include it (baseline (b) gets the features free).
Errors are ``max |W - W_batch|`` against a batch fit on everything seen.
"""

from __future__ import annotations

import contextlib
import copy
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import choldate
import numpy as np
import scipy.linalg
import torch

from bench.contention import record
from deltacl.learners import RFRLSC, RLSC

M, LAM, GAMMA = 500, 0.01, 0.5
REPS, CLASSES, WINDOWS, CHANNELS = 2, 7, 37, 64
DAILY_SPEEDUP, W_TOL, STREAM_MEDIAN_US = 100.0, 1e-8, 150.0
#: the daily update's arithmetic floor: the Gram's upper triangle (k m^2, a syrk) + Cholesky (m^3 / 3)
FLOOR_FLOPS = REPS * CLASSES * WINDOWS * M * M + M**3 / 3


@dataclass
class Row:
    """One line of the table; times in seconds."""

    method: str
    median: float
    p99: float | None = None
    ratio: float | None = None  # time of baseline (b) / this time
    error: float | None = None  # max |W - W_batch|
    target: str = ""


def day(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A day's calibration set: windows ``(518, 64)`` in [0, 1], labels ``(518,)`` in rep/class blocks."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(REPS * CLASSES * WINDOWS, CHANNELS, generator=g, dtype=torch.float64)
    y = torch.arange(CLASSES).repeat_interleave(WINDOWS).repeat(REPS)
    return x, y


def timed(fn: Callable[[object], object], arg: object) -> tuple[float, object]:
    """Wall time of ``fn(arg)`` and its result."""
    start = time.perf_counter()
    out = fn(arg)
    return time.perf_counter() - start, out


def interleaved_medians(cases: dict[str, tuple[Callable[[object], object], Callable[[], object], int]], rounds: int) -> dict[str, tuple[float, object]]:
    """Median time and last result of each ``name: (fn, setup, runs per round)``.

    One warm-up each, then ``rounds`` rounds running every case in turn, so that a burst of
    load on a shared machine hits all cases alike rather than one case's whole sample.
    Cases with several runs per round get one more, untimed, first: after a long
    single-threaded case the torch thread pool has gone to sleep and its first run pays
    for the wake-up.
    """
    times: dict[str, list[float]] = {name: [] for name in cases}
    results = {name: fn(setup()) for name, (fn, setup, _) in cases.items()}
    for _ in range(rounds):
        for name, (fn, setup, runs) in cases.items():
            if runs > 1:
                fn(setup())
            for _ in range(runs):
                elapsed, results[name] = timed(fn, setup())
                times[name].append(elapsed)
    return {name: (float(np.median(t)), results[name]) for name, t in times.items()}


# -- baseline (b): the original study's per-sample update --------------------------------
@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run NumPy/SciPy's BLAS on one thread inside (b).

    The 7-column triangular solves of (b) are faster on one thread here (~235 vs ~290 ms a
    day), and OpenBLAS threads left spinning after (b) slowed the torch case run next by
    2-10x when the cases were interleaved.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def choldate_step(r: np.ndarray, b: np.ndarray, phi: np.ndarray, label: int) -> np.ndarray:
    """One sample: ``R <- chol(R^T R + phi phi^T)`` in place, ``b += phi e_y^T``, ``W = R^{-1} R^{-T} b``."""
    choldate.cholupdate(r, phi.copy())  # modifies both arguments in place
    b[:, label] += phi
    z = scipy.linalg.solve_triangular(r, b, trans="T", check_finite=False)
    return scipy.linalg.solve_triangular(r, z, check_finite=False)


def choldate_state(model: RLSC) -> tuple[np.ndarray, np.ndarray]:
    """Copies of ``R (m, m)`` and ``b (m, c)`` as C-ordered float64 arrays."""
    return np.ascontiguousarray(model.factor.numpy()).copy(), model.targets.numpy().copy()


def choldate_day(state: tuple[np.ndarray, np.ndarray], phi: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(b) on a day ``phi: (k, m)``: ``k`` rank-1 updates, ``W (m, c)`` after each."""
    r, b = state
    w = b
    with single_threaded_blas():
        for i in range(phi.shape[0]):
            w = choldate_step(r, b, phi[i], int(y[i]))
    return w


# -- the previous streaming step (semiseparable rank-1 update of R itself) ----------------
def rank_one_update(
    r: torch.Tensor, x: torch.Tensor, beta: float = 1.0, buffers: tuple[torch.Tensor, torch.Tensor] | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Upper factor of ``beta * R^T R + x x^T``, and ``A'^{-1} x`` for the weight update.

    The package's per-sample step before :class:`DeferredFactor`, kept here as this bench's
    reference only: with ``p = R^{-T} x``, ``A' = R^T (I + p p^T) R`` and the factor of
    ``I + p p^T`` is semiseparable (method C1 of Gill, Golub, Murray & Saunders, 1974), so
    ``R' = L^T R`` is one cumulative sum over rows (~5 passes over ``R``, memory-bound).

    Args:
        r: ``(m, m)`` upper-triangular factor with positive diagonal (not modified).
        x: ``(m,)`` new sample.
        beta: forgetting factor in (0, 1] applied to the old information.
        buffers: two ``(m, m)`` scratch tensors, distinct from ``r``, to avoid allocation in
            a streaming loop; the new factor is written into ``buffers[0]``.
    Returns:
        ``(r_new (m, m), gain (m,))`` with ``gain = (beta R^T R + x x^T)^{-1} x``. The gain
        needs no solve with ``r_new``: ``(I + p p^T)^{-1} p = p / (1 + |p|^2)``.
    """
    scale = beta**0.5
    p = torch.linalg.solve_triangular(r, x[None, :], upper=True, left=False)[0].div_(scale)  # p^T (sR) = x^T
    inv_sigma = torch.cumsum(p * p, 0).add_(1.0)
    inv_sigma_prev = torch.cat([inv_sigma.new_ones(1), inv_sigma[:-1]])
    d = torch.sqrt(inv_sigma / inv_sigma_prev)
    coef = p / (inv_sigma_prev * d)
    gain = torch.linalg.solve_triangular(r, (p / (scale * inv_sigma[-1]))[:, None], upper=True)[:, 0]
    result, prefix = buffers if buffers is not None else (torch.empty_like(r), torch.empty_like(r))
    # prefix[j] = sum_{i<=j} p_i (sR)[i, :]; its last row is the full sum (x), so the tail
    # sum_{i>j} p_i (sR)[i, :] = -(prefix[j] - prefix[-1]) is exactly zero below the diagonal.
    torch.mul(r, (p * scale)[:, None], out=result)
    torch.cumsum(result, 0, out=prefix)
    prefix.sub_(prefix[-1:].clone())
    torch.mul(r, (d * scale)[:, None], out=result)
    result.addcmul_(prefix, coef[:, None], value=-1.0)
    return result, gain


class SemiseparableStream:
    """The per-sample update before the deferred factor: ``rank_one_update`` on ``R`` + ``W`` step."""

    def __init__(self, model: RLSC) -> None:
        self.model = model
        self.r = model.factor.clone()
        self.buffers = (torch.empty_like(self.r), torch.empty_like(self.r))
        self.weights = model.weights.clone()
        self.targets = model.targets.clone()

    def learn_one(self, x: torch.Tensor, y: int) -> None:
        """``y`` is the class column (the labels here are 0..6)."""
        phi = self.model.transform(self.model._check_x(x[None]))[0]
        old = self.r
        self.r, gain = rank_one_update(old, phi, 1.0, self.buffers)
        self.buffers = (old, self.buffers[1])
        self.targets[:, y].add_(phi)
        residual = -(phi @ self.weights)
        residual[y] += 1.0
        self.weights.add_(torch.outer(gain, residual))


def stream_times(step: Callable[[int], object], n: int) -> np.ndarray:
    """Per-sample wall times ``(n,)`` of ``step(i)`` for ``i < n``."""
    times = np.empty(n)
    for i in range(n):
        start = time.perf_counter()
        step(i)
        times[i] = time.perf_counter() - start
    return times


# -- the benchmark -----------------------------------------------------------------------
def daily_rows(prev: tuple[torch.Tensor, torch.Tensor], today: tuple[torch.Tensor, torch.Tensor], repeats: int) -> list[Row]:
    rf = RFRLSC(lam=LAM, gamma=GAMMA, n_features=M, seed=0)
    rf.fit(*prev)
    phi_prev, phi_day = rf.transform(prev[0]), rf.transform(today[0])
    phi_all, y_all = torch.cat([phi_prev, phi_day]), torch.cat([prev[1], today[1]])
    base = RLSC(lam=LAM, fit_intercept=False).fit(phi_prev, prev[1])  # on RF features: no bias column, as RFRLSC

    phi_np, y_np = phi_day.numpy(), today[1].numpy()
    fast = 3  # runs per round of the millisecond cases: their medians pool 3x more samples
    measured = interleaved_medians(
        {
            "ours": (lambda m: m.update(phi_day, today[1]), lambda: copy.deepcopy(base), fast),
            "batch": (lambda _: RLSC(lam=LAM, fit_intercept=False).fit(phi_all, y_all), lambda: None, fast),
            "features": (lambda x: rf.transform(x), lambda: today[0], fast),
            "choldate": (lambda s: choldate_day(s, phi_np, y_np), lambda: choldate_state(base), 1),
        },
        rounds=repeats,
    )
    (t_ours, ours), (t_batch, batch), (t_feat, _), (t_b, w_b) = (measured[k] for k in ("ours", "batch", "features", "choldate"))
    w_batch = batch.weights

    err_ours = float((ours.weights - w_batch).abs().max())
    err_b = float(np.abs(w_b - w_batch.numpy()).max())
    ok = t_b / t_ours >= DAILY_SPEEDUP and err_ours <= W_TOL
    peak = mm_peak_flops()
    t_floor = FLOOR_FLOPS / peak
    floor_note = (
        f"{FLOOR_FLOPS:.2e} flops / torch.mm peak {peak / 1e9:.1f} GFLOP/s ({torch.get_num_threads()} thread(s)); "
        f"ours achieves {FLOOR_FLOPS / t_ours / 1e9:.1f} GFLOP/s = {t_ours / t_floor:.2f}x the floor"
    )
    return [
        Row("daily: ours, RLSC.update (syrk + potrf, k=518)", t_ours, None, t_b / t_ours, err_ours, f"{'PASS' if ok else 'FAIL'} (>= {DAILY_SPEEDUP:.0f}x, err <= {W_TOL:g})"),
        Row("daily: (a) batch re-fit on all 1036 windows", t_batch, None, t_b / t_batch, 0.0),
        Row("daily: (b) choldate.cholupdate + 2 solves / sample", t_b, None, 1.0, err_b),
        Row("daily: RF feature map of 518 windows (not in the above)", t_feat),
        Row("daily: floor (Gram k m^2 + Cholesky m^3/3 at the torch.mm peak)", t_floor, None, t_b / t_floor, None, floor_note),
    ]


def mm_peak_flops(size: int = 1024, runs: int = 7) -> float:
    """float64 ``torch.mm`` rate (flop/s) of ``(size, size)`` matrices at the current thread count (median of runs)."""
    a = torch.randn(size, size, dtype=torch.float64)
    b = torch.randn(size, size, dtype=torch.float64)
    torch.mm(a, b)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        torch.mm(a, b)
        times.append(time.perf_counter() - start)
    return 2.0 * size**3 / float(np.median(times))


def streaming_rows(prev: tuple[torch.Tensor, torch.Tensor], today: tuple[torch.Tensor, torch.Tensor], repeats: int, n: int) -> list[Row]:
    base = RFRLSC(lam=LAM, gamma=GAMMA, n_features=M, seed=0).fit(*prev)
    x, y = today[0][:n], today[1][:n]
    ys = y.tolist()
    phi_np = base.transform(x).numpy()
    w_batch = RFRLSC(lam=LAM, gamma=GAMMA, n_features=M, seed=0).fit(torch.cat([prev[0], x]), torch.cat([prev[1], y])).weights

    def ours() -> tuple[np.ndarray, torch.Tensor]:
        model = copy.deepcopy(base)
        times = stream_times(lambda i: model.learn_one(x[i], ys[i]), n)
        return times, model.weights

    def previous() -> tuple[np.ndarray, torch.Tensor]:
        stream = SemiseparableStream(copy.deepcopy(base))
        times = stream_times(lambda i: stream.learn_one(x[i], ys[i]), n)
        return times, stream.weights

    def original() -> tuple[np.ndarray, torch.Tensor]:
        r, b = choldate_state(base)
        out: list[np.ndarray] = []
        with single_threaded_blas():
            times = stream_times(lambda i: out.append(choldate_step(r, b, phi_np[i], ys[i])), n)
        return times, torch.from_numpy(out[-1])

    results: dict[str, tuple[np.ndarray, float]] = {}
    methods = {"ours": ours, "previous": previous, "original": original}
    for fn in methods.values():  # warm-up
        fn()
    pooled: dict[str, list[np.ndarray]] = {k: [] for k in methods}
    for _ in range(repeats):
        for key, fn in methods.items():  # interleaved, so load spikes hit all methods alike
            times, weights = fn()
            pooled[key].append(times)
            results[key] = (times, float((weights - w_batch).abs().max()))
    stats = {k: (float(np.median(np.concatenate(v))), float(np.percentile(np.concatenate(v), 99))) for k, v in pooled.items()}
    t_b = stats["original"][0]
    ok = stats["ours"][0] <= STREAM_MEDIAN_US * 1e-6
    total = n * repeats
    return [
        Row(f"stream: ours, RFRLSC.learn_one (deferred, J={base.fold_every}) [{total}]", *stats["ours"], t_b / stats["ours"][0], results["ours"][1], f"{'PASS' if ok else 'FAIL'} (median <= {STREAM_MEDIAN_US:.0f} us)"),
        Row(f"stream: previous, semiseparable rank_one_update [{total}]", *stats["previous"], t_b / stats["previous"][0], results["previous"][1]),
        Row(f"stream: (b) choldate.cholupdate + 2 solves [{total}]", *stats["original"], 1.0, results["original"][1]),
    ]


def fmt_time(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    return f"{seconds * 1e6:.0f} us" if seconds < 1e-3 else f"{seconds * 1e3:.2f} ms"


def table(rows: list[Row]) -> str:
    head = ("method", "median", "p99", "vs (b)", "max|W-W_batch|", "target")
    lines = [
        (
            r.method,
            fmt_time(r.median),
            fmt_time(r.p99),
            "-" if r.ratio is None else f"{r.ratio:.1f}x",
            "-" if r.error is None else f"{r.error:.1e}",
            r.target,
        )
        for r in rows
    ]
    widths = [max(len(str(c)) for c in col) for col in zip(head, *lines)]
    out = [" | ".join(str(c).ljust(w) for c, w in zip(head, widths)), "-+-".join("-" * w for w in widths)]
    out += [" | ".join(str(c).ljust(w) for c, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


def run(repeats: int | None = None, quick: bool = False) -> bool:
    """Print the table; True when every target passed."""
    repeats = repeats or (3 if quick else 7)
    n_stream = 300 if quick else REPS * CLASSES * WINDOWS
    prev, today = day(0), day(1)
    rows = daily_rows(prev, today, repeats) + streaming_rows(prev, today, max(1, repeats // 2), n_stream)
    print(f"M={M}, lambda={LAM}, gamma={GAMMA}, day = {REPS} reps x {CLASSES} classes x {WINDOWS} windows x {CHANNELS} channels, float64")
    load = " ".join(f"{v:.2f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "unknown"
    print(f"torch threads {torch.get_num_threads()}, load average {load}")
    print(f"daily: median of {repeats} interleaved rounds (x3 runs for the ms cases); stream: {max(1, repeats // 2)} interleaved passes of {n_stream} samples")
    print(table(rows))
    for r in rows:  # for python -m bench --contended
        record(r.method, r.median)
    return all(not r.target or r.target.startswith("PASS") for r in rows)
