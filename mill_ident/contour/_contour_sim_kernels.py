"""Numba kernel of a two-axis contouring run: PID or DSMCC on the full plant of each axis. Private.

`simulate.simulate_contour` is the public wrapper; ``tests/contour_naive.py`` is the slow,
obviously-correct twin (numpy matrices of eq. 64-80 written out) that the tests compare with.

The plant of each axis is `model._plant_kernels._sample` (ripple eq. 16-17, LuGre eq. 29/38,
sub-stepped exact bristle flow; called through `_contour_blocks.plant_step`), the encoder, DAC
and saturation are the rig helpers of
`model._closed_loop_kernels`, the identified friction and ripple feedforward is its
`_feedforward`, all through `model.blocks`: nothing of the plant is re-derived here.

Sample convention (as every kernel of `model`): row k holds the true position at t_k, the
encoder reading x_m[k] taken then, and the command u[k] computed from it and held (ZOH)
over [t_k, t_k + T).

Controllers (ctrl): 0 decoupled PID per axis (ch. 3.4; no feedforward), 1 DSMCC (eq. 43-83,
derived in `dsmcc`): with the frame angle theta_k of the path tangent t_k = (cos, sin), the
task-frame transform T(k) = R(-theta_k) (eq. 60-63), dtheta_k = theta_{k+1} - theta_k and
tT(k) = T(k+1) T(k)^-1 = R(-dtheta_k) (eq. 70),

    v_hat  = (x_m[k] - x_m[k-1]) / T + K_n T / 2 (u[k-1] - d_hat)  velocity of model (52)
    zeta   = [T(k) e_p ; T(k) e_v],   e = R - [x_m ; v_hat]         eq. 53, 64
    phi_h  = zeta_h - T/2 zeta_l,   phi_l = zeta_l                    eq. 67
    C1(k)  = (I - tT(k)^-1 C1p) / T                                   eq. 73
    s(k)   = C1(k) phi_h + phi_l                                      eq. 71-72
    phi^-  = [tT phi_h + T tT phi_l ; tT phi_l]                       eq. 69-70, no control
    u_lin  = (K_n T)^-1 T(k+1)^T (C1(k+1) phi^-_h + phi^-_l - Q s(k)) eq. 79-80
    u_sw   = (K_n T)^-1 T(k+1)^T (eta T + W) sign(s(k))               eq. 80, 83 (half-width W)
    u_d    = d_hat(k-1) (V, per axis; 0 with the zero-centred bounds) eq. 83 (mid-point)
    u      = u_lin + LP(u_sw) + u_d + R_a / K_n                       eq. 58 (u_FF)

d_hat(k-1) = (u[k-1] + u[k-2]) / 2 - (x_m[k] - 2 x_m[k-1] + x_m[k-2]) / (K_n T^2) is the
lumped disturbance (V) of the last sample seen through model (52) (0 with the
zero-centred bounds), which also corrects the velocity of the held sample; LP is the first-order low
pass y <- y + alpha (x - y). The identified friction and ripple feedforward, when on, is added
on top of either controller with the reference velocity as its speed.
"""

from __future__ import annotations

import math

import numpy as np

from ..model._jit import JIT, njit
from ..model.blocks import drive_command as _drive_command
from ..model.blocks import encoder as _encoder
from ..model.blocks import feedforward as _feedforward
from ..model.blocks import prepare as _prepare
from ._contour_blocks import drop_stale_cache, plant_step

drop_stale_cache(__file__)


