"""Where a batch's jobs run: local worker processes or a Dask cluster, behind one small interface.

Both run the same `job.run_job` on the same `CampaignJob`s and yield `JobOutcome`s as jobs
finish; only placement differs. Each job limits numba's parallel kernels to its share of the
cores (jobs x threads <= cores), and BLAS runs single-threaded in every worker (what Dask's
workers do by default): the threads of a BLAS call change the order of its sums, so with them
the same fit differed in the 14th digit between executors.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from abc import ABC, abstractmethod
import threading
import time
import uuid
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Iterator, Mapping, Sequence

from ..errors import MillIdentError
from .job import CampaignJob, JobOutcome, run_job, utc_now

EXECUTORS = ("local", "dask")
WORKER_DIED = ("the worker process died while running this campaign (out of memory, or a crash in "
               "native code); it was retried once alone")


def _failed(job: CampaignJob, stage: str, message: str, error_type: str = "",
            traceback: str | None = None) -> JobOutcome:
    now = utc_now()
    return JobOutcome(name=job.name, status="failed", stage=stage, error_type=error_type, error_message=message,
                      traceback=traceback, started_utc=now, finished_utc=now)


class BatchExecutor(ABC):
    """Runs jobs somewhere and yields their outcomes in the order they finish.

    ``workers``: how many jobs run at once; ``numba_threads``: the threads each job's
    parallel kernels may use (None: each worker decides, `job.threads_for_worker`).
    """

    name = "base"

    def __init__(self, workers: int, numba_threads: int | None) -> None:
        if workers < 1:
            raise MillIdentError(f"jobs must be >= 1, got {workers}")
        self.workers = workers
        self.numba_threads = numba_threads

    @abstractmethod
    def run(self, jobs: Sequence[CampaignJob]) -> Iterator[JobOutcome]:
        """Run every job, yielding each outcome as it finishes."""


#: BLAS / OpenMP thread counts of every batch worker (see the module docstring).
BLAS_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def worker_environment(numba_threads: int | None) -> dict[str, str]:
    """Environment variables a worker process must start with (before numpy or numba load)."""
    env = dict(BLAS_ENVIRONMENT)
    if numba_threads is not None:
        env["NUMBA_NUM_THREADS"] = str(numba_threads)
    return env


@contextmanager
def _spawn_environment(env: Mapping[str, str]) -> Iterator[None]:
    """Set ``env`` in this process while worker processes are spawned (they inherit it), then
    restore it. numpy and numba read these when they load, which in a spawned worker happens
    before any initializer could set them."""
    saved = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _init_local_worker(numba_threads: int, parent_pid: int) -> None:
    """Runs first in every local worker: a watchdog that ends the worker when the batch process
    is gone (killed, say), so no orphan keeps writing into the output folder."""

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(3)

    threading.Thread(target=watch, name="mill-ident-parent-watch", daemon=True).start()


class LocalExecutor(BatchExecutor):
    """A `ProcessPoolExecutor` of ``workers`` processes started with 'spawn' (no forked numba or
    HDF5 state). A job whose worker dies is retried once alone in a fresh process, so one bad
    campaign cannot take the others down with it."""

    name = "local"

    def _pool(self, workers: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_local_worker,
                                   initargs=(self.numba_threads or 1, os.getpid()))

    def run(self, jobs: Sequence[CampaignJob]) -> Iterator[JobOutcome]:
        """Run every job, yielding each outcome as it finishes."""
        if not jobs:
            return
        broken: list[CampaignJob] = []
        yield from self._run_pool(jobs, min(self.workers, len(jobs)), broken)
        for job in broken:
            again: list[CampaignJob] = []
            yield from self._run_pool([job], 1, again)
            if again:
                yield _failed(job, "worker", WORKER_DIED, "BrokenProcessPool")

    def _run_pool(self, jobs: Sequence[CampaignJob], workers: int,
                  broken: list[CampaignJob]) -> Iterator[JobOutcome]:
        finished = False
        # ProcessPoolExecutor spawns its workers within submit(), in this thread.
        # BLAS threads only: NUMBA_NUM_THREADS in this process's environment would be re-read
        # by its own numba at the next compilation; each worker limits numba in run_job.
        with _spawn_environment(worker_environment(None)):
            pool = self._pool(workers)
            try:
                futures: dict[Future, CampaignJob] = {pool.submit(run_job, job): job for job in jobs}
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        try:
            for future in as_completed(futures):
                job = futures[future]
                try:
                    yield future.result()
                except BrokenProcessPool:
                    broken.append(job)
                except Exception as exc:  # noqa: BLE001 - e.g. a job that cannot be sent to the worker
                    yield _failed(job, "worker", f"unexpected {type(exc).__name__}: {exc}", type(exc).__name__)
            finished = True
        finally:
            # Interrupted (Ctrl-C, SIGTERM, or the caller stopped early): do not wait for running jobs.
            if not finished:
                _terminate_workers(pool)
            pool.shutdown(wait=finished, cancel_futures=True)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the pool's worker processes now. Ctrl-C reaches the whole process group, but SIGTERM
    (``timeout``, docker, CI) only the batch process: its workers would finish their campaigns
    into work folders the batch has already removed."""
    processes = getattr(pool, "_processes", None) or {}
    for process in list(processes.values()):
        try:
            process.terminate()
        except (OSError, AttributeError):
            pass


