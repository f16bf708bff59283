"""Multi-layer perceptron (torch, float32): ReLU hidden layers, Adam, early stopping.

``fit`` holds out a seeded, per-class ``validation_fraction`` of the windows (at least one
window of each class stays in training) and trains with Adam on mini-batches of the rest
for at most ``max_epochs``, stopping when the validation cross-entropy has not improved by
``min_delta`` for ``patience`` epochs, and keeps the best epoch's weights. With no window
to hold out it trains for ``max_epochs``. ``scores(x)`` are the logits ``(n, c)``.

``update`` fine-tunes (``update_rule = "fine_tune"``): ``update_epochs`` more epochs of Adam
(fresh optimizer state) on the new windows only, no early stopping; a class never seen
before gets a new output unit (zero weights and bias) and the old units keep their weights.

Deterministic under ``seed``: initialization, the validation split and the batch order use
their own generators (the global RNG is neither used nor changed); update ``j`` shuffles
with a generator derived from ``(seed, j)``, so a restored model keeps learning identically.

Example:
    >>> g = torch.Generator().manual_seed(0)
    >>> x = torch.randn(80, 4, generator=g); y = (x[:, 0] > 0).long() * 2
    >>> model = MLP(hidden_layers=1, units=16, max_epochs=50, lr=0.01, seed=0).fit(x, y)
    >>> bool((model.predict(x) == y).float().mean() > 0.9), model.scores(x).shape
    (True, torch.Size([80, 2]))
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from deltacl.baselines._common import check_state, columns, decode_json, encode_json, grow_rows
from deltacl.learners.base import Learner, merge_classes
from deltacl.learners.hyperparameters import in_interval, integer, non_negative, positive

F32 = torch.float32


def linear(n_in: int, n_out: int) -> nn.Linear:
    """An uninitialized ``nn.Linear`` (no draw from the global RNG); see :func:`init_net`."""
    return torch.nn.utils.skip_init(nn.Linear, n_in, n_out)


class MLPNet(nn.Module):
    """``x (n, d) -> logits (n, c)``: ``hidden_layers`` x (Linear, ReLU), then Linear; float32."""

    def __init__(self, n_inputs: int, hidden_layers: int, units: int, n_classes: int, classes: torch.Tensor) -> None:
        super().__init__()
        widths = [n_inputs] + [units] * hidden_layers
        layers: list[nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:]):
            layers += [linear(a, b), nn.ReLU()]
        self.hidden = nn.Sequential(*layers)
        self.out = linear(widths[-1], n_classes)
        self.register_buffer("classes", classes.clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.hidden(x.to(torch.float32)))


def init_net(net: MLPNet, generator: torch.Generator) -> None:
    """PyTorch's default ``nn.Linear`` initialization, drawn from ``generator``."""
    for layer in [m for m in net.modules() if isinstance(m, nn.Linear)]:
        bound = layer.in_features**-0.5
        with torch.no_grad():
            layer.weight.uniform_(-bound, bound, generator=generator)
            layer.bias.uniform_(-bound, bound, generator=generator)


def holdout(cols: torch.Tensor, fraction: float, generator: torch.Generator) -> torch.Tensor:
    """Boolean validation mask ``(n,)``: ``floor(fraction n_k)`` random windows of each class, at most ``n_k - 1``."""
    mask = torch.zeros(cols.shape[0], dtype=torch.bool)
    for k in torch.unique(cols).tolist():
        index = torch.nonzero(cols == k).squeeze(1)
        n_val = min(int(fraction * index.shape[0]), index.shape[0] - 1)
        mask[index[torch.randperm(index.shape[0], generator=generator)[:n_val]]] = True
    return mask


