"""Numba kernels of the plant (model.md): arrays and scalars in, arrays out. Private.

Plant vector layout (float64, see `plant_vector`):

    0 K (mm/(s^2 V))   1 offset (V)   2 P (mm)
    3 a0 (V)  4 a1 (V)  5 v0 (mm/s)  6 a2 (V s/mm)  7 a3 (V, the asymmetry in force)
    8 sigma0 (V/mm)  9 sigma1 (V s/mm)  10 vb (mm/s)

Harmonics come as four arrays (order, a, b, phase). Sample convention of every kernel:
row k holds x measured at t_k and the command u[k] computed from it and held (ZOH)
over [t_k, t_k + T). Each sample is integrated in ``substeps`` equal sub-steps with the
exact bristle update at frozen v and a symplectic Euler step for x, v.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._jit import JIT, JIT_PARALLEL, njit

N_PLANT = 11
I_K, I_OFFSET, I_P, I_A0, I_A1, I_V0, I_A2, I_A3, I_SIGMA0, I_SIGMA1, I_VB = range(N_PLANT)


@njit(**JIT)
def _ripple(x, u, period, orders, ha, hb, hq):
    """f_r(x, u), V (eq. 16-17 with the 2 pi written out)."""
    acc = 0.0
    w = 2.0 * math.pi * x / period
    for i in range(orders.size):
        acc += (ha[i] * u + hb[i]) * math.sin(orders[i] * w + hq[i])
    return acc


@njit(**JIT)
def _advance(x, v, z, u, dist, h, substeps, plant, fr):
    """Integrate one sample of held control ``u`` (V, saturated) and ripple ``fr`` (V).

    Returns the new (x, v, z). The bristle state is updated exactly over each sub-step
    at frozen v (model.md): z <- z_ss + (z - z_ss) exp(-sigma0 |v| h / g(v)).
    """
    K = plant[I_K]
    a0 = plant[I_A0]
    a1 = plant[I_A1]
    inv_v0 = 1.0 / plant[I_V0]
    a2 = plant[I_A2]
    a3 = plant[I_A3]
    sigma0 = plant[I_SIGMA0]
    sigma1 = plant[I_SIGMA1]
    inv_vb = 1.0 / plant[I_VB]
    inv_h = 1.0 / h
    drive = u - fr - plant[I_OFFSET] - dist
    for _ in range(substeps):
        av = abs(v)
        if av > 0.0:
            q = v * inv_v0
            g = a0 + a1 * math.exp(-q * q)
            z_ss = g / sigma0 if v > 0.0 else -g / sigma0
            z_new = z_ss + (z - z_ss) * math.exp(-sigma0 * av * h / g)
        else:
            z_new = z
        dzdt = (z_new - z) * inv_h
        s = -v * inv_vb
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
        friction = sigma0 * z_new + sigma1 * dzdt + a2 * v - a3 * s
        v_new = v + K * (drive - friction) * h
        x = x + v_new * h
        v = v_new
        z = z_new
    return x, v, z


@njit(**JIT)
def _open_loop(u, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, dist, x_out, v_out):
    """Free-run the plant on a logged command u (V); fill x_out (mm), v_out (mm/s)."""
    h = dt / substeps
    x, v, z = x0, v0, z0
    n = u.size
    for k in range(n):
        x_out[k] = x
        v_out[k] = v
        uk = u[k]
        if uk > 10.0:
            uk = 10.0
        elif uk < -10.0:
            uk = -10.0
        fr = _ripple(x, uk, plant[I_P], orders, ha, hb, hq)
        x, v, z = _advance(x, v, z, uk, dist[k], h, substeps, plant, fr)
    return x, v, z


@njit(**JIT)
def _open_loop_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0):
    """Sum of squared position errors (mm^2) of a free run against x_meas (eq. 33)."""
    h = dt / substeps
    x, v, z = x0, v0, z0
    sse = 0.0
    for k in range(u.size):
        e = x - x_meas[k]
        sse += e * e
        uk = u[k]
        if uk > 10.0:
            uk = 10.0
        elif uk < -10.0:
            uk = -10.0
        fr = _ripple(x, uk, plant[I_P], orders, ha, hb, hq)
        x, v, z = _advance(x, v, z, uk, 0.0, h, substeps, plant, fr)
        if not (abs(x) < 1e12):
            return np.inf
    return sse


@njit(**JIT_PARALLEL)
def _swarm_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0, v0, z0, positions, index):
    """Eq. 33 for every particle: positions (m, d) overwrite plant[index[j]].

    Each particle is simulated independently, so the result does not depend on the
    number of threads.
    """
    m = positions.shape[0]
    out = np.empty(m)
    for p in prange(m):
        pl = plant.copy()
        for j in range(index.size):
            pl[index[j]] = positions[p, j]
        out[p] = _open_loop_sse(u, x_meas, dt, substeps, pl, orders, ha, hb, hq, x0, v0, z0)
    return out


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
    h = dt / substeps
    x, v, z = x0, v0, z0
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
        if u > u_sat:
            u = u_sat
        elif u < -u_sat:
            u = -u_sat
        x_meas_out[k] = xm
        u_out[k] = u
        u_ff_out[k] = u_ff
        x_out[k] = x
        v_out[k] = v
        fr = _ripple(x, u, plant[I_P], orders, ha, hb, hq)
        x, v, z = _advance(x, v, z, u, dist[k], h, substeps, plant, fr)
        e_prev = e
        xm_prev = xm
    return x, v, z
