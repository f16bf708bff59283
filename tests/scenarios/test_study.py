"""``build_study``: every config option and experiment builds a Study without reading data;
the same config gives the same rows whatever the global random state; loggers come from conf."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from conftest import TINY
from deltacl.app import available
from deltacl.errors import ConfigError
from deltacl.learners import registry
from deltacl.loggers import NullLogger
from deltacl.scenarios.experiences import NormSource
from deltacl.scenarios.study import Study, build_study

#: values a group option needs before it can be built (its ``???`` keys)
REQUIRED = {"dataset=delta": ["dataset.root=/nowhere/DELTA"], "dataset=folder": ["dataset.root=/nowhere/study"], "+experiment=paper": ["dataset.root=/nowhere/DELTA"]}


def every_option() -> list[list[str]]:
    """One override list per option of every config group, and per experiment."""
    cases = [[f"+scenario={s}"] for s in available("scenario")]
    for group in ("dataset", "preprocessing", "learner", "selection", "logger"):
        cases += [["+scenario=days", f"{group}={option}"] for option in available(group)]
    cases += [[f"+experiment={e}"] for e in available("experiment")]
    return [[*case, *REQUIRED.get(case[-1], [])] for case in cases]


@pytest.mark.parametrize("overrides", every_option(), ids=lambda o: " ".join(o))
def test_every_option_builds_a_study_without_reading_data(overrides, compose, tmp_path):
    cfg = compose(overrides)
    if "cache_dir" in cfg.dataset:  # the synthetic generator: it would write here
        cfg.dataset.cache_dir = str(tmp_path / "cache")
    study = build_study(cfg)
    assert isinstance(study, Study)
    assert registry()[study.learner_cls.name] is study.learner_cls
    assert isinstance(study.norm_source, NormSource) and study.scenario.settings and callable(study.make_logger)
    assert not (tmp_path / "cache").exists()  # no data generated or read


def test_experiments_are_the_named_studies(compose):
    paper = compose(["+experiment=paper", "dataset.root=/nowhere"])
    assert (paper.dataset._target_.endswith("DeltaDataset"), paper.selection.name, paper.scenario.orders, paper.preprocessing.normalization) == (True, "paper", "all", "day")
    flexemg = compose(["+experiment=flexemg"])
    assert (flexemg.dataset._target_.endswith("FlexEMGDataset"), flexemg.selection.name, flexemg.scenario.orders) == (True, "fast", "all")
    assert compose(["+experiment=quick"]).dataset.n_days == 3


def test_each_value_is_refused_once_where_the_config_is_read(compose):
    with pytest.raises(ConfigError, match="preprocessing.normalization: expected one of"):
        build_study(compose(["+scenario=days", "preprocessing.normalization=weekly"]))
    with pytest.raises(ConfigError, match="scenario: expected a scenario"):
        build_study(compose([]))
    with pytest.raises(ConfigError, match="learner._target_"):
        build_study(compose(["+scenario=days", "learner._target_=deltacl.signal.chain.SignalChain"]))


def test_loggers_come_from_conf(compose, tmp_path):
    assert type(build_study(compose(["+scenario=days", "logger=none"])).make_logger(run_dir=tmp_path)) is NullLogger
    from deltacl.loggers.tensorboard import TensorBoardLogger

    logger = build_study(compose(["+scenario=days", "logger=tensorboard", "logger.enabled=false"])).make_logger(run_dir=tmp_path)
    assert type(logger) is TensorBoardLogger and not logger.enabled


def test_same_config_same_rows_whatever_the_global_seed(compose, tmp_path):
    cfg = compose(["+scenario=days", *TINY, f"dataset.cache_dir={tmp_path / 'cache'}", "logger=none", "progress=false", "checkpoints=false"])
    texts = []
    for global_seed in (1, 2):
        torch.manual_seed(global_seed)  # the study must neither use nor set the global RNG
        build_study(cfg).run(tmp_path / f"run{global_seed}", verbose=False)
        texts.append((tmp_path / f"run{global_seed}" / "results.csv").read_text())
    assert texts[0] == texts[1] and texts[0].count("\n") > 1


def test_importing_figures_and_loggers_leaves_the_matplotlib_backend(tmp_path):
    code = (
        "import matplotlib; before = matplotlib.get_backend()\n"
        "import deltacl.report.figures, deltacl.loggers.tensorboard\n"
        "print(before, matplotlib.get_backend())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={"MPLBACKEND": "svg", "PATH": ""}, check=True).stdout.split()
    assert out == ["svg", "svg"]


@pytest.mark.parametrize("name", sorted(registry()))
def test_no_learner_reads_the_global_random_state(name):
    """With the global seed gone from the study, every learner must seed itself (its ``seed``)."""
    g = torch.Generator().manual_seed(0)
    y = torch.arange(3).repeat_interleave(20)
    x = (torch.eye(3, 5, dtype=torch.float64)[y] + 0.3 * torch.rand(60, 5, generator=g, dtype=torch.float64)).clamp(0, 1)
    scores = []
    for global_seed in (1, 2):
        torch.manual_seed(global_seed)
        learner = registry()[name]()
        first, second = torch.arange(0, 60, 2), torch.arange(1, 60, 2)
        scores.append(learner.fit(x[first], y[first]).update(x[second], y[second]).scores(x))
    assert torch.equal(scores[0], scores[1])
