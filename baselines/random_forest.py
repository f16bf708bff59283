"""Random forest: trained by scikit-learn, predicted by a tensor traversal of its trees.

``fit`` trains ``sklearn.ensemble.RandomForestClassifier`` (seeded, ``n_jobs=1``) and
exports every tree into padded tensors: children ``(T, N, 2)``, split feature ``(T, N)``,
threshold ``(T, N)`` and leaf class probabilities ``(T, N, c)`` (``N`` = the largest node
count; a leaf's children point to itself, so a fixed number of steps, the deepest tree's
depth, reaches every leaf). :class:`ForestModule` walks all trees for all samples at once,
one depth level per step, and averages the leaf probabilities: ``scores(x)`` equals
``predict_proba(x)`` of the scikit-learn forest, and ``predict`` its ``predict``. Like
scikit-learn it compares the features rounded to float32 against the float64 thresholds.

No scikit-learn object is kept: the state is those tensors plus the training windows, as
``update`` re-trains on everything seen (``update_rule = "cumulative_retrain"``, the same
seed), which equals fitting on the union. scikit-learn is imported only by ``fit`` and
``update``; a loaded forest predicts without it.

Example:
    >>> x = torch.rand(40, 3, dtype=torch.float64); y = (x[:, 0] > 0.5).long() * 3
    >>> model = RandomForest(n_trees=5, seed=0).fit(x, y)
    >>> model.scores(x).shape, model.classes.tolist()
    (torch.Size([40, 2]), [0, 3])
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from deltacl.baselines._common import F64, check_state, decode_json, encode_json
from deltacl.errors import ConfigError
from deltacl.learners.base import Learner
from deltacl.learners.hyperparameters import finite_number, integer, optional_integer

#: split criteria of scikit-learn's RandomForestClassifier
CRITERIA = ("gini", "entropy", "log_loss")

TreeArrays = dict[str, torch.Tensor]  # children (T, N, 2), feature (T, N), threshold (T, N), value (T, N, c), depth ()


class ForestModule(nn.Module):
    """Scriptable forest ``x (n, d) -> (n, c)`` mean leaf class probabilities (float64)."""

    def __init__(self, children: torch.Tensor, feature: torch.Tensor, threshold: torch.Tensor, value: torch.Tensor, depth: int, classes: torch.Tensor) -> None:
        super().__init__()
        n_trees, n_nodes = feature.shape
        offsets = (torch.arange(n_trees) * n_nodes)[:, None]
        # one flat node table: node ids are global, the walk needs no per-tree gather
        self.register_buffer("child", (children + offsets[:, :, None]).reshape(-1, 2).clone())
        self.register_buffer("feature", feature.reshape(-1).clone())
        self.register_buffer("threshold", threshold.reshape(-1).to(F64).clone())
        self.register_buffer("value", value.reshape(n_trees * n_nodes, -1).to(F64).clone())
        self.register_buffer("roots", offsets.clone())
        self.register_buffer("classes", classes.clone())
        self.depth = int(depth)
        self.n_trees = int(n_trees)

    def leaves(self, x: torch.Tensor) -> torch.Tensor:
        """Global leaf id ``(T, n)`` each sample reaches in each tree."""
        x = x.to(torch.float32).to(torch.float64)  # scikit-learn's trees split float32 features
        samples = torch.arange(x.shape[0]).expand(self.n_trees, x.shape[0])
        node = self.roots.expand(self.n_trees, x.shape[0])
        for _ in range(self.depth):
            right = (x[samples, self.feature[node]] > self.threshold[node]).to(torch.int64)
            node = self.child[node, right]
        return node

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.value[self.leaves(x)].sum(dim=0) / self.n_trees


def export_forest(forest: Any) -> TreeArrays:
    """Padded tensors of a fitted ``RandomForestClassifier`` (see the module docstring)."""
    trees = [est.tree_ for est in forest.estimators_]
    n_nodes = max(t.node_count for t in trees)
    n_classes = len(forest.classes_)
    children = np.tile(np.arange(n_nodes)[None, :, None], (len(trees), 1, 2))  # padding: self loops
    feature = np.zeros((len(trees), n_nodes), dtype=np.int64)
    threshold = np.zeros((len(trees), n_nodes))
    value = np.zeros((len(trees), n_nodes, n_classes))
    for i, t in enumerate(trees):
        count, split = t.node_count, t.children_left >= 0
        nodes = np.arange(count)
        children[i, :count, 0] = np.where(split, t.children_left, nodes)
        children[i, :count, 1] = np.where(split, t.children_right, nodes)
        feature[i, :count] = np.where(split, t.feature, 0)
        threshold[i, :count] = np.where(split, t.threshold, 0.0)
        leaf = t.value[:, 0, :]
        total = leaf.sum(axis=1, keepdims=True)
        value[i, :count] = leaf / np.where(total == 0.0, 1.0, total)  # as DecisionTreeClassifier.predict_proba
    return {
        "children": torch.from_numpy(children.astype(np.int64)),
        "feature": torch.from_numpy(feature),
        "threshold": torch.from_numpy(threshold),
        "value": torch.from_numpy(value),
        "depth": torch.tensor(max(t.max_depth for t in trees)),
    }


def plain(value: Any) -> Any:
    """NumPy scalars as Python ``int`` / ``float`` (the hyperparameters are stored as JSON)."""
    if isinstance(value, (str, bool)) or value is None:
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    return float(value)


def check_max_features(value: Any) -> Any:
    """scikit-learn's choices: ``"sqrt"``, ``"log2"``, ``None``, an integer >= 1 or a fraction in (0, 1]."""
    if value in ("sqrt", "log2", None):
        return value
    expected = "'sqrt', 'log2', null, an integer >= 1 or a fraction in (0, 1] (RandomForest)"
    if isinstance(value, str):
        raise ConfigError("learner.max_features", expected, value)
    if isinstance(value, numbers.Integral):
        return integer("RandomForest", "max_features", value)
    number = finite_number("RandomForest", "max_features", value, expected)
    if not 0.0 < number <= 1.0:
        raise ConfigError("learner.max_features", expected, value)
    return number


