"""The swarm's eq. 33 on SIMD lanes (dynamic stage): one particle per lane, threads over blocks. Private.

`_swarm_sse` runs the scheme of `_plant_kernels` on SIMD lanes, one particle per lane: its
inner loops run across particles without branches, so LLVM vectorises them. There e^-y is a
branch-free polynomial (`_exp_neg_lanes`, within 1 ulp of `math.exp`, clamped at y = 50) and
the ripple's phasor rotates by Taylor series each sample instead of calling sin/cos; its
costs agree with `_open_loop_kernels._open_loop_sse` to ~1e-12 relative. Every lane does the
same operations whatever its block, so costs do not depend on the thread count or the block
layout.

`swarm.open_loop_costs` is the public wrapper; the tests compare it with single free runs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._jit import JIT, JIT_INLINE, JIT_PARALLEL, drop_stale_cache, njit
from ._plant_kernels import (I_A0, I_A1, I_A2, I_A3, I_DELTA, I_K, I_OFFSET, I_P, I_SIGMA0, I_SIGMA1, I_V0,
                             I_VB, _negative_direction, _saturate)

# helpers of these files are inlined here: numba's cache must follow them (`_jit.drop_stale_cache`)
drop_stale_cache(__file__, ("_plant_kernels.py", "_jit.py"))

_LN2_INV = 1.0 / math.log(2.0)
_LN2_HI = 6.93147180369123816490e-01  # ln 2 split so that k * _LN2_HI is exact for k < 2^20
_LN2_LO = 1.90821492927058770002e-10
_POW2_NEG = np.array([2.0 ** -k for k in range(80)])
#: Lanes per SIMD block are padded to a multiple of this (AVX2 holds 4 doubles); a block
#: needs at least MIN_BLOCK_LANES lanes before LLVM's vector loop takes over.
LANE_MULTIPLE = 4
MIN_BLOCK_LANES = 8


@njit(**JIT_INLINE)
def _exp_neg_lanes(y):
    """e^-y for y >= 0 without branches: y = k ln2 + r, |r| <= ln2/2, Taylor to r^13; y clamped at 50."""
    y = min(y, 50.0)
    k = math.floor(y * _LN2_INV + 0.5)
    t = (k * _LN2_HI - y) + k * _LN2_LO
    p = 1.0 / 6227020800.0
    p = p * t + 1.0 / 479001600.0
    p = p * t + 1.0 / 39916800.0
    p = p * t + 1.0 / 3628800.0
    p = p * t + 1.0 / 362880.0
    p = p * t + 1.0 / 40320.0
    p = p * t + 1.0 / 5040.0
    p = p * t + 1.0 / 720.0
    p = p * t + 1.0 / 120.0
    p = p * t + 1.0 / 24.0
    p = p * t + 1.0 / 6.0
    p = p * t + 0.5
    p = p * t + 1.0
    p = p * t + 1.0
    return p * _POW2_NEG[int(k)]


@njit(**JIT_INLINE)
def _substep_lanes(st, par, smp, h, nl):
    """`_substep` on every lane: st (4, nl) = x, v, v_previous, z; par (15, nl) = K, a0, a1,
    1/v0, a2, a3, sigma0, 1/sigma0, sigma1, 1/vb, a0_neg, a1_neg, 1/v0_neg, a2_neg, delta;
    smp (3, nl) = drive, f_r', x_k."""
    for j in range(nl):
        x = st[0, j]
        v = st[1, j]
        z = st[3, j]
        K = par[0, j]
        sigma0 = par[6, j]
        sigma1 = par[8, j]
        inv_vb = par[9, j]
        vm = v + 0.5 * (v - st[2, j])
        neg = vm < 0.0  # the negative direction's own terms (the same values in model.md's map)
        q = vm * (par[12, j] if neg else par[3, j])
        delta = par[14, j]
        qq = q * q if delta == 2.0 else abs(q) ** delta
        gauss_series = 1.0 - qq * (1.0 - qq * (0.5 - qq * (1.0 / 6.0 - qq * (1.0 / 24.0))))
        gauss_exp = _exp_neg_lanes(qq)
        gauss = gauss_series if qq < 1e-3 else gauss_exp
        g = (par[10, j] + par[11, j] * gauss) if neg else (par[1, j] + par[2, j] * gauss)
        sign = 1.0 if vm >= 0.0 else -1.0
        z_ss = sign * g * par[7, j]
        dbeta = sign * sigma0 / g
        y = vm * dbeta * h
        e = _exp_neg_lanes(y)
        phi1_series = 1.0 - y * (0.5 - y * (1.0 / 6.0 - y * (1.0 / 24.0 - y * (1.0 / 120.0 - y * (1.0 / 720.0 - y * (1.0 / 5040.0))))))
        dphi1_series = -0.5 + y * (1.0 / 3.0 - y * (1.0 / 8.0 - y * (1.0 / 30.0 - y * (1.0 / 144.0 - y * (1.0 / 840.0)))))
        inv_y = 1.0 / max(y, 1e-2)
        small = y < 1e-2
        phi1 = phi1_series if small else (1.0 - e) * inv_y
        dphi1 = dphi1_series if small else (e * (1.0 + y) - 1.0) * inv_y * inv_y
        gap = z_ss - z
        dz = gap * (1.0 - e)
        int_z = h * (z_ss - gap * phi1)
        ddz = gap * e * h * dbeta
        ramp = -vm * inv_vb
        s = min(max(ramp, 0.0), 1.0)
        ds = -inv_vb if (ramp > 0.0 and ramp < 1.0) else 0.0
        a2 = par[13, j] if neg else par[4, j]
        a3 = par[5, j]
        impulse = sigma0 * int_z + sigma1 * dz + (a2 * vm - a3 * s) * h
        slope = -sigma0 * gap * dphi1 * h * h * dbeta + sigma1 * ddz + (a2 - a3 * ds) * h
        x_mid = x + 0.5 * h * vm
        rhs = v + K * ((smp[0, j] - smp[1, j] * (x_mid - smp[2, j])) * h - impulse - slope * (0.5 * v - vm))
        v_new = rhs / (1.0 + 0.5 * K * slope)
        v_bar = 0.5 * (v + v_new)
        st[0, j] = x + h * v_bar
        st[1, j] = v_new
        st[2, j] = v
        st[3, j] = z + dz + ddz * (v_bar - vm)


