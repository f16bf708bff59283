"""The prosthesis controller: one TorchScript module from raw EMG blocks to a gesture.

Every tick (``hop`` new samples, 50 ms) :meth:`Controller.step` runs the causal notch +
band-pass with carried state (the blocked recursion of :class:`~deltacl.signal.sos.SOSFilter`
with block = hop, so one tick is three small matrix products), keeps the per-block sums of
squares of the last ``window`` samples, computes RMS, normalizes with the day's min-max
statistics, maps to random Fourier features, scores the classes, and smooths the raw
decision by a majority vote over the last ``n_vote`` decisions (ties go to the most recent).

It also runs the daily calibration on the device: :meth:`Controller.calibrate` sets the
normalization from the day's calibration recording, :meth:`Controller.update` folds the
calibration windows into the float64 Cholesky factor exactly as
:meth:`deltacl.learners.RLSC.update` does (``A <- beta A + Phi^T Phi``, ``W = A^{-1} b``).

Offline, the same decisions come from the pipeline in causal mode
(``preprocessing=causal``): a run is filtered from the steady state of its first sample,
which is what the first ``step`` after :meth:`reset` does.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import torch
from torch import nn

from deltacl.signal.normalize import inverse_span
from deltacl.signal.sos import SOSFilter


class Controller(nn.Module):
    """Scriptable controller; build it with :func:`deltacl.export.build.controller_from_checkpoint`.

    Args:
        sos: ``(n_sections, 6)`` notch + band-pass cascade.
        fs: sampling rate (Hz); n_channels: EMG channels.
        window, hop: RMS window and tick length in samples (``window % hop == 0``).
        norm_min, norm_max: ``(channels,)`` min-max statistics.
        omega, phase: random Fourier features ``(channels, M)``, ``(M,)``; ``None`` = linear RLSC.
        factor, targets: float64 ``R (m, m)`` and ``b (m, c)`` of the learner.
        classes: ``(c,)`` label of each learner column; class_names: name of every label.
        forgetting: the learner's forgetting factor; n_vote: majority-vote length.
        dtype: dtype of the tick (float32 for the device; float64 for bit-level parity checks).
    """

    def __init__(
        self,
        sos: torch.Tensor,
        fs: float,
        n_channels: int,
        window: int,
        hop: int,
        norm_min: torch.Tensor,
        norm_max: torch.Tensor,
        omega: torch.Tensor | None,
        phase: torch.Tensor | None,
        factor: torch.Tensor,
        targets: torch.Tensor,
        classes: torch.Tensor,
        class_names: List[str],
        forgetting: float = 1.0,
        n_vote: int = 5,
        config_hash: str = "",
        version: str = "",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        if window % hop != 0:
            raise ValueError(f"Controller: window ({window}) must be a multiple of hop ({hop}) to stream RMS by blocks")
        if n_vote < 1:
            raise ValueError(f"Controller: n_vote must be >= 1, got {n_vote}")
        n_labels = len(class_names)
        if int(classes.max()) >= n_labels:
            raise ValueError(f"Controller: learner class {int(classes.max())} has no name among {n_labels} class names")
        self.fs = float(fs)
        self.n_channels = int(n_channels)
        self.window = int(window)
        self.hop = int(hop)
        self.n_blocks = self.window // self.hop
        self.n_vote = int(n_vote)
        self.n_labels = n_labels
        self.class_names: List[str] = list(class_names)
        self.config_hash = config_hash
        self.version = version
        self.forgetting = float(forgetting)
        self.use_rff = omega is not None
        m = factor.shape[0]
        self.rff_scale = math.sqrt(2.0 / m) if self.use_rff else 1.0
        self.filter = SOSFilter(sos.numpy(), block=self.hop).to(dtype)  # the tick
        self.filter64 = SOSFilter(sos.numpy(), block=self.hop)  # calibration windows, as offline
        self.register_buffer("filter_state", torch.zeros(self.filter.state_size, n_channels, dtype=dtype))
        self.register_buffer("block_power", torch.zeros(self.n_blocks, n_channels, dtype=dtype))
        self.register_buffer("votes", torch.full((self.n_vote,), -1, dtype=torch.int64))
        self.started = False
        self.filled = 0
        self.position = 0
        self.n_votes = 0
        # float64 masters for the exact on-device update, dtype copies for the tick
        self.register_buffer("norm_min64", norm_min.double().clone())
        self.register_buffer("norm_scale64", inverse_span(norm_min.double(), norm_max.double()))
        self.register_buffer("norm_min", self.norm_min64.to(dtype))
        self.register_buffer("norm_scale", self.norm_scale64.to(dtype))
        self.register_buffer("omega", (omega if omega is not None else torch.zeros(n_channels, 0)).to(dtype).clone())
        self.register_buffer("phase", (phase if phase is not None else torch.zeros(0)).to(dtype).clone())
        self.register_buffer("omega64", (omega if omega is not None else torch.zeros(n_channels, 0)).double().clone())
        self.register_buffer("phase64", (phase if phase is not None else torch.zeros(0)).double().clone())
        # Learner columns spread over all labels; labels never trained on stay masked.
        full_targets = torch.zeros(m, n_labels, dtype=torch.float64)
        full_targets[:, classes] = targets.double()
        seen = torch.zeros(n_labels, dtype=torch.bool)
        seen[classes] = True
        self.register_buffer("factor", torch.triu(factor.double()).clone())
        self.register_buffer("targets", full_targets)
        self.register_buffer("seen", seen)
        self.register_buffer("weights64", torch.cholesky_solve(full_targets, self.factor, upper=True))
        self.register_buffer("weights", self.weights64.to(dtype))

    # -- streaming ----------------------------------------------------------------------
    @torch.jit.export
    def reset(self) -> None:
        """Forget the signal history (filter state, RMS buffer, votes); keep the model."""
        self.started = False
        self.filled = 0
        self.position = 0
        self.n_votes = 0
        self.filter_state.zero_()
        self.block_power.zero_()
        self.votes.fill_(-1)

    @torch.jit.export
    def step(self, block: torch.Tensor) -> Tuple[int, int, torch.Tensor]:
        """One tick: ``block: (hop, channels)`` raw samples -> ``(gesture, raw_decision, scores)``.

        ``gesture`` is the majority-voted decision and ``scores`` the ``(n_labels,)`` class
        scores (untrained labels at -inf). Until a full window has arrived all three say
        "no decision yet": ``(-1, -1, empty tensor)``.
        """
        if block.dim() != 2 or block.size(0) != self.hop or block.size(1) != self.n_channels:
            raise ValueError(
                "Controller.step: expected a block of shape (hop, channels) = (" + str(self.hop) + ", " + str(self.n_channels)
                + "), got (" + ", ".join([str(s) for s in block.shape]) + ")"
            )
        x = block.to(self.norm_min.dtype)
        if not self.started:
            self.filter_state.copy_(self.filter.initial_state(x[0]))
            self.started = True
        y, state = self.filter.causal(x, self.filter_state)
        self.filter_state.copy_(state)
        self.block_power[self.position] = (y * y).sum(0)
        self.position = (self.position + 1) % self.n_blocks
        self.filled = min(self.filled + 1, self.n_blocks)
        if self.filled < self.n_blocks:
            return -1, -1, torch.empty(0, dtype=x.dtype)
        rms = torch.sqrt(self.block_power.sum(0) / float(self.window))
        scores = self._scores(rms.unsqueeze(0))[0]
        raw = int(scores.argmax())
        return self._vote(raw), raw, scores

    def _scores(self, rms: torch.Tensor) -> torch.Tensor:
        z = (rms - self.norm_min) * self.norm_scale
        if self.use_rff:
            z = torch.cos(torch.addmm(self.phase, z, self.omega)) * self.rff_scale
        scores = z @ self.weights
        return scores.masked_fill(~self.seen, float("-inf"))

    def _vote(self, raw: int) -> int:
        self.votes[self.n_votes % self.n_vote] = raw
        self.n_votes += 1
        recent = self.votes[self.votes >= 0]
        counts = torch.bincount(recent, minlength=self.n_labels)
        best = int(counts.max())
        if int(counts[raw]) == best:
            return raw
        # ties between other labels: the most recent of them wins
        for back in range(1, self.n_vote):
            label = int(self.votes[(self.n_votes - 1 - back) % self.n_vote])
            if label >= 0 and int(counts[label]) == best:
                return label
        return int(counts.argmax())

    # -- the daily calibration, on the device ---------------------------------------------
    @torch.jit.export
    def features(self, segment: torch.Tensor) -> torch.Tensor:
        """RMS windows ``(n_windows, channels)`` of one continuous raw recording ``(n, channels)``.

        Filtered from the steady state of its first sample, full windows every ``hop`` samples:
        the offline causal chain's features of that run.
        """
        self._check_segment(segment)
        x = segment.to(torch.float64)
        y, _ = self.filter64.causal(x, self.filter64.initial_state(x[0]))
        frames = y.unfold(0, self.window, self.hop)
        return frames.square().mean(dim=-1).sqrt()

    @torch.jit.export
    def calibrate(self, features: torch.Tensor) -> None:
        """Set the min-max statistics from the day's calibration windows ``(n, channels)``."""
        if features.dim() != 2 or features.size(1) != self.n_channels or features.size(0) == 0:
            raise ValueError("Controller.calibrate: expected non-empty (n, channels) RMS windows with channels = " + str(self.n_channels))
        lo = features.min(0).values.double()
        hi = features.max(0).values.double()
        self.norm_min64.copy_(lo)
        self.norm_scale64.copy_(inverse_span(lo, hi))
        self.norm_min.copy_(lo.to(self.norm_min.dtype))
        self.norm_scale.copy_(self.norm_scale64.to(self.norm_scale.dtype))

    @torch.jit.export
    def update(self, features: torch.Tensor, labels: torch.Tensor) -> None:
        """Exact update with the day's calibration windows ``(k, channels)`` and labels ``(k,)``."""
        if features.dim() != 2 or features.size(1) != self.n_channels or features.size(0) == 0:
            raise ValueError("Controller.update: expected non-empty (k, channels) RMS windows with channels = " + str(self.n_channels))
        if labels.dim() != 1 or labels.size(0) != features.size(0):
            raise ValueError("Controller.update: expected one label per window")
        if int(labels.min()) < 0 or int(labels.max()) >= self.n_labels:
            raise ValueError("Controller.update: labels must be in [0, " + str(self.n_labels - 1) + "]")
        z = (features.double() - self.norm_min64) * self.norm_scale64
        if self.use_rff:
            z = torch.cos(torch.addmm(self.phase64, z, self.omega64)) * self.rff_scale
        gram = self.factor.t() @ self.factor
        gram = gram * self.forgetting + z.t() @ z
        self.factor.copy_(torch.linalg.cholesky(gram, upper=True))
        onehot = torch.zeros(labels.size(0), self.n_labels, dtype=torch.float64)
        onehot[torch.arange(labels.size(0)), labels] = 1.0
        self.targets.copy_(self.targets * self.forgetting + z.t() @ onehot)
        self.seen[labels] = True
        self.weights64.copy_(torch.cholesky_solve(self.targets, self.factor, upper=True))
        self.weights.copy_(self.weights64.to(self.weights.dtype))

    @torch.jit.export
    def scores_of_features(self, features: torch.Tensor) -> torch.Tensor:
        """Class scores ``(n, n_labels)`` of raw RMS windows ``(n, channels)`` (no streaming)."""
        return self._scores(features.to(self.norm_min.dtype))

    def _check_segment(self, segment: torch.Tensor) -> None:
        if segment.dim() != 2 or segment.size(1) != self.n_channels or segment.size(0) < self.window:
            raise ValueError(
                "Controller: expected a raw segment of shape (n >= window = " + str(self.window) + ", channels = " + str(self.n_channels) + ")"
            )


