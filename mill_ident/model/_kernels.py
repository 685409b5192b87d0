"""Numba kernels of the plant (model.md): arrays and scalars in, arrays out. Private.

Plant vector layout (float64, see `simulate.plant_arrays`):

    0 K (mm/(s^2 V))   1 offset (V)   2 P (mm)
    3 a0 (V)  4 a1 (V)  5 v0 (mm/s)  6 a2 (V s/mm)  7 a3 (V, the asymmetry in force)
    8 sigma0 (V/mm)  9 sigma1 (V s/mm)  10 vb (mm/s)

Harmonics come as four arrays (order, a, b, phase); orders are positive integers (stored
as floats). Sample convention of every kernel: row k holds x measured at t_k and the
command u[k] computed from it and held (ZOH) over [t_k, t_k + T).

The integrator (model.md "Integrating the model"; eq. 14-17, 29, 38)
---------------------------------------------------------------------
Each sample is cut into ``substeps`` sub-steps of h = T / substeps. Within a sample the
held command makes the ripple amplitude constant and the axis moves microns, so the ripple
is taken affine in x about x_k: f_r(x) = f_r(x_k) + f_r'(x_k) (x - x_k). One sub-step from
(x, v, z), with v_p the velocity one sub-step earlier (v_p = v at the start of a run):

1. Midpoint velocity predicted by extrapolation: v_m = v + (v - v_p) / 2.
2. At v_m frozen: g = g(v_m), beta = sigma0 |v_m| / g, z_ss = sgn(v_m) g / sigma0
   (sgn(0) = +1), y = beta h. The bristle flow is then exact:
   dz = (z_ss - z)(1 - e^-y),  int z dt = h (z_ss + (z - z_ss) phi1(y)),  phi1 = (1 - e^-y)/y.
3. Friction impulse over the sub-step (eq. 38):
   J(v_m) = sigma0 int z dt + sigma1 dz + (a2 v_m - a3 s(v_m)) h,
   and its slope J' = dJ/dv_m (g' neglected; s' = -1/vb inside the ramp).
4. Velocity by the trapezoidal rule on the impulse linearised about v_m, v_bar = (v + v_new)/2:
   v_new = v + K [(sat(u) - offset - d - f_r(x + h v_m/2)) h - J - J' (v_bar - v_m)],
   solved in closed form. Then x_new = x + h v_bar and z_new = z + dz + (d dz/d v_m)(v_bar - v_m).

Second order in h (the stick-slip kinks aside). On a stuck axis (beta -> 0) step 4 is the
implicit midpoint rule for the bristle spring and damping, stable for any sigma0, sigma1,
a3/vb and h; on a sliding axis the exponential absorbs the stiff bristle rate. The
exponentials are skipped where they do not change a double (series for tiny arguments,
zero beyond e^-50). `mill_ident.model.reference` is an independent plain-Python version of
the same scheme (and a `solve_ivp` one of the continuous model) that the tests compare with.

The swarm kernel `_swarm_sse` runs the same scheme on SIMD lanes, one particle per lane: its
inner loops run across particles without branches, so LLVM vectorises them. There e^-y is a
branch-free polynomial (`_exp_neg_lanes`, within 1 ulp of `math.exp`, clamped at y = 50) and
the ripple's phasor rotates by Taylor series each sample instead of calling sin/cos; its
costs agree with `_open_loop_sse` to ~1e-12 relative. Every lane does the same operations
whatever its block, so costs do not depend on the thread count or the block layout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._jit import JIT, JIT_INLINE, JIT_PARALLEL, njit

N_PLANT = 11
I_K, I_OFFSET, I_P, I_A0, I_A1, I_V0, I_A2, I_A3, I_SIGMA0, I_SIGMA1, I_VB = range(N_PLANT)

#: Position beyond which a free run counts as diverged (mm): its cost is +inf.
DIVERGED_MM = 1e9


@njit(**JIT)
def _ripple(x, u, period, orders, ha, hb, hq):
    """f_r(x, u), V (eq. 16-17 with the 2 pi written out)."""
    acc = 0.0
    w = 2.0 * math.pi * x / period
    for i in range(orders.size):
        acc += (ha[i] * u + hb[i]) * math.sin(orders[i] * w + hq[i])
    return acc


@njit(**JIT_INLINE)
def _ripple_affine(x, u, w, orders, ha, hb, cq, sq):
    """(f_r(x, u) in V, d f_r / dx in V/mm) with w = 2 pi / P; cq, sq = cos, sin of the phases.

    sin(n w x) and cos(n w x) come from the fundamental by complex multiplication, so a
    sample costs one sin and one cos whatever the number of harmonics.
    """
    fr0 = 0.0
    fr1 = 0.0
    if orders.size == 0:
        return fr0, fr1
    th = w * x
    c1 = math.cos(th)
    s1 = math.sin(th)
    cm = 1.0
    sm = 0.0
    m = 0
    for i in range(orders.size):
        n = int(orders[i])
        if n < m:
            cm = 1.0
            sm = 0.0
            m = 0
        while m < n:
            c_next = cm * c1 - sm * s1
            sm = sm * c1 + cm * s1
            cm = c_next
            m += 1
        amp = ha[i] * u + hb[i]
        fr0 += amp * (sm * cq[i] + cm * sq[i])
        fr1 += amp * (cm * cq[i] - sm * sq[i]) * (w * n)
    return fr0, fr1


@njit(**JIT_INLINE)
def _exp_neg(y):
    """e^-y for y >= 0: a series below 1e-3, 0 beyond 50 (both exact to a double's rounding)."""
    if y < 1e-3:
        return 1.0 - y * (1.0 - y * (0.5 - y * (1.0 / 6.0 - y * (1.0 / 24.0 - y * (1.0 / 120.0)))))
    if y > 50.0:
        return 0.0
    return math.exp(-y)


@njit(**JIT_INLINE)
def _constants(plant, h):
    """The plant scalars the sub-step needs, with reciprocals taken once."""
    return (plant[I_K], plant[I_A0], plant[I_A1], 1.0 / plant[I_V0], plant[I_A2], plant[I_A3],
            plant[I_SIGMA0], 1.0 / plant[I_SIGMA0], plant[I_SIGMA1], 1.0 / plant[I_VB], h)


@njit(**JIT_INLINE)
def _substep(x, v, vp, z, drive, fr1, xk, c):
    """One sub-step of the scheme in the module docstring.

    drive = sat(u) - offset - d - f_r(x_k) (V); fr1 = f_r'(x_k) (V/mm); c = `_constants`.
    Returns (x, v, v_previous, z) after the sub-step.
    """
    K, a0, a1, inv_v0, a2, a3, sigma0, inv_sigma0, sigma1, inv_vb, h = c
    vm = v + 0.5 * (v - vp)
    q = vm * inv_v0
    qq = q * q
    if qq < 1e-3:
        gauss = 1.0 - qq * (1.0 - qq * (0.5 - qq * (1.0 / 6.0 - qq * (1.0 / 24.0))))
    elif qq > 50.0:
        gauss = 0.0
    else:
        gauss = math.exp(-qq)
    g = a0 + a1 * gauss
    if vm >= 0.0:
        z_ss = g * inv_sigma0
        dbeta = sigma0 / g  # d beta / d v_m
    else:
        z_ss = -g * inv_sigma0
        dbeta = -sigma0 / g
    y = vm * dbeta * h
    e = _exp_neg(y)
    if y < 1e-2:
        phi1 = 1.0 - y * (0.5 - y * (1.0 / 6.0 - y * (1.0 / 24.0 - y * (1.0 / 120.0 - y * (1.0 / 720.0 - y * (1.0 / 5040.0))))))
        dphi1 = -0.5 + y * (1.0 / 3.0 - y * (1.0 / 8.0 - y * (1.0 / 30.0 - y * (1.0 / 144.0 - y * (1.0 / 840.0)))))
    else:
        inv_y = 1.0 / y
        phi1 = (1.0 - e) * inv_y
        dphi1 = (e * (1.0 + y) - 1.0) * inv_y * inv_y
    gap = z_ss - z
    dz = gap * (1.0 - e)
    int_z = h * (z_ss - gap * phi1)
    ddz = gap * e * h * dbeta  # d dz / d v_m
    s = -vm * inv_vb
    ds = 0.0
    if s <= 0.0:
        s = 0.0
    elif s >= 1.0:
        s = 1.0
    else:
        ds = -inv_vb
    impulse = sigma0 * int_z + sigma1 * dz + (a2 * vm - a3 * s) * h
    slope = -sigma0 * gap * dphi1 * h * h * dbeta + sigma1 * ddz + (a2 - a3 * ds) * h
    x_mid = x + 0.5 * h * vm
    rhs = v + K * ((drive - fr1 * (x_mid - xk)) * h - impulse - slope * (0.5 * v - vm))
    v_new = rhs / (1.0 + 0.5 * K * slope)
    v_bar = 0.5 * (v + v_new)
    return x + h * v_bar, v_new, v, z + dz + ddz * (v_bar - vm)


@njit(**JIT_INLINE)
def _sample(x, v, vp, z, u, dist, offset, substeps, c, w, orders, ha, hb, cq, sq):
    """Integrate one sample of held (saturated) command u (V) and disturbance dist (V)."""
    fr0, fr1 = _ripple_affine(x, u, w, orders, ha, hb, cq, sq)
    drive = u - offset - dist - fr0
    xk = x
    for _ in range(substeps):
        x, v, vp, z = _substep(x, v, vp, z, drive, fr1, xk, c)
    return x, v, vp, z


@njit(**JIT_INLINE)
def _saturate(u, limit):
    if u > limit:
        return limit
    if u < -limit:
        return -limit
    return u


@njit(**JIT)
def _open_loop(u, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, dist, x_out, v_out):
    """Free-run the plant on a logged command u (V); fill x_out (mm), v_out (mm/s).

    Returns the state (x, v, z) after the last sample.
    """
    c = _constants(plant, dt / substeps)
    w = 2.0 * math.pi / plant[I_P]
    offset = plant[I_OFFSET]
    cq = np.cos(hq)
    sq = np.sin(hq)
    x, v, vp, z = x0, v0, v0, z0
    for k in range(u.size):
        x_out[k] = x
        v_out[k] = v
        uk = _saturate(u[k], 10.0)
        x, v, vp, z = _sample(x, v, vp, z, uk, dist[k], offset, substeps, c, w, orders, ha, hb, cq, sq)
    return x, v, z


@njit(**JIT)
def _open_loop_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0):
    """Sum of squared position errors (mm^2) of a free run against x_meas (eq. 33); +inf if it diverges."""
    c = _constants(plant, dt / substeps)
    w = 2.0 * math.pi / plant[I_P]
    offset = plant[I_OFFSET]
    cq = np.cos(hq)
    sq = np.sin(hq)
    x, v, vp, z = x0, v0, v0, z0
    sse = 0.0
    for k in range(u.size):
        err = x - x_meas[k]
        sse += err * err
        uk = _saturate(u[k], 10.0)
        x, v, vp, z = _sample(x, v, vp, z, uk, 0.0, offset, substeps, c, w, orders, ha, hb, cq, sq)
        if not (abs(x) < DIVERGED_MM):
            return np.inf
    return sse


