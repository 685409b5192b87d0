"""Numba flags from one place (style: stumpy/config.py)."""

from __future__ import annotations

import numba

#: Options for every serial kernel. cache=True: a second process pays no compilation.
#: Numba checks a cached kernel against its own file only: after editing `_plant_kernels.py`
#: (whose helpers the other kernel files inline), touch those files or delete the
#: ``__pycache__/*.nbi``/``*.nbc`` files, or a stale compiled kernel is loaded.
#: fastmath stays off: every kernel is IEEE-exact in its own operation order, so a particle's
#: cost does not depend on how many threads evaluate the swarm.
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
#: Options for kernels that evaluate a swarm across threads (prange over particles).
JIT_PARALLEL = dict(JIT, parallel=True)
#: Small helpers of the integrator, inlined into their callers at numba-IR level (one
#: compiled body per kernel, no call overhead inside the sub-step loop).
JIT_INLINE = dict(JIT, inline="always")

njit = numba.njit
