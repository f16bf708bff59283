"""A cascade of second-order IIR sections as a torch module, causal or zero-phase.

The filter is realized in the state convention of ``scipy.signal.sosfilt`` (transposed
direct form II per section, state ``(n_sections, 2)`` per channel, flattened here to
``S = 2 * n_sections`` rows), but it never loops over samples in Python. A block of ``N``
samples is one linear map, precomputed once from the one-step state-space matrices
``(A, B, C, D)``::

    y     = T x + O s          T: (N, N) Toeplitz of the impulse response, O: (N, S)
    s_new = A^N s + K x        K: (S, N) input-to-state

so filtering is a few small matrix products per block, exact up to rounding (it equals
``scipy.signal.sosfilt`` to ~1e-12 in float64). The same maps serve the offline pass over a
whole recording and the 50 ms tick of the exported controller.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np
import torch
from torch import nn




def _step(sos: np.ndarray, x: float, state: np.ndarray) -> tuple[float, np.ndarray]:
    """One sample through the cascade in ``scipy.signal.sosfilt``'s convention (transposed
    direct form II, ``a0 = 1``): ``(y, new state (n_sections, 2))`` from ``state (n_sections, 2)``."""
    new = np.empty_like(state)
    for i, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        y = b0 * x + state[i, 0]
        new[i, 0] = b1 * x - a1 * y + state[i, 1]
        new[i, 1] = b2 * x - a2 * y
        x = y
    return x, new


def _state_space(sos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One-step ``(A (S,S), B (S,), C (S,), D scalar)`` of the cascade, by probing :func:`_step`
    (numpy: no ``scipy.signal`` import, which costs a cold run 0.6-1.6 s)."""
    n_sections = sos.shape[0]
    size = 2 * n_sections
    a = np.empty((size, size))
    c = np.empty(size)
    for j in range(size):
        zi = np.zeros(size)
        zi[j] = 1.0
        y, zf = _step(sos, 0.0, zi.reshape(n_sections, 2))
        a[:, j] = zf.reshape(-1)
        c[j] = y
    y, zf = _step(sos, 1.0, np.zeros((n_sections, 2)))
    return a, zf.reshape(-1), c, float(y)


