"""Numba flags from one place (style: stumpy/config.py)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba

#: Options for every serial kernel. cache=True: a second process pays no compilation.
#: Numba checks a cached kernel against its own file only, so every kernel module that inlines
#: helpers of another file calls `drop_stale_cache` at import: an edit of `_plant_kernels.py`
#: then recompiles its users instead of loading a stale kernel.
#: fastmath stays off: every kernel is IEEE-exact in its own operation order, so a particle's
#: cost does not depend on how many threads evaluate the swarm.
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
#: Options for kernels that evaluate a swarm across threads (prange over particles).
JIT_PARALLEL = dict(JIT, parallel=True)
#: Small helpers of the integrator, inlined into their callers at numba-IR level (one
#: compiled body per kernel, no call overhead inside the sub-step loop).
JIT_INLINE = dict(JIT, inline="always")

njit = numba.njit


def drop_stale_cache(module_file: str | Path, inlined: tuple[str | Path, ...]) -> None:
    """Delete the numba cache of ``module_file`` when a file it inlines (``inlined``: paths, or
    names of files beside ``module_file``) has changed.

    The stamp ``__pycache__/<stem>.deps`` beside the cache holds the sha256 of the ``inlined``
    files' bytes; a mismatch deletes ``<stem>.*.nbi``/``.nbc``, and numba recompiles at first
    call. An unwritable cache folder (an installed package) is left alone.
    """
    module = Path(module_file)
    digest = hashlib.sha256()
    for file in inlined:
        digest.update((module.parent / file).read_bytes())  # an absolute path stays itself
    cache = module.parent / "__pycache__"
    stamp = cache / f"{module.stem}.deps"
    try:
        if stamp.is_file() and stamp.read_text() == digest.hexdigest():
            return
        for old in cache.glob(f"{module.stem}.*.nb[ic]"):
            old.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass
