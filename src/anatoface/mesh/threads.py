"""The threads of the package's k-d tree queries: scipy's ``workers`` argument, chosen in one place.

Every :meth:`scipy.spatial.cKDTree.query` and ``query_ball_point`` of the reconstruction passes
``workers=query_workers(len(points))``. The answer is the same for any count: each point's search
is independent; only the time changes.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

#: k-d tree queries of fewer points than this run on the calling thread: scipy's ``workers=-1`` starts and
#: joins a Python thread per core on every query, which costs more than it saves on the fit's queries of a
#: few thousand points (0.3-0.7 ms CPU more per query of 10-4,000 points on the 2-core machine, and no gain
#: in wall time at 11,000). The answer is the same either way: each point's search is independent.
THREADED_QUERY_MIN = 16_384

#: True inside :func:`single_threaded_queries` (per thread and task: a context variable)
_SINGLE: contextvars.ContextVar[bool] = contextvars.ContextVar("anatoface_single_threaded_queries", default=False)


def query_workers(n: int) -> int:
    """``workers`` for a :meth:`scipy.spatial.cKDTree.query` of ``n`` points: 1 below
    :data:`THREADED_QUERY_MIN` or inside :func:`single_threaded_queries`, else -1 (all cores).

    >>> query_workers(100), query_workers(100_000)
    (1, -1)
    >>> with single_threaded_queries():
    ...     query_workers(100_000)
    1
    """
    return 1 if n < THREADED_QUERY_MIN or _SINGLE.get() else -1


@contextlib.contextmanager
def single_threaded_queries() -> Iterator[None]:
    """Run every k-d tree query of the block on the calling thread (:func:`query_workers` gives 1).

    For work that runs one job per core already (the batch's worker processes): a query's own
    threads would only compete with the other jobs for the cores.
    """
    token = _SINGLE.set(True)
    try:
        yield
    finally:
        _SINGLE.reset(token)


__all__ = ["THREADED_QUERY_MIN", "query_workers", "single_threaded_queries"]
