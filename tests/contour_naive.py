"""Slow, obviously-correct twin of `mill_ident.contour._contour_sim_kernels` (style habit 5).

Written from dissertation eq. 52-83 with explicit 4x4 numpy matrices (T_bar, F, A_w, C_bar,
B_w of eq. 64-72) and from `model.reference`, the plain-Python plant, not from the kernel's
closed-form rotations. Only for tests.
"""

from __future__ import annotations

import math

import numpy as np

from mill_ident.model import reference as plain
from mill_ident.model.simulate import plant_arrays


def _rot(theta: float) -> np.ndarray:
    """T(k) of eq. 62 for the tangent angle theta: rows t^T and n^T, n = b x t."""
    c, s = math.cos(theta), math.sin(theta)
    t = np.array([c, s])
    n = np.array([-s, c])
    return np.linalg.inv(np.column_stack([t, n]))


def naive_contour_loop(x_axis, y_axis, reference, angles, *, controller, settings, dist, k_plant=None):
    """(x, x_meas, u) (n, 2) of the run `simulate_contour` makes, with no measurement noise.

    dist (n, 2): eq. 14's d per axis, V. k_plant: the plants' K if they differ from the axes' (payload).
    """
    rig, ds = settings.rig, settings.dsmcc
    dt = rig.sample_time_s
    plants = []
    for i, ax in enumerate((x_axis, y_axis)):
        pa = plant_arrays(ax)
        pl = plain.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)
        if k_plant is not None:
            from dataclasses import replace
            pl = replace(pl, K=k_plant[i])
        plants.append(pl)
    k_nom = np.array([x_axis.motor.K, y_axis.motor.K])
    rp, rv, ra = reference.position_mm, reference.velocity_mm_s, reference.acceleration_mm_s2
    n = len(rp)
    theta = np.r_[angles, angles[-1], angles[-1]]
    h = dt / rig.substeps
    state = [[float(rp[0, i]), 0.0, 0.0, 0.0] for i in range(2)]  # x, v, v_before, z
    res = rig.encoder_resolution_mm
    lsb = rig.dac_lsb_V
    gains = [settings.pid["X"], settings.pid["Y"]]
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    F = np.block([[I2, 0.5 * dt * I2], [Z2, I2]])
    B_w = np.block([[Z2], [np.diag(k_nom * dt)]])
    C1p = np.diag(ds.c1p)
    Q = np.diag([1 - q * dt for q in ds.q])
    eta = np.diag(ds.eta)
    width = np.array(ds.width)
    alpha = ds.lowpass_alpha(dt)

    def T_bar(k):
        T = _rot(theta[k])
        return np.block([[T, Z2], [Z2, T]])

    def T_tilde(k):
        return _rot(theta[k + 1]) @ _rot(theta[k]).T

    def C_bar(k):
        C1 = (I2 - np.linalg.inv(T_tilde(k)) @ C1p) / dt
        return np.hstack([C1, I2])

    def A_w(k):
        Tt = T_tilde(k)
        return np.block([[Tt, dt * Tt], [Z2, Tt]])

    xs, xms, us = (np.zeros((n, 2)) for _ in range(3))
    integ = [0.0, 0.0]
    e_prev = [0.0, 0.0]
    hist_x = []
    hist_u = [np.zeros(2), np.zeros(2)]  # u[k-2], u[k-1]
    lp = np.zeros(2)
    for k in range(n):
        xm = np.array([math.floor(state[i][0] / res + 0.5) * res if res > 0 else state[i][0] for i in range(2)])
        if k == 0:
            hist_x = [xm.copy(), xm.copy()]  # x_m[k-2], x_m[k-1]
        u_ff = np.zeros(2)
        if controller == "pid":
            u_fb = np.zeros(2)
            for i in range(2):
                e = rp[k, i] - xm[i]
                if k == 0:
                    e_prev[i] = e
                integ[i] += e * dt
                g = gains[i]
                u_fb[i] = g.kp * e + g.ki * integ[i] + g.kd * (e - e_prev[i]) / dt
                e_prev[i] = e
        else:
            u1, u2 = hist_u[1], hist_u[0]
            d_hat = np.zeros(2)
            if ds.bounds == "last-sample" and k >= 2:
                d_hat = 0.5 * (u1 + u2) - (xm - 2 * hist_x[1] + hist_x[0]) / (k_nom * dt * dt)
            v_hat = (xm - hist_x[1]) / dt + 0.5 * k_nom * dt * (u1 - d_hat)
            x_e = np.r_[rp[k] - xm, rv[k] - v_hat]  # eq. 53
            phi = np.linalg.solve(F, T_bar(k) @ x_e)  # eq. 64, 67
            s = C_bar(k) @ phi  # eq. 71
            G = C_bar(k + 1) @ T_bar(k + 1) @ B_w  # eq. 80's C T B
            lin = np.linalg.solve(G, (C_bar(k + 1) @ A_w(k) - Q @ C_bar(k)) @ phi)
            sw = np.linalg.solve(G, (eta * dt + np.diag(width)) @ np.sign(s))
            if ds.filter_midpoint:
                lp = lp + alpha * (sw + d_hat - lp)
                u_fb = lin + lp
            else:
                lp = lp + alpha * (sw - lp)
                u_fb = lin + lp + d_hat
            u_ff = ra[k] / k_nom  # eq. 58
        u = np.zeros(2)
        for i in range(2):
            total = u_fb[i] + u_ff[i]
            if lsb > 0:
                total = math.floor(total / lsb + 0.5) * lsb
            u[i] = min(max(total, -rig.u_saturation_V), rig.u_saturation_V)
        xs[k] = [state[0][0], state[1][0]]
        xms[k] = xm
        us[k] = u
        hist_u = [hist_u[1], u.copy()]
        hist_x = [hist_x[1], xm.copy()]
        for i in range(2):
            state[i] = list(plain._sample(plants[i], *state[i], float(u[i]), float(dist[k, i]), rig.substeps, h))
    return xs, xms, us
