"""The controller as ``torch.export`` programs: a branch-free step and the daily update.

:class:`~deltacl.export.controller.Controller` keeps Python state (start flag, fill counter,
vote count, fault countdown) and branches on it; ``torch.export`` needs one graph. The
programs here wrap the *same* ``Controller`` (its filter and RMS windows, its ``_scores`` and
``_model_features64``, its buffers) and call the same kernels (``min_max_fit``, ``refactor``,
``update_targets``, ``solve``); every piece of state is a registered buffer, updated in place,
so the exported graph is a pure function of ``(state, input)``:

* :class:`StepProgram` ``forward(block (hop, channels), reset: () bool) -> (gesture, raw,
  scores (n_labels,), n_faults, n_fault_ticks)``. ``reset`` = :meth:`Controller.reset`
  before this tick. Every branch of :meth:`Controller.step` is computed and selected with
  ``torch.where`` (the held-sample repair is an identity on a clean block, the vote is a
  masked count with a "most recent of the tied labels" pick), so each tick gives the same
  decisions; before the window is full ``gesture = raw = -1`` and ``scores`` are zeros.
* :class:`CalibrateProgram` ``forward(features (n, channels) float64) -> code`` and
  :class:`UpdateProgram` ``forward(features (k, channels) float64, labels (k,) int64) ->
  code``: :meth:`Controller.calibrate` and :meth:`Controller.update`, all-or-nothing: every
  state tensor is written with ``where(code == 0, new, old)``, and ``code`` says why a
  refused call changed nothing (:data:`DAILY_CODES`).

``renormalize`` (the label-free statistics step) is the ``calibrate`` program. There is no
self-training program: torch.export cannot trace the selection rule
(:data:`deltacl.export.formats.SELF_TRAIN_NOT_EXPORTED`), so
:meth:`Controller.self_train` runs in the TorchScript controller only.

The three programs have the same state names (``c.*`` the controller's buffers, ``s.*`` the
step's counters), so a loader binds all of them to one set of tensors
(:mod:`deltacl.export.formats`).

Example (a tiny controller; the step refuses nothing, it only selects):

    >>> import torch
    >>> from deltacl.export.controller import Controller
    >>> c = Controller(torch.tensor([[1.0, 0, 0, 1, 0, 0]]), 1000.0, 2, 4, 2, torch.zeros(2), torch.ones(2),
    ...                None, None, torch.eye(2), torch.eye(2), torch.tensor([0, 1]), ["rest", "fist"], n_vote=3)
    >>> step = StepProgram(c)
    >>> no = torch.tensor(False)
    >>> [int(step(torch.tensor([[0.1, 0.9], [0.1, 0.9]]), no)[1]) for _ in range(3)]
    [-1, 1, 1]
    >>> int(step(torch.tensor([[float("nan"), 0.9], [0.1, 0.9]]), no)[0])  # a fault: the safe gesture
    0
"""

from __future__ import annotations

from typing import Dict, Tuple

import torch
from torch import nn

from deltacl.export.controller import Controller
from deltacl.learners.cholesky import refactor, solve, update_targets
from deltacl.signal.normalize import min_max_fit

#: The step's counters, each a 0-d buffer ``s.<name>`` (Python attributes in the Controller).
STREAM_STATE = {
    "started": torch.bool,
    "filled": torch.int64,
    "position": torch.int64,
    "n_votes": torch.int64,
    "fault_ticks_left": torch.int64,
    "n_faults": torch.int64,
    "n_fault_ticks": torch.int64,
    "faulted": torch.bool,
}
#: What a daily program's ``code`` means (0 = applied); the message ends "; nothing was changed".
DAILY_CODES = {
    1: "RMS values are NaN or infinite",
    2: "RMS windows outside [0, fault_limit] (expected features() of a clean recording)",
    3: "labels outside [0, n_labels - 1]",
    4: "the updated Gram matrix is not positive-definite (the windows are finite but too large for the model's normalization?)",
    5: "the update would give non-finite weights",
}


class StreamState(nn.Module):
    """The counters of :meth:`Controller.step` as 0-d buffers (copied from a controller)."""

    def __init__(self, controller: Controller) -> None:
        super().__init__()
        for name, dtype in STREAM_STATE.items():
            self.register_buffer(name, torch.tensor(getattr(controller, name), dtype=dtype))


class _Program(nn.Module):
    """``c``: the controller (its buffers are the model and stream state), ``s``: the counters."""

    def __init__(self, controller: Controller, stream: StreamState | None = None) -> None:
        super().__init__()
        self.c = controller
        self.s = stream if stream is not None else StreamState(controller)