class RandomForest(Learner):
    """Random forest of ``n_trees`` CART trees (scikit-learn's ``RandomForestClassifier``).

    Args:
        n_trees: ``T`` (SPEC §5 grid: 50 integers in 1..120).
        max_depth, min_samples_leaf, max_features, bootstrap, criterion: passed to scikit-learn.
        seed: ``random_state`` of the forest.

    Shapes: ``fit(x: (n, d), y: (n,))``, ``scores(x: (m, d)) -> (m, c)`` float64 class
    probabilities (``predict_proba``).
    """

    name = "random_forest"
    update_rule = "cumulative_retrain"
    test_params = {"n_trees": 10, "seed": 0}
    #: ``prequential`` refused: ``learn_one`` re-trains the whole forest once per window,
    #: 157 ms per window at 300-365 windows seen (100 trees, one thread), growing with every
    #: window (RLSC: 0.2 ms, the MLP's fine-tune: 15 ms)
    learns_per_window = False

    def __init__(
        self,
        n_trees: int = 100,
        max_depth: int | None = None,
        min_samples_leaf: int = 1,
        max_features: str | int | float | None = "sqrt",
        bootstrap: bool = True,
        criterion: str = "gini",
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.n_trees = integer("RandomForest", "n_trees", n_trees)
        self.max_depth = optional_integer("RandomForest", "max_depth", max_depth)
        self.min_samples_leaf = integer("RandomForest", "min_samples_leaf", min_samples_leaf)
        self.max_features = check_max_features(plain(max_features))
        self.bootstrap = bool(bootstrap)
        if criterion not in CRITERIA:
            raise ConfigError("learner.criterion", f"one of {list(CRITERIA)} (RandomForest)", criterion)
        self.criterion = str(criterion)
        self.seed = integer("RandomForest", "seed", seed, minimum=0)
        self.x: torch.Tensor | None = None  # (n, d) float64, everything seen
        self.y: torch.Tensor | None = None  # (n,)
        self.trees: TreeArrays | None = None
        self._module: ForestModule | None = None

    def sklearn_forest(self) -> Any:
        """An unfitted ``RandomForestClassifier`` with these hyperparameters."""
        try:
            from sklearn.ensemble import RandomForestClassifier
        except ImportError as err:  # pragma: no cover - scikit-learn is in the [dev] extra
            raise ImportError("RandomForest.fit needs scikit-learn: pip install scikit-learn") from err
        return RandomForestClassifier(
            n_estimators=self.n_trees,
            criterion=self.criterion,
            max_depth=self.max_depth,
            min_samples_leaf=self.min_samples_leaf,
            max_features=self.max_features,
            bootstrap=self.bootstrap,
            random_state=self.seed,
            n_jobs=1,
        )

    memory_key = "n_trees"

    def estimated_memory_bytes(self, n_inputs: int, n_train: int, n_classes: int = 7) -> int:
        """Everything seen (float64, kept for the re-training), scikit-learn's float32 copy, and
        the trees: at most ``2 n`` nodes each, ~64 bytes per node plus ``c`` float64 values."""
        return 12 * n_train * n_inputs + self.n_trees * 2 * n_train * (64 + 8 * n_classes)

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "RandomForest":
        x, y = self._check_fit_xy(x, y)
        self._train(x.to(F64), y)
        return self

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "RandomForest":
        """Re-train on everything seen plus ``x: (k, d)``, ``y: (k,)`` (before any fit: a fit)."""
        if self.x is None:
            return self.fit(x, y)
        x, y = self._check_xy(x, y)
        self._train(torch.cat([self.x, x.to(F64)]), torch.cat([self.y, y]))
        return self

    def _train(self, x: torch.Tensor, y: torch.Tensor) -> None:
        forest = self.sklearn_forest().fit(x.numpy(), y.numpy())
        self._set(x, y, torch.from_numpy(forest.classes_.astype(np.int64)), export_forest(forest))

    def _set(self, x: torch.Tensor, y: torch.Tensor, classes: torch.Tensor, trees: TreeArrays) -> None:
        self.x, self.y, self.trees = x, y, trees
        self.classes = classes
        self.n_features = int(x.shape[1])
        self._module = self._build_module()

    def _build_module(self) -> ForestModule:
        t = self.trees
        return ForestModule(t["children"], t["feature"], t["threshold"], t["value"], int(t["depth"]), self.classes)

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        return self._module(self._check_x(x))

    def hyperparameters(self) -> dict[str, Any]:
        return {
            "n_trees": self.n_trees,
            "max_depth": self.max_depth,
            "min_samples_leaf": self.min_samples_leaf,
            "max_features": self.max_features,
            "bootstrap": self.bootstrap,
            "criterion": self.criterion,
            "seed": self.seed,
        }

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"n_trees": [int(t) for t in np.unique(np.linspace(1, 120, 50).round())]}

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple:
        """Fewer trees is a smaller model."""
        return (cls.grid_value(params, "n_trees"),)

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        trees = {f"tree_{k}": v.clone() for k, v in self.trees.items()}
        return {"hyperparameters": encode_json(self.hyperparameters()), "classes": self.classes.clone(), "x": self.x.clone(), "y": self.y.clone(), **trees}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "RandomForest":
        tree_keys = {"children", "feature", "threshold", "value", "depth"}
        check_state(self, state, {"hyperparameters", "classes", "x", "y"} | {f"tree_{k}" for k in tree_keys})
        self.__init__(**decode_json(state["hyperparameters"]))
        trees = {k: state[f"tree_{k}"].clone() for k in tree_keys}
        self._set(state["x"].to(F64).clone(), state["y"].to(torch.int64).clone(), state["classes"].to(torch.int64).clone(), trees)
        return self

    def as_module(self) -> nn.Module:
        self._check_fitted()
        return self._build_module()
