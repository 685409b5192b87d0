"""Extended Kalman filter over (x, v, z, b) on a logged command u -> encoder x (eq. 14, 29, 38). Private.

The state map of one sample is the integrator of `_plant_kernels` (``substeps`` calls of
`_substep` under the held, saturated command), with two differences that make it a function of
the state alone: the sub-step's previous velocity starts at v at every sample (the filter carries
no v_previous), and the ripple is evaluated once at the filtered x_k and taken affine in x
(as `_sample` does within a sample), so perturbed states see f_r(x_k) + f_r'(x_k)(x - x_k).
b (V) is an offset that adds to the disturbance d of eq. 14 and walks randomly.

Noise model: d white, std q per sample, held over the sample (ZOH); b random walk, std
drift per sample; the encoder reads x with a white error of variance r_var (mm^2; res^2/12 for
quantisation). Jacobians by forward differences of the state map (steps ``_EPS``).

`ensemble.process_noise_nll` is the public wrapper; `reference.ekf_nll` the plain-Python twin.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import JIT, JIT_INLINE, drop_stale_cache, njit
from ._plant_kernels import _prepare, _ripple_affine, _saturate, _substep

# helpers of these files are inlined here: numba's cache must follow them (`_jit.drop_stale_cache`)
drop_stale_cache(__file__, ("_plant_kernels.py", "_jit.py"))

#: Forward-difference steps of the Jacobian: x mm, v mm/s, z mm, and d (or b) V.
EPS_X_MM, EPS_V_MM_S, EPS_Z_MM, EPS_D_V = 1e-7, 1e-5, 1e-8, 1e-5
#: Prior std of the initial state: v (mm/s), z (mm), b (V); x starts with the encoder's variance.
PRIOR_V_MM_S, PRIOR_Z_MM, PRIOR_B_V = 1e-3, 1e-4, 0.02


@njit(**JIT_INLINE)
def _state_map(x, v, z, b, drive0, fr1, xr, substeps, c):
    """(x, v, z) one sample later; drive0 = sat(u) - offset - d - f_r(xr) (V), b the offset (V)."""
    drive = drive0 - b - fr1 * (x - xr)
    vp = v
    xk = x
    for _ in range(substeps):
        x, v, vp, z = _substep(x, v, vp, z, drive, fr1, xk, c)
    return x, v, z


@njit(**JIT)
def _ekf_nll(dt, substeps, plant, orders, ha, hb, hq, x0, v0, u, y, q_std, drift_std, r_var, u_sat,
             innov_out):
    """Negative log-likelihood sum_k (log S_k + e_k^2 / S_k) of the innovations e_k (constants dropped).

    u (V) logged command, y (mm) encoder reading per sample; q_std, drift_std (V per sample),
    r_var (mm^2). innov_out[k] gets the normalised innovation e_k / sqrt(S_k).
    """
    n = u.size
    c, w, offset, cq, sq = _prepare(plant, hq, dt, substeps)
    s = np.array([x0, v0, 0.0, 0.0])
    P = np.zeros((4, 4))
    P[0, 0] = r_var
    P[1, 1] = PRIOR_V_MM_S * PRIOR_V_MM_S
    P[2, 2] = PRIOR_Z_MM * PRIOR_Z_MM
    P[3, 3] = PRIOR_B_V * PRIOR_B_V
    F = np.zeros((4, 4))
    FP = np.zeros((4, 4))
    G = np.zeros(4)
    kg = np.zeros(4)
    row0 = np.zeros(4)
    eps = np.array([EPS_X_MM, EPS_V_MM_S, EPS_Z_MM])
    q2 = q_std * q_std
    d2 = drift_std * drift_std
    nll = 0.0
    for k in range(n):
        # measurement update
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
        # prediction
        uk = _saturate(u[k], u_sat)
        xr = s[0]
        fr0, fr1 = _ripple_affine(xr, uk, w, orders, ha, hb, cq, sq)
        drive0 = uk - offset - fr0
        x1, v1, z1 = _state_map(s[0], s[1], s[2], s[3], drive0, fr1, xr, substeps, c)
        for j in range(3):
            xp, vq, zp = s[0], s[1], s[2]
            if j == 0:
                xp += eps[0]
            elif j == 1:
                vq += eps[1]
            else:
                zp += eps[2]
            xa, va, za = _state_map(xp, vq, zp, s[3], drive0, fr1, xr, substeps, c)
            F[0, j] = (xa - x1) / eps[j]
            F[1, j] = (va - v1) / eps[j]
            F[2, j] = (za - z1) / eps[j]
        xa, va, za = _state_map(s[0], s[1], s[2], s[3] + EPS_D_V, drive0, fr1, xr, substeps, c)
        G[0] = (xa - x1) / EPS_D_V
        G[1] = (va - v1) / EPS_D_V
        G[2] = (za - z1) / EPS_D_V
        G[3] = 0.0
        for i in range(3):
            F[i, 3] = G[i]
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
        P[3, 3] += d2
        s[0] = x1
        s[1] = v1
        s[2] = z1
    return nll
