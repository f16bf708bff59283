"""Every run-folder and config-value case of the reliability harness, in the order of its table.

:func:`cases` lists the :class:`~deltacl.testing.app_runs.Case` objects by family (the rows of
the README's reliability table); :func:`run_all` runs them and every hyperparameter
construction. ``tests/reliability/test_run_folder.py`` and ``test_config_values.py`` take
their families' cases from :func:`cases` and require ``clean``; ``python -m
deltacl.reliability`` counts them per family.

Example:
    >>> families = list(dict.fromkeys(c.family for c in cases()))
    >>> families[0], families[-1], len(families)
    ('Re-run with other settings', 'Concurrent runs', 9)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from deltacl.learners import RFRLSC
from deltacl.testing.app_runs import CLEAN, Case, Outcome, run_case
from deltacl.testing.config_values import (
    CLI_HYPERPARAMETERS,
    EXPORT_CASES,
    MEMORY_CASES,
    ORDER_CASES,
    construct_refused,
    estimate_refused,
    hyperparameter_cases,
    refused_up_front,
)
from deltacl.testing.run_folder import (
    WRITES,
    colliding_subjects,
    disk_full,
    file_size_limit,
    live_temp_files_kept,
    old_format_folder,
    parts_is_a_file,
    ragged_days,
    read_only_folder,
    rerun_finished_keeps_summary,
    rerun_other_seed,
    rerun_other_settings,
    rerun_run_only_keys,
    run_dir_is_a_file,
    run_dir_under_a_file,
    second_process_refused,
    stale_lock_taken_over,
    two_commands_at_once,
)


def cases() -> list[Case]:
    """Every case, by family (the order of the harness table)."""
    out = [
        Case("Re-run with other settings", "learner.lam and preprocessing.normalization changed", rerun_other_settings),
        Case("Re-run with other settings", "seed changed", rerun_other_seed),
        Case("Re-run with other settings", "run-only keys changed (progress, export)", rerun_run_only_keys),
        Case("Re-run with other settings", "finished run re-run: summary kept", rerun_finished_keeps_summary),
        Case("Re-run with other settings", "folder of an earlier deltacl (no fingerprint)", old_format_folder),
        Case("Colliding subject names", "Jörg / Jürg and P 1 / P_1", colliding_subjects),
        Case("Ragged days", "subjects with 3 and 4 days", ragged_days),
    ]
    out += [Case("Duplicate / empty orders", name, refused_up_front(o, m)) for name, (o, m) in ORDER_CASES.items()]
    out += [Case("Non-finite hyperparameters", name, refused_up_front(o, m)) for name, (o, m) in CLI_HYPERPARAMETERS.items()]
    out += [Case("Export settings", name, refused_up_front(o, m)) for name, (o, m) in EXPORT_CASES.items()]
    out += [Case("Learner memory", name, refused_up_front(o, m)) for name, (o, m) in MEMORY_CASES.items()]
    out.append(Case("Learner memory", "rf_rlsc M = 10^7 (estimate only)", estimate_refused(RFRLSC, 10_000_000)))
    out += [Case("Disk full / unwritable", f"ENOSPC writing the {kind}", disk_full(kind)) for kind in WRITES]
    out += [
        Case("Disk full / unwritable", "hydra.run.dir is a file", run_dir_is_a_file),
        Case("Disk full / unwritable", "hydra.run.dir under a file", run_dir_under_a_file),
        Case("Disk full / unwritable", "a file where parts/ should be", parts_is_a_file),
        Case("Disk full / unwritable", "read-only run folder (EROFS)", read_only_folder),
        Case("Disk full / unwritable", "real EFBIG (RLIMIT_FSIZE 64 KiB)", file_size_limit),
        Case("Concurrent runs", "second process while the lock is held", second_process_refused),
        Case("Concurrent runs", "stale lock of a dead pid", stale_lock_taken_over),
        Case("Concurrent runs", "temp files of live / dead / own pids", live_temp_files_kept),
        Case("Concurrent runs", "the command twice at once", two_commands_at_once),
    ]
    return out


def run_all(workdir: Path, log: Callable[[str], None] = print) -> tuple[list[Outcome], list[Outcome], float]:
    """Every case and every hyperparameter construction; returns both outcome lists and the seconds."""
    started = time.perf_counter()
    outcomes = [run_case(c, workdir) for c in cases()]
    constructions = [Outcome(f"{lname}({arg}={v})", "Non-finite hyperparameters", *construct_refused(lname, arg, v)) for lname, arg, v in hyperparameter_cases()]
    for o in outcomes + constructions:
        if o.status != CLEAN:
            log(f"NOT CLEAN [{o.family}] {o.case}: {o.status}: {o.detail}")
    return outcomes, constructions, time.perf_counter() - started
