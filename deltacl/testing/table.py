"""The reliability table of the README: every measurement of the harness, one Markdown row each.

:func:`measure` runs the bad-input fault table and the fuzzers per loader, the kill-and-resume
and corruption runs, the numerics and the controller cases; :func:`run_folder_rows` the
run-folder and config-value families. Each returns the table's lines and whether every check
passed; ``python -m deltacl.reliability`` (:mod:`deltacl.testing.__main__`) prints them.
"""

from __future__ import annotations

import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Callable

from deltacl.testing.app_runs import CLEAN, SILENT, TRACEBACK
from deltacl.testing.controller import calibration_cases, controller_checkpoint, controller_emg, refusal_outcome, stream_fault_cases, stream_fault_outcome
from deltacl.testing.controller_files import tampered_controller_cases, untrusted_file_cases
from deltacl.testing.faults import run_faults
from deltacl.testing.fuzz import FUZZ_KINDS, run_fuzz
from deltacl.testing.interrupt import SWEEP_UNITS, checkpoints_load, corrupt_and_rerun, kill_and_resume, run_sweep
from deltacl.testing.numerics import forgetting_condition, one_thread, stream_vs_batch
from deltacl.testing.runs import run_all

def controller_outcomes(workdir: Path) -> dict[str, dict[str, str]]:
    """Every controller case: ``{group: {case: outcome}}`` (groups: the reliability table's rows)."""
    import torch

    from deltacl.export.build import controller_from_checkpoint, save_controller

    with warnings.catch_warnings(), one_thread():
        warnings.simplefilter("ignore")
        checkpoint = controller_checkpoint(workdir / "ckpt" / "S1__0__incremental.pt")
        scripted = torch.jit.script(controller_from_checkpoint(checkpoint))
        make = lambda: torch.jit.script(controller_from_checkpoint(checkpoint))  # noqa: E731
        emg, _ = controller_emg(6000, seed=3)
        streams = {name: stream_fault_outcome(make, emg, inject) for name, inject in stream_fault_cases().items()}
        calibration = {}
        for name, call in calibration_cases().items():
            calibration[name] = refusal_outcome(scripted, call)
        good = save_controller(controller_from_checkpoint(checkpoint), workdir / "good" / "controller.pt")
        other = save_controller(controller_from_checkpoint(controller_checkpoint(workdir / "ckpt2" / "S1__0__incremental.pt", seed=1)), workdir / "other" / "controller.pt")
        tampered = {name: case() for name, case in tampered_controller_cases(good, other, workdir / "tampered").items()}
        untrusted = {name: case() for name, case in untrusted_file_cases(workdir, checkpoint).items()}
    return {"stream": streams, "calibration": calibration, "tampered": tampered, "untrusted": untrusted}


CONTROLLER_ROWS = {
    "stream": "Controller faults in the stream (NaN / Inf / 1e30 / out of range / dead channel)",
    "calibration": "Controller daily path: bad calibration, features, labels, blocks",
    "tampered": "Tampered controller file (manifest verified before load)",
    "untrusted": "Untrusted checkpoint / kpca files",
}


def controller_rows(workdir: Path, log: Callable[[str], None] = print) -> tuple[list[str], bool]:
    """The table rows (tried / clean / traceback / silent wrong) and whether every case was clean."""
    outcomes = controller_outcomes(workdir)
    lines, ok = [], True
    for group, title in CONTROLLER_ROWS.items():
        counts = Counter(outcomes[group].values())
        tried = sum(counts.values())
        ok &= counts["clean"] == tried
        lines.append(f"| {title} | {tried} cases | {counts['clean']} clean, {counts['traceback']} traceback, {counts['silent wrong']} silent wrong |")
        for name, outcome in outcomes[group].items():
            if outcome != "clean":
                log(f"FAILED controller case ({group}): {name}: {outcome}")
    return lines, ok




LOADER_NAMES = {"delta": "DELTA (.h5)", "flexemg": "flexemg (.mat)", "folder-h5": "own recordings (.h5)", "folder-npz": "own recordings (.npz)"}


