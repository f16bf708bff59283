"""Learners behind one interface (:class:`~deltacl.learners.base.Learner`).

:func:`registry` maps each ``learner=<name>`` choice to its class. It discovers every
concrete :class:`Learner` subclass defined in ``deltacl.learners`` and in the baselines
package (``baselines/``, installed as ``deltacl.baselines``), so a new learner is one
module plus one YAML file in ``conf/learner/`` and nothing else: the class describes itself
(``name``, ``update_rule``, ``hyperparameter_grid``, ``simplicity``, ``test_params``; see
:mod:`deltacl.learners.base`) and :func:`~deltacl.learners.checks.check_learner` checks it.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

from deltacl.learners.base import Learner
from deltacl.learners.checks import check_learner
from deltacl.learners.rf_rlsc import RFRLSC
from deltacl.learners.rlsc import RLSC

_PACKAGES = ("deltacl.learners", "deltacl.baselines")
_registry: dict[str, type[Learner]] | None = None


def registry() -> dict[str, type[Learner]]:
    """``{name: class}`` of every registered learner (discovered once, then cached)."""
    global _registry
    if _registry is None:
        found: dict[str, type[Learner]] = {}
        for package_name in _PACKAGES:
            package = importlib.import_module(package_name)
            for info in pkgutil.iter_modules(package.__path__):
                module = importlib.import_module(f"{package_name}.{info.name}")
                for _, cls in inspect.getmembers(module, inspect.isclass):
                    if issubclass(cls, Learner) and not inspect.isabstract(cls) and cls.__module__ == module.__name__:
                        if cls.name in found and found[cls.name] is not cls:
                            raise RuntimeError(f"two learners are named {cls.name!r}: {found[cls.name]} and {cls}")
                        found[cls.name] = cls
        _registry = dict(sorted(found.items()))
    return _registry


__all__ = ["Learner", "RLSC", "RFRLSC", "check_learner", "registry"]