# --- the swarm on SIMD lanes -------------------------------------------------------------------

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
    """`_substep` on every lane: st (4, nl) = x, v, v_previous, z; par (10, nl) = K, a0, a1,
    1/v0, a2, a3, sigma0, 1/sigma0, sigma1, 1/vb; smp (3, nl) = drive, f_r', x_k."""
    for j in range(nl):
        x = st[0, j]
        v = st[1, j]
        z = st[3, j]
        K = par[0, j]
        sigma0 = par[6, j]
        sigma1 = par[8, j]
        inv_vb = par[9, j]
        vm = v + 0.5 * (v - st[2, j])
        q = vm * par[3, j]
        qq = q * q
        gauss_series = 1.0 - qq * (1.0 - qq * (0.5 - qq * (1.0 / 6.0 - qq * (1.0 / 24.0))))
        gauss_exp = _exp_neg_lanes(qq)
        gauss = gauss_series if qq < 1e-3 else gauss_exp
        g = par[1, j] + par[2, j] * gauss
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
        a2 = par[4, j]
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
def _block_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, cq, sq, x0, v0, z0, positions, index,
               first, count, lanes, out):
    """Eq. 33 for particles first .. first+count-1 on ``lanes`` >= count SIMD lanes (padding lanes
    repeat the last particle and are dropped); writes out[first:first+count]."""
    nl = lanes
    h = dt / substeps
    w = 2.0 * math.pi / plant[I_P]
    offset = plant[I_OFFSET]
    st = np.empty((4, nl))
    par = np.empty((10, nl))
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
        uk = _saturate(u[k], 10.0)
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
def _swarm_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, positions, index):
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
        _block_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, cq, sq, x0, v0, z0, positions, index,
                   first, count, lanes, out)
    return out


