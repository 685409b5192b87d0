"""numba's thread count for one block of code: `numba_threads`, and the most it may be (`thread_limit`).

numba runs the parallel kernels (`model.swarm`, `model.ensemble`: a swarm's particles, an
ensemble's members) on ``numba.get_num_threads()`` threads of its pool. That count belongs to
the calling thread and can be changed at any time up to the pool's size, which numba fixes
when it loads (``NUMBA_NUM_THREADS``, default: the CPUs this process may run on). A stage
that wants another count sets it for its own work and gives the caller's back::

    with numba_threads(1):
        fit = fit_dynamic(runs, base, rng=0)

The kernels' results do not depend on the count (`model._jit`: no fastmath, each particle's
cost in its own operation order); only the wall time does. A worker process started with
``NUMBA_NUM_THREADS`` in its environment (`batch.executor.worker_environment`) sizes its pool
instead; that is the environment's business, not this module's.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numba


def thread_limit() -> int:
    """The size of numba's thread pool (``NUMBA_NUM_THREADS``): the most threads a block may use."""
    return int(numba.config.NUMBA_NUM_THREADS)


@contextmanager
def numba_threads(threads: int | None) -> Iterator[int]:
    """Run the block with numba's parallel kernels on ``threads`` threads, then restore the count
    the calling thread had before, also when the block raises.

    threads: 1 ... `thread_limit()`; None leaves the count as it is (and still restores it
    afterwards, should the block change it). Yields the count in effect inside the block.
    Raises ValueError (numba's) for a count outside 1 ... `thread_limit()`, before the block runs.
    """
    before = numba.get_num_threads()
    if threads is not None:
        numba.set_num_threads(int(threads))
    try:
        yield numba.get_num_threads()
    finally:
        numba.set_num_threads(before)
