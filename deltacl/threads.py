"""How many torch threads deltacl's hot paths use: one policy, set in one place (``threads:``).

Every hot path works on small matrices (a day's Gram is 500 x 500, one window is 1 x 64, the
selection's ``eigh`` is ~400 x 400): a second intra-op thread gains at most ~1.5x on a quiet
2-core machine (issue 13's figures) and nothing on a shared one, while with one other busy
process on one of the cores torch's pool waits for its stalled thread at every parallel
region, 10-100x slower (``python -m bench threads``
measures each path with 1 and 2 threads, idle and contended; the README has the table).
So the default is one torch thread for everything; ``threads: N`` (``N >= 1``) changes it.

One path is not a torch count: ``filtering``, the recordings of a subject filtered at a time
(:meth:`deltacl.signal.chain.SignalChain.features_of`), each in its own Python thread on one
torch thread (so ``N`` of them use ``N`` threads, never ``N x default``). Threads that share no
parallel region do not wait for each other, so a busy core only slows them to one core's pace:
the shipped config filters 2 recordings at a time (a DELTA subject's 6 days: 1.95x faster on a
quiet 2-core machine, and faster than one at a time beside a busy process; ``python -m bench
threads``). ``threads: N`` filters N at a time; ``threads: null`` one at a time (on torch's
count).

The config key (``conf/config.yaml``):

* ``threads: 1`` — every step of a run, one recording filtered at a time; or a mapping
  ``threads: {default: 1, selection: 2, filtering: 2}`` whose keys are :data:`PATHS` (missing
  keys take ``default``).
* ``threads: null`` — leave torch's setting alone (what the process was started with, e.g.
  ``OMP_NUM_THREADS``).
* on the command line: ``threads=2``, ``threads.selection=2``, ``threads.filtering=1``, ``threads=null``.
* ``selection.threads`` (older configs) still works: a number there overrides the policy's
  ``selection`` count for that selection; the shipped selection configs leave it ``null``.

What it touches, and when: :meth:`ThreadPolicy.applied` calls ``torch.set_num_threads`` on
entry and restores the previous count on exit, and limits the BLAS that NumPy / SciPy load
to the same count (``threadpoolctl``; deltacl's streaming update calls SciPy's ``dsymv``). :meth:`deltacl.scenarios.study.Study.run`
applies ``default`` around the whole run, and the model selection applies ``selection``
around each search (restored after). :meth:`~deltacl.signal.chain.SignalChain.features_of`'s
worker threads (``filtering > 1``) set their own torch count to one, and end with the call.
Nothing else in the library changes thread state, with one exception: a learner's ``fit`` / ``update`` / ``learn_one`` / ``predict`` called directly
runs with the caller's torch setting (call ``torch.set_num_threads(1)`` yourself, or use
``with ThreadPolicy().applied():``), but the first ``learn_one`` of a process, whose mat-vec is
SciPy's ``dsymv`` (:func:`deltacl.learners.cholesky.symmetric_mv`), sets the loaded BLAS
libraries to torch's thread count at that moment: a BLAS that SciPy loads after the policy
was applied (a run's first filter design or first ``learn_one`` do) would otherwise keep
OpenBLAS's one thread per core, and two OpenBLAS threads take ``dsymv`` from 20 to 79 us beside
a busy process. Inter-op threads (``torch.set_num_interop_threads``) are not
touched: deltacl calls no inter-op API (``torch.jit.fork``, ``at::launch``), so the lazily
created inter-op pool is never started by it.

The exported controller runs in its host: a C++ host should call ``at::set_num_threads(1)``
before the first tick (``examples/cpp`` does, ``--threads`` changes it); a Python host
``torch.set_num_threads(1)``.

Example:
    >>> import torch
    >>> policy = ThreadPolicy.from_config({"default": 1, "selection": 2})
    >>> policy.count("selection"), policy.count("default")
    (2, 1)
    >>> before = torch.get_num_threads()
    >>> with policy.applied("selection"):
    ...     torch.get_num_threads()
    2
    >>> torch.get_num_threads() == before
    True
    >>> ThreadPolicy.from_config(0)
    Traceback (most recent call last):
    ...
    deltacl.errors.ConfigError: threads: expected an integer >= 1, null, or a mapping with keys ['default', 'selection', 'filtering'], got 0
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

import torch

from deltacl.errors import ConfigError

#: The hot paths with their own count: ``default`` (the whole run: features, fit, update,
#: prediction) and ``selection`` (each model-selection search) are torch thread counts;
#: ``filtering`` is the recordings filtered at a time (see the module docstring).
PATHS = ("default", "selection", "filtering")
#: the paths :meth:`ThreadPolicy.applied` sets torch's count for
TORCH_PATHS = ("default", "selection")
DEFAULT_THREADS = 1


def check_count(key: str, value: object, allow_none: bool = True) -> int | None:
    """``value`` as a thread count (an integer >= 1, or ``None`` when allowed); ConfigError naming ``key`` otherwise.

    >>> check_count("threads", 2), check_count("threads", None)
    (2, None)
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value < 1:
        raise ConfigError(key, "an integer >= 1" + (" or null" if allow_none else ""), value)
    return int(value)


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (``None``: as is), then restore the count.

    >>> with torch_threads(1):
    ...     torch.get_num_threads()
    1
    """
    if n is None:
        yield
        return
    n = check_count("threads", n, allow_none=False)
    saved = torch.get_num_threads()
    if n != saved:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != saved:
            torch.set_num_threads(saved)


@contextmanager
def torch_and_blas_threads(n: int | None) -> Iterator[None]:
    """:func:`torch_threads` and the same count for the BLAS libraries NumPy and SciPy load
    (``threadpoolctl``): the per-sample mat-vec of ``learn_one`` is SciPy's ``dsymv``
    (:func:`deltacl.learners.cholesky.symmetric_mv`), and OpenBLAS on two threads stalls like
    torch's pool with another process on a core (20 -> 79 us a call here). ``None``: both as is.
    """
    if n is None:
        yield
        return
    from threadpoolctl import threadpool_limits

    with torch_threads(n), threadpool_limits(limits=n, user_api="blas"):
        yield


def blas_threads_like_torch() -> None:
    """Set every loaded BLAS library (NumPy's, SciPy's) to torch's current thread count.

    Called once, by the first ``learn_one`` (:func:`deltacl.learners.cholesky.symmetric_mv`),
    right after it imports SciPy's BLAS: a library loaded after :meth:`ThreadPolicy.applied`
    was entered is not limited by it and would keep OpenBLAS's one thread per core.
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=torch.get_num_threads(), user_api="blas")


