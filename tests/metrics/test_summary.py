"""``deltacl.metrics.summary`` against a few lines of independent numpy."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from deltacl.metrics import matrices_from_rows, ragged_mean, summarize


def rows_of(subject: str, setting: str, values: np.ndarray, n_reps: int, rng: np.random.Generator, n_classes: int = 4) -> list:
    """Rows whose per-cell mean over ``n_reps`` test repetitions is ``values[i, j]``."""
    out = []
    t = values.shape[0]
    for i, j in itertools.product(range(t), range(t)):
        noise = rng.uniform(-0.05, 0.05, n_reps)
        for acc in values[i, j] + noise - noise.mean():
            out.append(SimpleNamespace(subject=subject, order="-".join(map(str, range(t))), setting=setting, learner="rlsc",
                                       step=i, day_position=j, accuracy=float(acc), n_classes=n_classes))
    return out


def reference(r: np.ndarray, chance: float) -> tuple[float, float, float]:
    t = r.shape[0]
    acc = r[t - 1].mean()
    bwt = sum(r[t - 1, j] - r[j, j] for j in range(t - 1)) / (t - 1)
    fwt = sum(r[j - 1, j] - chance for j in range(1, t)) / (t - 1)
    return acc, bwt, fwt


@pytest.mark.parametrize("seed", range(5))
def test_summary_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0.3, 0.9, (3, 3)), rng.uniform(0.3, 0.9, (4, 4))  # two subjects, 3 and 4 days
    rows = rows_of("S1", "incremental", a, 3, rng) + rows_of("S2", "incremental", b, 2, rng)
    matrices = matrices_from_rows(rows)
    assert np.allclose(matrices[("S1", "0-1-2", "incremental", "rlsc")].values, a)
    got = summarize(rows, ["batch", "incremental"])
    assert list(got) == ["incremental"]  # a setting without rows is left out
    s = got["incremental"]
    ref = np.array([reference(a, 0.25), reference(b, 0.25)]).mean(axis=0)
    assert np.allclose([s["average_accuracy"], s["backward_transfer"], s["forward_transfer"]], ref)
    assert np.allclose(s["per_day"], [*((np.diag(a) + np.diag(b)[:3]) / 2), np.diag(b)[3]])
    assert s["per_day_streams"] == [2, 2, 2, 1] and s["streams"] == 2


def test_unevaluated_cells_are_nan():
    rows = [r for r in rows_of("S1", "batch", np.full((3, 3), 0.5), 1, np.random.default_rng(0)) if not (r.step == 0 and r.day_position == 2)]
    (matrix,) = matrices_from_rows(rows).values()
    assert np.isnan(matrix.values[0, 2]) and np.isfinite(matrix.values[1, 2])


def test_ragged_mean_matches_numpy():
    series = [np.array([0.5, 1.0, 1.0]), np.array([1.0, 1.0, 0.5, 0.25])]
    mean, std, count = ragged_mean(series)
    assert np.allclose(mean, [0.75, 1.0, 0.75, 0.25]) and np.allclose(std, [np.std([0.5, 1.0]), 0.0, np.std([1.0, 0.5]), 0.0]) and count == [2, 2, 2, 1]