class StepProgram(_Program):
    """:meth:`Controller.step` without Python control flow (module docstring)."""

    def forward(self, block: torch.Tensor, reset: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        c, s = self.c, self.s
        hop, n_channels, n_blocks = c.hop, c.n_channels, c.n_blocks
        keep = ~reset
        # Controller.reset() when asked (the fault counters n_faults / n_fault_ticks survive it)
        started = s.started & keep
        filled = torch.where(keep, s.filled, 0)
        position = torch.where(keep, s.position, 0)
        n_votes = torch.where(keep, s.n_votes, 0)
        ticks_left = torch.where(keep, s.fault_ticks_left, 0)
        votes = torch.where(keep, c.votes, -1)
        held = torch.where(keep, c.held, 0.0)
        filter_state = torch.where(keep, c.filter_state, 0.0)
        block_power = torch.where(keep, c.block_power, 0.0)

        # the fault policy (Controller._hold_faults): an identity on a clean block
        x = block.to(c.norm_min.dtype)
        good = x.abs() <= c.fault_limit  # False for NaN too
        any_bad = ~good.all()
        n_faults = s.n_faults + (~good).sum()
        ticks_left = torch.where(any_bad, n_blocks, ticks_left)
        first_good = good.to(torch.int64).argmax(0, keepdim=True)
        held_first = torch.where(good.any(0), x.gather(0, first_good)[0], torch.zeros_like(held))
        held = torch.where(started | ~any_bad, held, held_first)
        rows = torch.arange(hop).unsqueeze(1).expand(hop, n_channels)
        last_good_row = torch.where(good, rows, torch.full_like(rows, -1)).cummax(0).values
        from_block = x.gather(0, last_good_row.clamp(min=0))
        x = torch.where(last_good_row >= 0, from_block, held.unsqueeze(0).expand(hop, n_channels))

        # filter, block power, RMS, scores (Controller.step)
        held = x[-1]
        filter_state = torch.where(started, filter_state, c.filter.initial_state(x[0]))
        y, filter_state = c.filter.full_block(x, filter_state)
        slot = torch.arange(n_blocks).unsqueeze(1) == position
        block_power = torch.where(slot, c.rms.block_power(y).unsqueeze(0), block_power)
        position = (position + 1) % n_blocks
        filled = torch.clamp(filled + 1, max=n_blocks)
        faulted = ticks_left > 0
        ticks_left = torch.where(faulted, ticks_left - 1, ticks_left)
        decided = filled >= n_blocks
        scores = c._tick_scores(block_power.sum(0))
        raw = scores.argmax()

        # the majority vote (Controller._vote): ties go to the most recent of the tied labels
        n_vote = c.n_vote
        ballots = torch.arange(n_vote)
        cast = torch.where(ballots == n_votes % n_vote, raw, votes)
        n_cast = n_votes + 1
        labels = torch.arange(c.n_labels)
        counts = ((cast.unsqueeze(1) == labels) & (cast >= 0).unsqueeze(1)).sum(0)
        best = counts.max()
        recent = cast[(n_cast - 1 - ballots) % n_vote]  # the latest ballot (raw) first
        tied = (recent >= 0) & (counts.gather(0, recent.clamp(min=0)) == best)
        first_tied = torch.where(tied, ballots, n_vote).min().clamp(max=n_vote - 1)
        voted = torch.where(tied.any(), recent.gather(0, first_tied.unsqueeze(0))[0], counts.argmax())

        fault_tick = decided & faulted  # safe gesture, the vote restarts
        vote_tick = decided & ~faulted
        votes = torch.where(vote_tick, cast, torch.where(fault_tick, -1, votes))
        n_votes = torch.where(vote_tick, n_cast, torch.where(fault_tick, 0, n_votes))
        n_fault_ticks = s.n_fault_ticks + fault_tick.to(torch.int64)
        safe = torch.full_like(raw, c.safe_gesture)
        none = torch.full_like(raw, -1)
        gesture = torch.where(decided, torch.where(faulted, safe, voted), none)
        raw = torch.where(decided, torch.where(faulted, safe, raw), none)
        scores = torch.where(decided, scores, torch.zeros_like(scores))

        c.filter_state.copy_(filter_state)
        c.block_power.copy_(block_power)
        c.votes.copy_(votes)
        c.held.copy_(held)
        s.started.copy_(torch.ones_like(started))
        s.filled.copy_(filled)
        s.position.copy_(position)
        s.n_votes.copy_(n_votes)
        s.fault_ticks_left.copy_(ticks_left)
        s.n_faults.copy_(n_faults)
        s.n_fault_ticks.copy_(n_fault_ticks)
        s.faulted.copy_(faulted)
        return gesture, raw, scores, n_faults.clone(), n_fault_ticks.clone()


def _window_code(c: Controller, features: torch.Tensor) -> torch.Tensor:
    """0, or the :data:`DAILY_CODES` of windows that are non-finite (1) or out of range (2)."""
    finite = torch.isfinite(features).all()
    in_range = (features >= 0).all() & (features <= c.fault_limit).all()
    return torch.where(finite, torch.where(in_range, 0, 2), 1)


class CalibrateProgram(_Program):
    """:meth:`Controller.calibrate`: ``features (n, channels)`` float64 -> code (0 = applied)."""

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        c = self.c
        code = _window_code(c, features)
        ok = code == 0
        lo, _, scale = min_max_fit(features)
        c.norm_min64.copy_(torch.where(ok, lo, c.norm_min64))
        c.norm_scale64.copy_(torch.where(ok, scale, c.norm_scale64))
        c.norm_min.copy_(torch.where(ok, lo.to(c.norm_min.dtype), c.norm_min))
        c.norm_scale.copy_(torch.where(ok, scale.to(c.norm_scale.dtype), c.norm_scale))
        c._refresh_tick()  # from the (selected) statistics above
        return code


class UpdateProgram(_Program):
    """:meth:`Controller.update`: ``features (k, channels)`` float64, ``labels (k,)`` int64 -> code."""

    def forward(self, features: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        c = self.c
        code = _window_code(c, features)
        code = torch.where((code == 0) & ((labels < 0).any() | (labels >= c.n_labels).any()), 3, code)
        features = torch.where(code == 0, features, torch.zeros_like(features))  # keep LAPACK away from NaN
        labels = labels.clamp(0, c.n_labels - 1)
        z = c._model_features64(features)
        _, factor, factored = refactor(c.factor.t() @ c.factor, z, c.forgetting)
        code = torch.where((code == 0) & ~factored, 4, code)
        onehot = (labels.unsqueeze(1) == torch.arange(c.n_labels)).to(torch.float64)
        targets = update_targets(c.targets, z, onehot, c.forgetting)
        weights = solve(factor, targets)
        code = torch.where((code == 0) & ~torch.isfinite(weights).all(), 5, code)
        ok = code == 0
        n_inputs = c.weights.size(0)
        c.factor.copy_(torch.where(ok, factor, c.factor))
        c.targets.copy_(torch.where(ok, targets, c.targets))
        c.seen.copy_(c.seen | (ok & (onehot > 0).any(0)))
        c.weights64.copy_(torch.where(ok, weights, c.weights64))
        c.weights.copy_(torch.where(ok, weights[:n_inputs].to(c.weights.dtype), c.weights))
        if c.fit_intercept:
            c.bias.copy_(torch.where(ok, weights[n_inputs].to(c.bias.dtype), c.bias))
        c._refresh_tick()  # from the (selected) weights and seen above
        return code


PROGRAMS = ("step", "calibrate", "update")


def example_inputs(controller: Controller) -> Dict[str, tuple]:
    """Example inputs of each program (their shapes and dtypes are the programs' signature)."""
    dtype = controller.norm_min.dtype
    windows = torch.ones(8, controller.n_channels, dtype=torch.float64)
    return {
        "step": (torch.zeros(controller.hop, controller.n_channels, dtype=dtype), torch.tensor(False)),
        "calibrate": (windows,),
        "update": (windows, torch.zeros(8, dtype=torch.int64)),
    }


def export_programs(controller: Controller, strict: bool = True) -> Dict[str, torch.export.ExportedProgram]:
    """``torch.export`` the step and the daily programs of one controller, verified.

    The controller is deep-copied first (exporting runs the programs on example inputs; the
    caller's controller keeps its state). Each program is decomposed to the core ATen
    opset, where buffer mutations are program outputs, and passes ``ep.validate()``.
    The windows' count is a dynamic dimension ``n_windows >= 1``.
    """
    import copy

    controller = copy.deepcopy(controller)
    stream = StreamState(controller)
    inputs = example_inputs(controller)
    n_windows = torch.export.Dim("n_windows", min=1, max=1_000_000)
    modules = {"step": StepProgram(controller, stream), "calibrate": CalibrateProgram(controller, stream), "update": UpdateProgram(controller, stream)}
    shapes = {"step": None, "calibrate": ({0: n_windows},), "update": ({0: n_windows}, {0: n_windows})}
    programs = {}
    state = {k: v.clone() for k, v in modules["step"].state_dict().items()}
    for name, module in modules.items():
        module.load_state_dict(state)  # each program from the same state
        ep = torch.export.export(module, inputs[name], dynamic_shapes=shapes[name], strict=strict).run_decompositions()
        ep.validate()
        programs[name] = ep
    return programs
