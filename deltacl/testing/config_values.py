"""Config-value cases of the reliability harness (issue 11): refused before any work, naming the key.

Day orders (duplicates, empty, repeated or unknown days, wrong length, not nested), non-finite
hyperparameters on the command line and, for every numeric constructor argument of every
registered learner, ``inf`` / ``-inf`` / ``nan`` / ``-1`` (and ``0`` where it is meaningless)
at construction (:func:`hyperparameter_cases`, :func:`construct_refused`), export settings,
and a learner too large for memory (:func:`estimate_refused`).
``tests/reliability/test_config_values.py`` requires every case ``clean``.

Example:
    >>> bad_values("seed")  # 0 is a valid seed
    [inf, -inf, nan, -1.0]
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path
from typing import Callable

from deltacl.testing.app_runs import CLEAN, SILENT, TRACEBACK, refusal, run_app


def refused_up_front(overrides: list[str], must: list[str]) -> Callable[[Path], tuple[str, str]]:
    """A config refused before any work: one line, no data generated, no run folder content."""

    def case(workdir: Path) -> tuple[str, str]:
        tag = f"{abs(hash(tuple(overrides))):x}"
        run_dir, cache = workdir / f"refused-{tag}", workdir / f"cache-{tag}"
        result = run_app(run_dir, overrides, cache)
        status, detail = refusal(result.rc, result.stderr, must)
        if status == CLEAN and (cache.exists() or (run_dir / "parts").exists()):
            return SILENT, "work started before the refusal"
        return status, detail

    return case


ORDER_CASES = {
    "duplicate orders": (["scenario.orders=[[0,1,2],[0,1,2]]"], ["scenario.orders", "distinct"]),
    "empty orders": (["scenario.orders=[]"], ["scenario.orders", "at least one"]),
    "order with a repeated day": (["scenario.orders=[[0,1,1]]"], ["scenario.orders", "permutation"]),
    "order with an unknown day": (["scenario.orders=[[0,1,3]]"], ["scenario.orders", "permutation"]),
    "order shorter than the days": (["scenario.orders=[[0,1]]"], ["scenario.orders", "dataset.n_days = 3"]),
    "orders of two lengths": (["scenario.orders=[[0,1,2],[0,1]]"], ["scenario.orders", "one length"]),
    "orders not nested": (["scenario.orders=[0,1,2]"], ["scenario.orders", "day orders"]),
}

EXPORT_CASES = {
    "export.dtype=float16": (["export.enabled=true", "export.dtype=float16"], ["export.dtype", "float32", "float64"]),
    "export.dtype=foo": (["export.enabled=true", "export.dtype=foo"], ["export.dtype", "'foo'"]),
    "export.n_vote=0": (["export.enabled=true", "export.n_vote=0"], ["export.n_vote", "[1, 1000]"]),
    "export.n_vote=2.5": (["export.enabled=true", "export.n_vote=2.5"], ["export.n_vote"]),
    "export.setting=joint": (["export.enabled=true", "export.setting=joint"], ["export.setting", "incremental"]),
    "export.setting not run": (["export.enabled=true", "export.setting=batch", "scenario.settings=[incremental]"], ["export.setting", "scenario.settings"]),
    "export of a kNN": (["export.enabled=true", "learner=knn"], ["export.enabled", "RLSC-family"]),
}

MEMORY_CASES = {
    "rf_svm M = 10^7": (["learner=rf_svm", "learner.n_features=10000000"], ["learner.n_features", "GiB", "10000000"]),
}

CLI_HYPERPARAMETERS = {
    "learner.lam=inf (rlsc)": (["learner.lam=inf"], ["learner.lam"]),
    "learner.gamma=inf (rf_rlsc)": (["learner=rf_rlsc", "learner.gamma=inf"], ["learner.gamma"]),
    "learner.C=nan (rf_svm)": (["learner=rf_svm", "learner.C=nan"], ["learner.C", "finite"]),
}

#: numeric constructor arguments for which 0 is a valid value (the rest must be > 0 or >= 1)
ZERO_ALLOWED = {"seed", "validation_fraction", "weight_decay", "min_delta", "update_epochs", "update_max_iter", "shrinkage", "rank_one_below"}


def numeric_hyperparameters(cls) -> list[str]:
    """Constructor arguments annotated ``int`` / ``float`` (optional or not), bools excluded."""
    out = []
    for name, param in inspect.signature(cls.__init__).parameters.items():
        note = str(param.annotation)
        if name != "self" and ("int" in note or "float" in note) and "bool" not in note:
            out.append(name)
    return out


def bad_values(name: str) -> list[float]:
    values = [math.inf, -math.inf, math.nan, -1.0]
    return values if name in ZERO_ALLOWED else [*values, 0.0]


def hyperparameter_cases() -> list[tuple[str, str, float]]:
    """``(learner, argument, bad value)`` for every registered learner's numeric arguments."""
    from deltacl.learners import registry

    return [(lname, arg, v) for lname, cls in registry().items() for arg in numeric_hyperparameters(cls) for v in bad_values(arg)]


def construct_refused(learner: str, arg: str, value: float) -> tuple[str, str]:
    """Constructing the learner with ``arg=value`` must raise a ValueError (a ConfigError is
    one; the app turns either into one ``deltacl: error:`` line) that names ``arg``."""
    from deltacl.learners import registry

    try:
        registry()[learner](**{arg: value})
    except ValueError as exc:
        return (CLEAN, str(exc)) if arg in str(exc) else (SILENT, f"message does not name {arg}: {exc}")
    except Exception as exc:  # noqa: BLE001 - an OverflowError from int(inf), ...: a traceback in the CLI
        return (TRACEBACK, f"{type(exc).__name__}: {exc}")
    return SILENT, "accepted"


def estimate_refused(learner_cls: type, n_features: int) -> Callable[[Path], tuple[str, str]]:
    """The memory check alone (DELTA sizes), for a learner whose real run would allocate the
    memory it lacks before failing (not run on a shared machine)."""

    def case(workdir: Path) -> tuple[str, str]:
        from deltacl.errors import ConfigError
        from deltacl.learners.memory import check_memory

        try:
            check_memory(learner_cls(n_features=n_features), 64, 3108)
        except ConfigError as exc:
            ok = exc.key == "learner.n_features" and "GiB" in str(exc)
            return (CLEAN, str(exc)) if ok else (SILENT, f"names {exc.key}: {exc}")
        return SILENT, "estimate fits: the run would allocate until it fails"

    return case

