"""Numba flags from one place (style: stumpy/config.py)."""

from __future__ import annotations

import numba

#: Options for every serial kernel. cache=True: a second process pays no compilation.
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
#: Options for kernels that evaluate a swarm across threads (prange over particles).
JIT_PARALLEL = dict(JIT, parallel=True)

njit = numba.njit
