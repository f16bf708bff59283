"""The application run as a hostile user runs it, and what happened classified.

:func:`run_app` runs the app in-process (through :func:`deltacl.app.run_reporting`) and
:func:`run_cli` as the real command where the process boundary is the point (Hydra's folder
creation, a file-size limit, two processes in one folder). A :class:`Case` returns one of:

* ``clean``: the expected outcome: a refusal with one ``deltacl: error:`` line naming the key or
  path and the cause (:func:`refusal`), before any work and leaving nothing half-written; or a
  correct result (resumed, all subjects present, ragged days summarized);
* ``traceback``: an exception other than deltacl's own, or a multi-line / missing message;
* ``silent wrong``: exit 0 where a refusal was due, or a result that is not what it claims.

The cases themselves are :mod:`deltacl.testing.run_folder` and
:mod:`deltacl.testing.config_values`; :mod:`deltacl.testing.runs` lists them in table order.

Example:
    >>> refusal(2, "deltacl: error: seed: 0 -> 1 (delete the folder)\\n", ["seed: 0 -> 1"])[0]
    'clean'
    >>> refusal(0, "", ["seed"])
    ('silent wrong', 'exit 0')
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable


#: the small study of the issue's repros (3 days at 1 kHz, 4 repetitions of 0.5 s)
TINY = [
    "+scenario=days",
    "dataset.n_days=3",
    "dataset.fs=1000.0",
    "dataset.repetition_s=0.5",
    "dataset.n_repetitions=4",
    "preprocessing.chain.band_high=450.0",
    "learner=rlsc",
    "logger=none",
    "progress=false",
]
CLEAN, TRACEBACK, SILENT = "clean", "traceback", "silent wrong"


@dataclass
class Outcome:
    case: str
    family: str
    status: str
    detail: str = ""


@dataclass
class Case:
    family: str
    name: str
    run: Callable[[Path], tuple[str, str]]  # workdir -> (status, detail)


@dataclass
class AppResult:
    rc: int
    stderr: str
    summary: dict | None = None

    @property
    def error_lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip() and not line.startswith("warning")]


def compose(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from deltacl.app import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=overrides)


def run_app(run_dir: Path, overrides: list[str], cache: Path | None, base: list[str] = TINY) -> AppResult:
    """The app in this process: exit status 0 / 2 and stderr, or a ``traceback`` (rc 1).

    ``cache``: the synthetic data's folder (``None``: a dataset without one, e.g. ``folder``).
    """
    import warnings

    import deltacl.app

    run_reporting = getattr(deltacl.app, "run_reporting", None) or _report  # _report: the app before run_reporting existed
    err = io.StringIO()
    run_dir.mkdir(parents=True, exist_ok=True)  # Hydra creates the run folder before the app runs
    try:
        cfg = compose([*base, *([] if cache is None else [f"dataset.cache_dir={cache}"]), *overrides])
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = run_reporting(cfg, run_dir)
    except BaseException:  # noqa: BLE001 - what escapes is the finding
        return AppResult(1, err.getvalue() + traceback.format_exc())
    summary = run_dir / "summary.json"
    return AppResult(rc, err.getvalue(), json.loads(summary.read_text()) if rc == 0 and summary.is_file() else None)


def _report(cfg, run_dir: Path) -> int:
    """What ``_main`` of the app did before :func:`deltacl.app.run_reporting` (for comparisons
    against older code): a DeltaclError, a refused component or a config error is rc 2."""
    from hydra.errors import InstantiationException
    from omegaconf.errors import OmegaConfBaseException

    from deltacl.app import run
    from deltacl.errors import DeltaclError

    try:
        run(cfg, run_dir)
    except DeltaclError as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        return 2
    except InstantiationException as exc:
        cause = exc.__cause__ or exc
        if isinstance(cause, DeltaclError | ValueError | TypeError):
            print(f"deltacl: error: {cause}", file=sys.stderr)
            return 2
        raise
    except OmegaConfBaseException as exc:
        print(f"deltacl: error: {exc}", file=sys.stderr)
        return 2
    return 0


def run_cli(args: list[str], cache: Path, timeout: float = 300, preexec: Callable[[], None] | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "DELTACL_CACHE": str(cache), "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    return subprocess.run([sys.executable, "-m", "deltacl", *TINY, *args], capture_output=True, text=True, env=env, timeout=timeout, preexec_fn=preexec)


def refusal(rc: int, stderr: str, must: list[str]) -> tuple[str, str]:
    """Classify a run that must be refused: rc 2, one ``deltacl: error:`` line holding ``must``."""
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith("warning")]
    if "Traceback" in stderr or rc not in (0, 2):
        return TRACEBACK, stderr[-600:]
    if rc == 0:
        return SILENT, "exit 0"
    if len(lines) != 1 or not lines[0].startswith("deltacl: error:"):
        return TRACEBACK, f"{len(lines)} lines: {stderr[-400:]}"
    missing = [m for m in must if m not in lines[0]]
    return (CLEAN, lines[0]) if not missing else (SILENT, f"message lacks {missing}: {lines[0]}")


def temp_files(run_dir: Path) -> list[Path]:
    return sorted(p for p in run_dir.rglob(".*.tmp")) if run_dir.exists() else []


def result_rows(run_dir: Path) -> list[tuple[str, ...]]:
    import csv

    path = run_dir / "results.csv"
    with open(path, newline="", encoding="utf-8") as f:
        return [tuple(r) for r in csv.reader(f)]



def run_case(case: Case, workdir: Path) -> Outcome:
    """Run ``case`` in ``workdir``; an exception of the harness itself is a ``traceback`` outcome."""
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        status, detail = case.run(workdir)
    except Exception:  # noqa: BLE001 - the harness itself must report, not stop
        status, detail = TRACEBACK, traceback.format_exc()[-600:]
    return Outcome(case.name, case.family, status, detail)