def measure(quick: bool, workdir: Path, log: Callable[[str], None] = print) -> tuple[list[str], bool]:
    """Run everything; returns the Markdown table's lines and whether every check passed."""
    ok = True
    lines = ["| What | Tried | Result |", "| --- | --- | --- |"]

    started = time.perf_counter()
    outcomes = run_faults(workdir / "faults", study=None if quick else True)
    fuzz_examples = 300 if quick else 3000
    fuzz = run_fuzz(workdir / "fuzz", fuzz_examples, seed=0)
    for loader, name in LOADER_NAMES.items():
        mine = [o for o in outcomes if o.fault.loader == loader]
        good = sum(o.ok for o in mine)
        escaped = sum(o.status == "escaped" for o in mine)
        accepted = sum(o.status == "accepted" for o in mine)
        counts = fuzz[loader]
        total = sum(counts.values())
        ok &= good == len(mine) and counts["escaped"] == 0
        lines.append(
            f"| Bad input, {name} | {len(mine)} fault cases, {total} fuzzed files | {good}/{len(mine)} refused with one DeltaclError naming file and field"
            f" ({escaped} escaped, {accepted} accepted, {sum(o.partial for o in mine)} partial results); fuzz: {counts['refused']} refused,"
            f" {counts['valid']} valid recordings, {counts['escaped']} escaped |"
        )
    for o in outcomes:
        if not o.ok:
            log(f"FAILED fault case: {o.describe()}")
    for escape in fuzz["_escapes"]:
        log(f"FAILED fuzz example: {escape}")
    log(f"bad input: {len(outcomes)} fault cases ({'loader' if quick else 'whole study'}) and {sum(sum(fuzz[k].values()) for k in FUZZ_KINDS)} fuzz examples in {time.perf_counter() - started:.1f} s")

    started = time.perf_counter()
    base = workdir / "sweep"
    reference, cache = base / "reference", base / "cache"
    run_sweep(reference, cache)
    kill_report = kill_and_resume(base, kills=6 if quick else 12, seed=1, reference=reference)
    broken = corrupt_and_rerun(base, reference, cache)
    loaded_ref, failed_ref = checkpoints_load(reference)
    loaded_res, failed_res = checkpoints_load(kill_report["run_dir"])
    repaired = [b for b in broken if b["refused"] is None and b.get("identical") == 1 and len(b["warnings"]) == 1]
    quarantined = sum(bool(b["quarantined"]) for b in broken)
    rewritten = sum(b["corruption"].startswith("results.csv") and b in repaired for b in broken)
    compared = kill_report["compared"] + sum(b.get("compared", 0) for b in broken)
    lost = kill_report["lost"] + sum(b.get("lost", 0) for b in broken)
    duplicated = kill_report["duplicated"] + kill_report["extra"] + sum(b.get("duplicated", 0) + b.get("extra", 0) for b in broken)
    ok &= kill_report["identical"] == 1 and kill_report["kills"] >= 5 and len(repaired) == len(broken) and not failed_ref and not failed_res and lost == 0 and duplicated == 0
    lines.append(
        f"| SIGKILL during a sweep ({SWEEP_UNITS} units) | {kill_report['kills']} kills at seeded random points, {kill_report['resumes']} runs resumed |"
        f" {kill_report['compared']} rows compared: {kill_report['lost']} lost, {kill_report['duplicated'] + kill_report['extra']} duplicated,"
        f" results.csv {'byte-identical' if kill_report['identical'] else 'DIFFERENT'}; {kill_report['half_written_parts_seen']} half-written parts seen |"
    )
    lines.append(
        f"| Corrupted result files | {len(broken)} ({quarantined} parts, {len(broken) - quarantined} results.csv), rerun each |"
        f" {len(repaired)}/{len(broken)} detected with a warning naming the file: {quarantined} parts moved to parts/corrupt/ and recomputed,"
        f" {rewritten} results.csv rewritten from the parts; 0 appended to |"
    )
    lines.append(f"| Rows compared after kills and corruptions | {compared} rows | {lost} lost, {duplicated} duplicated |")
    lines.append(
        f"| Checkpoints (checkpoints/ and kpca/) | {loaded_ref + loaded_res + len(failed_ref) + len(failed_res)} files of the reference and the resumed run |"
        f" {loaded_ref + loaded_res} load with torch.load(weights_only=True), {len(failed_ref) + len(failed_res)} fail |"
    )
    for b in broken:
        if b not in repaired:
            log(f"FAILED corruption: {b}")
    log(f"interrupted work: {time.perf_counter() - started:.1f} s")

    started = time.perf_counter()
    stream = stream_vs_batch(10**5, 500)
    ok &= stream["rel_error"] < 1e-6
    lines.append(
        f"| Streaming vs batch RF-RLSC (64-d inputs, 7 classes) | 10^5 learn_one updates at M = 500 |"
        f" max relative weight error {stream['rel_error']:.1e} (bound 1e-6) in {stream['seconds']:.1f} s ({stream['us_per_update']:.0f} us/update, 1 thread) |"
    )
    trace = forgetting_condition(20000, 500, beta=0.999, every=1000)
    worst, last = max(c for _, c, _ in trace), trace[-1][1]
    ok &= worst < 20.0
    lines.append(f"| Forgetting factor 0.999, bounded inputs | 2 x 10^4 updates at M = 500, cond(R) every 10^3 | cond_2(R) <= {worst:.1f} (last {last:.1f}; test bound 20) |")
    log(f"numerics: {time.perf_counter() - started:.1f} s")

    started = time.perf_counter()
    controller_lines, controller_ok = controller_rows(workdir / "controller", log)
    lines += controller_lines
    ok &= controller_ok
    log(f"controller: {time.perf_counter() - started:.1f} s")
    return lines, ok


#: table rows of the run-folder / config-value families, in order
RUN_FOLDER_FAMILIES = (
    "Re-run with other settings",
    "Colliding subject names",
    "Ragged days",
    "Duplicate / empty orders",
    "Non-finite hyperparameters",
    "Export settings",
    "Learner memory",
    "Disk full / unwritable",
    "Concurrent runs",
)


def run_folder_rows(workdir: Path, log: Callable[[str], None] = print) -> tuple[list[str], bool]:
    """One table row per family: tried / clean / traceback / silent wrong, with what was tried."""
    outcomes, constructions, seconds = run_all(workdir / "run-folder", log)
    lines, ok = [], True
    for family in RUN_FOLDER_FAMILIES:
        mine = [o for o in outcomes + constructions if o.family == family]
        counts = Counter(o.status for o in mine)
        ok &= counts[CLEAN] == len(mine)
        tried = "; ".join(o.case for o in outcomes if o.family == family)
        if family == "Non-finite hyperparameters":
            tried = f"{len(constructions)} constructions (inf, -inf, nan, -1, 0 per numeric argument of every learner); CLI: {tried}"
        lines.append(
            f"| {family} | {len(mine)}: {tried} | {counts[CLEAN]} clean, {counts[TRACEBACK]} traceback, {counts[SILENT]} silent wrong |"
        )
    log(f"run folders and config values: {len(outcomes) + len(constructions)} cases in {seconds:.1f} s")
    return lines, ok

