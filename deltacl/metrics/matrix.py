"""The accuracy matrix of a stream of experiences, and the continual-learning summaries.

``R[i, j]`` is the accuracy on experience ``j``'s test split after training through
experience ``i`` (``T`` experiences, 0-based). With ``b_j`` the accuracy of an untrained
model on experience ``j`` (chance level ``1 / n_classes`` for balanced accuracy, which is
what a model predicting a constant class gets):

* average accuracy ``ACC = (1/T) sum_j R[T-1, j]``  (after the whole stream);
* backward transfer ``BWT = 1/(T-1) sum_{j<T-1} (R[T-1, j] - R[j, j])``  (< 0: forgetting);
* forward transfer ``FWT = 1/(T-1) sum_{j>0} (R[j-1, j] - b_j)``  (zero-shot gain on the next day).

(Lopez-Paz & Ranzato, "Gradient Episodic Memory for Continual Learning", NeurIPS 2017.)
The days scenario also reports the *per-day accuracy* ``R[j, j]``: day ``j`` tested right
after its own calibration (incremental) or with the day-1 model (batch).

Example:
    >>> m = AccuracyMatrix.from_array([[0.9, 0.5, 0.4], [0.8, 0.9, 0.6], [0.8, 0.85, 0.9]], chance=0.25)
    >>> round(m.average_accuracy, 4), round(m.backward_transfer, 4), round(m.forward_transfer, 4)
    (0.85, -0.075, 0.3)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AccuracyMatrix:
    """``values: (T, T)`` accuracies; ``chance``: accuracy of an untrained model."""

    values: np.ndarray
    chance: float

    @classmethod
    def from_array(cls, values, chance: float) -> "AccuracyMatrix":
        arr = np.asarray(values, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
            raise ValueError(f"AccuracyMatrix: expected a non-empty square (T, T) matrix, got {arr.shape}")
        return cls(arr, float(chance))

    @property
    def n_experiences(self) -> int:
        return int(self.values.shape[0])

    @property
    def per_day(self) -> np.ndarray:
        """``R[j, j]`` for each experience ``j``."""
        return np.diag(self.values).copy()

    @property
    def average_accuracy(self) -> float:
        return float(self.values[-1].mean())

    @property
    def backward_transfer(self) -> float:
        t = self.n_experiences
        if t < 2:
            return float("nan")
        return float(np.mean(self.values[-1, :-1] - np.diag(self.values)[:-1]))

    @property
    def forward_transfer(self) -> float:
        t = self.n_experiences
        if t < 2:
            return float("nan")
        return float(np.mean([self.values[j - 1, j] - self.chance for j in range(1, t)]))