def _steady_state(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(S,)`` state after a unit step has settled (``scipy.signal.sosfilt_zi``): the fixed
    point ``s = A s + B`` of the one-step map ``(A (S, S), B (S,))`` (:func:`_state_space`)."""
    return np.linalg.solve(np.eye(a.shape[0]) - a, b)


class SOSFilter(nn.Module):
    """IIR filter from second-order sections, over the time axis of ``(n, channels)`` input.

    Args:
        sos: ``(n_sections, 6)`` coefficients in scipy's layout.
        block: samples per block of the blocked recursion (32 is fastest offline on wide
            batches; the controller uses its hop, so one tick is one block).

    Example:
        >>> import scipy.signal
        >>> sos = scipy.signal.butter(4, [20, 450], btype="bandpass", fs=2000, output="sos")
        >>> filt = SOSFilter(sos)
        >>> x = torch.randn(1000, 3, dtype=torch.float64)
        >>> y, state = filt.causal(x)
        >>> bool(np.allclose(y.numpy(), scipy.signal.sosfilt(sos, x.numpy(), axis=0)))
        True
    """

    def __init__(self, sos: np.ndarray, block: int = 32) -> None:
        super().__init__()
        sos = np.atleast_2d(np.asarray(sos, dtype=np.float64))
        if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] == 0:
            raise ValueError(f"SOSFilter: sos must be an (n_sections, 6) array, got shape {sos.shape}")
        if not np.all(sos[:, 3] == 1.0):  # as scipy.signal.sosfilt requires
            raise ValueError(f"SOSFilter: sos[:, 3] (each section's a0) must be 1, got {sos[:, 3].tolist()}")
        if block < 1:
            raise ValueError(f"SOSFilter: block must be a length >= 1 sample, got {block}")
        self.n_sections = int(sos.shape[0])
        self.state_size = 2 * self.n_sections
        self.block = int(block)
        a, b, c, d = _state_space(sos)
        size = self.state_size
        powers = np.empty((block + 1, size, size))
        powers[0] = np.eye(size)
        for r in range(1, block + 1):
            powers[r] = a @ powers[r - 1]
        impulse = np.empty(block)
        impulse[0] = d
        impulse[1:] = np.einsum("s,rst,t->r", c, powers[: block - 1], b)
        idx = np.arange(block)
        lag = idx[:, None] - idx[None, :]
        toeplitz = np.where(lag >= 0, impulse[np.clip(lag, 0, None)], 0.0)
        observe = np.einsum("s,rst->rt", c, powers[:block])
        inject = np.stack([powers[block - 1 - k] @ b for k in range(block)], axis=1)
        self.register_buffer("sos", torch.from_numpy(sos))
        self.register_buffer("toeplitz", torch.from_numpy(toeplitz))
        self.register_buffer("observe", torch.from_numpy(observe))
        self.register_buffer("inject", torch.from_numpy(inject))
        self.register_buffer("powers", torch.from_numpy(powers))
        # one full block: [y; s_new] = [O; A^N] s + [T; K] x  ((N + S, C)), as one product of
        # block_map = [[O, T], [A^N, K]] ((N + S, S + N)) with [s; x]
        block_map = np.block([[observe, toeplitz], [powers[block], inject]])
        self.register_buffer("block_map", torch.from_numpy(block_map))
        self.register_buffer("steady_state", torch.from_numpy(_steady_state(a, b)))
        taps = 2 * self.n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
        self.padlen = 3 * taps

    @torch.jit.export
    def initial_state(self, first: torch.Tensor) -> torch.Tensor:
        """Steady-state for a constant input equal to ``first: (channels,)`` -> ``(S, channels)``.

        Starting from it removes the start-up transient of a DC offset (scipy's ``sosfilt_zi``).
        """
        return self.steady_state.to(first.dtype)[:, None] * first[None, :]

    @torch.jit.export
    def full_block(self, x: torch.Tensor, state: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """One block of exactly ``block`` samples ``x: (block, channels)`` from ``state: (S, channels)``.

        One matrix product, ``[[O, T], [A^N, K]] [s; x]``, gives the output and the new state
        together: the controller's tick (block = hop; 11 us against 15 us for ``[O; A^N] s + [T; K] x``
        as two products, float32, 64 channels, hop 100). Returns views ``(y (block, channels),
        state (S, channels))`` of one ``(block + S, channels)`` result. Buffers must already be in
        ``x.dtype`` (``SOSFilter(...).to(dtype)``).
        """
        both = torch.mm(self.block_map, torch.cat([state, x]))
        return both[: self.block], both[self.block :]

    @torch.jit.export
    def causal(self, x: torch.Tensor, state: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, torch.Tensor]:
        """Filter forward in time, carrying state.

        Args:
            x: ``(n, channels)`` samples.
            state: ``(S, channels)``; ``None`` = zero state (as ``scipy.signal.sosfilt``).
        Returns:
            ``y: (n, channels)`` and the final state ``(S, channels)``; filtering in chunks with
            the returned state equals one pass over the concatenation.
        """
        if x.dim() != 2:
            raise ValueError("SOSFilter.causal: expected x of shape (n, channels)")
        if state is None:
            state = torch.zeros(self.state_size, x.shape[1], dtype=x.dtype)
        assert state is not None
        out = torch.empty_like(x)
        return out, self._blocks(x, out, state, False)

    def _blocks(self, x: torch.Tensor, out: torch.Tensor, state: torch.Tensor, backward: bool) -> torch.Tensor:
        """Filter ``x: (n, channels)`` block by block into ``out`` (``x`` itself is allowed);
        returns the final state.

        ``backward``: time runs from the last sample to the first, as filtering the reversed
        signal and reversing the result, without either reversal: the block maps are
        conjugated by the reversal ``J`` instead (``J T J``, ``J O``, ``K J``; ``A^N`` stays),
        and the blocks are taken from the end, so the short block is the first one.
        (Batching every block's ``[T; K] x`` into one product measured 1.5x slower on a DELTA
        day: the extra pass over memory costs more than the per-block dispatch saves. One
        product of ``[s; x]`` is 1.25x faster compiled than ``addmm(mm(A^N, s), K, x)``, which
        TorchScript splits into two products and an add.)
        """
        dtype = x.dtype
        full = self.block
        toeplitz = self.toeplitz.to(dtype)
        observe = self.observe.to(dtype)
        inject = self.inject.to(dtype)
        powers = self.powers.to(dtype)
        if backward:
            toeplitz = torch.flip(toeplitz, [0, 1])
            observe = torch.flip(observe, [0])
            inject = torch.flip(inject, [1])
            block_map = torch.cat([torch.cat([observe, powers[full]]), torch.cat([toeplitz, inject])], dim=1)
        else:
            block_map = self.block_map.to(dtype)
        n = x.shape[0]
        done = 0
        while done < n:
            r = min(full, n - done)
            start = n - done - r if backward else done
            xb = x[start : start + r]
            if r == full:  # as full_block: output and new state from one product
                both = torch.mm(block_map, torch.cat([state, xb]))
                out[start : start + r] = both[:full]
                state = both[full:]
            else:  # the reversed short block is the reversed corner of the forward maps
                if backward:
                    t, o, k = toeplitz[full - r :, full - r :], observe[full - r :], inject[:, :r]
                else:
                    t, o, k = toeplitz[:r, :r], observe[:r], inject[:, full - r :]
                y = t @ xb + o @ state
                state = powers[r] @ state + k @ xb
                out[start : start + r] = y  # after xb's last use: out may be x
            done += r
        return state

    @torch.jit.export
    def zero_phase(self, x: torch.Tensor) -> torch.Tensor:
        """Forward-backward filtering, identical to ``scipy.signal.sosfiltfilt(sos, x, axis=0)``.

        Uses scipy's defaults: odd extension by ``padlen = 3 * ntaps`` samples and steady-state
        initial conditions at both ends. ``x: (n, channels)`` with ``n > padlen``. One
        ``(n + 2 padlen, channels)`` buffer holds the extension and both passes (in place).
        """
        n = x.shape[0]
        pad = self.padlen
        if n <= pad:
            raise ValueError("SOSFilter.zero_phase: need more than padlen = 3 * ntaps samples per channel for the edge padding")
        ext = torch.empty(n + 2 * pad, x.shape[1], dtype=x.dtype)
        ext[:pad] = 2 * x[:1] - torch.flip(x[1 : pad + 1], [0])
        ext[pad : pad + n] = x
        ext[pad + n :] = 2 * x[-1:] - torch.flip(x[-pad - 1 : -1], [0])
        self._blocks(ext, ext, self.initial_state(ext[0]), False)
        self._blocks(ext, ext, self.initial_state(ext[-1]), True)
        return ext[pad : pad + n]


def cascade(*filters_sos: np.ndarray) -> np.ndarray:
    """Concatenate SOS arrays into one cascade (e.g. notch then band-pass)."""
    return np.concatenate([np.atleast_2d(s) for s in filters_sos], axis=0)
