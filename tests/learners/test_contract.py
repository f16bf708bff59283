"""The learner contract outside the class: discovery and the config group.

What a learner class must do (shapes, determinism, state round trip, bad input, unseen
classes, what ``update`` did by its ``update_rule``, ...) is
:func:`deltacl.learners.checks.check_learner`, run for every registered learner by
``test_checks.py``. Here: a new learner is one module plus one YAML, so every class the
registry discovers has ``conf/learner/<name>.yaml`` naming it, and nothing else names it.
"""

from __future__ import annotations

import pytest
from hydra.utils import get_class

from deltacl.app import available
from deltacl.learners import Learner, registry

REGISTRY = registry()


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registered_learner_has_a_config_naming_its_class(name, compose):
    assert name in available("learner"), f"conf/learner/{name}.yaml is missing"
    cfg = compose([f"learner={name}"])
    assert get_class(cfg.learner._target_) is REGISTRY[name]


def test_registry_finds_the_concrete_learners_of_both_packages():
    modules = {cls.__module__.split(".")[1] for cls in REGISTRY.values()}
    assert modules == {"learners", "baselines"}
    assert all(issubclass(cls, Learner) and cls.name == name for name, cls in REGISTRY.items())
    assert registry() is REGISTRY  # discovered once