@njit(**JIT_PARALLEL)
def _swarm_open_loop(u, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, positions, index, x_out):
    """Free runs of every particle's plant (as `_swarm_sse`): x_out (m, n) in mm."""
    m = positions.shape[0]
    dist = np.zeros(u.size)
    for p in prange(m):
        pl = plant.copy()
        for j in range(index.size):
            pl[index[j]] = positions[p, j]
        v_tmp = np.empty(u.size)
        _open_loop(u, dt, substeps, pl, orders, ha, hb, hq, x0, v0, z0, dist, x_out[p], v_tmp)


@njit(**JIT)
def _feedforward(x, v_est, u_fb, comp, corders, cha, chb, chq):
    """Model feedforward (V): ripple + static friction + offset, solved for the ripple's
    dependence on the total command u = u_fb + u_ff (the amplitude is linear in u).

    comp = [P, a0, a1, v0, a2, a3, vb, offset].
    """
    period = comp[0]
    w = 2.0 * math.pi * x / period
    sa = 0.0
    sb = 0.0
    for i in range(corders.size):
        sn = math.sin(corders[i] * w + chq[i])
        sa += cha[i] * sn
        sb += chb[i] * sn
    q = v_est / comp[3]
    g = comp[1] + comp[2] * math.exp(-q * q)
    if v_est > 0.0:
        f = g
    elif v_est < 0.0:
        f = -g
    else:
        f = 0.0
    s = -v_est / comp[6]
    if s < 0.0:
        s = 0.0
    elif s > 1.0:
        s = 1.0
    f += comp[4] * v_est - comp[5] * s
    denom = 1.0 - sa
    if denom < 0.2:
        denom = 0.2
    u_total = (u_fb + f + comp[7] + sb) / denom
    return u_total - u_fb