class MLP(Learner):
    """MLP classifier.

    Args:
        hidden_layers, units: depth and width (SPEC §5 grid: {1, 2, 3} x {25, 50, 100}).
        lr, weight_decay: Adam's learning rate and L2 weight decay.
        batch_size: mini-batch size; max_epochs: epoch limit of ``fit``.
        validation_fraction, patience, min_delta: early stopping of ``fit``.
        update_epochs: epochs of fine-tuning per ``update``.
        seed: seeds initialization, split and batch order.

    Shapes: ``fit(x: (n, d), y: (n,))``, ``scores(x: (m, d)) -> (m, c)`` float32 logits.
    """

    name = "mlp"
    update_rule = "fine_tune"
    test_params = {"hidden_layers": 1, "units": 32, "lr": 0.01, "max_epochs": 60, "update_epochs": 20, "seed": 0}

    def __init__(
        self,
        hidden_layers: int = 1,
        units: int = 100,
        lr: float = 1e-3,
        weight_decay: float = 1e-4,
        batch_size: int = 64,
        max_epochs: int = 200,
        validation_fraction: float = 0.1,
        patience: int = 10,
        min_delta: float = 1e-4,
        update_epochs: int = 20,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.hidden_layers, self.units = integer("MLP", "hidden_layers", hidden_layers), integer("MLP", "units", units)
        self.lr, self.weight_decay = positive("MLP", "lr", lr), non_negative("MLP", "weight_decay", weight_decay)
        self.batch_size, self.max_epochs = integer("MLP", "batch_size", batch_size), integer("MLP", "max_epochs", max_epochs)
        self.validation_fraction = in_interval("MLP", "validation_fraction", validation_fraction, 0.0, 1.0, closed_high=False)
        self.patience, self.min_delta = integer("MLP", "patience", patience), non_negative("MLP", "min_delta", min_delta)
        self.update_epochs, self.seed = integer("MLP", "update_epochs", update_epochs, minimum=0), integer("MLP", "seed", seed, minimum=0)
        self.net: MLPNet | None = None
        self.n_updates = 0
        self.epochs_run = 0  # epochs of the last fit (best epoch kept)

    @classmethod
    def simplicity(cls, params: Mapping[str, Any]) -> tuple[int, int]:
        """Model-selection tie-break key, smaller = simpler: fewer layers, then fewer units."""
        return int(cls.grid_value(params, "hidden_layers")), int(cls.grid_value(params, "units"))

    # -- training ---------------------------------------------------------------------
    memory_key = "units"

    def estimated_memory_bytes(self, n_inputs: int, n_train: int, n_classes: int = 7) -> int:
        """Weights x 5 (parameters, gradients, two Adam moments, the best epoch's copy), the
        activations of the whole training set (validation and prediction run in one batch)
        and a float64 copy of the data."""
        widths = [n_inputs] + [self.units] * self.hidden_layers + [n_classes]
        weights = sum((a + 1) * b for a, b in zip(widths, widths[1:]))
        return 4 * (5 * weights + n_train * sum(widths)) + 8 * n_train * n_inputs

    def fit(self, x: torch.Tensor, y: torch.Tensor) -> "MLP":
        x, y = self._check_fit_xy(x, y)
        classes, _ = merge_classes(None, y)
        generator = torch.Generator().manual_seed(self.seed)
        net = MLPNet(x.shape[1], self.hidden_layers, self.units, classes.shape[0], classes)
        init_net(net, generator)
        cols = columns(classes, y)
        val = holdout(cols, self.validation_fraction, generator)
        x32 = x.to(F32)
        self.epochs_run = self._train(net, x32[~val], cols[~val], x32[val], cols[val], self.max_epochs, generator)
        self.net, self.classes, self.n_features, self.n_updates = net, classes, int(x.shape[1]), 0
        return self

    def update(self, x: torch.Tensor, y: torch.Tensor) -> "MLP":
        """Fine-tune on ``x: (k, d)``, ``y: (k,)`` for ``update_epochs`` (before any fit: a fit)."""
        if self.net is None:
            return self.fit(x, y)
        x, y = self._check_xy(x, y)
        self._grow_output(y)
        self.n_updates += 1
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + self.n_updates)
        empty = x[:0].to(F32)
        self._train(self.net, x.to(F32), columns(self.classes, y), empty, y[:0], self.update_epochs, generator)
        return self

    def _grow_output(self, y: torch.Tensor) -> None:
        """New output units (zero weights) for labels of ``y`` not seen so far."""
        classes, moved = merge_classes(self.classes, y)
        if classes.shape[0] == self.classes.shape[0]:
            return
        old = self.net.out
        out = linear(old.in_features, classes.shape[0])
        with torch.no_grad():
            out.weight.copy_(grow_rows(old.weight.detach(), moved, classes.shape[0]))
            out.bias.copy_(grow_rows(old.bias.detach(), moved, classes.shape[0]))
        self.net.out = out
        self.net.classes = classes.clone()
        self.classes = classes

    def _train(self, net: MLPNet, x: torch.Tensor, y: torch.Tensor, x_val: torch.Tensor, y_val: torch.Tensor, epochs: int, generator: torch.Generator) -> int:
        """Adam on ``x: (n, d)``, ``y: (n,)`` columns; early stopping when ``x_val`` is not empty.

        Returns the epochs run; with validation the best epoch's weights are restored.
        """
        optimizer = torch.optim.Adam(net.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        best, best_state, waited, epoch = float("inf"), None, 0, 0
        for epoch in range(1, epochs + 1):
            net.train()
            for batch in torch.randperm(x.shape[0], generator=generator).split(self.batch_size):
                optimizer.zero_grad()
                F.cross_entropy(net(x[batch]), y[batch]).backward()
                optimizer.step()
            if x_val.shape[0] == 0:
                continue
            with torch.no_grad():
                loss = float(F.cross_entropy(net(x_val), y_val))
            if loss < best - self.min_delta:
                best, best_state, waited = loss, copy.deepcopy(net.state_dict()), 0
            else:
                waited += 1
                if waited >= self.patience:
                    break
        if best_state is not None:
            net.load_state_dict(best_state)
        net.eval()
        return epoch

    # -- prediction and state -----------------------------------------------------------
    def scores(self, x: torch.Tensor) -> torch.Tensor:
        self._check_fitted()
        x = self._check_x(x)
        with torch.no_grad():
            return self.net(x)

    def hyperparameters(self) -> dict[str, Any]:
        keys = ("hidden_layers", "units", "lr", "weight_decay", "batch_size", "max_epochs", "validation_fraction", "patience", "min_delta", "update_epochs", "seed")
        return {k: getattr(self, k) for k in keys}

    @classmethod
    def hyperparameter_grid(cls) -> dict[str, list[Any]]:
        return {"hidden_layers": [1, 2, 3], "units": [25, 50, 100]}

    def state_dict(self) -> dict[str, torch.Tensor]:
        self._check_fitted()
        net = {f"net.{k}": v.detach().clone() for k, v in self.net.state_dict().items()}
        return {"hyperparameters": encode_json(self.hyperparameters()), "n_inputs": torch.tensor(self.n_features), "n_updates": torch.tensor(self.n_updates), **net}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> "MLP":
        check_state(self, state, {"hyperparameters", "n_inputs", "n_updates", "net.classes"})
        self.__init__(**decode_json(state["hyperparameters"]))
        classes = state["net.classes"].to(torch.int64)
        net = MLPNet(int(state["n_inputs"]), self.hidden_layers, self.units, classes.shape[0], classes)
        net.load_state_dict({k[len("net."):]: v for k, v in state.items() if k.startswith("net.")})
        net.eval()
        self.net, self.classes = net, classes.clone()
        self.n_features, self.n_updates = int(state["n_inputs"]), int(state["n_updates"])
        return self

    def as_module(self) -> nn.Module:
        self._check_fitted()
        return copy.deepcopy(self.net).eval()
