"""Slow, obviously-correct twins of the simulation kernels (style habit 5). Not for production.

Written from the formulas of model.md and of the scheme described in `_plant_kernels`, not from
the kernels' code: plain Python floats, one harmonic at a time with `math.sin`/`math.cos`,
`math.exp` everywhere, series only where a closed form cancels. Tests compare the kernels
with these to tight tolerance; `experiments/bench_dynamic.py` times them as baselines.

- `open_loop`, `open_loop_sse`, `closed_loop`: the kernels' discrete scheme (same
  sample convention, same sub-steps), so they agree with the kernels to rounding.
- `ekf_nll`: the extended Kalman filter of `_ekf_kernels` with numpy matrices.
- `ode_open_loop`: the continuous model (eq. 14-17, 29, 38) by `scipy.integrate.solve_ivp`,
  restarted at every sample because u is held (ZOH); ripple evaluated at the current x.
  The scheme converges to it as the sub-steps grow.

Units: x mm, v mm/s, z mm, u V, t s (model.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..units import U_SATURATION_V
from . import _plant_kernels as kern


@dataclass(frozen=True)
class Plant:
    """The plant vector of `_plant_kernels` with names (model.md units)."""

    # Repeats params.FrictionParams' fields on purpose: this twin is written apart from the production code (habit 5).
    K: float
    offset: float
    period: float
    a0: float
    a1: float
    v0: float
    a2: float
    a3: float
    sigma0: float
    sigma1: float
    vb: float
    harmonics: tuple[tuple[int, float, float, float], ...]  # (order, a, b, phase)
    # the general static map (model.md "Static map forms"); None: model.md's map
    a0_neg: float | None = None
    a1_neg: float | None = None
    v0_neg: float | None = None
    a2_neg: float | None = None
    delta: float | None = None

    @classmethod
    def from_arrays(cls, plant: np.ndarray, orders, ha, hb, hq) -> Plant:
        """The plant of a kernel's arguments: the plant vector (`_plant_kernels` layout) and the harmonics."""
        p = [float(value) for value in plant]
        harmonics = tuple((int(round(n)), float(a), float(b), float(q)) for n, a, b, q in zip(orders, ha, hb, hq))

        def own(slot: int, positive: int) -> float:  # NaN: as the positive direction
            return p[positive] if math.isnan(p[slot]) else p[slot]
        return cls(K=p[kern.I_K], offset=p[kern.I_OFFSET], period=p[kern.I_P], a0=p[kern.I_A0],
                   a1=p[kern.I_A1], v0=p[kern.I_V0], a2=p[kern.I_A2], a3=p[kern.I_A3],
                   sigma0=p[kern.I_SIGMA0], sigma1=p[kern.I_SIGMA1], vb=p[kern.I_VB],
                   harmonics=harmonics, a0_neg=own(kern.I_A0N, kern.I_A0), a1_neg=own(kern.I_A1N, kern.I_A1),
                   v0_neg=own(kern.I_V0N, kern.I_V0), a2_neg=own(kern.I_A2N, kern.I_A2), delta=p[kern.I_DELTA])

    def ripple(self, x: float, u: float) -> float:
        """f_r(x, u) = sum (a u + b) sin(2 pi n x / P + q), V (eq. 16-17)."""
        return sum((a * u + b) * math.sin(2 * math.pi * n * x / self.period + q)
                   for n, a, b, q in self.harmonics)

    def ripple_slope(self, x: float, u: float) -> float:
        """d f_r / dx, V/mm."""
        return sum((a * u + b) * math.cos(2 * math.pi * n * x / self.period + q) * 2 * math.pi * n / self.period
                   for n, a, b, q in self.harmonics)

    def stribeck(self, v: float) -> float:
        """g_d(v) = a0_d + a1_d exp(-|v/v0_d|^delta), V (eq. 29; model.md: a0 + a1 exp(-(v/v0)^2))."""
        a0, a1, v0 = self.a0, self.a1, self.v0
        if v < 0 and self.a0_neg is not None:
            a0, a1, v0 = self.a0_neg, self.a1_neg, self.v0_neg
        delta = 2.0 if self.delta is None else self.delta
        return a0 + a1 * math.exp(-abs(v / v0) ** delta)

    def viscous(self, v: float) -> float:
        """a2_d, V s/mm: the viscous coefficient of v's direction."""
        return self.a2_neg if (v < 0 and self.a2_neg is not None) else self.a2

    def asymmetry(self, v: float) -> float:
        """s(v) = clip(-v/vb, 0, 1) (eq. 38 as settled in model.md)."""
        return min(max(-v / self.vb, 0.0), 1.0)


