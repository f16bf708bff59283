"""deltacl's sweeper (``hydra_plugins/deltacl_sweeper``): Hydra's basic sweeper, one compose per job.

Against Hydra's own basic sweeper on the same sweep: the same job configs, half the composes;
the check before any job runs still refuses a bad override; other-process launchers still work.
"""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hydra._internal.config_loader_impl import ConfigLoaderImpl
from hydra._internal.utils import create_config_search_path
from hydra.types import RunMode
from omegaconf import OmegaConf

from deltacl.app import config_dir
from hydra_plugins.deltacl_sweeper import ComposedOnce

TINY = [
    "+scenario=days", "dataset.n_days=2", "dataset.fs=1000.0", "dataset.repetition_s=0.5", "dataset.n_repetitions=4",
    "preprocessing.chain.band_high=450.0", "logger=none", "progress=false", "checkpoints=false",
]

#: runs the app as ``python -m deltacl -m ...`` does, counting the composes of Hydra's loader
COUNTING = textwrap.dedent(
    """
    import json, sys
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    calls = []
    inner = ConfigLoaderImpl.load_sweep_config
    def counted(self, master_config, sweep_overrides):
        calls.append(list(sweep_overrides))
        return inner(self, master_config, sweep_overrides)
    ConfigLoaderImpl.load_sweep_config = counted
    from deltacl.app import main
    sys.argv = ["deltacl", "-m", *sys.argv[1:]]
    try:
        main()
    finally:
        print("COMPOSES " + json.dumps(calls))
    """
)


def sweep(tmp: Path, *overrides: str) -> tuple[subprocess.CompletedProcess, list]:
    """The sweep run from ``tmp``'s parent, outside the repository: the sweeper must be found
    from the install (an editable one included), not from the working folder."""
    result = subprocess.run([sys.executable, "-c", COUNTING, *TINY, *overrides, f"hydra.sweep.dir={tmp}"], capture_output=True, text=True, timeout=600,
                            cwd=tmp.parent)
    lines = [line for line in result.stdout.splitlines() if line.startswith("COMPOSES ")]
    calls = json.loads(lines[-1][len("COMPOSES "):]) if lines else []
    swept = len(overrides) - sum(1 for o in overrides if "," not in o)  # each job's overrides end with the swept ones
    return result, [c[len(c) - swept:] for c in calls]


def job_records(folder: Path) -> list[tuple[str, str]]:
    """Each job's task config and overrides, as deltacl records them (``.hydra/``)."""
    jobs = sorted((p for p in folder.iterdir() if p.is_dir()), key=lambda p: int(p.name))
    return [((job / ".hydra" / "config.yaml").read_text(), (job / ".hydra" / "overrides.yaml").read_text()) for job in jobs]


def test_a_sweep_composes_each_job_once_and_runs_the_configs_of_hydras_basic_sweeper(tmp_path):
    ours, ours_calls = sweep(tmp_path / "ours", "learner=rlsc,lda", "seed=0,1")
    assert ours.returncode == 0, ours.stderr[-2000:]
    basic, basic_calls = sweep(tmp_path / "basic", "learner=rlsc,lda", "seed=0,1", "hydra/sweeper=basic")
    assert basic.returncode == 0, basic.stderr[-2000:]
    jobs = [["learner=rlsc", "seed=0"], ["learner=rlsc", "seed=1"], ["learner=lda", "seed=0"], ["learner=lda", "seed=1"]]
    assert basic_calls == jobs + jobs  # Hydra: the batch's check, then the launcher's compose of each
    assert ours_calls == jobs  # one compose per job
    assert job_records(tmp_path / "ours") == job_records(tmp_path / "basic")
    assert len(job_records(tmp_path / "ours")) == 4
    for job in range(4):
        hydra = OmegaConf.load(tmp_path / "ours" / str(job) / ".hydra" / "hydra.yaml").hydra
        assert hydra.sweeper._target_ == "hydra_plugins.deltacl_sweeper.DeltaclSweeper"
        assert hydra.job.num == job and [str(o) for o in hydra.overrides.task][-2:] == jobs[job]


def test_repeated_overrides_and_one_job_a_batch_compose_each_job_once(tmp_path):
    result, calls = sweep(tmp_path / "s", "learner=rlsc,rlsc", "hydra.sweeper.max_batch_size=1")
    assert result.returncode == 0, result.stderr[-2000:]
    assert calls == [["learner=rlsc"], ["learner=rlsc"]]  # 2 batches: a check each, the launcher takes it
    assert len(list(tmp_path.glob("s/*/results.csv"))) == 2


def test_a_bad_override_still_fails_the_sweep_before_any_job_runs(tmp_path):
    result, calls = sweep(tmp_path / "s", "learner=rlsc,no_such_learner")
    assert result.returncode != 0
    assert "no_such_learner" in result.stderr, result.stderr[-2000:]
    assert not list(tmp_path.glob("s/*/results.csv"))  # the check refused it: job 0 never ran
    assert calls == [["learner=rlsc"], ["learner=no_such_learner"]]


@pytest.mark.slow
def test_the_local_parallel_launcher_composes_in_its_workers_and_runs_every_job(tmp_path):
    result, calls = sweep(tmp_path / "s", "learner=rlsc,lda", "hydra/launcher=local")
    assert result.returncode == 0, result.stderr[-2000:]
    assert calls == [["learner=rlsc"], ["learner=lda"]]  # the check, here; the workers' composes are theirs
    assert len(list(tmp_path.glob("s/*/results.csv"))) == 2


