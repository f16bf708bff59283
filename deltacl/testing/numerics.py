"""Numerics of the streaming learner: ``learn_one`` against the batch solution, and conditioning.

:func:`stream_vs_batch` streams ``n`` samples one by one through ``RFRLSC.learn_one`` and
compares the weights with ``RFRLSC.fit`` on the same data (the exact-update claim);
:func:`forgetting_condition` tracks ``cond_2(R)`` of the Cholesky factor under a forgetting
factor on bounded inputs (it must stay bounded). ``tests/reliability/test_numerics.py`` runs
them at test sizes; ``python -m deltacl.reliability`` at 10^5 updates, M = 500.

Example:
    >>> x, y = stream_data(5, d=3, n_classes=2)
    >>> tuple(x.shape), tuple(y.shape), bool(((0 <= x) & (x <= 1)).all())
    ((5, 3), (5,), True)
"""

from __future__ import annotations

import time

def one_thread():
    """Run torch on one intra-op thread inside the block (restored after): :func:`deltacl.threads.torch_threads`.

    ``learn_one`` is made of small BLAS-2 calls: on a loaded 2-core machine two intra-op
    threads made it ~50x slower (7.6 ms instead of 77 us per update at M = 100), so the timed
    numerics run single-threaded.
    """
    from deltacl.threads import torch_threads

    return torch_threads(1)


def stream_data(n: int, d: int = 64, n_classes: int = 7, seed: int = 0):
    """``x (n, d)`` uniform in [0, 1] (float64) and labels ``y (n,)`` in ``0..n_classes-1``
    from a fixed random linear map (so the classes are learnable, not noise)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, d, generator=g, dtype=torch.float64)
    y = ((x - 0.5) @ torch.randn(d, n_classes, generator=g, dtype=torch.float64)).argmax(1)
    return x, y


def stream_vs_batch(n: int, m: int, seed: int = 0, lam: float = 0.01, gamma: float = 0.5) -> dict[str, float]:
    """``n`` sample-by-sample ``RFRLSC.learn_one`` updates against ``RFRLSC.fit`` on the same data.

    Returns ``rel_error = max |W_inc - W_batch| / max |W_batch|``, the streaming time in seconds
    and the time per update in microseconds.
    """
    from deltacl.learners import RFRLSC

    x, y = stream_data(n, seed=seed)
    with one_thread():
        inc = RFRLSC(lam=lam, gamma=gamma, n_features=m, seed=seed)
        start = time.perf_counter()
        for i in range(n):
            inc.learn_one(x[i], int(y[i]))
        seconds = time.perf_counter() - start
        batch = RFRLSC(lam=lam, gamma=gamma, n_features=m, seed=seed).fit(x, y)
    diff = (inc.weights - batch.weights).abs().max() / batch.weights.abs().max()
    return {"n": n, "m": m, "rel_error": float(diff), "seconds": seconds, "us_per_update": seconds / n * 1e6}


def forgetting_condition(n: int, m: int, beta: float = 0.999, every: int = 1000, seed: int = 1, lam: float = 0.01) -> list[tuple[int, float, float]]:
    """Stream ``n`` bounded samples (inputs in [0, 1]) through ``RFRLSC(forgetting=beta).learn_one``
    and every ``every`` updates record ``(t, cond_2(R), max|diag R| / min|diag R|)``."""
    import torch

    from deltacl.learners import RFRLSC

    x, y = stream_data(n, seed=seed)
    out = []
    with one_thread():
        model = RFRLSC(lam=lam, gamma=0.5, n_features=m, seed=0, forgetting=beta)
        for i in range(n):
            model.learn_one(x[i], int(y[i]))
            if (i + 1) % every == 0:
                r = model.factor
                diag = r.diagonal().abs()
                out.append((i + 1, float(torch.linalg.cond(r)), float(diag.max() / diag.min())))
    return out

