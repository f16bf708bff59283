"""The prosthesis controller: one TorchScript module from raw EMG blocks to a gesture.

Every tick (``hop`` new samples, 50 ms) :meth:`Controller.step` runs the causal notch +
band-pass with carried state (the blocked recursion of :class:`~deltacl.signal.sos.SOSFilter`
with block = hop: :meth:`~deltacl.signal.sos.SOSFilter.full_block`, the output and the new
state from two matrix products), keeps the per-block sums of
squares of the last ``window`` samples, computes RMS, normalizes with the day's min-max
statistics, maps to random Fourier features, scores the classes, and smooths the raw
decision by a majority vote over the last ``n_vote`` decisions (ties go to the most recent).

It also runs the daily calibration on the device: :meth:`Controller.calibrate` sets the
normalization from the day's calibration recording, :meth:`Controller.update` folds the
calibration windows into the float64 Cholesky factor exactly as
:meth:`deltacl.learners.RLSC.update` does (``A <- beta A + Phi^T Phi``, ``W = A^{-1} b``).

The label-free daily routine (the scenario's ``renormalize`` and ``self_training``
settings) runs on the device too, on the day's calibration windows without their labels::

    x = controller.features(segment)                        # per recording, then concatenated
    controller.renormalize(x)                               # min-max statistics only (= calibrate)
    added = controller.self_train(x, threshold, class_cap)  # confident windows, the exact update

:meth:`Controller.self_train` scores the windows in float64 as the offline learner does,
selects them with :func:`deltacl.learners.pseudo_labels.select_confident` (the one rule) and
folds them in with the update above; :meth:`Controller.pseudo_labels` shows the selection
without changing anything. The selection and the update use the float64 masters in either
tick dtype, so a float32 controller selects the same windows as a float64 one.

With ``fit_intercept`` the model's feature vector is ``[z, 1]``: the constant is appended as
the last column after the feature map (after min-max for linear RLSC, after the random
Fourier features for RF-RLSC), so ``factor`` is ``(m + 1, m + 1)``.

The controller is composed of the offline pipeline's own pieces, so each piece of maths has
one implementation: :class:`~deltacl.signal.sos.SOSFilter` (the tick in its dtype, the
calibration windows in float64), :class:`~deltacl.signal.windows.RMSWindows` (offline frames
for :meth:`Controller.features`, its block form for the tick),
:func:`~deltacl.signal.normalize.min_max_fit` / :func:`~deltacl.signal.normalize.min_max_apply`
on the controller's statistics, :class:`~deltacl.learners.random_features.RandomFourierFeatures`
and :class:`~deltacl.learners.rlsc.BiasFeature` (the model's feature map), and the update
kernel :func:`~deltacl.learners.cholesky.refactor` / :func:`~deltacl.learners.cholesky.update_targets`
/ :func:`~deltacl.learners.cholesky.solve` that ``RLSC.update`` uses. What is the
controller's own: the fault policy, the majority vote and the state a stream carries.

Offline, the same decisions come from the pipeline in causal mode
(``preprocessing=causal``): a run is filtered from the steady state of its first sample,
which is what the first ``step`` after :meth:`reset` does.

Fault policy (what a prosthesis engineer can rely on)
-----------------------------------------------------
A *faulted sample* is one value ``block[t, ch]`` that is NaN, +-Inf or larger in magnitude
than ``fault_limit`` (in the recording's unit; default :data:`DEFAULT_FAULT_LIMIT`).

* It never enters the filter: it is replaced by that channel's last good sample
  (sample-and-hold; before any good sample of a channel since :meth:`reset`, by the channel's
  first good sample in the block, or 0 if it has none). Holding keeps the signal
  continuous, so the filter sees no step (zeroing would inject a step of the DC offset -- up
  to tens of mV on some amplifiers -- and ring the 50 Hz notch for several hundred ms); the
  filter state stays bounded and there is no transient when clean data returns.
* ``n_faults`` counts the replaced values: one per (sample, channel), cumulative since the
  module was loaded (:meth:`reset` does not clear it; it is a device diagnostic).
  ``n_fault_ticks`` counts the ticks that fell back to the safe gesture, and ``faulted``
  says whether the last tick did. All three are attributes, readable from C++ with
  ``module.attr("n_faults").toInt()``.
* While the current RMS window holds a faulted sample (the tick of the faulted block and
  the ``window / hop - 1`` ticks after it) :meth:`step` returns ``(safe_gesture,
  safe_gesture, scores)``: ``safe_gesture`` (default 0 = rest) for both the voted and the
  raw decision; ``scores`` are those of the held signal, finite for every trained label.
* Each faulted tick empties the majority vote, so decisions from before or during a fault
  never outvote the first clean ones: after recovery the vote builds up again from clean
  ticks, as after :meth:`reset` (but the filter keeps its state).
* Recovery needs no :meth:`reset`: the first tick whose window is clean again decides
  normally. A channel that stays broken keeps the hand on the safe gesture.
* The daily path refuses bad input instead of repairing it: :meth:`features` refuses a
  segment with a faulted sample; :meth:`calibrate` (:meth:`renormalize`), :meth:`update` and
  :meth:`self_train` refuse RMS windows that are non-finite or outside ``[0, fault_limit]``,
  labels that are not integers in range, selection settings out of range (``threshold``
  not finite or ``< 0``, ``class_cap`` not finite or ``<= 0``), and any input whose update
  would not be finite. ``self_train`` with nothing confident adds nothing and changes nothing. Every check runs before any state changes (all-or-nothing): a refused call leaves
  the controller bit-identical.

Why ``DEFAULT_FAULT_LIMIT = 1e5`` (recording units): the DELTA amplifier and the synthetic
data are in microvolts with a +-16 384 uV full scale, the flexemg loader gives millivolts;
1e5 is beyond full scale in either unit, so no sample a real ADC can produce is ever
flagged, while every accepted sample keeps the float32 filter output and its squares finite
by a wide margin. A device that knows its full scale should export with ``fault_limit`` set
to it (``python -m deltacl.export --fault-limit``).

Why one module of ~400 lines: TorchScript compiles one ``nn.Module`` class with its methods, and
the tick, the fault policy and the daily update share its buffers; the maths lives in the
composed modules (above), the input checks in :mod:`deltacl.export.checks`.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import torch
from torch import nn

from deltacl.export.checks import TICK_DTYPES, check_block, check_labels, check_segment, check_selection, check_settings, check_windows  # noqa: F401 (TICK_DTYPES: public here)
from deltacl.learners.cholesky import refactor, solve, update_targets
from deltacl.learners.pseudo_labels import select_confident
from deltacl.learners.random_features import RandomFourierFeatures
from deltacl.learners.rlsc import BiasFeature
from deltacl.signal.normalize import inverse_span, min_max_apply, min_max_fit
from deltacl.signal.sos import SOSFilter
from deltacl.signal.windows import RMSWindows

#: |sample| above this (in the recording's unit) is a fault; see the module docstring.
DEFAULT_FAULT_LIMIT = 1e5
#: The gesture the hand falls back to while the window holds a fault: label 0 (rest).
DEFAULT_SAFE_GESTURE = 0


class Controller(nn.Module):
    """Scriptable controller; build it with :func:`deltacl.export.build.controller_from_checkpoint`.

    Args:
        sos: ``(n_sections, 6)`` notch + band-pass cascade.
        fs: sampling rate (Hz); n_channels: EMG channels.
        window, hop: RMS window and tick length in samples (``window % hop == 0``).
        norm_min, norm_max: ``(channels,)`` min-max statistics.
        omega, phase: random Fourier features ``(channels, M)``, ``(M,)``; ``None`` = linear RLSC.
        factor, targets: float64 ``R (m, m)`` and ``b (m, c)`` of the learner, ``m`` = model
            features (channels or M, plus 1 with ``fit_intercept``).
        classes: ``(c,)`` label of each learner column; class_names: name of every label.
        forgetting: the learner's forgetting factor; n_vote: majority-vote length.
        dtype: dtype of the tick: float32 (the device) or float64 (bit-level parity checks).
        fault_limit: ``|sample|`` above this is a fault (recording units; module docstring).
        safe_gesture: label returned while the RMS window holds a fault.
        fit_intercept: the model's features are ``[z, 1]`` (constant last).
    """

    # a constant for TorchScript: the branches on it compile for this model only (tick_folded
    # reads the random features' buffers, which a linear model does not have)
    __constants__ = ["use_rff"]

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
        fault_limit: float = DEFAULT_FAULT_LIMIT,
        safe_gesture: int = DEFAULT_SAFE_GESTURE,
        fit_intercept: bool = False,
    ) -> None:
        super().__init__()
        n_labels = len(class_names)
        n_inputs = omega.shape[1] if omega is not None else int(n_channels)
        check_settings(window, hop, n_vote, dtype, fault_limit, safe_gesture, n_labels)
        if factor.shape != (n_inputs + int(fit_intercept),) * 2 or targets.shape != (factor.shape[0], classes.numel()):
            raise ValueError(
                f"Controller: factor {tuple(factor.shape)} and targets {tuple(targets.shape)} do not fit {n_inputs} model features"
                f"{' + 1 intercept' if fit_intercept else ''} and {classes.numel()} learner classes"
            )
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
        self.fit_intercept = bool(fit_intercept)
        self.fault_limit = float(fault_limit)
        self.safe_gesture = int(safe_gesture)
        self.filter = SOSFilter(sos.numpy(), block=self.hop).to(dtype)  # the tick
        self.filter64 = SOSFilter(sos.numpy(), block=self.hop)  # calibration windows, as offline
        self.rms = RMSWindows(self.window, self.hop)
        # the model's feature map: the tick's copy in its dtype, the float64 master for the update
        self.rff: nn.Module = nn.Identity()
        self.rff64: nn.Module = nn.Identity()
        if omega is not None and phase is not None:
            self.rff = RandomFourierFeatures.from_buffers(omega.to(dtype), phase.to(dtype))
            self.rff64 = RandomFourierFeatures.from_buffers(omega.double(), phase.double())
        self.bias_feature = BiasFeature()
        self.register_buffer("filter_state", torch.zeros(self.filter.state_size, n_channels, dtype=dtype))
        self.register_buffer("block_power", torch.zeros(self.n_blocks, n_channels, dtype=dtype))
        self.register_buffer("votes", torch.full((self.n_vote,), -1, dtype=torch.int64))
        self.register_buffer("held", torch.zeros(n_channels, dtype=dtype))  # last good sample per channel
        self.started = False
        self.filled = 0
        self.position = 0
        self.n_votes = 0
        self.n_faults = 0
        self.n_fault_ticks = 0
        self.faulted = False
        self.fault_ticks_left = 0
        # float64 masters for the exact on-device update, dtype copies for the tick
        self.register_buffer("norm_min64", norm_min.double().clone())
        self.register_buffer("norm_scale64", inverse_span(norm_min.double(), norm_max.double()))
        self.register_buffer("norm_min", self.norm_min64.to(dtype))
        self.register_buffer("norm_scale", self.norm_scale64.to(dtype))
        # Learner columns spread over all labels; labels never trained on stay masked.
        m = factor.shape[0]
        full_targets = torch.zeros(m, n_labels, dtype=torch.float64)
        full_targets[:, classes] = targets.double()
        seen = torch.zeros(n_labels, dtype=torch.bool)
        seen[classes] = True
        self.register_buffer("factor", torch.triu(factor.double()).clone())
        self.register_buffer("targets", full_targets)
        self.register_buffer("seen", seen)
        self.register_buffer("weights64", solve(self.factor, full_targets))
        # the tick's copies: weights of z (n_inputs, n_labels) and the intercept row (0 without)
        self.register_buffer("weights", torch.zeros(n_inputs, n_labels, dtype=dtype))
        self.register_buffer("bias", torch.zeros(n_labels, dtype=dtype))
        self.register_buffer("tick_shift", torch.zeros(n_channels, dtype=dtype))
        self.register_buffer("tick_offset", torch.zeros(n_labels, dtype=dtype))
        # the tick's folded maps (_tick_scores): the first map reads sqrt(window power) itself
        self.register_buffer("tick_map", torch.zeros(n_channels, n_inputs if omega is not None else 0, dtype=dtype))
        self.register_buffer("tick_phase", torch.zeros(n_inputs if omega is not None else 0, dtype=dtype))
        self.register_buffer("tick_weights", torch.zeros(n_labels, n_inputs if omega is not None else n_channels, dtype=dtype))  # transposed: one gemv
        self.register_buffer("tick_bias", torch.zeros(n_labels, dtype=dtype))
        self._refresh_tick_weights()  # and every folded map of the tick (_refresh_tick)

    # the random-feature draw as the checkpoint holds it, for Python callers (a TorchScript
    # module has no properties: there it is rff64.omega / rff64.phase); None for linear RLSC
    __jit_unused_properties__ = ["omega64", "phase64"]

    @property
    def omega64(self) -> torch.Tensor | None:
        return self.rff64.omega if self.use_rff else None

    @property
    def phase64(self) -> torch.Tensor | None:
        return self.rff64.phase if self.use_rff else None

    # -- streaming ----------------------------------------------------------------------
    @torch.jit.export
    def reset(self) -> None:
        """Forget the signal history (filter state, RMS buffer, votes, held samples); keep the
        model and the fault counters."""
        self.started = False
        self.filled = 0
        self.position = 0
        self.faulted = False
        self.fault_ticks_left = 0
        self.filter_state.zero_()
        self.block_power.zero_()
        self.held.zero_()
        self._clear_votes()

    @torch.jit.export
    def step(self, block: torch.Tensor) -> Tuple[int, int, torch.Tensor]:
        """One tick: ``block: (hop, channels)`` raw samples -> ``(gesture, raw_decision, scores)``.

        ``gesture`` is the majority-voted decision and ``scores`` the ``(n_labels,)`` class
        scores (untrained labels at -inf). Until a full window has arrived all three say
        "no decision yet": ``(-1, -1, empty tensor)``. While the window holds a faulted
        sample both decisions are ``safe_gesture`` (module docstring: fault policy).
        """
        check_block(block, self.hop, self.n_channels)
        x = block.to(self.norm_min.dtype)
        # NaN propagates through aminmax, so this one reduction also catches NaN and Inf
        lowest, highest = torch.aminmax(x)
        if not (float(highest) <= self.fault_limit and float(lowest) >= -self.fault_limit):
            x = self._hold_faults(x)
        self.held.copy_(x[-1])
        if not self.started:
            self.filter_state.copy_(self.filter.initial_state(x[0]))
            self.started = True
        y, state = self.filter.full_block(x, self.filter_state)  # filter + new state: two products
        self.filter_state.copy_(state)
        self.block_power[self.position] = self.rms.block_power(y)
        self.position = (self.position + 1) % self.n_blocks
        self.filled = min(self.filled + 1, self.n_blocks)
        self.faulted = self.fault_ticks_left > 0
        if self.faulted:
            self.fault_ticks_left -= 1
        if self.filled < self.n_blocks:
            return -1, -1, torch.empty(0, dtype=x.dtype)
        scores = self._tick_scores(self.block_power.sum(0))
        if self.faulted:
            self.n_fault_ticks += 1
            self._clear_votes()
            return self.safe_gesture, self.safe_gesture, scores
        raw = int(scores.argmax())
        return self._vote(raw), raw, scores

    def _hold_faults(self, x: torch.Tensor) -> torch.Tensor:
        """``x: (hop, channels)`` with every faulted value replaced by its channel's last good one.

        Counts them in ``n_faults`` and keeps the window faulted for the next ``n_blocks`` ticks.
        """
        good = x.abs() <= self.fault_limit  # False for NaN too
        self.n_faults += int((~good).sum())
        self.fault_ticks_left = self.n_blocks
        channels = torch.arange(self.n_channels)
        if not self.started:
            # nothing held yet: a channel starts from its first good sample of the block
            first_good = good.to(torch.int64).argmax(0)
            self.held.copy_(torch.where(good.any(0), x[first_good, channels], torch.zeros_like(self.held)))
        # only the faulted channels are filled (a fault touches a few: the cummax over all 64
        # took 33 us of a faulted tick's ~190); the others are copied as they are
        faulted = torch.nonzero(~good.all(0)).flatten()
        k = faulted.numel()
        part, part_good = x.index_select(1, faulted), good.index_select(1, faulted)
        rows = torch.arange(self.hop).unsqueeze(1).expand(self.hop, k)
        last_good_row = torch.where(part_good, rows, torch.full_like(rows, -1)).cummax(0).values
        from_block = part.gather(0, last_good_row.clamp(min=0))
        held = self.held.index_select(0, faulted).unsqueeze(0).expand(self.hop, k)
        out = x.clone()  # never the caller's block, changed in place
        out.index_copy_(1, faulted, torch.where(last_good_row >= 0, from_block, held))
        return out

    def _scores(self, rms: torch.Tensor) -> torch.Tensor:
        """``(n, n_labels)`` scores of raw RMS ``(n, channels)`` in the tick's dtype; untrained labels -inf.

        Fewer small ops per tick, the same maths: the min-max step is one ``addcmul`` with
        :attr:`tick_shift` ``= -min * scale``; the bias row and the untrained labels' ``-inf``
        are one offset :attr:`tick_offset` added by the ``addmm`` of the scores (not a column of
        ones, :meth:`_model_features64`; no ``masked_fill``). Both are derived from the model
        state by :meth:`tick_derived` whenever it changes.
        """
        z = torch.addcmul(self.tick_shift, rms, self.norm_scale)  # min_max_apply: (rms - min) * scale
        if self.use_rff:
            z = self.rff(z)
        return torch.addmm(self.tick_offset, z, self.weights)  # + bias, -inf for untrained labels

    def _tick_scores(self, power: torch.Tensor) -> torch.Tensor:
        """``(n_labels,)`` scores of the window power ``(channels,)`` (the sums of squares of the
        ``window`` filtered samples), in the tick's dtype: :meth:`_scores` of its RMS, with the
        RMS scale ``1 / sqrt(window)``, the min-max step and the random features' ``sqrt(2 / M)``
        folded into :attr:`tick_map`, :attr:`tick_phase`, :attr:`tick_weights` and
        :attr:`tick_bias` (:meth:`tick_folded`), and mat-vecs instead of ``(1, n)`` products:
        six tensor ops fewer a tick (``python -m bench controller``: p50 60 -> 47 us).
        """
        r = torch.sqrt(power)
        if self.use_rff:
            r = torch.cos(torch.addmv(self.tick_phase, self.tick_map.t(), r))
        return torch.addmv(self.tick_bias, self.tick_weights, r)

    def _clear_votes(self) -> None:
        self.n_votes = 0
        self.votes.fill_(-1)

    def _vote(self, raw: int) -> int:
        """Majority of the last ``n_vote`` ballots (``raw`` the latest); ties: the most recent label.

        Integer arithmetic on the ``n_vote`` ballots (one ``tolist``), no tensor ops per label:
        one pass counts each label, one pass from the latest ballot back takes the first label
        with the most votes (``n_vote + n_vote`` steps of the interpreter, not ``n_vote^2``).
        """
        self.votes[self.n_votes % self.n_vote].fill_(raw)  # fill_: no scalar tensor made
        self.n_votes += 1
        ballots = torch.jit.annotate(List[int], self.votes.tolist())
        counts = [0] * self.n_labels
        for label in ballots:
            if label >= 0:
                counts[label] += 1
        best = -1
        best_count = 0
        for back in range(self.n_vote):  # the most recent ballot first: it wins a tie
            label = ballots[(self.n_votes - 1 - back) % self.n_vote]
            if label >= 0 and counts[label] > best_count:
                best, best_count = label, counts[label]
        return best

    # -- the daily calibration, on the device ---------------------------------------------
    @torch.jit.export
    def features(self, segment: torch.Tensor) -> torch.Tensor:
        """RMS windows ``(n_windows, channels)`` of one continuous raw recording ``(n, channels)``.

        Filtered from the steady state of its first sample, full windows every ``hop`` samples:
        the offline causal chain's features of that run. A segment with a faulted sample
        (NaN, Inf or beyond ``fault_limit``) is refused: calibrate from clean recordings.
        """
        check_segment(segment, self.window, self.n_channels, self.fault_limit)
        x = segment.to(torch.float64)
        y, _ = self.filter64.causal(x, self.filter64.initial_state(x[0]))
        return self.rms(y)

    @torch.jit.export
    def calibrate(self, features: torch.Tensor) -> None:
        """Set the min-max statistics from the day's calibration windows ``(n, channels)``."""
        check_windows("Controller.calibrate", features, self.n_channels, self.fault_limit)
        minimum, _, scale = min_max_fit(features.double())
        self.norm_min64.copy_(minimum)
        self.norm_scale64.copy_(scale)
        self.norm_min.copy_(minimum.to(self.norm_min.dtype))
        self.norm_scale.copy_(scale.to(self.norm_scale.dtype))
        self._refresh_tick()

    @torch.jit.export
    def renormalize(self, features: torch.Tensor) -> None:
        """The label-free daily step: the min-max statistics from the day's (unlabelled)
        calibration windows ``(n, channels)``; the same method as :meth:`calibrate` under the
        name of the scenario's ``renormalize`` setting. No model weight changes (factor,
        targets, weights bit-identical): only ``norm_*`` and the tick's ``tick_shift``."""
        self.calibrate(features)

    @torch.jit.export
    def update(self, features: torch.Tensor, labels: torch.Tensor) -> None:
        """Exact update with the day's calibration windows ``(k, channels)`` and labels ``(k,)``.

        Everything is checked and computed before the model changes: a refused update
        leaves factor, targets and weights bit-identical.
        """
        check_windows("Controller.update", features, self.n_channels, self.fault_limit)
        check_labels(labels, features.size(0), self.n_labels)
        self._fold_in("Controller.update", self._model_features64(features.double()), labels.to(torch.int64))

    @torch.jit.export
    def pseudo_labels(self, features: torch.Tensor, threshold: float, class_cap: float) -> Tuple[torch.Tensor, torch.Tensor]:
        """The windows :meth:`self_train` would add and their labels: ``(index (k,), labels (k,))``.

        ``features (n, channels)``: raw RMS windows (unlabelled), scored in float64 with the
        current statistics and model as the offline learner scores them (``learner.scores`` of
        the min-max-normalized windows; columns = the labels trained on, in label order), then
        :func:`~deltacl.learners.pseudo_labels.select_confident` (margin > ``threshold``, at
        most ``ceil(class_cap * n / c)`` per class); positions are mapped to labels. Changes
        nothing.
        """
        index, labels, _ = self._select(features, threshold, class_cap)
        return index, labels

    def _select(self, features: torch.Tensor, threshold: float, class_cap: float) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`pseudo_labels` and the model features ``z (n, m)`` of every window (float64), so
        that :meth:`self_train` maps the day once."""
        check_windows("Controller.self_train", features, self.n_channels, self.fault_limit)
        check_selection("Controller.self_train", threshold, class_cap)
        trained = torch.nonzero(self.seen).flatten()
        z = self._model_features64(features.double())
        index, positions = select_confident(z @ self.weights64.index_select(1, trained), threshold, class_cap)
        return index, trained[positions], z

    @torch.jit.export
    def self_train(self, features: torch.Tensor, threshold: float, class_cap: float) -> int:
        """Self-training on the day's unlabelled calibration windows ``(n, channels)``.

        The windows :meth:`pseudo_labels` selects are folded in with their predicted labels by
        the exact update of :meth:`update` (the forgetting factor applied once, as
        ``learner.update(x[index], labels)``). Returns the number of windows added; 0 changes
        nothing (no forgetting step either). All-or-nothing like :meth:`update`: refused
        input (the window checks, ``threshold`` / ``class_cap`` out of range, an update
        that would not be finite) leaves the controller bit-identical. Run
        :meth:`renormalize` first with the same windows (the offline ``self_training``
        setting scores the day normalized with its own statistics).

        Example (a tiny linear controller, 2 channels, 2 labels):

            >>> c = torch.jit.script(Controller(torch.tensor([[1.0, 0, 0, 1, 0, 0]]), 1000.0, 2, 4, 2, torch.zeros(2),
            ...     torch.ones(2), None, None, torch.eye(2), torch.eye(2), torch.tensor([0, 1]), ["rest", "fist"]))
            >>> x = torch.tensor([[0.9, 0.1], [0.1, 0.8], [0.5, 0.5], [1.0, 0.0]], dtype=torch.float64)
            >>> c.renormalize(x)
            >>> [t.tolist() for t in c.pseudo_labels(x, 0.5, 1.0)]  # window 2 is not confident
            [[0, 1, 3], [0, 1, 0]]
            >>> c.self_train(x, 0.5, 1.0), c.self_train(x, 100.0, 1.0)  # windows added; none above 100
            (3, 0)
        """
        index, labels, z = self._select(features, threshold, class_cap)
        if index.numel() == 0:
            return 0
        self._fold_in("Controller.self_train", z.index_select(0, index), labels)
        return int(index.numel())

    def _fold_in(self, where: str, z: torch.Tensor, labels: torch.Tensor) -> None:
        """The exact update with the model features ``z (k, m)`` (float64, of checked windows) and
        int64 labels ``(k,)``: ``A <- beta A + Phi^T Phi``, ``b <- beta b + Phi^T Y``,
        ``W = A^{-1} b``; computed in full before any state changes."""
        _, factor, ok = refactor(self.factor.t() @ self.factor, z, self.forgetting)
        if not bool(ok):
            raise RuntimeError(
                where + ": the updated Gram matrix is not positive-definite (the windows are finite but too large "
                "for the model's normalization?); nothing was changed"
            )
        onehot = torch.zeros(labels.size(0), self.n_labels, dtype=torch.float64)
        onehot[torch.arange(labels.size(0)), labels] = 1.0
        targets = update_targets(self.targets, z, onehot, self.forgetting)
        weights = solve(factor, targets)
        if not bool(torch.isfinite(weights).all()):
            raise RuntimeError(where + ": the update would give non-finite weights; nothing was changed")
        self.factor.copy_(factor)
        self.targets.copy_(targets)
        self.seen[labels] = True
        self.weights64.copy_(weights)
        self._refresh_tick_weights()

    @torch.jit.export
    def scores_of_features(self, features: torch.Tensor) -> torch.Tensor:
        """Class scores ``(n, n_labels)`` of raw RMS windows ``(n, channels)`` (no streaming)."""
        return self._scores(features.to(self.norm_min.dtype))

    def _model_features64(self, features: torch.Tensor) -> torch.Tensor:
        """float64 ``(k, channels)`` RMS windows -> the model's ``(k, m)`` features (with the 1 column)."""
        z = min_max_apply(features, self.norm_min64, self.norm_scale64)
        if self.use_rff:
            z = self.rff64(z)
        if self.fit_intercept:
            z = self.bias_feature(z)
        return z

    def _refresh_tick_weights(self) -> None:
        n_inputs = self.weights.size(0)
        self.weights.copy_(self.weights64[:n_inputs].to(self.weights.dtype))
        if self.fit_intercept:
            self.bias.copy_(self.weights64[n_inputs].to(self.bias.dtype))
        self._refresh_tick()

    def _refresh_tick(self) -> None:
        """Every buffer the tick derives from the model state: after calibrate / update (the
        exported programs call it too, :mod:`deltacl.export.program`)."""
        shift, offset = self.tick_derived()
        self.tick_shift.copy_(shift)
        self.tick_offset.copy_(offset)
        tick_map, phase, weights, bias = self.tick_folded()
        self.tick_map.copy_(tick_map)
        self.tick_phase.copy_(phase)
        self.tick_weights.copy_(weights)
        self.tick_bias.copy_(bias)

    @torch.jit.export
    def tick_folded(self) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The folded maps of :meth:`_tick_scores`, from the float64 masters, in the tick's dtype:
        ``(tick_map (channels, M), tick_phase (M,), tick_weights (n_labels, M or channels),
        tick_bias (n_labels,))``.

        With ``s = norm_scale / sqrt(window)`` and ``t = -norm_min * norm_scale`` the model's
        normalized input is ``r * s + t`` for ``r = sqrt(window power)``, so the random features
        are ``cos(r (diag(s) Omega) + (t Omega + phase))`` and their ``sqrt(2 / M)`` moves into
        the weights; a linear model takes ``diag(s) W`` and ``t W + bias``. Untrained labels get
        ``-inf`` in ``tick_bias``. (``tick_map`` / ``tick_phase`` are empty for a linear model.)
        """
        dtype = self.norm_min.dtype
        n_inputs = self.weights.size(0)
        scale = self.norm_scale64 / math.sqrt(float(self.window))
        shift = -(self.norm_min64 * self.norm_scale64)
        weights = self.weights64[:n_inputs]
        bias = self.weights64[n_inputs] if self.fit_intercept else torch.zeros(self.n_labels, dtype=torch.float64)
        tick_map = torch.zeros(self.n_channels, 0, dtype=torch.float64)
        phase = torch.zeros(0, dtype=torch.float64)
        if self.use_rff:
            omega, rff_phase = self.rff64.omega, self.rff64.phase
            tick_map = scale.unsqueeze(1) * omega
            phase = rff_phase + shift @ omega
            weights = weights * math.sqrt(2.0 / float(omega.size(1)))
        else:
            bias = bias + shift @ weights
            weights = scale.unsqueeze(1) * weights
        return tick_map.to(dtype), phase.to(dtype), weights.t().contiguous().to(dtype), bias.to(dtype).masked_fill(~self.seen, float("-inf"))

    @torch.jit.export
    def tick_derived(self) -> Tuple[torch.Tensor, torch.Tensor]:
        """What the tick derives from the model state, in its dtype (:meth:`_scores`):
        ``tick_shift = -norm_min * norm_scale (channels,)`` and ``tick_offset (n_labels,)``
        (the bias, or 0, and ``-inf`` for labels never trained on). The exported programs
        (:mod:`deltacl.export.program`) refresh both from it after calibrate / update."""
        shift = (-(self.norm_min64 * self.norm_scale64)).to(self.norm_min.dtype)
        # without the intercept `bias` is not read at all: torch.export / AOTI would otherwise
        # see a state buffer that no program mutates and fold it into code
        offset = self.bias if self.fit_intercept else torch.zeros(self.n_labels, dtype=self.norm_min.dtype)
        return shift, offset.masked_fill(~self.seen, float("-inf"))