@dataclass(frozen=True)
class ThreadPolicy:
    """Intra-op thread count per hot path (see the module docstring); ``None``: leave torch's setting.

    Attributes:
        counts: ``{path: count or None}`` for every path of :data:`PATHS`.
    """

    counts: Mapping[str, int | None] = field(default_factory=lambda: {p: DEFAULT_THREADS for p in PATHS})

    @classmethod
    def from_config(cls, node: object) -> "ThreadPolicy":
        """From the ``threads:`` value: an integer, ``None``, or a mapping over :data:`PATHS`."""
        expected = f"an integer >= 1, null, or a mapping with keys {list(PATHS)}"
        if node is None or (not isinstance(node, Mapping) and not hasattr(node, "keys")):
            if node is not None and (isinstance(node, bool) or not isinstance(node, (int, float)) or int(node) != node or node < 1):
                raise ConfigError("threads", expected, node)
            count = None if node is None else int(node)
            return cls({p: count for p in PATHS})
        values = {str(k): node[k] for k in node.keys()}
        unknown = sorted(set(values) - set(PATHS))
        if unknown:
            raise ConfigError(f"threads.{unknown[0]}", f"one of the keys {list(PATHS)}", unknown[0])
        default = check_count("threads.default", values.get("default", DEFAULT_THREADS))
        counts = {p: default if p == "default" or values.get(p) is None else check_count(f"threads.{p}", values[p]) for p in PATHS}
        return cls(counts)

    def count(self, path: str = "default") -> int | None:
        """The thread count of ``path`` (one of :data:`PATHS`)."""
        if path not in PATHS:
            raise ValueError(f"ThreadPolicy: unknown path {path!r}; one of {list(PATHS)}")
        return self.counts[path]

    def applied(self, path: str = "default"):
        """A context manager: ``count(path)`` torch threads and BLAS threads inside, the old counts
        restored after; ``path`` one of :data:`TORCH_PATHS`."""
        if path not in TORCH_PATHS:
            raise ValueError(f"ThreadPolicy.applied: {path!r} is not a torch thread count; one of {list(TORCH_PATHS)}")
        return torch_and_blas_threads(self.count(path))

    def describe(self) -> dict[str, int | None]:
        """``{path: count}`` as configured (``None``: torch's setting)."""
        return dict(self.counts)