@njit(**JIT)
def _contour_loop(dt, substeps, plant, orders, ha, hb, hq, x_start,
                  ctrl, pid, k_nom, c1p, q, eta, width, lp_alpha, use_dhat, lp_mid,
                  rp, rv, ra, theta,
                  ff_on, comp, corders, cha, chb, chq,
                  encoder_res, meas_noise, dac_lsb, u_sat, dist,
                  x_out, xm_out, u_out, uff_out, s_out):
    """Run both axes (index 0 = X, 1 = Y) over the n samples of the reference.

    plant (2, N_PLANT); orders, ha, hb, hq (2, H): each axis's harmonics, padded with zero
    amplitudes; x_start (2,) mm, the axes start at rest there with relaxed bristles.
    pid (2, 3): kp V/mm, ki V/(mm s), kd V s/mm per axis. k_nom (2,): nominal K mm/(s^2 V)
    of the DSMCC's model (52) and u_FF. c1p, q (1/s), eta (mm/s^2), width (mm/s): (t, n).
    lp_alpha: the low pass's 1 - exp(-T/tau) (1: no filter). use_dhat: centre the bounds on
    the last sample's lumped disturbance (1) or on zero (0). lp_mid: the low pass also acts
    on that mid-point u_d (an alternative reading; by default only the switching is filtered).
    rp, rv, ra (n, 2): reference mm, mm/s, mm/s^2; theta (n + 2,): tangent angle, rad.
    ff_on: add the identified friction and ripple feedforward; comp (2, 8) and corders,
    cha, chb, chq (2, H2) its arrays (`model.simulate.compensator_arrays`).
    encoder_res (2,) mm; meas_noise (n, 2) mm; dac_lsb V; u_sat V; dist (n, 2) V (eq. 14's d).
    Outputs (n, 2): true x, encoder x_m, command u (V, as applied), the part of u that is
    feedforward (R_a/K_n and/or friction+ripple), DSMCC's s (mm/s; 0 for PID).
    Returns the number of samples on which some axis's command reached the saturation.
    """
    n = rp.shape[0]
    pX = _prepare(plant[0], hq[0], dt, substeps)
    pY = _prepare(plant[1], hq[1], dt, substeps)
    x = np.empty(2)
    v = np.zeros(2)
    vp = np.zeros(2)
    z = np.zeros(2)
    for i in range(2):
        x[i] = x_start[i]
    integ = np.zeros(2)
    e_prev = np.zeros(2)
    xm = np.zeros(2)
    xm1 = np.zeros(2)  # x_m[k-1]
    xm2 = np.zeros(2)  # x_m[k-2]
    u1 = np.zeros(2)  # u[k-1] as applied
    u2 = np.zeros(2)  # u[k-2]
    lp = np.zeros(2)
    u_fb = np.zeros(2)
    u_ff = np.zeros(2)
    ep = np.zeros(2)
    ev = np.zeros(2)
    dh = np.zeros(2)  # d_hat(k-1), V
    saturated = 0
    for k in range(n):
        for i in range(2):
            xm[i] = _encoder(x[i] + meas_noise[k, i], encoder_res[i])
        if k == 0:
            for i in range(2):
                xm1[i] = xm[i]
                xm2[i] = xm[i]
        if ctrl == 0:
            for i in range(2):
                e = rp[k, i] - xm[i]
                if k == 0:
                    e_prev[i] = e
                integ[i] += e * dt
                u_fb[i] = pid[i, 0] * e + pid[i, 1] * integ[i] + pid[i, 2] * (e - e_prev[i]) / dt
                e_prev[i] = e
                u_ff[i] = 0.0
        else:
            for i in range(2):
                dh[i] = 0.0
                if use_dhat and k >= 2:
                    dh[i] = 0.5 * (u1[i] + u2[i]) - (xm[i] - 2.0 * xm1[i] + xm2[i]) / (k_nom[i] * dt * dt)
                v_hat = (xm[i] - xm1[i]) / dt + 0.5 * k_nom[i] * dt * (u1[i] - dh[i])
                ep[i] = rp[k, i] - xm[i]
                ev[i] = rv[k, i] - v_hat
            th0 = theta[k]
            th1 = theta[k + 1]
            th2 = theta[k + 2]
            c0 = math.cos(th0)
            s0 = math.sin(th0)
            # zeta = T(k) e with T(k) = R(-theta): rows t^T and n^T, n = (-sin, cos)
            zh0 = c0 * ep[0] + s0 * ep[1]
            zh1 = -s0 * ep[0] + c0 * ep[1]
            zl0 = c0 * ev[0] + s0 * ev[1]
            zl1 = -s0 * ev[0] + c0 * ev[1]
            ph0 = zh0 - 0.5 * dt * zl0
            ph1 = zh1 - 0.5 * dt * zl1
            pl0 = zl0
            pl1 = zl1
            # C1(k) = (I - R(d0) C1p) / T, tT(k)^-1 = R(d0), d0 = theta_{k+1} - theta_k
            d0 = th1 - th0
            cd = math.cos(d0)
            sd = math.sin(d0)
            s_t = ((1.0 - cd * c1p[0]) * ph0 + sd * c1p[1] * ph1) / dt + pl0
            s_n = (-sd * c1p[0] * ph0 + (1.0 - cd * c1p[1]) * ph1) / dt + pl1
            # phi^-(k+1) = A_w(k) phi(k): tT(k) = R(-d0)
            a0 = cd * ph0 + sd * ph1
            a1 = -sd * ph0 + cd * ph1
            b0 = cd * pl0 + sd * pl1
            b1 = -sd * pl0 + cd * pl1
            mh0 = a0 + dt * b0
            mh1 = a1 + dt * b1
            # C1(k+1) with d1 = theta_{k+2} - theta_{k+1}
            d1 = th2 - th1
            ce = math.cos(d1)
            se = math.sin(d1)
            w0 = ((1.0 - ce * c1p[0]) * mh0 + se * c1p[1] * mh1) / dt + b0 - (1.0 - q[0] * dt) * s_t
            w1 = (-se * c1p[0] * mh0 + (1.0 - ce * c1p[1]) * mh1) / dt + b1 - (1.0 - q[1] * dt) * s_n
            sg0 = 1.0 if s_t > 0.0 else (-1.0 if s_t < 0.0 else 0.0)
            sg1 = 1.0 if s_n > 0.0 else (-1.0 if s_n < 0.0 else 0.0)
            r0 = (eta[0] * dt + width[0]) * sg0
            r1 = (eta[1] * dt + width[1]) * sg1
            # back to the machine frame: T(k+1)^T = R(theta_{k+1})
            c1 = math.cos(th1)
            s1 = math.sin(th1)
            lin_x = c1 * w0 - s1 * w1
            lin_y = s1 * w0 + c1 * w1
            sw_x = c1 * r0 - s1 * r1
            sw_y = s1 * r0 + c1 * r1
            lin = (lin_x, lin_y)
            sw = (sw_x, sw_y)
            for i in range(2):
                b = k_nom[i] * dt
                if lp_mid:
                    lp[i] += lp_alpha * (sw[i] / b + dh[i] - lp[i])
                    u_fb[i] = lin[i] / b + lp[i]
                else:
                    lp[i] += lp_alpha * (sw[i] / b - lp[i])
                    u_fb[i] = lin[i] / b + lp[i] + dh[i]
                u_ff[i] = ra[k, i] / k_nom[i]
            s_out[k, 0] = s_t
            s_out[k, 1] = s_n
        if ff_on:
            for i in range(2):
                u_ff[i] += _feedforward(xm[i], rv[k, i], u_fb[i] + u_ff[i], comp[i], corders[i], cha[i], chb[i],
                                        chq[i])
        sat_here = False
        for i in range(2):
            total = u_fb[i] + u_ff[i]
            if total >= u_sat or total <= -u_sat:
                sat_here = True
            u = _drive_command(total, dac_lsb, u_sat)
            x_out[k, i] = x[i]
            xm_out[k, i] = xm[i]
            u_out[k, i] = u
            uff_out[k, i] = u_ff[i]
            u2[i] = u1[i]
            u1[i] = u
            xm2[i] = xm1[i]
            xm1[i] = xm[i]
        if sat_here:
            saturated += 1
        plant_step(x, v, vp, z, 0, u1[0], dist[k, 0], pX, substeps, orders, ha, hb)
        plant_step(x, v, vp, z, 1, u1[1], dist[k, 1], pY, substeps, orders, ha, hb)
    return saturated