# ------------------------------------------------------------------ ComposedOnce, on Hydra's real loader
class Spy:
    """Hydra's config loader, counting ``load_sweep_config``."""

    def __init__(self) -> None:
        self.loader = ConfigLoaderImpl(config_search_path=create_config_search_path(str(config_dir())))
        self.calls = 0

    def load_sweep_config(self, master_config, sweep_overrides):
        self.calls += 1
        return self.loader.load_sweep_config(master_config, sweep_overrides)


@pytest.fixture(scope="module")
def master():
    loader = ConfigLoaderImpl(config_search_path=create_config_search_path(str(config_dir())))
    return loader.load_configuration("config", ["+scenario=days", "learner=rlsc,lda"], RunMode.MULTIRUN)


def test_the_launchers_call_gets_a_copy_of_the_checked_config_once(master):
    spy = Spy()
    once = ComposedOnce(spy)
    with once.checking():
        checked = once.load_sweep_config(master, ["learner=lda"])
    checked.learner.shrinkage = 0.5  # the caller's own: the kept copy is not changed
    launched = once.load_sweep_config(master, ["learner=lda"])
    assert spy.calls == 1
    assert launched is not checked and launched.learner.shrinkage == 0.0
    assert OmegaConf.to_yaml(launched) == OmegaConf.to_yaml(spy.loader.load_sweep_config(master, ["learner=lda"]))
    once.load_sweep_config(master, ["learner=lda"])  # a third call composes again
    once.load_sweep_config(master, ["learner=lda"])  # and kept nothing: outside a check
    assert spy.calls == 3 and not once._kept


def test_each_check_starts_with_nothing_kept(master):
    spy = Spy()
    once = ComposedOnce(spy)
    with once.checking():  # a batch whose second job the launcher never took
        once.load_sweep_config(master, ["learner=lda"])
        once.load_sweep_config(master, ["learner=rlsc"])
    once.load_sweep_config(master, ["learner=lda"])
    with once.checking():  # the next batch: the leftover is dropped
        once.load_sweep_config(master, ["learner=knn"])
    assert list(once._kept) == [("learner=knn",)]
    once.load_sweep_config(master, ["learner=rlsc"])  # composed again
    assert spy.calls == 4


def test_other_overrides_or_another_master_config_compose(master):
    spy = Spy()
    once = ComposedOnce(spy)
    with once.checking():
        once.load_sweep_config(master, ["learner=lda"])
    assert once.load_sweep_config(master, ["learner=rlsc"]).learner._target_.endswith("RLSC")
    assert spy.calls == 2
    other = master.copy()  # equal, but not the sweep's config
    once.load_sweep_config(other, ["learner=lda"])
    assert spy.calls == 3


def test_at_most_capacity_configs_are_kept(master):
    spy = Spy()
    once = ComposedOnce(spy, capacity=2)
    batch = [["learner=lda"], ["learner=rlsc"], ["learner=knn"]]
    with once.checking():
        for overrides in batch:
            once.load_sweep_config(master, overrides)
    for overrides in batch:  # the launcher: the first two were kept, the third is composed again
        once.load_sweep_config(master, overrides)
    assert spy.calls == 4


def test_a_compose_through_the_package_selects_the_sweeper_from_any_folder(tmp_path):
    code = (
        "from hydra import initialize_config_module, compose\n"
        "with initialize_config_module('deltacl.conf', version_base=None):\n"
        "    print(compose('config', overrides=['+scenario=days'], return_hydra_config=True).hydra.sweeper._target_)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0 and result.stdout.split() == ["hydra_plugins.deltacl_sweeper.DeltaclSweeper"], result.stderr[-2000:]


def test_another_process_gets_the_plain_loader(master):
    loader = ConfigLoaderImpl(config_search_path=create_config_search_path(str(config_dir())))
    once = ComposedOnce(loader)
    with once.checking():
        once.load_sweep_config(master, ["learner=lda"])
    copied = pickle.loads(pickle.dumps(once))
    assert type(copied) is ConfigLoaderImpl  # not the kept configs
    assert once.get_group_options("learner") == loader.get_group_options("learner")
    assert "lda" in once.get_group_options("learner") and "learner" in once.list_groups("")


@pytest.mark.parametrize("launcher, keeps", [("basic", True), ("local", False)])
def test_configs_are_kept_only_for_a_launcher_that_composes_here(launcher, keeps):
    from hydra.core.utils import setup_globals
    from hydra.types import HydraContext

    from hydra_plugins.deltacl_sweeper import DeltaclSweeper

    setup_globals()
    loader = ConfigLoaderImpl(config_search_path=create_config_search_path(str(config_dir())))
    config = loader.load_configuration("config", ["+scenario=days", "learner=rlsc,lda", f"hydra/launcher={launcher}"], RunMode.MULTIRUN)
    sweeper = DeltaclSweeper()
    sweeper.setup(hydra_context=HydraContext(config_loader=loader, callbacks=None), task_function=lambda cfg: None, config=config)
    assert sweeper.keeps_configs is keeps
    once = sweeper.hydra_context.config_loader
    sweeper.basic.validate_batch_is_legal([["learner=lda"]])
    assert len(once._kept) == (1 if keeps else 0)
