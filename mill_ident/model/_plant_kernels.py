"""Numba building blocks of the plant (model.md eq. 14-17, 29, 38): layout, ripple, one sub-step. Private.

Plant vector layout (float64, filled by `simulate.plant_arrays`; `PLANT_NAMES` in order):

    0 K (mm/(s^2 V))   1 offset (V)   2 P (mm)
    3 a0 (V)  4 a1 (V)  5 v0 (mm/s)  6 a2 (V s/mm)  7 a3 (V, the asymmetry in force)
    8 sigma0 (V/mm)  9 sigma1 (V s/mm)  10 vb (mm/s)
    11 a0_neg (V)  12 a1_neg (V)  13 v0_neg (mm/s)  14 a2_neg (V s/mm)  15 delta (-)

Slots 11-15 are the general static map (`model.friction`, model.md "Static map forms"): the
negative direction's own Coulomb, Stribeck excess, Stribeck velocity and viscous terms, and
the Stribeck exponent. A NaN in slots 11-14 means "as the positive direction" (resolved once
per run in `_constants`, so replacing a0 in a plant vector moves both directions of
model.md's map); model.md's map is NaN there and delta = 2 (what `simulate.plant_arrays`
fills in when the parameters have none): then the sub-step does exactly the operations it
did before these slots existed.

Harmonics come as four arrays (order, a, b, phase); orders are positive integers (stored
as floats). Sample convention of every kernel: row k holds x measured at t_k and the
command u[k] computed from it and held (ZOH) over [t_k, t_k + T).

The kernels that use these blocks: `_open_loop_kernels` (free runs and their eq. 33 cost),
`_swarm_kernels` (eq. 33 for a whole swarm on SIMD lanes), `_closed_loop_kernels` (a run
under its controller and feedforward). Every kernel takes the drive's saturation limit
u_sat (V) as an argument; the one value is `units.U_SATURATION_V`.

The integrator (model.md "Integrating the model"; eq. 14-17, 29, 38)
---------------------------------------------------------------------
Each sample is cut into ``substeps`` sub-steps of h = T / substeps. Within a sample the
held command makes the ripple amplitude constant and the axis moves microns, so the ripple
is taken affine in x about x_k: f_r(x) = f_r(x_k) + f_r'(x_k) (x - x_k). One sub-step from
(x, v, z), with v_p the velocity one sub-step earlier (v_p = v at the start of a run):

1. Midpoint velocity predicted by extrapolation: v_m = v + (v - v_p) / 2.
2. At v_m frozen: g = g_d(v_m) (the direction d of v_m's sign, exponent delta),
   beta = sigma0 |v_m| / g, z_ss = sgn(v_m) g / sigma0 (sgn(0) = +1), y = beta h. The bristle flow is then exact:
   dz = (z_ss - z)(1 - e^-y),  int z dt = h (z_ss + (z - z_ss) phi1(y)),  phi1 = (1 - e^-y)/y.
3. Friction impulse over the sub-step (eq. 38):
   J(v_m) = sigma0 int z dt + sigma1 dz + (a2_d v_m - a3 s(v_m)) h,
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
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import JIT_INLINE, njit

#: Names of the plant vector's slots, in order (units in the module docstring).
PLANT_NAMES = ("K", "offset", "period", "a0", "a1", "v0", "a2", "a3", "sigma0", "sigma1", "vb",
               "a0_neg", "a1_neg", "v0_neg", "a2_neg", "delta")
N_PLANT = len(PLANT_NAMES)
(I_K, I_OFFSET, I_P, I_A0, I_A1, I_V0, I_A2, I_A3, I_SIGMA0, I_SIGMA1, I_VB,
 I_A0N, I_A1N, I_V0N, I_A2N, I_DELTA) = range(N_PLANT)
#: Length of the `_constants` tuple.
N_CONSTANTS = 16


def slot_index(names) -> np.ndarray:
    """Plant-vector slots of ``names`` (from `PLANT_NAMES`), int64, in the order given."""
    unknown = [name for name in names if name not in PLANT_NAMES]
    if unknown:
        raise KeyError(f"unknown plant parameter(s) {unknown}; expected names from {PLANT_NAMES}")
    return np.array([PLANT_NAMES.index(name) for name in names], dtype=np.int64)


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
    """The plant scalars the sub-step needs, with reciprocals taken once (`N_CONSTANTS` of them)."""
    a0n, a1n, v0n, a2n = _negative_direction(plant)
    return (plant[I_K], plant[I_A0], plant[I_A1], 1.0 / plant[I_V0], plant[I_A2], plant[I_A3],
            plant[I_SIGMA0], 1.0 / plant[I_SIGMA0], plant[I_SIGMA1], 1.0 / plant[I_VB], h,
            a0n, a1n, 1.0 / v0n, a2n, plant[I_DELTA])


@njit(**JIT_INLINE)
def _negative_direction(plant):
    """(a0, a1, v0, a2) of the negative direction: slots 11-14, a NaN there taking the positive one's."""
    a0n = plant[I_A0N]
    a1n = plant[I_A1N]
    v0n = plant[I_V0N]
    a2n = plant[I_A2N]
    if math.isnan(a0n):
        a0n = plant[I_A0]
    if math.isnan(a1n):
        a1n = plant[I_A1]
    if math.isnan(v0n):
        v0n = plant[I_V0]
    if math.isnan(a2n):
        a2n = plant[I_A2]
    return a0n, a1n, v0n, a2n


@njit(**JIT_INLINE)
def _prepare(plant, hq, dt, substeps):
    """What an integrating kernel computes once per run: (`_constants` at h = dt / substeps,
    w = 2 pi / P in rad/mm, offset in V, cos and sin of the harmonics' phases)."""
    return _constants(plant, dt / substeps), 2.0 * math.pi / plant[I_P], plant[I_OFFSET], np.cos(hq), np.sin(hq)


@njit(**JIT_INLINE)
def _substep(x, v, vp, z, drive, fr1, xk, c):
    """One sub-step of the scheme in the module docstring.

    drive = sat(u) - offset - d - f_r(x_k) (V); fr1 = f_r'(x_k) (V/mm); c = `_constants`.
    Returns (x, v, v_previous, z) after the sub-step.
    """
    K, a0, a1, inv_v0, a2, a3, sigma0, inv_sigma0, sigma1, inv_vb, h, a0n, a1n, inv_v0n, a2n, delta = c
    vm = v + 0.5 * (v - vp)
    if vm < 0.0:  # the negative direction's own terms (the same values in model.md's map)
        a0 = a0n
        a1 = a1n
        inv_v0 = inv_v0n
        a2 = a2n
    q = vm * inv_v0
    if delta == 2.0:
        qq = q * q
    else:
        qq = abs(q) ** delta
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
    """sat(u) = clip(u, -limit, limit), V (model.md; limit = `units.U_SATURATION_V`)."""
    if u > limit:
        return limit
    if u < -limit:
        return -limit
    return u