@njit(**JIT)
def _closed_loop(dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0,
                 ctrl, kp, ki, kd, kv, r, u_open, comp_on, ff_mode, u_ff_given,
                 comp, corders, cha, chb, chq,
                 encoder_res, meas_noise, dac_lsb, u_sat, dist,
                 x_meas_out, u_out, u_ff_out, x_out, v_out):
    """A run as a rig executes it, one controller update per sample (ZOH).

    ctrl: 0 none, 1 p, 2 pi, 3 pd, 4 pid, 5 pv (campaign-format.md). u = u_open + u_fb + u_ff.
    ff_mode: 0 none, 1 the given u_ff_given where comp_on, 2 the model `comp` where comp_on.
    encoder_res mm (0: none), meas_noise mm per sample added before quantisation,
    dac_lsb V (0: none), u_sat V, dist V per sample (process disturbance).
    """
    n = r.size
    c = _constants(plant, dt / substeps)
    w = 2.0 * math.pi / plant[I_P]
    offset = plant[I_OFFSET]
    cq = np.cos(hq)
    sq = np.sin(hq)
    x, v, vp, z = x0, v0, v0, z0
    integ = 0.0
    e_prev = 0.0
    xm_prev = 0.0
    for k in range(n):
        xm = x + meas_noise[k]
        if encoder_res > 0.0:
            xm = math.floor(xm / encoder_res + 0.5) * encoder_res
        if k == 0:
            xm_prev = xm
        e = r[k] - xm
        if k == 0:
            e_prev = e
        v_est = (xm - xm_prev) / dt
        u_fb = 0.0
        if ctrl == 1:
            u_fb = kp * e
        elif ctrl == 2:
            integ += e * dt
            u_fb = kp * e + ki * integ
        elif ctrl == 3:
            u_fb = kp * e + kd * (e - e_prev) / dt
        elif ctrl == 4:
            integ += e * dt
            u_fb = kp * e + ki * integ + kd * (e - e_prev) / dt
        elif ctrl == 5:
            u_fb = kv * (kp * e - v_est)
        u_fb += u_open[k]
        u_ff = 0.0
        if comp_on[k]:
            if ff_mode == 1:
                u_ff = u_ff_given[k]
            elif ff_mode == 2:
                u_ff = _feedforward(xm, v_est, u_fb, comp, corders, cha, chb, chq)
        u = u_fb + u_ff
        if dac_lsb > 0.0:
            u = math.floor(u / dac_lsb + 0.5) * dac_lsb
        u = _saturate(u, u_sat)
        x_meas_out[k] = xm
        u_out[k] = u
        u_ff_out[k] = u_ff
        x_out[k] = x
        v_out[k] = v
        x, v, vp, z = _sample(x, v, vp, z, u, dist[k], offset, substeps, c, w, orders, ha, hb, cq, sq)
        e_prev = e
        xm_prev = xm
    return x, v, z
