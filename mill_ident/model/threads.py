"""Thread counts for one block of code: numba's (`numba_threads`, at most `thread_limit`) and BLAS's
(`single_thread_blas`).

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

BLAS is another matter: OpenBLAS splits a product's sums across its threads, so its last bits
depend on ``OPENBLAS_NUM_THREADS`` (and on a dask worker, which sets it to 1), and the dynamic
stage amplifies a last bit (measured on the shipped campaign: 1 against 2 BLAS threads moved a0
by 4e-13 and a3_dyn by 6e-3; experiments/README.md, "Amplifiers"). A fit therefore runs BLAS
on one thread (`single_thread_blas`): the same bits for any environment's thread setting. The
products are small (Jacobians of a few parameters), so a second BLAS thread bought no speed.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numba
from threadpoolctl import threadpool_limits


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


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """Run the block with every BLAS library of the process (numpy's and scipy's OpenBLAS) on one
    thread, then restore their counts, also when the block raises (module docstring: why)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
