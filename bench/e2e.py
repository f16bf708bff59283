"""End to end: the original authors' study, deltacl (feature cache cold / warm) against a
reimplementation of the original approach, each run in a fresh process (start-up counts).

The study: one synthetic DELTA-size subject (6 days, 7 classes x 10 repetitions of 2 s at
2 kHz, 64 channels), chronological order, RLSC and RF-RLSC (the configs in ``conf/learner``),
batch + incremental, every day tested after every day (the accuracy matrix).

* **deltacl**: ``python -m deltacl -m +scenario=days scenario.settings=[batch,incremental]
  learner=rlsc,rf_rlsc`` (one process, both learners, defaults otherwise: TensorBoard logger,
  checkpoints), with an empty feature-cache folder (cold) and again with it filled (warm).
* **original**: this file run as ``python -m bench.e2e --original FOLDER``: per day, h5py read,
  ``scipy.signal.filtfilt`` (notch, then 4th-order Butterworth 20-500 Hz, ``(b, a)`` form) per
  2 s clip, RMS windows (200 / 50 ms), the day's windows pickled in ``FOLDER/day<d>.pkl`` (the
  authors' per-day cache: cold = empty folder, warm = filled); per-day min-max from the
  calibration windows; RLSC / RF-RLSC (M = 500) fitted on day 1 by a Cholesky solve, and in
  the incremental setting updated sample by sample with ``choldate.cholupdate`` and two
  triangular solves (as in the original study's loop, :mod:`bench.update`).

Both sides print ACC (the final model's mean accuracy over the 6 days' test repetitions) so
the comparison is of the same work. Targets: deltacl warm >= 5x faster than the original warm;
deltacl cold >= 2x faster than the original cold. ``--quick``: one run of each (else the best of 2).

Start-up is timed on its own (a fresh ``python -c "import ..."`` of each side's modules:
torch + Hydra + deltacl against numpy + scipy + h5py + choldate) and the table also compares
the work after it (wall - start-up): a fresh process's ``import torch`` bounds the warm ratio.

Also the default run: ``python -m deltacl +scenario=days`` (rf_rlsc, batch + incremental +
joint) cold and warm: targets <= 15 s and <= 5 s. And, for scale, the warm study run again in
one long-lived process through the API (``--in-process``: Hydra's compose + ``deltacl.app.run``,
three rounds, the best after the first), which a fresh process per run cannot show.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LEARNERS = ("rlsc", "rf_rlsc")
#: the imports each side's fresh process needs before it does any work (timed separately)
STARTUP_IMPORTS = {"deltacl": "torch, hydra, deltacl.app, deltacl.scenarios.study", "original": "numpy, scipy.signal, scipy.linalg, h5py, choldate"}
WARM_SPEEDUP, COLD_SPEEDUP, DEFAULT_COLD_S, DEFAULT_WARM_S = 5.0, 2.0, 15.0, 5.0
FS, POWERLINE, N_REPS, CAL_REPS, WINDOW, HOP = 2000.0, 50.0, 10, 2, 400, 100
RLSC_LAM, RF_LAM, RF_GAMMA, RF_M = 1.0, 0.01, 0.5, 500


# ------------------------------------------------------------------ the original approach
def day_features(path: Path) -> dict:
    """Filter every 2 s clip of one DELTA file with ``filtfilt`` and take RMS windows."""
    import h5py
    import scipy.signal

    with h5py.File(path, "r") as f:
        matrix = np.asarray(f[path.stem][()], dtype=np.float64)
    emg, labels = matrix[:, :-1], matrix[:, -1].astype(int)
    b_notch, a_notch = scipy.signal.iirnotch(POWERLINE, 30.0, FS)
    b_band, a_band = scipy.signal.butter(4, [20.0, 500.0], btype="bandpass", fs=FS)
    xs, ys, reps = [], [], []
    change = np.flatnonzero(np.diff(labels)) + 1
    for start, stop in zip(np.r_[0, change], np.r_[change, len(labels)]):
        clip_len = (stop - start) // N_REPS
        for rep in range(N_REPS):
            clip = emg[start + rep * clip_len : start + (rep + 1) * clip_len]
            clip = scipy.signal.filtfilt(b_notch, a_notch, clip, axis=0)
            clip = scipy.signal.filtfilt(b_band, a_band, clip, axis=0)
            for w in range(0, clip.shape[0] - WINDOW + 1, HOP):
                xs.append(np.sqrt(np.mean(clip[w : w + WINDOW] ** 2, axis=0)))
                ys.append(labels[start])
                reps.append(rep)
    return {"x": np.array(xs), "y": np.array(ys), "rep": np.array(reps)}


def load_days(files: list[Path], cache: Path) -> list[dict]:
    """The authors' cache: ``cache/day<d>.pkl`` per day, computed when absent."""
    days = []
    for d, path in enumerate(files):
        pkl = cache / f"day{d}.pkl"
        if pkl.is_file():
            with open(pkl, "rb") as f:
                days.append(pickle.load(f))
            continue
        feats = day_features(path)
        with open(pkl, "wb") as f:
            pickle.dump(feats, f)
        days.append(feats)
    return days


