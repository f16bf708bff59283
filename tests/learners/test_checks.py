"""``check_learner``: every registered learner passes it, and a broken learner is caught by name."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from deltacl.baselines.mlp import MLP
from deltacl.learners import RLSC, Learner, registry
from deltacl.learners.base import merge_classes
from deltacl.learners.checks import UNION_RULES, check_learner, check_native_update_changes_the_model_and_keeps_old_classes, checks_for

REGISTRY = registry()


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registered_learner_passes_check_learner(name):
    cls = REGISTRY[name]
    ran = check_learner(cls)
    assert ran == [check.__name__ for check in checks_for(cls)]
    by_rule = "check_update_equals_fit_on_the_union" if cls.update_rule in UNION_RULES else "check_native_update_changes_the_model_and_keeps_old_classes"
    assert by_rule in ran and "check_state_dict_round_trip" in ran


def test_all_seven_learners_are_registered():
    assert sorted(REGISTRY) == ["knn", "lda", "mlp", "random_forest", "rf_rlsc", "rf_svm", "rlsc"]
    assert all(REGISTRY[name].name == name for name in REGISTRY)


def drop_first_row(update):
    def broken(self, x, y):
        return update(self, x[1:], y[1:])

    return broken


def skip_last_sample(learn_block):
    def broken(self, phi, y):
        return learn_block(self, phi[:-1], y[:-1])

    return broken


def counted_twice(learn_one):
    def broken(self, x, y):
        return learn_one(learn_one(self, x, y), x, y)

    return broken


@pytest.mark.parametrize(
    "attribute, breaking, check",
    [
        ("update", drop_first_row, "check_update_equals_fit_on_the_union"),  # the block path loses a row
        ("_learn_block", skip_last_sample, "check_update_equals_fit_on_the_union"),  # the rank-one path of a small block
        ("learn_one", counted_twice, "check_learn_one_equals_fit_on_the_union"),
    ],
    ids=["update-drops-a-row", "small-block-drops-a-sample", "learn_one-counts-twice"],
)
def test_a_broken_exact_update_is_caught(monkeypatch, attribute, breaking, check):
    monkeypatch.setattr(RLSC, attribute, breaking(getattr(RLSC, attribute)))
    with pytest.raises(AssertionError, match=rf"check_learner\(RLSC 'rlsc'\): {check} failed: .*differs from the fit on the union"):
        check_learner(RLSC)


def test_a_native_update_that_does_nothing_is_caught(monkeypatch):
    def update(self, x, y):
        self._check_xy(x, y)
        self._grow_output(y)
        return self

    monkeypatch.setattr(MLP, "update", update)
    with pytest.raises(AssertionError, match=r"check_learner\(MLP 'mlp'\): check_unseen_class_in_update failed: the new class is predicted on 0.00"):
        check_learner(MLP)
    with pytest.raises(AssertionError, match=r"update \(fine_tune\) left the scores unchanged"):
        check_native_update_changes_the_model_and_keeps_old_classes(MLP)


def test_a_learner_that_accepts_nan_is_caught(monkeypatch):
    monkeypatch.setattr(RLSC, "_check_x", lambda self, x, what="x": x)
    with pytest.raises(AssertionError, match=r"check_bad_input_is_refused failed: fit on empty: expected ValueError"):
        check_learner(RLSC)


class NearestCentroid(Learner):
    """A learner written outside the package: class means, an exact update of counts and sums."""

    name = "nearest_centroid"
    update_rule = "exact"
    test_params: dict[str, Any] = {"shrink": 0.0}

    def __init__(self, shrink: float = 0.0) -> None:
        super().__init__()
        self.shrink = float(shrink)
        self.sums: torch.Tensor | None = None  # (c, d)
        self.counts: torch.Tensor | None = None  # (c,)

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"shrink": [0.0, 0.5]}

    @classmethod
    def simplicity(cls, params):
        return (-cls.grid_value(params, "shrink"),)

    def fit(self, x, y):
        x, y = self._check_fit_xy(x, y)
        self.classes, self.n_features, self.sums, self.counts = None, int(x.shape[1]), None, None
        return self._add(x, y)

    def update(self, x, y):
        if self.classes is None:
            return self.fit(x, y)
        return self._add(*self._check_xy(x, y))

    def _add(self, x, y):
        classes, moved = merge_classes(self.classes, y)
        sums = torch.zeros(classes.shape[0], x.shape[1], dtype=torch.float64)
        counts = torch.zeros(classes.shape[0], dtype=torch.float64)
        if self.sums is not None:
            sums[moved], counts[moved] = self.sums, self.counts
        column = torch.searchsorted(classes, y)
        self.sums = sums.index_add_(0, column, x.to(torch.float64))
        self.counts = counts.index_add_(0, column, torch.ones(y.shape[0], dtype=torch.float64))
        self.classes = classes
        return self

    def scores(self, x):
        self._check_fitted()
        centres = (1.0 - self.shrink) * self.sums / self.counts[:, None]
        return -torch.cdist(self._check_x(x).to(torch.float64), centres)

    def state_dict(self):
        self._check_fitted()
        return {"shrink": torch.tensor(self.shrink), "classes": self.classes.clone(), "sums": self.sums.clone(), "counts": self.counts.clone()}

    def load_state_dict(self, state):
        self.__init__(float(state["shrink"]))
        self.classes, self.sums, self.counts = state["classes"].clone(), state["sums"].clone(), state["counts"].clone()
        self.n_features = int(self.sums.shape[1])
        return self


def test_a_new_learner_written_outside_the_package_is_checked_the_same_way():
    ran = check_learner(NearestCentroid)
    # learn_one is Learner's default (update on one window): exact too, so checked as well
    assert "check_update_equals_fit_on_the_union" in ran and "check_learn_one_equals_fit_on_the_union" in ran
