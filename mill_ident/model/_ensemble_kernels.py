"""Closed-loop ensembles (particle x noise member) on the scheme of `_plant_kernels`. Private.

`_closed_loop_ensemble` runs P x M independent closed loops in one parallel kernel: pair
(p, m) has particle p's values in the plant slots ``index`` and member m's process disturbance
``noise_std * noise[m]``. No feedforward, no open-loop command, no measurement noise.

Each pair does exactly the operations of `_closed_loop_kernels._closed_loop` (the same inline
encoder, controller law and DAC helpers, `_ripple_affine` and `_substep` in `_sample`'s order),
so a member is bit for bit the run `simulate.simulate_closed_loop` gives for the same plant and
disturbance. The pairs run ``LANES`` at a time in lock step, one sub-step of every lane after
the other: the sub-step is one long chain of dependent operations, and independent chains side
by side let the processor overlap them (1.4x on the presliding run). A lane's arithmetic does
not depend on its neighbours, so results do not depend on the blocking or the thread count.

`ensemble.closed_loop_ensemble` is the public wrapper.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._closed_loop_kernels import _drive_command, _encoder, _feedback
from ._jit import JIT_PARALLEL, drop_stale_cache, njit
from ._plant_kernels import I_OFFSET, I_P, N_CONSTANTS, _constants, _ripple_affine, _substep

# helpers of these files are inlined here: numba's cache must follow them (`_jit.drop_stale_cache`)
drop_stale_cache(__file__, ("_plant_kernels.py", "_closed_loop_kernels.py", "_jit.py"))

#: Pairs integrated side by side in one block (2 and 4 gave the same speed, 1 is 1.4x slower).
LANES = 2
_N_CONSTANTS = N_CONSTANTS  # the length of `_plant_kernels._constants`


@njit(**JIT_PARALLEL)
def _closed_loop_ensemble(dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, ctrl, kp, ki, kd, kv, r,
                          encoder_res, dac_lsb, u_sat, positions, index, noise, noise_std, u_out, xm_out):
    """Fill u_out, xm_out (P, M, n): pair (p, m) = plant with plant[index] = positions[p] under the
    disturbance noise_std * noise[m] (V per sample); everything else as `_closed_loop`."""
    n = r.size
    n_members = noise.shape[0]
    n_pairs = positions.shape[0] * n_members
    n_blocks = (n_pairs + LANES - 1) // LANES
    cq = np.cos(hq)
    sq = np.sin(hq)
    for block in prange(n_blocks):
        first = block * LANES
        nl = min(LANES, n_pairs - first)
        particle = np.empty(nl, dtype=np.int64)
        member = np.empty(nl, dtype=np.int64)
        cons = np.empty((nl, _N_CONSTANTS))
        w = np.empty(nl)
        offset = np.empty(nl)
        for j in range(nl):
            p = (first + j) // n_members
            particle[j] = p
            member[j] = first + j - p * n_members
            pl = plant.copy()
            for i in range(index.size):
                pl[index[i]] = positions[p, i]
            # as `_prepare` (the harmonics' phases are no plant slot: cq, sq are common)
            c = _constants(pl, dt / substeps)
            w[j] = 2.0 * math.pi / pl[I_P]
            offset[j] = pl[I_OFFSET]
            for i in range(_N_CONSTANTS):
                cons[j, i] = c[i]
        x = np.full(nl, x0)
        v = np.full(nl, v0)
        vp = np.full(nl, v0)
        z = np.full(nl, z0)
        integ = np.zeros(nl)
        e_prev = np.zeros(nl)
        xm_prev = np.zeros(nl)
        drive = np.empty(nl)
        fr1 = np.empty(nl)
        xk = np.empty(nl)
        for k in range(n):
            for j in range(nl):
                xm = _encoder(x[j] + 0.0, encoder_res)
                if k == 0:
                    xm_prev[j] = xm
                e = r[k] - xm
                if k == 0:
                    e_prev[j] = e
                v_est = (xm - xm_prev[j]) / dt
                u_fb, integ[j] = _feedback(ctrl, kp, ki, kd, kv, e, e_prev[j], integ[j], v_est, dt)
                u_fb += 0.0
                u = _drive_command(u_fb + 0.0, dac_lsb, u_sat)
                xm_out[particle[j], member[j], k] = xm
                u_out[particle[j], member[j], k] = u
                # `_sample`: the ripple at x_k, then the sub-steps under the held drive
                fr0, fr1[j] = _ripple_affine(x[j], u, w[j], orders, ha, hb, cq, sq)
                drive[j] = u - offset[j] - noise_std * noise[member[j], k] - fr0
                xk[j] = x[j]
                e_prev[j] = e
                xm_prev[j] = xm
            for _ in range(substeps):
                for j in range(nl):
                    c = (cons[j, 0], cons[j, 1], cons[j, 2], cons[j, 3], cons[j, 4], cons[j, 5], cons[j, 6],
                         cons[j, 7], cons[j, 8], cons[j, 9], cons[j, 10], cons[j, 11], cons[j, 12],
                         cons[j, 13], cons[j, 14], cons[j, 15])
                    x[j], v[j], vp[j], z[j] = _substep(x[j], v[j], vp[j], z[j], drive[j], fr1[j], xk[j], c)
