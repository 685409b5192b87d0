"""Blocks shared by the contour kernels (private; `_contour_sim_kernels`, `r3_simulate`).

`plant_step`: one held sample of one axis's plant (`model.blocks.sample`: model.md eq. 14-17,
29, 38) on the kernels' per-axis state arrays; inlined at numba-IR level (`model._jit.JIT_INLINE`).

`drop_stale_cache`: numba checks a cached kernel against its own file only (see `model._jit`):
an edit of `model._plant_kernels` (or `_closed_loop_kernels`, `_jit`), or of this module's
`plant_step`, all inlined into the contour kernels, would otherwise leave a stale compiled loop
(a wrong plant-vector layout); `model._jit.drop_stale_cache` against those files.
"""

from __future__ import annotations

from pathlib import Path

from ..model._jit import JIT_INLINE, njit
from ..model._jit import drop_stale_cache as _drop_stale_cache
from ..model.blocks import KERNEL_FILES
from ..model.blocks import sample as _sample

#: The files inlined into a contour kernel: the plant's and rig's blocks and this module.
INLINED_FILES = (*KERNEL_FILES, Path(__file__))


@njit(**JIT_INLINE)
def plant_step(x, v, vp, z, i, u, dist, consts, substeps, orders, ha, hb):
    """Advance axis ``i`` of the state arrays x (mm), v, vp (mm/s), z (bristle, mm) over one held
    sample under the command u (V) and disturbance dist (V, eq. 14's d).

    consts: that axis's `model.blocks.prepare` tuple (c, w, offset, cq, sq); orders, ha, hb (axes, H):
    the harmonics of every axis (row i is used).
    """
    c, w, off, cq, sq = consts
    x[i], v[i], vp[i], z[i] = _sample(x[i], v[i], vp[i], z[i], u, dist, off, substeps, c, w, orders[i], ha[i], hb[i],
                                      cq, sq)


def drop_stale_cache(module_file: str | Path) -> None:
    """`model._jit.drop_stale_cache` of ``module_file`` against `INLINED_FILES`."""
    _drop_stale_cache(module_file, INLINED_FILES)