@njit(**JIT)
def _block_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, cq, sq, x0, v0, z0, u_sat, positions, index,
               first, count, lanes, out):
    """Eq. 33 for particles first .. first+count-1 on ``lanes`` >= count SIMD lanes (padding lanes
    repeat the last particle and are dropped); writes out[first:first+count]."""
    nl = lanes
    h = dt / substeps
    w = 2.0 * math.pi / plant[I_P]
    offset = plant[I_OFFSET]
    st = np.empty((4, nl))
    par = np.empty((15, nl))
    smp = np.empty((3, nl))
    ph = np.empty((4, nl))  # cos, sin of w x; cos, sin of n w x
    sse = np.zeros(nl)
    pl = plant.copy()
    for j in range(nl):
        p = first + min(j, count - 1)
        for i in range(index.size):
            pl[index[i]] = positions[p, i]
        par[0, j] = pl[I_K]
        par[1, j] = pl[I_A0]
        par[2, j] = pl[I_A1]
        par[3, j] = 1.0 / pl[I_V0]
        par[4, j] = pl[I_A2]
        par[5, j] = pl[I_A3]
        par[6, j] = pl[I_SIGMA0]
        par[7, j] = 1.0 / pl[I_SIGMA0]
        par[8, j] = pl[I_SIGMA1]
        par[9, j] = 1.0 / pl[I_VB]
        a0n, a1n, v0n, a2n = _negative_direction(pl)
        par[10, j] = a0n
        par[11, j] = a1n
        par[12, j] = 1.0 / v0n
        par[13, j] = a2n
        par[14, j] = pl[I_DELTA]
        st[0, j] = x0
        st[1, j] = v0
        st[2, j] = v0
        st[3, j] = z0
        ph[0, j] = math.cos(w * x0)
        ph[1, j] = math.sin(w * x0)
    nh = orders.size
    max_order = 0
    for i in range(nh):
        max_order = max(max_order, int(orders[i]))
    for k in range(u.size):
        uk = _saturate(u[k], u_sat)
        xm = x_meas[k]
        drive0 = uk - offset
        for j in range(nl):
            x = st[0, j]
            err = x - xm
            sse[j] += err * err
            smp[0, j] = drive0
            smp[1, j] = 0.0
            smp[2, j] = x
            ph[2, j] = ph[0, j]  # cos, sin of n w x for n = 1
            ph[3, j] = ph[1, j]
        for n in range(1, max_order + 1):  # the ripple (eq. 16-17): harmonics by complex powers
            first_i = -1
            for i in range(nh):
                if int(orders[i]) == n:
                    first_i = i
                    break
            if first_i < 0:
                if n > 1:
                    for j in range(nl):
                        c_next = ph[2, j] * ph[0, j] - ph[3, j] * ph[1, j]
                        ph[3, j] = ph[3, j] * ph[0, j] + ph[2, j] * ph[1, j]
                        ph[2, j] = c_next
                continue
            for i in range(first_i, nh):
                if int(orders[i]) != n:
                    continue
                amp = ha[i] * uk + hb[i]
                ci = cq[i]
                si = sq[i]
                amp_slope = amp * w * n
                if i == first_i and n > 1:  # step the power and add the harmonic in one pass
                    for j in range(nl):
                        c_n = ph[2, j] * ph[0, j] - ph[3, j] * ph[1, j]
                        s_n = ph[3, j] * ph[0, j] + ph[2, j] * ph[1, j]
                        ph[2, j] = c_n
                        ph[3, j] = s_n
                        smp[0, j] -= amp * (s_n * ci + c_n * si)
                        smp[1, j] += amp_slope * (c_n * ci - s_n * si)
                else:
                    for j in range(nl):
                        smp[0, j] -= amp * (ph[3, j] * ci + ph[2, j] * si)
                        smp[1, j] += amp_slope * (ph[2, j] * ci - ph[3, j] * si)
        for _ in range(substeps):
            _substep_lanes(st, par, smp, h, nl)
        far = 0
        for j in range(nl):  # rotate the fundamental's phasor by d = w (x_new - x_k)
            d = w * (st[0, j] - smp[2, j])
            far += 1 if abs(d) > 0.2 else 0
            d2 = d * d
            sn = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0) * (
                1.0 - d2 * (1.0 / 72.0) * (1.0 - d2 * (1.0 / 110.0) * (1.0 - d2 * (1.0 / 156.0)))))))
            cs = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0) * (
                1.0 - d2 * (1.0 / 90.0) * (1.0 - d2 * (1.0 / 132.0) * (1.0 - d2 * (1.0 / 182.0)))))))
            c_new = ph[0, j] * cs - ph[1, j] * sn
            s_new = ph[1, j] * cs + ph[0, j] * sn
            norm = 1.5 - 0.5 * (c_new * c_new + s_new * s_new)
            ph[0, j] = c_new * norm
            ph[1, j] = s_new * norm
        if far > 0:  # a lane moved more than 0.2 rad of the fundamental in one sample: exact phasors
            for j in range(nl):
                ph[0, j] = math.cos(w * st[0, j])
                ph[1, j] = math.sin(w * st[0, j])
    for j in range(count):
        out[first + j] = sse[j] if math.isfinite(sse[j]) else np.inf


@njit(**JIT_PARALLEL)
def _swarm_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, u_sat, positions, index):
    """Eq. 33 for every particle: positions (m, d) overwrite plant[index[j]]; +inf where a run fails.

    The swarm is cut into m // MIN_BLOCK_LANES blocks (at least one; 20 particles: two of
    10), each padded to a multiple of LANE_MULTIPLE lanes and run on one thread (prange). The
    layout depends on m only, and lanes are independent, so the costs do not depend on the
    number of threads.
    """
    m = positions.shape[0]
    out = np.empty(m)
    if m == 0:
        return out
    blocks = max(1, m // MIN_BLOCK_LANES)
    per_block = (m + blocks - 1) // blocks
    blocks = (m + per_block - 1) // per_block
    lanes = ((per_block + LANE_MULTIPLE - 1) // LANE_MULTIPLE) * LANE_MULTIPLE
    cq = np.cos(hq)
    sq = np.sin(hq)
    for b in prange(blocks):
        first = b * per_block
        count = min(per_block, m - first)
        _block_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, cq, sq, x0, v0, z0, u_sat, positions, index,
                   first, count, lanes, out)
    return out
