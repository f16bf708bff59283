"""Exact updates of an upper Cholesky factor ``A = R^T R`` (float64).

Two updates keep ``R`` the factor of ``A' = beta * A + X^T X`` (``beta`` = forgetting factor):

* :func:`rank_one_update` — one sample, ``O(m^2)``, **without a Python loop over columns**.
  With ``p = R^{-T} x`` we have ``A' = R^T (I + p p^T) R``. The Cholesky factor of
  ``I + p p^T`` is semiseparable, ``L = diag(d) + strictly_lower(p beta^T)``, with
  ``1/sigma_j = 1 + sum_{i<=j} p_i^2``, ``d_j = sqrt(sigma_{j-1} / sigma_j)`` and
  ``beta_j = sigma_{j-1} p_j / d_j`` (method C1 of Gill, Golub, Murray & Saunders, 1974,
  where the scalar recurrence collapses to a cumulative sum). Then ``R' = L^T R``::

      R'[j, :] = d_j R[j, :] + beta_j * sum_{i>j} p_i R[i, :]

  and the tail sums are one cumulative sum over rows. Every step is a BLAS-2 or vectorized
  pass, so at m = 500 it runs in a fraction of the time of a column-by-column Givens sweep.
* :func:`rank_k_update` — a block of ``k`` samples: re-factor ``beta R^T R + X^T X``
  (``O(k m^2 + m^3)``), which beats ``k`` rank-one updates once ``k`` exceeds a few samples
  at ``m`` in the hundreds (see ``bench/``).

Both are exact in exact arithmetic; the tests check them against a batch factorization.

Example:
    >>> m = 4
    >>> x0 = torch.randn(10, m, dtype=torch.float64)
    >>> a = x0.T @ x0 + torch.eye(m, dtype=torch.float64)
    >>> r = torch.linalg.cholesky(a, upper=True)
    >>> x = torch.randn(m, dtype=torch.float64)
    >>> r1, gain = rank_one_update(r, x)
    >>> bool(torch.allclose(r1.T @ r1, a + torch.outer(x, x)))
    True
"""

from __future__ import annotations

import torch


def rank_one_update(
    r: torch.Tensor, x: torch.Tensor, beta: float = 1.0, buffers: tuple[torch.Tensor, torch.Tensor] | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Upper factor of ``beta * R^T R + x x^T``, and ``A'^{-1} x`` for the weight update.

    Args:
        r: ``(m, m)`` upper-triangular factor with positive diagonal (not modified).
        x: ``(m,)`` new sample.
        beta: forgetting factor in (0, 1] applied to the old information.
        buffers: two ``(m, m)`` scratch tensors, distinct from ``r``, to avoid allocation in
            a streaming loop; the new factor is written into ``buffers[0]``.
    Returns:
        ``(r_new (m, m), gain (m,))`` with ``gain = (beta R^T R + x x^T)^{-1} x``. The gain
        needs no solve with ``r_new``: ``(I + p p^T)^{-1} p = p / (1 + |p|^2)``.
    """
    scale = beta**0.5
    p = torch.linalg.solve_triangular(r, x[None, :], upper=True, left=False)[0].div_(scale)  # p^T (sR) = x^T
    inv_sigma = torch.cumsum(p * p, 0).add_(1.0)
    inv_sigma_prev = torch.cat([inv_sigma.new_ones(1), inv_sigma[:-1]])
    d = torch.sqrt(inv_sigma / inv_sigma_prev)
    coef = p / (inv_sigma_prev * d)
    gain = torch.linalg.solve_triangular(r, (p / (scale * inv_sigma[-1]))[:, None], upper=True)[:, 0]
    result, prefix = buffers if buffers is not None else (torch.empty_like(r), torch.empty_like(r))
    # prefix[j] = sum_{i<=j} p_i (sR)[i, :]; its last row is the full sum (x), so the tail
    # sum_{i>j} p_i (sR)[i, :] = -(prefix[j] - prefix[-1]) is exactly zero below the diagonal.
    torch.mul(r, (p * scale)[:, None], out=result)
    torch.cumsum(result, 0, out=prefix)
    prefix.sub_(prefix[-1:].clone())
    torch.mul(r, (d * scale)[:, None], out=result)
    result.addcmul_(prefix, coef[:, None], value=-1.0)
    return result, gain


def rank_k_update(r: torch.Tensor, x: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """Upper factor of ``beta * R^T R + X^T X`` for ``x: (k, m)``."""
    gram = r.T @ r
    if beta != 1.0:
        gram.mul_(beta)
    gram.addmm_(x.T, x)
    return cholesky_upper(gram)


def cholesky_upper(a: torch.Tensor) -> torch.Tensor:
    """Upper factor of a symmetric positive-definite ``a: (m, m)``; a clear error otherwise."""
    r, info = torch.linalg.cholesky_ex(a, upper=True)
    if int(info) != 0:
        raise FloatingPointError(
            f"the regularized Gram matrix is not positive definite (leading minor {int(info)} of {a.shape[0]}): "
            "increase lambda or check the features for NaN/Inf"
        )
    return r


def solve(r: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(R^T R)^{-1} b`` for ``b: (m, c)`` by two triangular solves."""
    return torch.cholesky_solve(b, r, upper=True)