def normalized(day: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-channel min-max from the calibration windows; ``(x, y, calibration mask)``."""
    cal = day["rep"] < CAL_REPS
    lo, hi = day["x"][cal].min(0), day["x"][cal].max(0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return (day["x"] - lo) / span, day["y"], cal


def feature_map(name: str, n_inputs: int):
    if name == "rlsc":
        return lambda x: np.hstack([x, np.ones((x.shape[0], 1))]), RLSC_LAM
    rng = np.random.default_rng(0)
    omega, phase = rng.normal(0.0, np.sqrt(2 * RF_GAMMA), (n_inputs, RF_M)), rng.uniform(0, 2 * np.pi, RF_M)
    return lambda x: np.sqrt(2.0 / RF_M) * np.cos(x @ omega + phase), RF_LAM


def accuracy_of(w: np.ndarray, phi: np.ndarray, y: np.ndarray, rep: np.ndarray) -> float:
    """Mean over test repetitions of the accuracy in each."""
    pred = (phi @ w).argmax(1)
    return float(np.mean([np.mean(pred[rep == r] == y[rep == r]) for r in np.unique(rep)]))


def original_study(files: list[Path], cache: Path) -> dict:
    """ACC per learner and setting; batch: day-1 model; incremental: choldate per sample."""
    import choldate
    import scipy.linalg
    from threadpoolctl import threadpool_limits

    raw = load_days(files, cache)
    days = [normalized(d) for d in raw]
    n_classes = int(max(d[1].max() for d in days)) + 1
    out = {}
    for name in LEARNERS:
        phi_of, lam = feature_map(name, days[0][0].shape[1])
        phis = [phi_of(x) for x, _, _ in days]
        tests = [(phi[~cal], y[~cal], day_rep[~cal]) for phi, (_, y, cal), day_rep in zip(phis, days, [d["rep"] for d in raw])]
        phi0, (_, y0, cal0) = phis[0][days[0][2]], days[0]
        targets = np.eye(n_classes)[y0[cal0]]
        r = scipy.linalg.cholesky(phi0.T @ phi0 + lam * np.eye(phi0.shape[1]))  # upper
        b = phi0.T @ targets
        w = scipy.linalg.cho_solve((r, False), b)
        matrix = {"batch": [[accuracy_of(w, *t) for t in tests]], "incremental": [[accuracy_of(w, *t) for t in tests]]}
        r, b = np.ascontiguousarray(r), b.copy()
        with threadpool_limits(limits=1, user_api="blas"):
            for phi, (_, y, cal) in zip(phis[1:], days[1:]):
                for row, label in zip(phi[cal], y[cal]):
                    choldate.cholupdate(r, row.copy())
                    b[:, label] += row
                    w = scipy.linalg.solve_triangular(r, scipy.linalg.solve_triangular(r, b, trans="T", check_finite=False), check_finite=False)
                matrix["incremental"].append([accuracy_of(w, *t) for t in tests])
                matrix["batch"].append(matrix["batch"][0])
        out[name] = {s: float(np.mean(m[-1])) for s, m in matrix.items()}
    return out


# ------------------------------------------------------------------ deltacl in one long-lived process
def in_process_study(features: Path, out: Path, rounds: int = 3) -> list[float]:
    """The same study (both learners, batch + incremental) run ``rounds`` times in this one
    process through the API (Hydra's compose + :func:`deltacl.app.run`), each into a new
    folder, with the feature cache warm: what a notebook or a study server pays per run once
    torch and the code are loaded. Returns the wall time of each round (the first pays the
    imports)."""
    from hydra import compose, initialize_config_dir

    from deltacl.app import config_dir
    from deltacl.app import run as run_app

    times = []
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        for i in range(rounds):
            start = time.perf_counter()
            for learner in LEARNERS:
                overrides = ["+scenario=days", "scenario.settings=[batch,incremental]", f"learner={learner}", f"cache.dir={features}", "progress=false"]
                with contextlib.redirect_stdout(io.StringIO()):
                    run_app(compose(config_name="config", overrides=overrides), out / f"round{i}" / learner)
            times.append(time.perf_counter() - start)
    return times


# ------------------------------------------------------------------ the timed runs
def timed(cmd: list[str], env: dict) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return elapsed, proc.stdout


def deltacl_cmd(run_dir: Path, features: Path, overrides: list[str], multirun: bool) -> list[str]:
    where = f"hydra.sweep.dir={run_dir}" if multirun else f"hydra.run.dir={run_dir}"
    return [sys.executable, "-m", "deltacl", *(["-m"] if multirun else []), "+scenario=days", *overrides, where, f"cache.dir={features}", "progress=false"]


def deltacl_acc(sweep_dir: Path) -> dict:
    out = {}
    for job in sorted(p for p in sweep_dir.iterdir() if (p / "summary.json").is_file()):
        summary = json.loads((job / "summary.json").read_text())
        out[summary["learner"]] = {s: v["average_accuracy"] for s, v in summary["settings"].items()}
    return out


def load_line() -> str:
    one, five, _ = os.getloadavg()
    return f"load average (1 / 5 min): {one:.2f} / {five:.2f} on {os.cpu_count()} cores"


def run(repeats: int | None = None, quick: bool = False) -> bool:
    from deltacl.data.synthetic import SyntheticDelta

    rounds = 1 if quick else (repeats or 2)
    data = SyntheticDelta()  # generated once (untimed) into the data cache; both sides read these files
    files = data.day_files("P01")
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    study = ["scenario.settings=[batch,incremental]", "learner=rlsc,rf_rlsc"]
    times: dict[str, list[float]] = {k: [] for k in ("deltacl cold", "deltacl warm", "original cold", "original warm", "default cold", "default warm", "deltacl start-up", "original start-up",
                                                     "deltacl in-process first", "deltacl in-process again")}
    acc: dict[str, dict] = {}
    print(load_line())
    with tempfile.TemporaryDirectory(prefix="bench-e2e-") as tmp:
        tmp = Path(tmp)
        for i in range(rounds):  # interleaved: a burst of load hits every case alike
            features, pickles = tmp / f"features{i}", tmp / f"pickles{i}"
            pickles.mkdir()
            for phase in ("cold", "warm"):
                t, _ = timed(deltacl_cmd(tmp / f"d{i}{phase}", features, study, multirun=True), env)
                times[f"deltacl {phase}"].append(t)
                acc["deltacl"] = deltacl_acc(tmp / f"d{i}{phase}")
                t, out = timed([sys.executable, "-m", "bench.e2e", "--original", str(pickles), *map(str, files)], env)
                times[f"original {phase}"].append(t)
                acc["original"] = json.loads(out.strip().splitlines()[-1])
            for side, modules in STARTUP_IMPORTS.items():  # what every fresh process pays before any work
                t, _ = timed([sys.executable, "-c", f"import {modules}"], env)
                times[f"{side} start-up"].append(t)
            t, out = timed([sys.executable, "-m", "bench.e2e", "--in-process", str(features), str(tmp / f"inproc{i}")], env)
            rounds_s = json.loads(out.strip().splitlines()[-1])
            times["deltacl in-process first"].append(rounds_s[0])
            times["deltacl in-process again"].append(min(rounds_s[1:]))
            default_features = tmp / f"default{i}"
            for phase in ("cold", "warm"):
                t, _ = timed(deltacl_cmd(tmp / f"def{i}{phase}", default_features, [], multirun=False), env)
                times[f"default {phase}"].append(t)
    best = {k: min(v) for k, v in times.items()}
    print(f"\nend to end (6 DELTA-size days, RLSC + RF-RLSC, batch + incremental), best of {rounds}, each a fresh process, OMP_NUM_THREADS={env['OMP_NUM_THREADS']}")
    print(f"{'run':<16} | {'wall s':>7} | {'vs original cold':>16} | {'vs original warm':>16} | {'start-up s':>10} | {'work s':>7} | {'work vs original':>16}")
    for k in ("original cold", "original warm", "deltacl cold", "deltacl warm"):
        side, phase = k.split()
        work = {s: best[f"{s} {phase}"] - best[f"{s} start-up"] for s in ("original", "deltacl")}
        print(f"{k:<16} | {best[k]:7.2f} | {best['original cold'] / best[k]:15.1f}x | {best['original warm'] / best[k]:15.1f}x | "
              f"{best[f'{side} start-up']:10.2f} | {work[side]:7.2f} | {work['original'] / work[side]:15.1f}x")
    print(f"start-up = a fresh `python -c 'import ...'` of each side's modules ({STARTUP_IMPORTS['deltacl']} / {STARTUP_IMPORTS['original']}); "
          "work = wall - start-up, compared at the same phase (cold with cold, warm with warm)")
    again = best["deltacl in-process again"]
    print(f"deltacl warm, one long-lived process (the study again through the API, torch already imported): {again:.2f} s a run "
          f"= {best['original warm'] / again:.1f}x the original warm's fresh process (first run in that process {best['deltacl in-process first']:.2f} s); "
          "not the target's measure (a fresh process per run), what a notebook or study server would see")
    print("\nACC (final model, mean over the 6 days' test repetitions):")
    print(f"{'learner':<8} | {'setting':<11} | {'deltacl':>7} | {'original':>8}")
    for name in LEARNERS:
        for setting in ("batch", "incremental"):
            print(f"{name:<8} | {setting:<11} | {acc['deltacl'][name][setting]:7.3f} | {acc['original'][name][setting]:8.3f}")
    warm_ok = best["original warm"] / best["deltacl warm"] >= WARM_SPEEDUP
    cold_ok = best["original cold"] / best["deltacl cold"] >= COLD_SPEEDUP
    dcold_ok, dwarm_ok = best["default cold"] <= DEFAULT_COLD_S, best["default warm"] <= DEFAULT_WARM_S
    print(f"\ndefault run `python -m deltacl +scenario=days`: cold {best['default cold']:.2f} s (target <= {DEFAULT_COLD_S:.0f} s: {'PASS' if dcold_ok else 'FAIL'}), "
          f"warm {best['default warm']:.2f} s (target <= {DEFAULT_WARM_S:.0f} s: {'PASS' if dwarm_ok else 'FAIL'})")
    print(f"deltacl warm vs original warm: {best['original warm'] / best['deltacl warm']:.1f}x (target >= {WARM_SPEEDUP:.0f}x: {'PASS' if warm_ok else 'FAIL'}); "
          f"deltacl's start-up alone bounds it at {best['original warm'] / best['deltacl start-up']:.1f}x")
    print(f"deltacl cold vs original cold: {best['original cold'] / best['deltacl cold']:.1f}x (target >= {COLD_SPEEDUP:.0f}x: {'PASS' if cold_ok else 'FAIL'})")
    print(load_line())
    return warm_ok and cold_ok and dcold_ok and dwarm_ok


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--in-process":
        print(json.dumps(in_process_study(Path(argv[1]), Path(argv[2]))))
        return 0
    if argv and argv[0] == "--original":
        cache, files = Path(argv[1]), [Path(p) for p in argv[2:]]
        print(json.dumps(original_study(files, cache)))
        return 0
    ok = run(quick="--quick" in argv)
    return 0 if ok or "--strict" not in argv else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
