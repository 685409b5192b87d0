"""Kernels and helpers of `presliding_estimators.py` (experiments only; not part of mill_ident).

Everything here is self-contained on purpose: the study must not depend on private kernels
that other work may move. The plant integrator is a transcription of the scheme documented
in ``mill_ident/model/_kernels.py`` (second-order, exact bristle flow at the frozen midpoint
velocity, linearly implicit trapezoidal velocity update, ripple affine in x within a sample),
so a noise-free replay here equals ``simulate_closed_loop`` to rounding (checked by the study).

Units: x mm, v mm/s, z mm, u and every force V, t s (docs/model.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")

# plant vector layout (same as the workbench's kernels)
N_PLANT = 11
I_K, I_OFFSET, I_P, I_A0, I_A1, I_V0, I_A2, I_A3, I_SIGMA0, I_SIGMA1, I_VB = range(N_PLANT)


def plant_vector(params) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(plant, orders, a, b, phase) of a `mill_ident.model.params.Params` with friction and motor."""
    fr, mo = params.friction, params.motor
    p = np.zeros(N_PLANT)
    p[I_K], p[I_OFFSET] = mo.K, mo.offset
    p[I_P] = params.ripple.period if params.ripple is not None else 1.0
    p[I_A0], p[I_A1], p[I_V0], p[I_A2] = fr.a0, fr.a1, fr.v0, fr.a2
    p[I_A3] = fr.a3_dyn if fr.a3_dyn is not None else fr.a3
    p[I_SIGMA0], p[I_SIGMA1], p[I_VB] = fr.sigma0, fr.sigma1, fr.vb
    if params.ripple is not None and params.ripple.harmonics:
        o, a, b, q = params.ripple.arrays()
    else:
        o = a = b = q = np.zeros(0)
    return p, o, a, b, q


