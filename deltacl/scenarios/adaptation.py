"""Label-free daily adaptation: the ``renormalize`` and ``self_training`` settings of the days scenario.

Both start from the first day's model (fitted on its labelled calibration split) and never see
a later day's labels:

* ``renormalize``: the model is never updated; each later day's features are normalized with
  that day's own min-max statistics, computed from its (unlabelled) calibration recording.
* ``self_training``: as ``renormalize``, and each later day the current model scores that day's
  calibration windows; :func:`deltacl.learners.pseudo_labels.select_confident` keeps those
  whose margin (best minus second-best confidence) is above ``threshold``, at most
  ``ceil(class_cap * n / c)`` per class, and the learner folds them in with its own ``update``
  under the labels it predicted (the exact update for the RLSC family). A day where nothing is
  selected (or whose calibration split is empty) changes nothing.

Normalization. The label-free settings always take each day's own calibration statistics
(:func:`norm_source_for`): that is what they are. ``batch`` / ``incremental`` / ``joint``
follow ``preprocessing.normalization``. With the default ``calibration`` source ``batch``
therefore already renormalizes every day and ``renormalize`` gives the same rows as ``batch``;
the study is run with ``frozen``, where ``batch`` is no adaptation at all (the lower bound),
``renormalize`` adapts the statistics only, ``self_training`` the statistics and the weights
(pseudo-labels), ``incremental`` uses the labels (the upper bound). The rows of a label-free
setting record the statistics they used (``norm_source = calibration``).

One threshold for every learner. The margin is taken on each learner's scores mapped to one
*confidence* scale (:func:`confidence_scores`), where 1.0 is "one full class apart": the RLSC
family's scores are regressions of one-hot targets (already on that scale; the exported
controller scores the same way), kNN's are vote fractions, the random forest's class
probabilities; RF-SVM's decision values of one-vs-rest targets +-1 are halved (targets 1 apart,
as one-hot), and the two learners whose scores are log-odds (LDA's discriminants, the MLP's
logits) are mapped to posteriors by a softmax. ``scenario.self_training.threshold`` is a
margin on that scale. Its default, 0.1, was chosen from a sweep of 0, 0.1, 0.25, 0.5, 1.0 on the
synthetic default (chronological + reverse) and flexemg 001 (all orders), RLSC and RF-RLSC,
frozen normalization: the only value where self-training was never worse than ``renormalize``
in any of the four (data set, learner) cells, later-day accuracy +0.050 / +0.069 (synthetic
RLSC / RF-RLSC), +0.046 / +0.003 (flexemg; each day first averaged over its test repetitions); 0 was best on average but cost RF-RLSC on flexemg
0.022. For LDA (softmax posteriors saturate near 0 / 1) and kNN with ``k = 1`` (every margin
is 1) a threshold between 0 and 0.5 filters almost no window out: there the class cap alone
decides what is added.

Example:
    >>> import torch
    >>> from deltacl.learners import RLSC
    >>> x = torch.tensor([[0.0, 0.0], [0.1, 0.0], [1.0, 1.0], [0.9, 1.0]], dtype=torch.float64)
    >>> model = RLSC(lam=0.01).fit(x, torch.tensor([3, 3, 5, 5]))
    >>> index, labels = self_training_step(model, torch.tensor([[0.05, 0.0], [0.5, 0.5], [1.0, 0.95]], dtype=torch.float64), 0.5, 1.0)
    >>> index.tolist(), labels.tolist()  # the ambiguous middle window is left out; labels are the learner's classes
    ([0, 2], [3, 5])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import torch

from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.learners.pseudo_labels import select_confident
from deltacl.scenarios.experiences import NormSource, Split

#: the settings that never see a later day's labels
LABEL_FREE = ("renormalize", "self_training")

#: learner name -> the map of its ``scores`` to the confidence scale (module docstring): a
#: softmax for log-odds (discriminants, logits), a half for +-1 targets; others: as they are
CONFIDENCE_SCALE = {
    "lda": lambda s: torch.softmax(s, dim=1),
    "mlp": lambda s: torch.softmax(s, dim=1),
    "rf_svm": lambda s: 0.5 * s,
}


def norm_source_for(setting: str, configured: NormSource | str) -> NormSource:
    """The normalization a setting's experiences take: the day's own calibration statistics for
    the label-free settings, ``preprocessing.normalization`` for the others.

    >>> str(norm_source_for("renormalize", "frozen")), str(norm_source_for("batch", "frozen"))
    ('calibration', 'frozen')
    """
    return NormSource.CALIBRATION if setting in LABEL_FREE else NormSource(configured)


@dataclass(frozen=True)
class SelfTraining:
    """``scenario.self_training``: the pseudo-label rule (checked once, here).

    Attributes:
        threshold: minimum margin on the confidence scale, ``>= 0`` (a window is kept only when
            its margin is strictly above it).
        class_cap: ``> 0``; each class keeps at most ``ceil(class_cap * n / c)`` of a day's
            ``n`` windows (1.0 = a class's share of a balanced recording).

    >>> SelfTraining.from_config({"threshold": 0.5, "class_cap": 1.0})
    SelfTraining(threshold=0.5, class_cap=1.0)
    >>> SelfTraining.from_config({"threshold": -0.1, "class_cap": 1.0})
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: scenario.self_training.threshold: expected a margin >= 0 (best minus second-best confidence), got -0.1
    """

    threshold: float = 0.1
    class_cap: float = 1.0

    @classmethod
    def from_config(cls, node: Mapping[str, Any] | None) -> "SelfTraining":
        node = {} if node is None else dict(node)
        unknown = sorted(set(node) - {"threshold", "class_cap"})
        if unknown:
            raise ConfigError("scenario.self_training", "the keys threshold and class_cap", unknown)
        threshold, cap = node.get("threshold", cls.threshold), node.get("class_cap", cls.class_cap)
        if not _number(threshold) or not threshold >= 0.0:
            raise ConfigError("scenario.self_training.threshold", "a margin >= 0 (best minus second-best confidence)", threshold)
        if not _number(cap) or not cap > 0.0:
            raise ConfigError("scenario.self_training.class_cap", "a number > 0 (1.0 = a class's share of a balanced day)", cap)
        return cls(float(threshold), float(cap))


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def confidence_scores(learner: Learner, x: torch.Tensor) -> torch.Tensor:
    """``(n, c)`` scores of ``x: (n, d)`` on the confidence scale of the module docstring."""
    scores = learner.scores(x)
    scale = CONFIDENCE_SCALE.get(learner.name)
    return scores if scale is None else scale(scores)


def self_training_step(learner: Learner, x: torch.Tensor, threshold: float, class_cap: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Which of a day's unlabelled windows ``x: (n, d)`` the model teaches itself, and as what.

    Returns ``(index (k,), labels (k,))``: increasing window indices and their pseudo-labels
    (values of ``learner.classes``). Selection only: nothing is updated.
    """
    if x.shape[0] == 0:
        return torch.zeros(0, dtype=torch.int64), torch.zeros(0, dtype=torch.int64)
    index, positions = select_confident(confidence_scores(learner, x), threshold, class_cap)
    return index, learner.classes[positions]


@dataclass(frozen=True)
class PseudoLabels:
    """What one self-training step added: ``count`` windows, ``accuracy`` the fraction whose
    pseudo-label equals the true label (analysis only; NaN when none were added)."""

    count: int = 0
    accuracy: float = math.nan


def self_train_day(learner: Learner, calibration: Split, rule: SelfTraining) -> PseudoLabels:
    """One later day of ``self_training``: select on the day's calibration windows, then
    ``learner.update`` on the selected windows and their pseudo-labels (never with 0 rows).
    ``calibration.y`` is read only to measure the pseudo-labels' accuracy."""
    index, labels = self_training_step(learner, calibration.x, rule.threshold, rule.class_cap)
    if index.numel() == 0:
        return PseudoLabels()
    learner.update(calibration.x[index], labels)
    return PseudoLabels(int(index.numel()), float((labels == calibration.y[index]).double().mean()))
