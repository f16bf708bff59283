"""``check_learner(cls)``: the contract every :class:`~deltacl.learners.base.Learner` passes.

In the spirit of river's ``check_estimator``: :func:`checks_for` lists small named check
functions, each ``check(cls)`` building ``cls(**cls.test_params)`` on a few hundred
class-structured float64 windows and raising ``AssertionError`` on a violation;
:func:`check_learner` runs them and names the learner and the check that failed.

Every learner: shapes and dtypes of ``scores`` / ``predict``, learning separable data,
arbitrary (non-contiguous) labels, determinism under the same parameters, a ``state_dict``
round trip through ``torch.save`` / ``torch.load(weights_only=True)`` with identical scores
(and identical updates after it), bad-input errors (NaN, wrong width, float labels, empty,
...) that leave a fitted model as it was, an unseen class arriving in ``update``,
``as_module()`` scriptable and equal to ``scores`` (where implemented), the grid keys being
constructor arguments and ``simplicity`` defined on every grid point.

By :attr:`~deltacl.learners.base.Learner.update_rule`:

* ``"exact"``: fit-then-update equals a fit on the union (scores to 1e-8), through a small
  block and a large one (RLSC's rank-one and re-factor paths), with a new class arriving in
  the update, and sample by sample through ``learn_one`` (the class's own, or the base
  class's ``update`` on a block of one);
* ``"append"`` (kNN's growing reference set) and ``"cumulative_retrain"``: update equals a
  fit on everything seen;
* any other, native rule (``"fine_tune"``, ``"warm_start"``, ...): update changes the model
  and keeps every earlier class predictable.

Learners that implement the optional ``forget`` (:meth:`~deltacl.learners.base.Learner.can_forget`):
``forget`` undoes ``update`` (scores to 1e-8), for a small and a large block, and removing the
first day's block after an update equals a fit on what is left.

Example:
    >>> from deltacl.learners import RLSC
    >>> ran = check_learner(RLSC)
    >>> "check_update_equals_fit_on_the_union" in ran, "check_learn_one_equals_fit_on_the_union" in ran
    (True, True)
"""

from __future__ import annotations

import inspect
import io
import itertools
from collections.abc import Callable

import torch

from deltacl.learners.base import Learner

Check = Callable[[type[Learner]], None]
#: scores of an exact update against a fit on the union
EXACT_TOL = 1e-8
#: update rules whose update equals a fit on everything seen
UNION_RULES = ("exact", "append", "cumulative_retrain")


def check_learner(cls: type[Learner]) -> list[str]:
    """Run every check of :func:`checks_for` on ``cls``; returns the names of the checks run.

    Raises:
        AssertionError: ``check_learner(<class> '<name>'): <check> failed: <what>`` for the
            first check that fails (an unexpected exception inside a check counts as a failure).
    """
    ran = []
    for check in checks_for(cls):
        try:
            check(cls)
        except Exception as exc:  # any failure of the learner under check is reported, named
            what = str(exc) if isinstance(exc, AssertionError) else f"raised {type(exc).__name__}: {exc}"
            raise AssertionError(f"check_learner({cls.__name__} {cls.name!r}): {check.__name__} failed: {what}") from exc
        ran.append(check.__name__)
    return ran


def checks_for(cls: type[Learner]) -> list[Check]:
    """The checks that apply to ``cls``: the common ones, then those of its ``update_rule``."""
    checks = list(COMMON_CHECKS)
    if cls.update_rule in UNION_RULES:
        checks.append(check_update_equals_fit_on_the_union)
    elif cls.update_rule != "none":
        checks.append(check_native_update_changes_the_model_and_keeps_old_classes)
    if cls.update_rule == "exact":  # every learner has learn_one (Learner's default: update on one window)
        checks.append(check_learn_one_equals_fit_on_the_union)
    if cls.can_forget():
        checks.append(check_forget_undoes_update)
    return checks