def _phi1_and_slope(y: float) -> tuple[float, float]:
    """phi1(y) = (1 - e^-y)/y and its derivative; the Taylor series below y = 0.5."""
    if y < 0.5:
        phi1 = 0.0
        dphi1 = 0.0
        term = 1.0  # (-y)^n / (n+1)!
        n = 0
        while True:
            phi1 += term
            if n >= 1:
                dphi1 += n * term / y if y != 0.0 else 0.0
            if abs(term) < 1e-30 or n > 60:
                break
            n += 1
            term *= -y / (n + 1)
        if y == 0.0:
            dphi1 = -0.5
        return phi1, dphi1
    e = math.exp(-y)
    return (1 - e) / y, (e * (1 + y) - 1) / (y * y)


def substep(p: Plant, x: float, v: float, v_before: float, z: float, drive: float, ripple_slope: float,
            x_sample: float, h: float) -> tuple[float, float, float, float]:
    """One sub-step of the scheme of `_plant_kernels` (its module docstring), written out.

    ``drive`` = sat(u) - offset - d - f_r(x_sample) (V), ``ripple_slope`` = f_r'(x_sample).
    Returns (x, v, v_before, z) after the sub-step.
    """
    vm = v + (v - v_before) / 2  # 1. predicted midpoint velocity
    g = p.stribeck(vm)  # 2. frozen friction state
    sign = 1.0 if vm >= 0 else -1.0
    z_ss = sign * g / p.sigma0
    beta = p.sigma0 * abs(vm) / g
    dbeta_dv = sign * p.sigma0 / g
    y = beta * h
    phi1, dphi1 = _phi1_and_slope(y)
    decay = math.exp(-y)
    dz = (z_ss - z) * (1 - decay)  # exact bristle flow at frozen v
    int_z = h * (z_ss + (z - z_ss) * phi1)
    ddz_dv = (z_ss - z) * decay * h * dbeta_dv
    dint_z_dv = h * (z - z_ss) * dphi1 * h * dbeta_dv
    s = p.asymmetry(vm)
    ds_dv = -1 / p.vb if 0 < -vm / p.vb < 1 else 0.0
    a2 = p.viscous(vm)
    impulse = p.sigma0 * int_z + p.sigma1 * dz + (a2 * vm - p.a3 * s) * h  # 3. eq. 38 over h
    slope = p.sigma0 * dint_z_dv + p.sigma1 * ddz_dv + (a2 - p.a3 * ds_dv) * h
    force = (drive - ripple_slope * (x + h * vm / 2 - x_sample)) * h
    # 4. v_new = v + K (force - impulse - slope ((v + v_new)/2 - vm)), solved for v_new
    v_new = (v + p.K * (force - impulse - slope * (v / 2 - vm))) / (1 + p.K * slope / 2)
    v_bar = (v + v_new) / 2
    return x + h * v_bar, v_new, v, z + dz + ddz_dv * (v_bar - vm)


def _sample(p: Plant, x, v, v_before, z, u, dist, substeps, h):
    drive = u - p.offset - dist - p.ripple(x, u)
    slope = p.ripple_slope(x, u)
    x_sample = x
    for _ in range(substeps):
        x, v, v_before, z = substep(p, x, v, v_before, z, drive, slope, x_sample, h)
    return x, v, v_before, z


def open_loop(plant: Plant, u, sample_time: float, substeps: int, *, x0: float = 0.0, v0: float = 0.0,
              z0: float = 0.0, disturbance=None, u_saturation: float = U_SATURATION_V) -> tuple[np.ndarray, np.ndarray]:
    """(x mm, v mm/s) at each sample instant of a free run on u (V), as `_open_loop_kernels._open_loop`."""
    n = len(u)
    dist = np.zeros(n) if disturbance is None else disturbance
    xs = np.empty(n)
    vs = np.empty(n)
    x, v, v_before, z = float(x0), float(v0), float(v0), float(z0)
    h = sample_time / substeps
    for k in range(n):
        xs[k], vs[k] = x, v
        uk = min(max(float(u[k]), -u_saturation), u_saturation)
        x, v, v_before, z = _sample(plant, x, v, v_before, z, uk, float(dist[k]), substeps, h)
    return xs, vs