class DaskExecutor(BatchExecutor):
    """The same jobs on a dask.distributed cluster: the scheduler at ``scheduler``, or a
    `LocalCluster` of ``workers`` single-threaded worker processes. The output folder must be
    visible to every worker under the same path (a shared file system)."""

    name = "dask"

    def __init__(self, workers: int, numba_threads: int | None, scheduler: str | None = None) -> None:
        super().__init__(workers, numba_threads)
        self.scheduler = scheduler

    def run(self, jobs: Sequence[CampaignJob]) -> Iterator[JobOutcome]:
        """Run every job, yielding each outcome as it finishes."""
        if not jobs:
            return
        distributed = import_distributed()
        cluster = None
        try:
            if self.scheduler:
                try:
                    client = distributed.Client(self.scheduler, timeout="20s")
                except (OSError, TimeoutError, ValueError) as exc:
                    raise MillIdentError(f"cannot reach the Dask scheduler at {self.scheduler!r}: {exc}") from None
            else:
                import dask

                # A local cluster's nannies live in this process and apply pre-spawn-environ to
                # os.environ here too: NUMBA_NUM_THREADS there would be re-read by this process's
                # numba at its next compilation (run_job sets each worker's numba threads itself),
                # and whatever the nannies set is put back afterwards.
                key = "distributed.nanny.pre-spawn-environ"
                env = {**(dask.config.get(key, default=None) or {}), **worker_environment(None)}
                saved_environ = dict(os.environ)
                try:
                    with dask.config.set({key: env}):
                        cluster = distributed.LocalCluster(n_workers=min(self.workers, len(jobs)),
                                                           threads_per_worker=1, processes=True,
                                                           dashboard_address=None, silence_logs=logging.ERROR)
                finally:
                    os.environ.clear()
                    os.environ.update(saved_environ)
                client = distributed.Client(cluster)
        except BaseException:
            if cluster is not None:
                cluster.close()
            raise
        finished = False
        futures: dict = {}
        try:
            batch_id = uuid.uuid4().hex[:8]
            futures = {client.submit(run_job, job, pure=False, key=f"mill-ident-{batch_id}-{i}"): job
                       for i, job in enumerate(jobs)}
            for future in distributed.as_completed(list(futures)):
                job = futures[future]
                try:
                    yield future.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker and the like: this job failed
                    yield _failed(job, "worker", f"the Dask worker could not run this campaign: "
                                                 f"{type(exc).__name__}: {exc}", type(exc).__name__)
            finished = True
        finally:
            if not finished and futures:
                client.cancel(list(futures))
            client.close()
            if cluster is not None:
                cluster.close()


def import_distributed():
    """dask.distributed, or a MillIdentError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise MillIdentError("the dask executor needs dask.distributed, which is not installed: "
                             "pip install 'mill-ident[dask]'") from None
    return distributed


def make_executor(executor: str, *, workers: int, numba_threads: int | None,
                  scheduler: str | None = None) -> BatchExecutor:
    """The executor named ``executor`` ("local" or "dask") with ``workers`` workers."""
    if executor == "local":
        if scheduler is not None:
            raise MillIdentError("a scheduler address is only used with the dask executor")
        return LocalExecutor(workers, numba_threads)
    if executor == "dask":
        import_distributed()  # fail before any work when the extra is missing
        return DaskExecutor(workers, numba_threads, scheduler)
    raise MillIdentError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