# -- data and helpers -------------------------------------------------------------------
def toy_data(n: int = 120, d: int = 6, n_classes: int = 3, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``x: (n, d)`` float64 in about [0, 1], ``y: (n,)`` labels ``0..n_classes-1`` cycling."""
    g = torch.Generator().manual_seed(seed)
    y = torch.arange(n) % n_classes
    centres = torch.rand(n_classes, d, generator=g, dtype=torch.float64)
    return centres[y] + 0.05 * torch.randn(n, d, generator=g, dtype=torch.float64), y


def make(cls: type[Learner]) -> Learner:
    """A fresh learner with the class's small test parameters."""
    return cls(**dict(cls.test_params))


def expect(condition: bool, message: str) -> None:
    """``AssertionError(message)`` unless ``condition`` (not ``assert``: it survives ``-O``)."""
    if not condition:
        raise AssertionError(message)


def expect_raises(error: type[Exception], call: Callable[[], object], what: str) -> None:
    try:
        call()
    except error:
        return
    except Exception as exc:
        raise AssertionError(f"{what}: expected {error.__name__}, got {type(exc).__name__}: {exc}") from exc
    raise AssertionError(f"{what}: expected {error.__name__}, nothing was raised")


def max_difference(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.detach().to(torch.float64) - b.detach().to(torch.float64)).abs().max())


def constructor_arguments(cls: type[Learner]) -> set[str] | None:
    """Names ``cls.__init__`` accepts (``None``: it takes ``**kwargs``, anything goes)."""
    parameters = inspect.signature(cls.__init__).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return None
    return {p.name for p in parameters} - {"self"}


# -- checks for every learner -----------------------------------------------------------
def check_description(cls: type[Learner]) -> None:
    """``name`` and ``update_rule`` are set; ``test_params`` are constructor arguments."""
    expect(isinstance(cls.name, str) and cls.name not in ("", Learner.name), f"name must be the class's own registry name, got {cls.name!r}")
    expect(isinstance(cls.update_rule, str) and cls.update_rule != "", f"update_rule must name the rule, got {cls.update_rule!r}")
    accepted = constructor_arguments(cls)
    unknown = sorted(set(cls.test_params) - accepted) if accepted is not None else []
    expect(not unknown, f"test_params {unknown} are not constructor arguments")


def check_shapes_and_dtypes(cls: type[Learner]) -> None:
    """``scores (n, c)`` floating, ``predict (n,)`` int64 within ``classes``; float32 input accepted."""
    x, y = toy_data()
    model = make(cls).fit(x, y)
    scores, labels = model.scores(x), model.predict(x)
    expect(scores.shape == (x.shape[0], 3) and scores.is_floating_point(), f"scores: expected floating (120, 3), got {scores.dtype} {tuple(scores.shape)}")
    expect(labels.shape == (x.shape[0],) and labels.dtype == torch.int64, f"predict: expected int64 (120,), got {labels.dtype} {tuple(labels.shape)}")
    expect(model.classes.tolist() == [0, 1, 2] and model.classes.dtype == torch.int64, f"classes: expected int64 [0, 1, 2], got {model.classes}")
    expect(set(labels.tolist()) <= {0, 1, 2}, f"predict returned labels outside classes: {sorted(set(labels.tolist()))}")
    expect(model.predict(x.float()).shape == (x.shape[0],), "predict on float32 input")


def check_learns_separable_data(cls: type[Learner]) -> None:
    """Training accuracy above 0.9 on well-separated clusters."""
    x, y = toy_data()
    accuracy = float((make(cls).fit(x, y).predict(x) == y).double().mean())
    expect(accuracy > 0.9, f"training accuracy {accuracy:.3f} on separable data (expected > 0.9)")