def open_loop_sse(plant: Plant, u, x_measured, sample_time: float, substeps: int, *, x0: float = 0.0,
                  v0: float = 0.0, z0: float = 0.0, u_saturation: float = U_SATURATION_V) -> float:
    """Eq. 33: sum of squared position errors, mm^2."""
    x, _ = open_loop(plant, u, sample_time, substeps, x0=x0, v0=v0, z0=z0, u_saturation=u_saturation)
    return float(sum((a - b) ** 2 for a, b in zip(x, x_measured)))


def feedforward(x: float, v_est: float, u_fb: float, compensator: Plant) -> float:
    """Model feedforward u_ff (V) with u = u_fb + u_ff: ripple (linear in u), F_ss (eq. 37), offset.

    u = u_fb + f_r(x, u) + F_ss(v) + offset, solved for u, the ripple's u-factor capped so
    that 1 - sum a_n sin(.) >= 0.2 (as the kernel).
    """
    c = compensator
    sa = sum(a * math.sin(2 * math.pi * n * x / c.period + q) for n, a, b, q in c.harmonics)
    sb = sum(b * math.sin(2 * math.pi * n * x / c.period + q) for n, a, b, q in c.harmonics)
    sign = (v_est > 0) - (v_est < 0)
    f_ss = sign * c.stribeck(v_est) + c.viscous(v_est) * v_est - c.a3 * c.asymmetry(v_est)
    u_total = (u_fb + f_ss + c.offset + sb) / max(1 - sa, 0.2)
    return u_total - u_fb


def closed_loop(plant: Plant, *, sample_time: float, substeps: int, reference, controller: str = "none",
                kp: float = 0.0, ki: float = 0.0, kd: float = 0.0, kv: float = 0.0, u_open=None,
                compensation=None, compensator: Plant | None = None, u_comp_given=None,
                encoder_resolution: float = 0.0, measurement_noise=None, dac_lsb: float = 0.0,
                u_saturation: float = U_SATURATION_V, disturbance=None, x0: float = 0.0, v0: float = 0.0,
                z0: float = 0.0) -> dict[str, np.ndarray]:
    """A sampled loop as `_closed_loop_kernels._closed_loop`: keys x_meas, u, u_comp, x, v.

    Controllers (campaign-format.md), e = r - x_meas: p kp e; pi + ki sum(e T);
    pd + kd (e_k - e_k-1)/T; pid both; pv kv (kp e - (x_meas_k - x_meas_k-1)/T).
    """
    n = len(reference)
    zeros = np.zeros(n)
    u_open = zeros if u_open is None else u_open
    dist = zeros if disturbance is None else disturbance
    noise = zeros if measurement_noise is None else measurement_noise
    comp_on = np.zeros(n, dtype=bool) if compensation is None else compensation
    out = {key: np.empty(n) for key in ("x_meas", "u", "u_comp", "x", "v")}
    h = sample_time / substeps
    x, v, v_before, z = float(x0), float(v0), float(v0), float(z0)
    integral = 0.0
    e_before = x_meas_before = None
    for k in range(n):
        x_meas = x + float(noise[k])
        if encoder_resolution > 0:
            x_meas = math.floor(x_meas / encoder_resolution + 0.5) * encoder_resolution
        if x_meas_before is None:
            x_meas_before = x_meas
        e = float(reference[k]) - x_meas
        if e_before is None:
            e_before = e
        v_est = (x_meas - x_meas_before) / sample_time
        if controller in ("pi", "pid"):
            integral += e * sample_time
        u_fb = {"none": 0.0, "p": kp * e, "pi": kp * e + ki * integral,
                "pd": kp * e + kd * (e - e_before) / sample_time,
                "pid": kp * e + ki * integral + kd * (e - e_before) / sample_time,
                "pv": kv * (kp * e - v_est)}[controller]
        u_fb += float(u_open[k])
        u_ff = 0.0
        if comp_on[k]:
            if u_comp_given is not None:
                u_ff = float(u_comp_given[k])
            elif compensator is not None:
                u_ff = feedforward(x_meas, v_est, u_fb, compensator)
        u = u_fb + u_ff
        if dac_lsb > 0:
            u = math.floor(u / dac_lsb + 0.5) * dac_lsb
        u = min(max(u, -u_saturation), u_saturation)
        out["x_meas"][k], out["u"][k], out["u_comp"][k], out["x"][k], out["v"][k] = x_meas, u, u_ff, x, v
        x, v, v_before, z = _sample(plant, x, v, v_before, z, u, float(dist[k]), substeps, h)
        e_before, x_meas_before = e, x_meas
    return out


