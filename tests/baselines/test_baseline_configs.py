"""Each baseline's YAML names its class and sets every constructor argument to its default."""

from __future__ import annotations

import inspect

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from deltacl.learners import registry

BASELINES = ["knn", "lda", "mlp", "random_forest", "rf_svm"]


@pytest.mark.parametrize("name", BASELINES)
def test_yaml_sets_every_constructor_argument_to_its_default(name, compose):
    cfg = compose([f"learner={name}"])
    values = OmegaConf.to_container(cfg.learner, resolve=True)
    cls = registry()[name]
    assert values.pop("_target_") == f"{cls.__module__}.{cls.__qualname__}"
    defaults = {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items() if k != "self"}
    assert values == defaults  # seed: ${seed} resolves to the config's 0
    model = instantiate(cfg.learner)
    assert type(model) is cls and model.hyperparameters() == defaults
