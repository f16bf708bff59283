"""Every ``ConfigError`` names a key the user can actually set: its dotted path exists in the
composed config (the scenario added, every dataset, learner and selection option composed)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from omegaconf import DictConfig, ListConfig

from conftest import compose_config
from deltacl.app import available

ROOT = Path(__file__).resolve().parents[1]
#: module constants that f-string keys start with (``{KEY}.mode`` in the signal chain, ...)
CONSTANTS = {"KEY": "preprocessing.chain", "CHAIN": "preprocessing.chain"}
#: per file, local names whose value is a config key (a parameter's default)
LOCALS = {"deltacl/signal/design.py": {"key": "preprocessing.chain.band"}, "deltacl/export/settings.py": {"prefix": "export"}}
CALL = re.compile(r"ConfigError\(\s*(f?)\"([^\"]+)\"")


def config_paths() -> set[str]:
    """Every dotted path (and every prefix of one) of every composed option."""
    from dataclasses import fields

    from deltacl.data.synthetic import SyntheticConfig

    # the generator's other SyntheticConfig fields are settable as +dataset.<field>=...
    paths: set[str] = {f"dataset.{f.name}" for f in fields(SyntheticConfig)}

    def walk(node, prefix: str) -> None:
        if prefix:
            paths.add(prefix)
        if isinstance(node, DictConfig):
            for k in node.keys():
                walk(node._get_node(k), f"{prefix}.{k}" if prefix else str(k))
        elif isinstance(node, ListConfig):
            return

    overrides = [["+scenario=days"]]
    overrides += [["+scenario=days", f"dataset={d}"] for d in available("dataset")]
    overrides += [["+scenario=days", f"learner={name}"] for name in available("learner")]
    overrides += [["+scenario=days", f"selection={s}"] for s in available("selection")]
    overrides += [[f"+experiment={e}"] for e in available("experiment")]
    for extra in overrides:
        walk(compose_config(extra), "")
    return paths


def error_keys() -> list[tuple[str, str]]:
    """``(file:line, key)`` of every ConfigError whose key is a string literal or an f-string."""
    found = []
    for path in [*ROOT.joinpath("deltacl").rglob("*.py"), *ROOT.joinpath("baselines").rglob("*.py")]:
        text = path.read_text()
        for match in CALL.finditer(text):
            is_f, key = match.groups()
            if " " in key:  # a message, not a key (e.g. a doctest's expected output)
                continue
            if is_f:
                for name, value in {**CONSTANTS, **LOCALS.get(str(path.relative_to(ROOT)), {})}.items():
                    key = key.replace("{" + name + "}", value)
                key = key.split("{")[0].rstrip("._")  # a dynamic tail: its static prefix must exist
            line = text[: match.start()].count("\n") + 1
            found.append((f"{path.relative_to(ROOT)}:{line}", key))
    return found


def test_every_config_error_names_a_real_config_key() -> None:
    paths = config_paths()
    keys = error_keys()
    assert len(keys) > 40  # the scan finds the errors (it would pass vacuously otherwise)
    wrong = [(where, key) for where, key in keys if key not in paths]
    assert not wrong, f"ConfigError keys absent from the composed config: {wrong}"


@pytest.mark.parametrize("key", ["preprocessing.chain.band_high", "preprocessing.chain.window_ms", "preprocessing.chain.round_to_samples", "selection.tie_break"])
def test_the_keys_the_issue_named_exist(key: str) -> None:
    assert key in config_paths()
