"""Exact updates of an upper Cholesky factor ``A = R^T R`` (float64).

Everything here keeps ``R`` (or an exact implicit form of it) the factor of
``A' = beta * A + X^T X`` (``beta`` = forgetting factor), in torch only.

* :class:`DeferredFactor` — the per-sample (streaming) path. It keeps the factor ``R0`` of the
  last refresh, the exact Gram ``A0 = R0^T R0`` (once known), ``P0 = A0^{-1}`` and the samples
  since then as ``j`` rows ``U (j, m)``, so that::

      A = s * (A0 + U^T U),      A^{-1} = (P0 - K^T K) / s,

  with ``s`` the product of the forgetting factors since the refresh (each row of ``U`` is
  ``x / sqrt(s_at_arrival)``) and ``K (j, m)`` the Woodbury correction in product form. A new
  sample ``u = x / sqrt(s)`` costs one ``(m, m)`` mat-vec and two ``(j, m)`` mat-vecs::

      h = P0 u                            (= A0^{-1} u)
      q = h - K^T (K u)                   (= M^{-1} u, M = A0 + U^T U before the sample)
      delta = 1 + u^T q                   (>= 1: never breaks down)
      K <- [K; q^T / sqrt(delta)]         (Sherman-Morrison on M, in product form)
      gain = A'^{-1} x = q / (delta * sqrt(s))

  and the learner sets ``W += gain (e_y - W^T x)^T``. Every ``capacity`` samples (and on any
  read of the factor) the buffer is *folded*: ``R0 <- chol(s * (A0 + U^T U))`` with one
  ``(j, m)`` Gram product (upper triangle) and one LAPACK Cholesky, the Gram kept for the
  next fold; ``P0`` is recomputed from the new ``R0`` (``cholesky_inverse``) at the next push.
  ``A0^{-1} u`` is one mat-vec with ``P0`` rather than two triangular solves with ``R0``
  (trsv is sequential and reads ``R0`` with a stride; the mat-vec splits over the cores).
  Per ``capacity`` samples there is one fold (a Cholesky plus the weight refresh) and one
  inverse (on the next sample); ``python -m bench update`` gives the current timings.
  Numerics: nothing accumulates across folds — each fold re-factors the exactly summed Gram
  (summed as batch RLSC sums it), ``P0`` is recomputed from that factor (never updated), and
  ``K`` lives at most ``capacity`` samples, each step a Sherman-Morrison downdate whose
  denominator ``delta`` is ``>= 1``. Explicit ``P0`` vs triangular solves gave the same
  ``max |W - W_batch|`` up to cond(A) ~ 5e8 in our checks. The one weak spot of the product
  form is cancellation in ``h - K^T K u`` when the buffered information dominates ``A0``
  (relative error ~ eps * |h| / |q|, e.g. learning from ``R0 = sqrt(lambda) I`` with a tiny
  lambda, or strong forgetting): the buffer is folded early once ``|h| / |q|`` exceeds
  ``max_growth = 1e4``, a sample is redone from a fresh ``R0`` should ``delta`` ever come out
  ``< 1``, and ``s`` is folded away before it gets below ``1e-30``. :class:`DeferredFactor`
  compiles with TorchScript (:func:`script_deferred_factor`).
* :func:`refactor` — THE block update, shared by :meth:`DeferredFactor.add_block` (so
  :meth:`deltacl.learners.RLSC.update`) and the exported controller's on-device update
  (:meth:`deltacl.export.controller.Controller.update`, its ``torch.export`` program):
  ``gram <- beta gram + X^T X`` and its Cholesky factor, with an ``ok`` flag instead of an
  exception so that a branch-free program can keep the old state; :func:`update_targets` is
  its twin for ``b <- beta b + X^T Y``. Both compile with TorchScript. Eagerly, float64 on the
  CPU, the Gram's triangle is one SciPy ``dsyrk`` and the factor one ``dpotrf``, both in place
  on Fortran-order views (:func:`add_gram_upper`, :func:`potrf_upper`); scripted, exported,
  float32 or under autograd, torch's ``addmm_`` blocks and ``cholesky_ex``: the same values up
  to rounding (1.4-1.6x slower at m = 500).
* :func:`downdate` — its inverse, the exact rank-``k`` *downdate* that removes a block again:
  ``gram <- gram - w X^T X`` and the factor of the result (``w = beta^age``, the weight the block
  carries after ``age`` forgetting steps), with the same ``ok`` flag; ``ok`` is false unless the
  result is positive definite *beyond the rounding of the subtraction* (see its docstring);
  :func:`downdate_targets` is its twin for ``b <- b - w X^T Y``.
  :meth:`DeferredFactor.remove_block` raises on a failed downdate and leaves the state as it was.
* :func:`rank_k_update` — a block of ``k`` samples: re-factor ``beta R^T R + X^T X``. Only
  the upper triangle of the Gram is formed, block column by block column, skipping the zero
  lower part of ``R`` (:func:`gram_upper`): ``~k m^2 + 2 m^3 / 3`` flops instead of
  ``2 (k + m) m^2``; a known exact Gram (``gram=``, or :meth:`DeferredFactor.add_block`,
  which keeps it between calls) skips ``R^T R`` altogether (:func:`add_gram_upper`).
  ``python -m bench update`` times the daily update.

All are exact in exact arithmetic; the tests check them against a batch factorization.

Example:
    >>> m = 4
    >>> x0 = torch.randn(10, m, dtype=torch.float64)
    >>> a = x0.T @ x0 + torch.eye(m, dtype=torch.float64)
    >>> r = torch.linalg.cholesky(a, upper=True)
    >>> x = torch.randn(m, dtype=torch.float64)
    >>> lazy = DeferredFactor(r, capacity=8)
    >>> gain = lazy.push(x)
    >>> r1 = lazy.factor()
    >>> bool(torch.allclose(r1.T @ r1, a + torch.outer(x, x))) and bool(torch.allclose(gain, torch.linalg.solve(a + torch.outer(x, x), x)))
    True
    >>> gram, r2, ok = refactor(a.clone(), x[None], 0.5)  # the block kernel: 0.5 A + x x^T
    >>> bool(ok) and bool(torch.allclose(r2.T @ r2, 0.5 * a + torch.outer(x, x)))
    True
    >>> bool(refactor(-a, x[None], 1.0)[2])  # not positive definite: ok is False, nothing raised
    False
    >>> gram3, r3, ok = downdate(gram.clone(), x[None], 1.0)  # and back: 0.5 A
    >>> bool(ok) and bool(torch.allclose(r3.T @ r3, 0.5 * a))
    True
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np
import torch

from deltacl.learners.numpy_views import viewable, views, without_views

def gram_upper(r: torch.Tensor, x: torch.Tensor | None = None, beta: float = 1.0, block: int = 128) -> torch.Tensor:
    """``beta * R^T R + X^T X`` on and above the diagonal blocks, for ``r: (m, m)`` upper.

    Block column ``[c0, c1)`` of the upper part needs only rows ``< c1`` of ``R`` (the rest is
    zero), so ``R^T R`` costs ``~2 m^3 / 3`` flops instead of ``2 m^3``, and ``X^T X`` about
    half of a full product. Entries strictly below the diagonal blocks are zero, not the
    symmetric values: use the result only where the upper triangle is read, e.g.
    :func:`cholesky_upper`.

    Args:
        r: ``(m, m)`` upper-triangular factor.
        x: ``(k, m)`` new samples, or ``None`` for ``beta * R^T R`` alone.
        beta: weight of ``R^T R``.
        block: block-column width (128 measured best at m = 500 on 2 cores).
    Returns:
        ``(m, m)`` with the upper triangle (and the diagonal blocks) of the Gram.
    """
    m = r.shape[0]
    gram = torch.zeros(m, m, dtype=r.dtype)
    for c0 in range(0, m, block):
        c1 = min(m, c0 + block)
        part = gram[:c1, c0:c1]  # a strided view: gemm writes it in place (no temporary)
        part.addmm_(r[:c1, :c1].T, r[:c1, c0:c1], beta=0.0, alpha=beta)
        if x is not None:
            part.addmm_(x[:, :c1].T, x[:, c0:c1])
    return gram


def add_gram_upper(out: torch.Tensor, x: torch.Tensor, beta: float = 1.0, block: int = 128, negate: bool = False) -> torch.Tensor:
    """``out <- beta * out + X^T X`` in place, on and above the diagonal (at least) only.

    Eagerly, for float64 CPU tensors, one BLAS ``dsyrk`` (SciPy's) on the Fortran-order view of
    ``out``, whose lower triangle is ``out``'s upper one: ``k m^2`` flops, the triangle only,
    no temporary (:func:`_host_float64` says when). Otherwise (TorchScript, ``torch.export``,
    float32, a strided ``out``) ``addmm_`` block column by block column, which also writes the
    lower part of the diagonal blocks. Either way only the upper triangle is meaningful.

    Args:
        out: ``(m, m)`` Gram whose upper triangle is read (entries below the diagonal are
            left as they are, or hold partial sums: never read them).
        x: ``(k, m)`` samples.
        beta: weight of the old ``out``.
        block: block-column width of the ``addmm_`` form, as in :func:`gram_upper`.
        negate: ``out <- beta * out - X^T X`` instead (the downdate, :func:`downdate`).
    Returns:
        ``out``.
    """
    if torch.jit.is_scripting():
        return _add_gram_upper_blocks(out, x, beta, block, negate)
    return _add_gram_upper_eager(out, x, beta, block, negate)


def _add_gram_upper_blocks(out: torch.Tensor, x: torch.Tensor, beta: float, block: int, negate: bool) -> torch.Tensor:
    m = out.shape[0]
    alpha = -1.0 if negate else 1.0
    for c0 in range(0, m, block):
        c1 = min(m, c0 + block)
        out[:c1, c0:c1].addmm_(x[:, :c1].t(), x[:, c0:c1], beta=beta, alpha=alpha)
    return out


@torch.jit.ignore
def _add_gram_upper_eager(out: torch.Tensor, x: torch.Tensor, beta: float, block: int, negate: bool) -> torch.Tensor:
    x = x.contiguous()  # a strided x (k m entries) is cheaper to copy than to take blockwise
    if not (x.shape[0] > 0 and _host_float64(out, x)):
        return _add_gram_upper_blocks(out, x, beta, block, negate)
    dsyrk = _scipy("dsyrk")
    view = out.numpy().T  # F-order: its lower triangle is out's upper one
    # x.numpy().T is X^T (m, k) in F-order, so trans=0 computes X^T X: no copy either way
    result = dsyrk(-1.0 if negate else 1.0, x.numpy().T, beta=beta, c=view, trans=0, lower=1, overwrite_c=1)
    if not np.shares_memory(result, view):  # pragma: no cover - f2py copies only non-F-order input
        view[...] = result
    return out


def rank_k_update(r: torch.Tensor, x: torch.Tensor, beta: float = 1.0, gram: torch.Tensor | None = None) -> torch.Tensor:
    """Upper factor of ``beta * R^T R + X^T X`` for ``x: (k, m)``.

    Args:
        r: ``(m, m)`` upper factor of the old information.
        x: ``(k, m)`` new samples.
        beta: forgetting factor.
        gram: optional exact ``R^T R (m, m)`` (only its upper triangle is read; not modified),
            which skips forming it from ``r``.
    Returns:
        ``(m, m)`` upper factor, strictly lower triangle exactly zero.
    """
    if gram is None:
        return cholesky_upper(gram_upper(r, x, beta))
    return cholesky_upper(add_gram_upper(gram.clone(), x, beta))


def refactor(gram: torch.Tensor, x: torch.Tensor, beta: float = 1.0) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The rank-``k`` update: ``gram <- beta * gram + X^T X`` and its upper Cholesky factor.

    The one implementation of the exact update, used by :meth:`DeferredFactor.add_block`
    (hence ``RLSC.update``) and by the exported controller (TorchScript and ``torch.export``).
    Only the upper triangle of ``gram`` is read and updated (:func:`add_gram_upper`).

    Args:
        gram: ``(m, m)`` Gram of the old information, updated in place (pass new storage).
        x: ``(k, m)`` new samples (the model's features).
        beta: forgetting factor of the old information.
    Returns:
        ``(gram (m, m), factor (m, m) upper, ok)``: ``ok`` a 0-d bool, false when the new
        Gram is not positive definite or the factor not finite (then ``factor`` is garbage:
        keep the old state; nothing is raised, so a branch-free program can select).
    """
    gram = add_gram_upper(gram, x, beta)
    factor, info = potrf_upper(gram)
    # One reduction instead of isfinite(factor).all() (which made four (m, m) temporaries):
    # with info == 0 and a finite Gram, |R_ij| <= sqrt(G_jj) < 1.4e154, so the sum of the
    # m^2 entries cannot overflow; it is finite exactly when every entry is. A non-finite
    # Gram gives a non-finite factor (NaN/Inf propagate through potrf) or info != 0.
    return gram, factor, (info == 0) & torch.isfinite(factor.sum())


#: :func:`downdate` refuses a result whose smallest pivot ``R_ii^2`` is below this many
#: ``m * eps * max_i A_ii`` of the Gram before the subtraction (rounding of ``A - X^T X``)
DOWNDATE_MARGIN = 16.0


def downdate(gram: torch.Tensor, x: torch.Tensor, weight: float = 1.0, margin: float = DOWNDATE_MARGIN) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The rank-``k`` downdate: ``gram <- gram - weight * X^T X`` and its upper Cholesky factor.

    Removes a block that :func:`refactor` added (``weight = beta^age`` when ``age`` forgetting
    steps have scaled it since). Method: the downdated Gram itself is re-factored (one LAPACK
    ``potrf``), not the old factor rotated. The Gram is known exactly (it is kept:
    :class:`DeferredFactor`), so the result is the factor of ``A - w X^T X + E`` with
    ``|E_ij| <= eps (|A_ij| + w |X^T X|_ij)`` (one rounding per entry), the bound a hyperbolic
    rotation downdate attains only in its best case, and the error does not compound along a
    chain of rotations. What cancellation can do is make a nearly singular result meaningless, so
    ``ok`` also requires every pivot ``R_ii^2`` (the Schur complements, each ``>=`` the smallest
    eigenvalue) to exceed :data:`DOWNDATE_MARGIN` ``* m * eps * max_i A_ii``: below that the
    result is within rounding of singular and is refused. For RLSC the kept information is
    ``>= lambda I`` (scaled by the forgetting) in exact arithmetic, so a refusal means a block
    that was never added (or was already removed).

    Args:
        gram: ``(m, m)`` Gram (upper triangle read and updated, in place: pass new storage).
        x: ``(k, m)`` samples to remove.
        weight: their weight in ``gram`` (``beta^age``; 1.0 without forgetting).
        margin: the pivot floor in units of ``m * eps * max_i A_ii`` (:data:`DOWNDATE_MARGIN`).
    Returns:
        ``(gram (m, m), factor (m, m) upper, ok)``, ``ok`` a 0-d bool as in :func:`refactor`.

    Example:
        >>> g = torch.eye(3, dtype=torch.float64) * 2
        >>> bool(downdate(g.clone(), torch.ones(1, 3, dtype=torch.float64))[2])  # 2I - 11^T: not PD
        False
    """
    m = gram.shape[0]
    scale = gram.diagonal().abs().max()
    gram = add_gram_upper(gram, x * math.sqrt(weight), beta=1.0, negate=True)
    factor, info = potrf_upper(gram)
    floor = margin * m * 2.220446049250313e-16 * scale
    pivots = factor.diagonal()
    ok = (info == 0) & torch.isfinite(factor.sum()) & (pivots * pivots).min().ge(floor)
    return gram, factor, ok


def downdate_targets(targets: torch.Tensor, x: torch.Tensor, onehot: torch.Tensor, weight: float = 1.0) -> torch.Tensor:
    """``b <- b - weight * X^T Y``: :func:`update_targets` undone (new storage)."""
    return torch.addmm(targets, x.t(), onehot, alpha=-weight)


def update_targets(targets: torch.Tensor, x: torch.Tensor, onehot: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """``b <- beta * b + X^T Y`` for ``targets: (m, c)``, ``x: (k, m)``, one-hot ``onehot: (k, c)`` (new storage)."""
    return torch.addmm(targets, x.t(), onehot, beta=beta)


_F64 = torch.float64
_SCIPY: dict = {}  # SciPy's dger / dsymv / dsyrk / dpotrf, imported on first eager use (_scipy)


def _scipy(name: str):
    """SciPy's BLAS / LAPACK routine ``name`` (``dger``, ``dsymv``, ``dsyrk``, ``dpotrf``), imported on
    first use: 0.2-0.4 s of import, paid once, by the first eager fit / update / ``learn_one``."""
    if not _SCIPY:
        from scipy.linalg.blas import dger, dsymv, dsyrk
        from scipy.linalg.lapack import dpotrf

        from deltacl.threads import blas_threads_like_torch

        blas_threads_like_torch()  # the BLAS this may just have loaded: not one thread per core
        _SCIPY.update(dger=dger, dsymv=dsymv, dsyrk=dsyrk, dpotrf=dpotrf)
    return _SCIPY[name]


@torch.jit.ignore
def _host_float64(*tensors: torch.Tensor) -> bool:
    """Whether SciPy's BLAS / LAPACK may work on ``tensors`` through ``.numpy()`` views, in place:
    :func:`~deltacl.learners.numpy_views.viewable` float64 tensors, C-contiguous, outside
    ``torch.export`` / ``torch.compile`` tracing.

    Why SciPy's: at m = 500 on one thread, its ``dsyrk`` forms the Gram's triangle in 5.0 ms
    where four ``addmm_`` block calls take 7.9 ms, and its ``dpotrf`` works in place on the
    Fortran-order view (2.2 ms) where ``torch.linalg.cholesky_ex`` copies, factors and zeroes
    with ``triu`` (3.3 ms); ``python -m bench update`` has the daily update.
    """
    return not torch.compiler.is_compiling() and all(viewable(t, _F64) and t.is_contiguous() for t in tensors)


def potrf_upper(a: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """``torch.linalg.cholesky_ex(a, upper=True)``: the upper factor of ``a: (m, m)`` (only its
    upper triangle is read) in new storage, strictly lower triangle zero, and ``info`` (0-d
    int32, 0 when ``a`` is positive definite, else the order of the failing leading minor;
    the factor is then garbage).

    Eagerly, for a float64 CPU ``a``: LAPACK ``dpotrf`` (SciPy's) on the Fortran-order view of
    a copy, in place; otherwise (TorchScript, ``torch.export``, float32) torch's.
    """
    if torch.jit.is_scripting():
        return torch.linalg.cholesky_ex(a, upper=True)
    return _potrf_upper_eager(a)


@torch.jit.ignore
def _potrf_upper_eager(a: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    if not (a.ndim == 2 and a.shape[0] > 0 and _host_float64(a)):
        return torch.linalg.cholesky_ex(a, upper=True)
    factor = a.clone()
    view = factor.numpy().T  # F-order: its lower triangle is a's upper one
    # lower=1 on the view: A = L L^T with L^T = factor's upper triangle; clean=1 zeroes the rest
    result, info = _scipy("dpotrf")(view, lower=1, clean=1, overwrite_a=1)
    if not np.shares_memory(result, view):  # pragma: no cover - f2py copies only non-F-order input
        view[...] = result
    return factor, torch.tensor(info, dtype=torch.int32)


def cholesky_upper(a: torch.Tensor) -> torch.Tensor:
    """Upper factor of a symmetric positive-definite ``a: (m, m)``; a clear error otherwise.

    Only the upper triangle of ``a`` is read (LAPACK ``potrf``), so a Gram whose lower part
    was never formed (:func:`gram_upper`) is fine.
    """
    r, info = potrf_upper(a)
    if int(info) != 0:
        raise FloatingPointError(
            f"the regularized Gram matrix is not positive definite (leading minor {int(info)} of {a.shape[0]}): "
            "increase lambda or check the features for NaN/Inf"
        )
    return r


def solve(r: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(R^T R)^{-1} b`` for ``b: (m, c)`` by two triangular solves.

    Two ``solve_triangular`` calls measured ~30% faster than ``torch.cholesky_solve`` at
    m = 500, c = 7.
    """
    z = torch.linalg.solve_triangular(r.T, b, upper=False)  # R^T z = b
    return torch.linalg.solve_triangular(r, z, upper=True)




def symmetric_mv(p: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """``p @ u`` for a symmetric ``p: (m, m)`` (both triangles stored) and ``u: (m,)``.

    A contiguous float64 CPU ``p`` goes through BLAS ``dsymv`` (SciPy's), which reads one
    triangle: at m = 500 the per-sample mat-vec of :class:`DeferredFactor` streams 1 MB
    instead of 2 MB, 52 -> 20 us with its other buffers in the cache (``python -m bench
    update``: ``learn_one`` median 175 -> 131 us with the 1-D feature map). It runs on the
    BLAS threads that :class:`deltacl.threads.ThreadPolicy` sets (one by default: two
    threads are 4x slower with another process on a core). Anything else, and under
    TorchScript: ``torch.mv``.
    """
    if torch.jit.is_scripting():
        return torch.mv(p, u)
    return _symmetric_mv_eager(p, u)


@torch.jit.ignore
def _symmetric_mv_eager(p: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    if _host_float64(p, u):
        # p.numpy().T is p itself (symmetric) in Fortran order: no copy on the way in
        return torch.from_numpy(_scipy("dsymv")(1.0, p.numpy().T, u.numpy()))
    return torch.mv(p, u)



def woodbury_solve(inverse: torch.Tensor, correction: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``q = (A0^{-1} - K^T K) u`` and ``h = A0^{-1} u``.

    Args:
        inverse: ``P0 = A0^{-1} (m, m)`` (one mat-vec).
        correction: ``K (j, m)``.
        u: ``(m,)``.
    Returns:
        ``(q (m,), h (m,))``. ``q = (A0 + U^T U)^{-1} u`` when ``K`` holds the
        Sherman-Morrison rows of ``U`` (:class:`DeferredFactor`). ``|h| / |q|`` bounds the
        cancellation in ``h - K^T K u`` (relative error ~ eps |h| / |q|).
    """
    return woodbury_from(torch.mv(inverse, u), correction, u)


def woodbury_from(h: torch.Tensor, correction: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`woodbury_solve` given ``h = A0^{-1} u (m,)`` already (:class:`DeferredFactor`
    computes it with :func:`symmetric_mv`)."""
    if correction.shape[0] == 0:
        return h, h
    return torch.addmv(h, correction.T, torch.mv(correction, u), alpha=-1.0), h


class DeferredFactor:
    """Exact ``A = s (R0^T R0 + U^T U)`` with the samples since the last refresh kept aside.

    See the module docstring for the method. ``push`` returns ``A'^{-1} x`` for the weight
    update; :meth:`factor` folds the buffer and returns the upper factor of ``A``.

    Args:
        r0: ``(m, m)`` upper factor with positive diagonal (kept by reference, not modified).
        capacity: ``J``, samples kept before :meth:`full` asks for a fold.
        gram: optional exact ``R0^T R0 (m, m)`` (upper triangle read); saves ``R0^T R0`` at
            the first fold. The object takes ownership (it is updated in place).
    """

    def __init__(self, r0: torch.Tensor, capacity: int = 64, gram: torch.Tensor | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"DeferredFactor: capacity must be >= 1, got {capacity}")
        m = r0.shape[0]
        self.r0 = r0
        self.gram = gram
        self.inverse = torch.jit.annotate(Optional[torch.Tensor], None)  # P0 = A0^{-1} (m, m), made on demand
        self.capacity = int(capacity)
        self.samples = torch.empty(self.capacity, m, dtype=r0.dtype)  # U: (J, m), rows x / sqrt(s_i)
        self.correction = torch.empty(self.capacity, m, dtype=r0.dtype)  # K: (J, m)
        self.count = 0  # j, samples not yet folded into r0
        self.scale = 1.0  # s
        self.stale = False  # the buffer grew too large relative to A0: fold now
        self.min_scale = 1e-30  # fold before the accumulated forgetting s gets this small
        self.max_growth = 1e4  # fold once |A0^{-1} u| / |(A0 + U^T U)^{-1} u| exceeds this

    def full(self) -> bool:
        """Whether the caller should fold: ``capacity`` samples held, or :attr:`stale`."""
        return self.count >= self.capacity or self.stale

    def forget(self, beta: float) -> None:
        """``A <- beta A`` (O(1): only the scale changes)."""
        if beta != 1.0:
            if self.scale * beta < self.min_scale:
                self.fold()
            self.scale *= beta

    def push(self, x: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """``A <- beta A + x x^T``; returns the gain ``A^{-1} x (m,)`` with the new ``A``.

        ``x: (m,)`` float64. Folds first when the buffer is full. Raises ``ValueError``
        (before any state changes) when ``x`` gives a non-finite update.
        """
        if self.full() or self.scale * beta < self.min_scale:
            self.fold()
        q, delta, root = self._gain(x, beta)
        if self.count > 0 and delta < 1.0 - 1e-8:
            # delta >= 1 in exact arithmetic: rounding broke the product form, restart from a fresh R0
            self.fold()
            q, delta, root = self._gain(x, beta)
        j = self.count
        torch.mul(q, 1.0 / math.sqrt(delta), out=self.correction[j])
        self.count = j + 1
        self.scale *= beta
        return q.mul_(1.0 / (delta * root))

    def _gain(self, x: torch.Tensor, beta: float) -> tuple[torch.Tensor, float, float]:
        """Writes ``u`` into the next row of ``U`` (not yet counted); ``(q (m,), delta, sqrt(s'))``.

        Sets :attr:`stale` when the buffer dominates ``A0`` (the cancellation in ``q`` is
        ~ eps * growth).
        """
        j = self.count
        root = math.sqrt(self.scale * beta)
        u = self.samples[j]
        torch.mul(x, 1.0 / root, out=u)
        k = self.correction[:j]
        q, h = woodbury_from(symmetric_mv(self.a0_inverse(), u), k, u)
        delta = 1.0 + float(torch.dot(u, q))
        if not math.isfinite(delta):
            raise ValueError("DeferredFactor.push: the sample gives a non-finite update (NaN/Inf in x?)")
        if j > 0:
            self.stale = float(torch.dot(h, h)) > self.max_growth * self.max_growth * float(torch.dot(q, q))
        return q, delta, root

    def a0_inverse(self) -> torch.Tensor:
        """``P0 = A0^{-1} = R0^{-1} R0^{-T} (m, m)``, computed once per fold (LAPACK potri)."""
        inverse = self.inverse
        if inverse is None:
            inverse = torch.cholesky_inverse(self.r0, upper=True)
            if not inverse.is_contiguous():
                # potri's result is column-major and exactly symmetric (torch fills the other
                # triangle by copying), so its transpose is the same matrix, row-major: the
                # per-sample mat-vec then streams rows (~30 vs ~50 us at m = 500)
                inverse = inverse.t()
            self.inverse = inverse
        return inverse

    def factor(self) -> torch.Tensor:
        """Upper factor ``(m, m)`` of the current ``A`` (folds the buffer if needed)."""
        if self.count > 0:
            return self.fold()
        if self.scale != 1.0:  # only forgotten: chol(s A0) = sqrt(s) R0
            self.r0 = self.r0 * math.sqrt(self.scale)
            gram = self.gram
            if gram is not None:
                gram.mul_(self.scale)
            self.inverse = None
            self.scale = 1.0
        return self.r0

    def fold(self) -> torch.Tensor:
        """``R0 <- chol(s (A0 + U^T U))``; empties the buffer. Returns the new ``R0``."""
        return self._refactor(self._current_gram())

    def add_block(self, x: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """``A <- beta A + X^T X`` for a block ``x: (k, m)`` by one re-factorization (:func:`refactor`).

        Reuses the Gram this object keeps (no ``R^T R`` once it is known, e.g. from ``gram=``
        or an earlier fold) and keeps the new one. Pending samples are included. Returns the
        new upper factor ``(m, m)``. All or nothing: when the new Gram is not positive
        definite (e.g. samples whose squares overflow) it raises ``FloatingPointError`` and
        the state is exactly as before.
        """
        gram, factor, ok = refactor(self._current_gram(), x, beta)
        if not bool(ok):
            raise FloatingPointError("the regularized Gram matrix is not positive definite: increase lambda or check the features for NaN/Inf")
        return self._adopt(gram, factor)

    def remove_block(self, x: torch.Tensor, weight: float = 1.0) -> torch.Tensor:
        """``A <- A - weight X^T X``: a block added earlier removed again (:func:`downdate`).

        ``weight = beta^age`` for a block added ``age`` forgetting steps ago. Pending samples are
        folded in first. Returns the new upper factor ``(m, m)``. All or nothing: when the
        downdate is refused (the result is not positive definite beyond rounding: a block that
        was never added, or a wrong weight) it raises ``FloatingPointError`` and the state is
        exactly as before.
        """
        gram, factor, ok = downdate(self._current_gram(), x, weight)
        if not bool(ok):
            raise FloatingPointError(
                "the downdated Gram matrix is not positive definite beyond rounding: the block removed was "
                "not added to this model (or with another weight / forgetting age)"
            )
        return self._adopt(gram, factor)

    def _current_gram(self) -> torch.Tensor:
        """``s (A0 + U^T U)`` (upper triangle), in new storage: the kept Gram is only replaced
        once the re-factorization of the result has succeeded (:meth:`_refactor`)."""
        gram = self.gram
        gram = gram_upper(self.r0) if gram is None else gram.clone()
        if self.count > 0:
            add_gram_upper(gram, self.samples[: self.count])
        if self.scale != 1.0:
            gram.mul_(self.scale)
        return gram

    def _refactor(self, gram: torch.Tensor) -> torch.Tensor:
        """Start afresh from ``A0 = gram``: ``R0 = chol(gram)``, empty buffer (nothing changes if it raises)."""
        return self._adopt(gram, cholesky_upper(gram))

    def _adopt(self, gram: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
        """``A0 = gram`` with its upper factor ``R0 = factor``; the buffer emptied."""
        self.r0 = factor
        self.gram = gram
        self.inverse = None  # recomputed from the new R0 at the next push, not accumulated
        self.count = 0
        self.scale = 1.0
        self.stale = False
        return self.r0


class EagerDeferredFactor(DeferredFactor):
    """:class:`DeferredFactor` whose per-sample step runs in numpy, for eager callers (float64).

    The same state, the same arithmetic and every other method as the base; only the step of
    :meth:`push` (``u``, ``h = P0 u`` by SciPy's ``dsymv``, ``q = h - K^T (K u)``, ``delta``, the
    new row of ``K`` and the gain) works on numpy views of :attr:`samples`, :attr:`correction`
    and ``P0``. Why: ``learn_one`` at m = 500 is dispatch-bound. A torch op on a 500-vector
    costs ~5 us of dispatch on a 2.25 GHz core, a numpy call ~2 us, and making a numpy view
    2.5 us, so the views are made once. They are re-made whenever a tensor behind them is
    another one, checked by data pointer: a copy, e.g. ``copy.deepcopy``, gets its own views,
    and pickling drops them. :class:`deltacl.learners.RLSC` uses this class. TorchScript
    compiles the base (:func:`script_deferred_factor`), never this one. Tensors other than
    float64 go through the base.
    """

    def push(self, x: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        if self.samples.dtype != _F64 or not viewable(x, _F64):
            return super().push(x, beta)
        return torch.from_numpy(self.push_array(x.numpy(), beta))

    def push_array(self, x: np.ndarray, beta: float = 1.0) -> np.ndarray:
        """:meth:`push` of a float64 ``x: (m,)`` array; returns the gain as an array ``(m,)``."""
        if self.full() or self.scale * beta < self.min_scale:
            self.fold()
        views = self._views()
        q, delta, root = self._gain_array(x, beta, views)
        if self.count > 0 and delta < 1.0 - 1e-8:
            # delta >= 1 in exact arithmetic: rounding broke the product form, restart from a fresh R0
            self.fold()
            views = self._views()
            q, delta, root = self._gain_array(x, beta, views)
        j = self.count
        np.multiply(q, 1.0 / math.sqrt(delta), out=views[1][j])
        self.count = j + 1
        self.scale *= beta
        q *= 1.0 / (delta * root)
        return q

    def _gain_array(self, x: np.ndarray, beta: float, views: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, float, float]:
        """:meth:`DeferredFactor._gain` in numpy (the same steps, the same checks) on ``views``
        (:meth:`_views`)."""
        j = self.count
        root = math.sqrt(self.scale * beta)
        samples, correction, inverse = views
        u = samples[j]
        np.multiply(x, 1.0 / root, out=u)
        h = _scipy("dsymv")(1.0, inverse, u)
        if j == 0:
            q = h
        else:
            k = correction[:j]
            q = h - (k @ u) @ k
        delta = 1.0 + float(u @ q)
        if not math.isfinite(delta):
            raise ValueError("DeferredFactor.push: the sample gives a non-finite update (NaN/Inf in x?)")
        if j > 0:
            self.stale = float(h @ h) > self.max_growth * self.max_growth * float(q @ q)
        return q, delta, root

    def _views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """numpy views ``(U (J, m), K (J, m), P0 (m, m) in F-order)`` of the current tensors."""
        samples, correction, inverse = views(self, "step", self.samples, self.correction, self.a0_inverse())
        # P0 is symmetric and C-contiguous (a0_inverse), so its .T view is P0 in F-order
        return samples, correction, inverse.T

    def __getstate__(self) -> dict:
        return without_views(self.__dict__)


def script_deferred_factor() -> type:
    """Compile :class:`DeferredFactor` with TorchScript (for the device); returns the class.

    Called here so that the names its methods use resolve in this module. Afterwards
    TorchScript functions and modules may construct and use ``DeferredFactor``.
    """
    return torch.jit.script(DeferredFactor)
