"""The docstring examples of the baselines (``baselines/`` is outside pytest's doctest paths)."""

from __future__ import annotations

import doctest
import importlib

import pytest


@pytest.mark.parametrize("module", ["knn", "lda", "mlp", "random_forest", "rf_svm"])
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(f"deltacl.baselines.{module}"), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
