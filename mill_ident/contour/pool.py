"""Running contour cases on a thread pool: the CPUs available, the pool, and a group's noise stream."""

from __future__ import annotations

import os
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np


def available_cpus() -> int:
    """The CPUs this process may use (its affinity on Linux, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def default_workers(n_cases: int) -> int:
    """Threads over ``n_cases`` runs by default: the CPUs available, at most one per run."""
    return min(n_cases, available_cpus())


def map_cases(one, specs: list, workers: int | None) -> list:
    """``[one(s) for s in specs]`` in spec order, on a pool of ``workers`` threads (default:
    `default_workers`; the kernels release the GIL); `suite.run_cases` and `r3_runs.run_r3_cases`."""
    n_workers = workers or default_workers(len(specs))
    if n_workers <= 1:
        return [one(s) for s in specs]
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        return list(pool.map(one, specs))


def group_stream(seed: int, label: str) -> np.random.Generator:
    """The process noise of the runs labelled ``label`` (a group of runs sharing a reference):
    ``SeedSequence(seed, spawn_key=(crc32(label),))``, the same for every run of the group
    (common random numbers) and independent of which other groups ran or in what order."""
    key = zlib.crc32(label.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))