def check_non_contiguous_labels(cls: type[Learner]) -> None:
    """Labels ``{2, 5, 9}`` are classes as they are."""
    x, y = toy_data()
    labels = torch.tensor([2, 5, 9])[y]
    model = make(cls).fit(x, labels)
    expect(model.classes.tolist() == [2, 5, 9], f"classes of labels {{2, 5, 9}}: {model.classes.tolist()}")
    expect(set(model.predict(x).tolist()) <= {2, 5, 9}, "predict returned a label never seen")


def check_deterministic(cls: type[Learner]) -> None:
    """The same parameters and data give identical scores, fitted and updated."""
    x, y = toy_data()
    a, b = make(cls).fit(x[:60], y[:60]), make(cls).fit(x[:60], y[:60])
    expect(torch.equal(a.scores(x), b.scores(x)), f"two fits differ by {max_difference(a.scores(x), b.scores(x)):.3g}")
    a.update(x[60:], y[60:]), b.update(x[60:], y[60:])
    expect(torch.equal(a.scores(x), b.scores(x)), f"two updates differ by {max_difference(a.scores(x), b.scores(x)):.3g}")


def check_state_dict_round_trip(cls: type[Learner]) -> None:
    """Plain tensors through ``torch.save`` / ``torch.load(weights_only=True)`` into ``cls()``:
    identical scores and predictions, and identical updates afterwards."""
    x, y = toy_data()
    model = make(cls).fit(x[:60], y[:60]).update(x[60:100], y[60:100])
    buffer = io.BytesIO()
    torch.save(model.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    expect(all(isinstance(v, torch.Tensor) for v in state.values()), f"state_dict holds non-tensors: {sorted(k for k, v in state.items() if not isinstance(v, torch.Tensor))}")
    restored = cls().load_state_dict(state)
    expect(torch.equal(restored.scores(x), model.scores(x)), f"restored scores differ by {max_difference(restored.scores(x), model.scores(x)):.3g}")
    expect(torch.equal(restored.predict(x), model.predict(x)), "restored predictions differ")
    restored.update(x[100:], y[100:]), model.update(x[100:], y[100:])
    expect(torch.equal(restored.scores(x), model.scores(x)), f"after one more update the restored model differs by {max_difference(restored.scores(x), model.scores(x)):.3g}")


def check_bad_input_is_refused(cls: type[Learner]) -> None:
    """Empty, mismatched, 1-D, float-labelled, NaN and negative-label data raise; so do a
    wrong width and a call before ``fit``; a refused update leaves the model as it was."""
    x, y = toy_data()
    bad = {
        "empty": (x[:0], y[:0], ValueError),
        "length mismatch": (x, y[:-1], ValueError),
        "1-D x": (x[:, 0], y, ValueError),
        "float labels": (x, y.double(), TypeError),
        "NaN": (x.masked_fill(x > 0.9, float("nan")), y, ValueError),
        "negative labels": (x, y - 1, ValueError),
    }
    for what, (bx, by, error) in bad.items():
        expect_raises(error, lambda: make(cls).fit(bx, by), f"fit on {what}")
    expect_raises(RuntimeError, lambda: make(cls).predict(x), "predict before fit")
    model = make(cls).fit(x, y)
    before = model.scores(x)
    expect_raises(ValueError, lambda: model.predict(x[:, :4]), "predict with 4 of 6 features")
    expect_raises(ValueError, lambda: model.update(x[:, :4], y), "update with 4 of 6 features")
    expect_raises(ValueError, lambda: model.update(x.masked_fill(x > 0.9, float("nan")), y), "update on NaN")
    expect_raises(TypeError, lambda: model.update(x, y.double()), "update with float labels")
    expect(torch.equal(model.scores(x), before), "a refused update changed the model")


def check_unseen_class_in_update(cls: type[Learner]) -> None:
    """A label never seen arrives in ``update``: a new class column, predicted on its windows."""
    x, y = toy_data(n_classes=4)
    first = y < 3
    model = make(cls).fit(x[first], y[first])
    expect(model.classes.tolist() == [0, 1, 2], f"classes after fit: {model.classes.tolist()}")
    model.update(x[~first], y[~first])
    expect(model.classes.tolist() == [0, 1, 2, 3], f"classes after an update with class 3: {model.classes.tolist()}")
    expect(model.scores(x).shape == (x.shape[0], 4), f"scores after the new class: {tuple(model.scores(x).shape)}")
    hit = float((model.predict(x[~first]) == 3).double().mean())
    expect(hit > 0.5, f"the new class is predicted on {hit:.2f} of its windows (expected > 0.5)")


def check_as_module(cls: type[Learner]) -> None:
    """``as_module()`` compiles with TorchScript and gives ``scores`` (skipped when not implemented)."""
    x, y = toy_data()
    model = make(cls).fit(x, y)
    try:
        module = model.as_module()
    except NotImplementedError:
        return
    scripted = torch.jit.script(module)
    expect(max_difference(scripted(x), model.scores(x)) <= 1e-12, f"scripted module differs from scores by {max_difference(scripted(x), model.scores(x)):.3g}")


def check_grid(cls: type[Learner]) -> None:
    """``hyperparameter_grid()`` keys are constructor arguments and every value builds the learner;
    ``simplicity`` gives a tuple for every grid point, and the points sort by it."""
    grid = cls.hyperparameter_grid()
    accepted = constructor_arguments(cls)
    for key, values in grid.items():
        expect(accepted is None or key in accepted, f"grid key {key!r} is not a constructor argument")
        expect(len(values) > 0, f"grid key {key!r} has no values")
        for value in values:
            cls(**{**cls.test_params, key: value})
    points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    keys = [cls.simplicity(point) for point in points]
    expect(all(isinstance(k, tuple) for k in keys), f"simplicity must return tuples, got {type(keys[0]).__name__}")
    sorted(zip(keys, range(len(points))))  # comparable: the tie-break sorts grid points by it


def check_test_features_are_fixed(cls: type[Learner]) -> None:
    """``scores_of_features(test_features(x)) == scores(x)``, and ``test_features`` depends on the
    constructor only: a model fitted on other data, then updated, maps ``x`` the same way (the
    scenario computes each test split's features once per stream)."""
    x, y = toy_data()
    first = make(cls).fit(x[:60], y[:60])
    z = first.test_features(x)
    expect(max_difference(first.scores_of_features(z), first.scores(x)) <= 1e-12, "scores_of_features(test_features(x)) differs from scores(x)")
    other = make(cls).fit(x[60:], y[60:]).update(x[:30], y[:30])
    expect(max_difference(other.test_features(x), z) == 0.0, "test_features changed with the data a fit / update saw")
    expect(max_difference(other.scores_of_features(z), other.scores(x)) <= 1e-12, "scores_of_features differs from scores after an update")


COMMON_CHECKS: tuple[Check, ...] = (
    check_description,
    check_shapes_and_dtypes,
    check_learns_separable_data,
    check_non_contiguous_labels,
    check_deterministic,
    check_state_dict_round_trip,
    check_bad_input_is_refused,
    check_unseen_class_in_update,
    check_as_module,
    check_grid,
    check_test_features_are_fixed,
)


# -- checks by update rule --------------------------------------------------------------
def check_update_equals_fit_on_the_union(cls: type[Learner]) -> None:
    """fit(a), update(b1), update(b2) scores like fit(a + b1 + b2), to 1e-8: ``b1`` a small
    block (3 windows), ``b2`` a large one holding a class ``a`` lacks."""
    x, y = toy_data(n_classes=4)
    a = torch.nonzero(y < 3).squeeze(1)[:45]
    rest = torch.tensor(sorted(set(range(x.shape[0])) - set(a.tolist())))
    b1, b2 = rest[:3], rest[3:]
    updated = make(cls).fit(x[a], y[a]).update(x[b1], y[b1]).update(x[b2], y[b2])
    union = torch.cat([a, b1, b2])
    fitted = make(cls).fit(x[union], y[union])
    expect(updated.classes.tolist() == fitted.classes.tolist(), f"classes {updated.classes.tolist()} != {fitted.classes.tolist()} of the fit on the union")
    diff = max_difference(updated.scores(x), fitted.scores(x))
    expect(diff <= EXACT_TOL, f"update ({cls.update_rule}) differs from the fit on the union by {diff:.3g} (tolerance {EXACT_TOL:g})")


def check_learn_one_equals_fit_on_the_union(cls: type[Learner]) -> None:
    """fit(a), then ``learn_one`` sample by sample (a new class among them) scores like fit(a + b)."""
    x, y = toy_data(n_classes=4)
    a = torch.nonzero(y < 3).squeeze(1)[:45]
    b = torch.tensor(sorted(set(range(x.shape[0])) - set(a.tolist())))[:20]
    model = make(cls).fit(x[a], y[a])
    for i in b.tolist():
        model.learn_one(x[i], int(y[i]))
    union = torch.cat([a, b])
    fitted = make(cls).fit(x[union], y[union])
    diff = max_difference(model.scores(x), fitted.scores(x))
    expect(diff <= EXACT_TOL, f"learn_one differs from the fit on the union by {diff:.3g} (tolerance {EXACT_TOL:g})")


def check_native_update_changes_the_model_and_keeps_old_classes(cls: type[Learner]) -> None:
    """An update with every earlier class and a new one changes the scores, keeps the earlier
    classes' columns and still predicts each earlier class on most of its windows."""
    x, y = toy_data(n_classes=4)
    first = y < 3
    model = make(cls).fit(x[first], y[first])
    before = model.scores(x)
    model.update(x[60:], y[60:])
    after = model.scores(x)
    expect(model.classes[:3].tolist() == [0, 1, 2], f"earlier classes moved: {model.classes.tolist()}")
    # beyond rounding: a model that recomputes its scores with one more output column may
    # round differently (float32 MLP scores moved by 1e-6 with MKL on an AMD CPU) without
    # having learned anything
    change = max_difference(after[:, :3], before)
    rounding = 1e3 * torch.finfo(before.dtype).eps * max(1.0, float(before.abs().max()))
    expect(change > rounding, f"update ({cls.update_rule}) left the scores unchanged (max change {change:.3g}, rounding {rounding:.3g})")
    for c in (0, 1, 2):
        hit = float((model.predict(x[y == c]) == c).double().mean())
        expect(hit > 0.5, f"class {c} is predicted on {hit:.2f} of its windows after the update (expected > 0.5)")


def check_forget_undoes_update(cls: type[Learner]) -> None:
    """``forget(update(b))`` scores like the model before the update (a 3-window block and a
    large one), and ``fit(a)``, ``update(b)``, ``forget(a, age=1)`` like ``fit(b)``, to 1e-8."""
    x, y = toy_data()
    model = make(cls).fit(x[:60], y[:60])
    before = model.scores(x)
    for block in (slice(60, 63), slice(60, 120)):
        model.update(x[block], y[block]).forget(x[block], y[block])
        diff = max_difference(model.scores(x), before)
        expect(diff <= EXACT_TOL, f"forget after update ({block.stop - block.start} windows) differs from the model before by {diff:.3g} (tolerance {EXACT_TOL:g})")
    model.update(x[60:], y[60:]).forget(x[:60], y[:60], age=1)
    diff = max_difference(model.scores(x), make(cls).fit(x[60:], y[60:]).scores(x))
    if getattr(model, "forgetting", 1.0) == 1.0:
        expect(diff <= EXACT_TOL, f"forgetting the fitted block differs from a fit on what is left by {diff:.3g} (tolerance {EXACT_TOL:g})")


__all__ = ["COMMON_CHECKS", "EXACT_TOL", "UNION_RULES", "check_forget_undoes_update", "check_learner", "checks_for", "toy_data"]