def lugre_rhs(plant: Plant, state, u: float, dist: float) -> list[float]:
    """d(x, v, z)/dt of the continuous model (eq. 14, 38) at held command u (V, saturated)."""
    p = plant
    x, v, z = state
    g = p.stribeck(v)
    dz = v - p.sigma0 * abs(v) * z / g
    friction = p.sigma0 * z + p.sigma1 * dz + p.viscous(v) * v - p.a3 * p.asymmetry(v)
    dv = p.K * (u - p.ripple(x, u) - friction - p.offset - dist)
    return [v, dv, dz]


def ode_open_loop(plant: Plant, u, sample_time: float, *, x0: float = 0.0, v0: float = 0.0,
                  z0: float = 0.0, method: str = "LSODA", rtol: float = 1e-10,
                  atol: float = 1e-13, u_saturation: float = U_SATURATION_V) -> tuple[np.ndarray, np.ndarray]:
    """(x, v) at each sample of the continuous model, by `solve_ivp` restarted every sample."""
    from scipy.integrate import solve_ivp

    n = len(u)
    xs = np.empty(n)
    vs = np.empty(n)
    state = [float(x0), float(v0), float(z0)]
    for k in range(n):
        xs[k], vs[k] = state[0], state[1]
        uk = min(max(float(u[k]), -u_saturation), u_saturation)
        sol = solve_ivp(lambda _t, s, u_held=uk: lugre_rhs(plant, s, u_held, 0.0), (0.0, sample_time), state,
                        method=method, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at sample {k}: {sol.message}")
        state = [float(sol.y[0, -1]), float(sol.y[1, -1]), float(sol.y[2, -1])]
    return xs, vs


def ekf_nll(plant: Plant, u, x_measured, sample_time: float, substeps: int, *, noise_std: float, drift_std: float,
            measurement_variance: float, x0: float = 0.0, v0: float = 0.0,
            u_saturation: float = U_SATURATION_V) -> tuple[float, np.ndarray]:
    """(NLL, normalised innovations) of the EKF over (x, v, z, b), as `_ekf_kernels._ekf_nll`.

    State map of one sample: `substep` ``substeps`` times under drive = sat(u) - offset - b -
    f_r(x_k) - f_r'(x_k)(x - x_k), x_k the filtered position, v_before = v at the sample's start.
    Jacobians by forward differences (x 1e-7 mm, v 1e-5 mm/s, z 1e-8 mm, b 1e-5 V);
    P <- F P F^T + G G^T noise_std^2, P_bb += drift_std^2; NLL = sum log S + e^2 / S.
    """
    h = sample_time / substeps
    eps = (1e-7, 1e-5, 1e-8)
    eps_b = 1e-5

    def state_map(state, drive0, slope, x_filtered):
        x, v, z, b = state
        drive = drive0 - b - slope * (x - x_filtered)
        v_before, x_sample = v, x
        for _ in range(substeps):
            x, v, v_before, z = substep(plant, x, v, v_before, z, drive, slope, x_sample, h)
        return np.array([x, v, z])

    s = np.array([float(x0), float(v0), 0.0, 0.0])
    P = np.diag([measurement_variance, 1e-3 ** 2, 1e-4 ** 2, 0.02 ** 2])
    nll = 0.0
    innovations = np.empty(len(u))
    for k in range(len(u)):
        S = P[0, 0] + measurement_variance
        e = float(x_measured[k]) - s[0]
        nll += math.log(S) + e * e / S
        innovations[k] = e / math.sqrt(S)
        gain = P[:, 0] / S
        s = s + gain * e
        P = P - np.outer(gain, P[0, :])
        uk = min(max(float(u[k]), -u_saturation), u_saturation)
        x_filtered = s[0]
        drive0 = uk - plant.offset - plant.ripple(x_filtered, uk)
        slope = plant.ripple_slope(x_filtered, uk)
        f0 = state_map(s, drive0, slope, x_filtered)
        F = np.eye(4)
        for j in range(3):
            shifted = s.copy()
            shifted[j] += eps[j]
            F[:3, j] = (state_map(shifted, drive0, slope, x_filtered) - f0) / eps[j]
        shifted = s.copy()
        shifted[3] += eps_b
        G = np.zeros(4)
        G[:3] = (state_map(shifted, drive0, slope, x_filtered) - f0) / eps_b
        F[:3, 3] = G[:3]
        P = F @ P @ F.T + np.outer(G, G) * noise_std ** 2
        P = (P + P.T) / 2
        P[3, 3] += drift_std ** 2
        s = np.array([f0[0], f0[1], f0[2], s[3]])
    return nll, innovations