# ------------------------------------------------------------------------------------------
# plant integrator
# ------------------------------------------------------------------------------------------
@njit(**JIT)
def _ripple_affine(x, u, w, orders, ha, hb, cq, sq):
    """(f_r(x, u) V, d f_r/dx V/mm), w = 2 pi / P (eq. 16-17).

    sin and cos of n w x by complex powers of the fundamental's phasor: one sin and one cos
    per sample whatever the orders (ascending orders assumed; a smaller one restarts).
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


@njit(**JIT)
def _exp_neg(y):
    if y < 1e-3:
        return 1.0 - y * (1.0 - y * (0.5 - y * (1.0 / 6.0 - y * (1.0 / 24.0 - y * (1.0 / 120.0)))))
    if y > 50.0:
        return 0.0
    return math.exp(-y)


@njit(**JIT)
def _substep(x, v, vp, z, drive, fr1, xk, p, h):
    """One sub-step (x, v, v_prev, z) -> same; drive = sat(u) - offset - d - f_r(x_k) (V)."""
    K = p[I_K]
    a0 = p[I_A0]
    a1 = p[I_A1]
    v0 = p[I_V0]
    a2 = p[I_A2]
    a3 = p[I_A3]
    sigma0 = p[I_SIGMA0]
    sigma1 = p[I_SIGMA1]
    vb = p[I_VB]
    vm = v + 0.5 * (v - vp)
    q = vm / v0
    qq = q * q
    if qq < 1e-3:
        gauss = 1.0 - qq * (1.0 - qq * (0.5 - qq * (1.0 / 6.0 - qq * (1.0 / 24.0))))
    elif qq > 50.0:
        gauss = 0.0
    else:
        gauss = math.exp(-qq)
    g = a0 + a1 * gauss
    if vm >= 0.0:
        z_ss = g / sigma0
        dbeta = sigma0 / g
    else:
        z_ss = -g / sigma0
        dbeta = -sigma0 / g
    y = vm * dbeta * h
    e = _exp_neg(y)
    if y < 1e-2:
        phi1 = 1.0 - y * (0.5 - y * (1.0 / 6.0 - y * (1.0 / 24.0 - y * (1.0 / 120.0 - y * (1.0 / 720.0 - y * (1.0 / 5040.0))))))
        dphi1 = -0.5 + y * (1.0 / 3.0 - y * (1.0 / 8.0 - y * (1.0 / 30.0 - y * (1.0 / 144.0 - y * (1.0 / 840.0)))))
    else:
        phi1 = (1.0 - e) / y
        dphi1 = (e * (1.0 + y) - 1.0) / (y * y)
    gap = z_ss - z
    dz = gap * (1.0 - e)
    int_z = h * (z_ss - gap * phi1)
    ddz = gap * e * h * dbeta
    s = -vm / vb
    ds = 0.0
    if s <= 0.0:
        s = 0.0
    elif s >= 1.0:
        s = 1.0
    else:
        ds = -1.0 / vb
    impulse = sigma0 * int_z + sigma1 * dz + (a2 * vm - a3 * s) * h
    slope = -sigma0 * gap * dphi1 * h * h * dbeta + sigma1 * ddz + (a2 - a3 * ds) * h
    x_mid = x + 0.5 * h * vm
    rhs = v + K * ((drive - fr1 * (x_mid - xk)) * h - impulse - slope * (0.5 * v - vm))
    v_new = rhs / (1.0 + 0.5 * K * slope)
    v_bar = 0.5 * (v + v_new)
    return x + h * v_bar, v_new, v, z + dz + ddz * (v_bar - vm)


@njit(**JIT)
def _sample(x, v, vp, z, u, dist, p, substeps, dt, w, orders, ha, hb, cq, sq):
    """One ZOH sample of command u (V, saturated) and disturbance dist (V)."""
    fr0, fr1 = _ripple_affine(x, u, w, orders, ha, hb, cq, sq)
    drive = u - p[I_OFFSET] - dist - fr0
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        x, v, vp, z = _substep(x, v, vp, z, drive, fr1, xk, p, h)
    return x, v, vp, z


# ------------------------------------------------------------------------------------------
# closed loop (PID on the encoder reading, DAC, saturation), one run and an ensemble
# ------------------------------------------------------------------------------------------
@njit(**JIT)
def pid_loop(p, orders, ha, hb, hq, dt, substeps, x0, r, kp, ki, kd, enc_res, dac_lsb, u_sat,
             dist, u_out, xm_out):
    """Presliding run as the rig executes it: u = PID(r - Q(x)), DAC, saturation; fills u, x_meas."""
    n = r.size
    w = 2.0 * math.pi / p[I_P]
    cq = np.cos(hq)
    sq = np.sin(hq)
    x = x0
    v = 0.0
    vp = 0.0
    z = 0.0
    integ = 0.0
    e_prev = 0.0
    for k in range(n):
        xm = x
        if enc_res > 0.0:
            xm = math.floor(xm / enc_res + 0.5) * enc_res
        e = r[k] - xm
        if k == 0:
            e_prev = e
        integ += e * dt
        u = kp * e + ki * integ + kd * (e - e_prev) / dt
        if dac_lsb > 0.0:
            u = math.floor(u / dac_lsb + 0.5) * dac_lsb
        if u > u_sat:
            u = u_sat
        elif u < -u_sat:
            u = -u_sat
        u_out[k] = u
        xm_out[k] = xm
        x, v, vp, z = _sample(x, v, vp, z, u, dist[k], p, substeps, dt, w, orders, ha, hb, cq, sq)
        e_prev = e


@njit(parallel=True, **JIT)
def pid_ensemble(p, orders, ha, hb, hq, dt, substeps, x0, r, kp, ki, kd, enc_res, dac_lsb, u_sat,
                 noise, scale, u_out, xm_out):
    """M closed-loop runs with disturbance scale * noise[m] (common random numbers), in parallel."""
    m_count = noise.shape[0]
    for m in prange(m_count):
        d = noise[m] * scale
        pid_loop(p, orders, ha, hb, hq, dt, substeps, x0, r, kp, ki, kd, enc_res, dac_lsb, u_sat,
                 d, u_out[m], xm_out[m])


# ------------------------------------------------------------------------------------------
# extended Kalman filter over (x, v, z, b) on the logged u -> encoder x (prediction error)
# ------------------------------------------------------------------------------------------
@njit(**JIT)
def _ekf_step(s, u, d, p, substeps, dt, fr0, fr1, xr, out):
    """Deterministic sample map of the 4-state model; b = s[3] (V) is a slow offset added to d.

    The ripple (fr0, fr1) is evaluated once at xr and taken affine in x (as in `_sample`).
    """
    x = s[0]
    v = s[1]
    vp = s[1]
    z = s[2]
    drive = u - p[I_OFFSET] - d - s[3] - (fr0 + fr1 * (x - xr))
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        x, v, vp, z = _substep(x, v, vp, z, drive, fr1, xk, p, h)
    out[0] = x
    out[1] = v
    out[2] = z
    out[3] = s[3]


@njit(**JIT)
def ekf_nll(p, orders, ha, hb, hq, dt, substeps, x0, u, y, q_std, drift_std, r_var, innov_out):
    """Negative log-likelihood (sum over samples of log S + e^2 / S, constants dropped).

    Process noise: d white with std q_std (V per sample, ZOH); drift b random walk with std
    drift_std (V per sample). Measurement: encoder x with white error variance r_var (mm^2,
    res^2/12). Jacobians by forward differences of the sample map. innov_out[k] gets e_k/sqrt(S_k).
    """
    n = u.size
    w = 2.0 * math.pi / p[I_P]
    cq = np.cos(hq)
    sq = np.sin(hq)
    s = np.array([x0, 0.0, 0.0, 0.0])
    P = np.zeros((4, 4))
    P[0, 0] = r_var
    P[1, 1] = 1e-6
    P[2, 2] = 1e-8
    P[3, 3] = (0.02) ** 2
    f0 = np.empty(4)
    f1 = np.empty(4)
    F = np.zeros((4, 4))
    FP = np.zeros((4, 4))
    G = np.zeros(4)
    kg = np.zeros(4)
    row0 = np.zeros(4)
    eps = np.array([1e-7, 1e-5, 1e-8, 1e-5])
    pert = np.empty(4)
    q2 = q_std * q_std
    nll = 0.0
    for k in range(n):
        S = P[0, 0] + r_var
        e = y[k] - s[0]
        nll += math.log(S) + e * e / S
        innov_out[k] = e / math.sqrt(S)
        for i in range(4):
            kg[i] = P[i, 0] / S
            row0[i] = P[0, i]
        for i in range(4):
            s[i] += kg[i] * e
            for j in range(4):
                P[i, j] -= kg[i] * row0[j]
        fr0, fr1 = _ripple_affine(s[0], u[k], w, orders, ha, hb, cq, sq)
        _ekf_step(s, u[k], 0.0, p, substeps, dt, fr0, fr1, s[0], f0)
        for j in range(3):
            for i in range(4):
                pert[i] = s[i]
            pert[j] += eps[j]
            _ekf_step(pert, u[k], 0.0, p, substeps, dt, fr0, fr1, s[0], f1)
            for i in range(4):
                F[i, j] = (f1[i] - f0[i]) / eps[j]
        _ekf_step(s, u[k], eps[3], p, substeps, dt, fr0, fr1, s[0], f1)
        for i in range(3):
            G[i] = (f1[i] - f0[i]) / eps[3]
            F[i, 3] = G[i]
        G[3] = 0.0
        F[3, 0] = 0.0
        F[3, 1] = 0.0
        F[3, 2] = 0.0
        F[3, 3] = 1.0
        for i in range(4):
            for j in range(4):
                acc = 0.0
                for m in range(4):
                    acc += F[i, m] * P[m, j]
                FP[i, j] = acc
        for i in range(4):
            for j in range(i, 4):
                acc = 0.0
                for m in range(4):
                    acc += FP[i, m] * F[j, m]
                acc += G[i] * G[j] * q2
                P[i, j] = acc
                P[j, i] = acc
        P[3, 3] += drift_std * drift_std
        for i in range(4):
            s[i] = f0[i]
    return nll


@njit(parallel=True, **JIT)
def burst_harmonics(u, xm, r, starts, length, c1, s1, c3, s3, out):
    """Per member and burst: 2/N sums of u cos, u sin (1st, 3rd harmonic) and e cos, e sin (1st).

    u, xm: (M, n); starts: burst start samples; c1, s1, c3, s3: (length,) tables of the burst
    phase; out: (M, bursts * 6) in the order [u1c, u1s, u3c, u3s, e1c, e1s] per burst, e = r - xm.
    """
    m_count = u.shape[0]
    scale = 2.0 / length
    for m in prange(m_count):
        for b in range(starts.size):
            k0 = starts[b]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            a3 = 0.0
            a4 = 0.0
            a5 = 0.0
            for j in range(length):
                uk = u[m, k0 + j]
                ek = r[k0 + j] - xm[m, k0 + j]
                a0 += uk * c1[j]
                a1 += uk * s1[j]
                a2 += uk * c3[j]
                a3 += uk * s3[j]
                a4 += ek * c1[j]
                a5 += ek * s1[j]
            o = 6 * b
            out[m, o] = a0 * scale
            out[m, o + 1] = a1 * scale
            out[m, o + 2] = a2 * scale
            out[m, o + 3] = a3 * scale
            out[m, o + 4] = a4 * scale
            out[m, o + 5] = a5 * scale
