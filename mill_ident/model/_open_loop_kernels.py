"""Free runs of the plant on a logged command (eq. 14, 38) and their position cost (eq. 33). Private.

The scheme and the plant layout are in `_plant_kernels`; `simulate.simulate_open_loop` and
`swarm.open_loop_sse` are the public wrappers, `reference.open_loop` the plain-Python twin.
"""

from __future__ import annotations

import numpy as np

from ._jit import JIT, drop_stale_cache, njit
from ._plant_kernels import _prepare, _sample, _saturate

# helpers of these files are inlined here: numba's cache must follow them (`_jit.drop_stale_cache`)
drop_stale_cache(__file__, ("_plant_kernels.py", "_jit.py"))

#: Position beyond which a free run counts as diverged (mm): its cost is +inf.
DIVERGED_MM = 1e9


@njit(**JIT)
def _open_loop(u, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, u_sat, dist, x_out, v_out):
    """Free-run the plant on a logged command u (V), saturated at +-u_sat (V), under the process
    disturbance dist (V per sample); fill x_out (mm), v_out (mm/s).

    Returns the state (x, v, z) after the last sample.
    """
    c, w, offset, cq, sq = _prepare(plant, hq, dt, substeps)
    x, v, vp, z = x0, v0, v0, z0
    for k in range(u.size):
        x_out[k] = x
        v_out[k] = v
        uk = _saturate(u[k], u_sat)
        x, v, vp, z = _sample(x, v, vp, z, uk, dist[k], offset, substeps, c, w, orders, ha, hb, cq, sq)
    return x, v, z


@njit(**JIT)
def _open_loop_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, u_sat):
    """Sum of squared position errors (mm^2) of a free run against x_meas (eq. 33); +inf if it diverges."""
    c, w, offset, cq, sq = _prepare(plant, hq, dt, substeps)
    x, v, vp, z = x0, v0, v0, z0
    sse = 0.0
    for k in range(u.size):
        err = x - x_meas[k]
        sse += err * err
        uk = _saturate(u[k], u_sat)
        x, v, vp, z = _sample(x, v, vp, z, uk, 0.0, offset, substeps, c, w, orders, ha, hb, cq, sq)
        if not (abs(x) < DIVERGED_MM):
            return np.inf
    return sse
