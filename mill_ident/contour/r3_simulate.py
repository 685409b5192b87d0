"""Three-axis contouring on the full model of each axis (model.md) under the R^3 controllers (dissertation ch. 4).

`simulate_r3(axes, reference, frames, control=..., rig=..., rng=...)` checks its arguments,
flattens each axis's model (`model.simulate.plant_arrays`: ripple eq. 16-17, LuGre eq. 29/38),
and runs `_r3_loop`, a numba loop that calls the plant's own sample step and the rig's encoder
and DAC (`model.blocks`: the very functions of `model._plant_kernels` and
`_closed_loop_kernels`): nothing of the plant is re-derived here. The law is the one
`r3_control` writes out (eq. 111-117 and 118-133); the estimates are those of `r3` (eq. 103,
ch. 4.3), computed inline; `r3.linear_estimate` and `r3.substitute_estimate` are their slow twins.

**Axes.** X and Y are the chapter 3 twins (`axes.twin_axis`: the thesis-x truth with
K = 200.2 and 341.7 mm/(s^2 V)). **The Z axis preset** (`twin_z_axis`) -- what chapter 2.1 gives:
a current-mode drive of 1 A/V (Aerotech Soloist CP10) and an encoder of 0.09 um. Chosen here
(not in the text): the same linear-motor family as X and Y (the thesis-x axis: K = 342.24
mm/(s^2 V) through a 0.35 A/V drive is 977.8 mm/(s^2 A)) carrying a 31.3 kg counterbalanced
slide (no gravity load), so K_Z = 1 A/V x 977.8 mm/(s^2 A) x 16 kg / 31.3 kg = 500 mm/(s^2 V)
(`Z_K_MM_S2_V`; 16 kg the Y slide's mass, `axes.AXIS_MASS_KG`);
its friction and ripple are the thesis-x forces in amperes, i.e. the thesis-x values in V times
0.35 (V of a 0.35 A/V drive -> V of a 1 A/V drive), and sigma0, sigma1 likewise.

**Rig** (`R3Rig`): control period 0.5 ms (the text's "saturation at 0.4315 s" is a multiple of
0.5 ms, not of 1 ms; the normal loop's sqrt(k_pn) = 387 rad/s needs the faster rate),
2 sub-steps, encoders 0.02 / 0.02 / 0.09 um (ch. 2.1), 16-bit DAC, saturation +-10 V on every
axis, white process noise 0.002 V per sample per axis (the chapter 2 twin's).

Sample convention (as every kernel of `model`): row k holds the true position at t_k, the encoder
reading then, and the command computed from it and held over [t_k, t_k + T).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ContourError
from ..model._jit import JIT, njit
from ..model.blocks import drive_command as _drive_command
from ..model.blocks import encoder as _encoder
from ..model.blocks import prepare as _prepare
from ..model.params import Params
from ..twin import preset
from ..units import DAC_BITS, SUBSTEPS_DEFAULT, U_SATURATION_V
from . import axes as _axes
from ._contour_blocks import drop_stale_cache, plant_step
from .r3 import V_MIN_MM_S
from .r3_control import R3ControlSettings, nominal_model
from .simulate import process_noise_V, reference_arrays, stacked_plants

#: Axes of every (n, 3) signal.
AXES_R3 = ("X", "Y", "Z")
#: Z axis (ch. 2.1 and the module docstring): drive gain A/V, encoder mm, K mm/(s^2 V).
Z_DRIVE_GAIN_A_V = 1.0
Z_ENCODER_RESOLUTION_MM = 9e-5
Z_K_MM_S2_V = 500.0
#: The thesis-x axis's drive gain, A/V (ch. 3.4: 1.05 A through 0.35 A/V).
XY_DRIVE_GAIN_A_V = 0.35
#: The control period of the R^3 loops, s.
CONTROL_PERIOD_R3_S = 5e-4


drop_stale_cache(__file__)


def twin_z_axis() -> Params:
    """The Z axis preset (module docstring): K = 500 mm/(s^2 V); thesis-x friction and ripple x 0.35."""
    truth, _ = preset("thesis-x")
    scale = XY_DRIVE_GAIN_A_V / Z_DRIVE_GAIN_A_V
    motor = replace(truth.motor, K=Z_K_MM_S2_V, f_c=truth.motor.f_c * scale, c_v=truth.motor.c_v * scale,
                    offset=truth.motor.offset * scale)
    ripple = replace(truth.ripple, harmonics=tuple(replace(h, a=h.a, b=h.b * scale) for h in truth.ripple.harmonics))
    fr = truth.friction
    friction = replace(fr, a0=fr.a0 * scale, a1=fr.a1 * scale, a2=fr.a2 * scale, a3=fr.a3 * scale,
                       a3_dyn=None if fr.a3_dyn is None else fr.a3_dyn * scale, sigma0=fr.sigma0 * scale,
                       sigma1=fr.sigma1 * scale)
    return replace(truth, campaign="ch4-z", motor=motor, ripple=ripple, friction=friction)


def twin_axes_r3() -> tuple[Params, Params, Params]:
    """(X, Y, Z) twins of the 3-axis micro mill (module docstring)."""
    return _axes.twin_axis("X"), _axes.twin_axis("Y"), twin_z_axis()


@dataclass(frozen=True)
class R3Rig:
    """The rig of the three axes: period s, sub-steps, encoders mm (X, Y, Z), DAC bits, noise V, saturation V."""

    sample_time_s: float = CONTROL_PERIOD_R3_S
    substeps: int = SUBSTEPS_DEFAULT
    encoder_resolution_mm: tuple[float, float, float] = (_axes.ENCODER_RESOLUTION_MM, _axes.ENCODER_RESOLUTION_MM,
                                                        Z_ENCODER_RESOLUTION_MM)
    dac_bits: int = DAC_BITS
    process_noise_V: float = _axes.PROCESS_NOISE_V
    u_saturation_V: float = U_SATURATION_V

    def __post_init__(self) -> None:
        enc = tuple(self.encoder_resolution_mm)
        if not (self.sample_time_s > 0 and self.substeps >= 1 and len(enc) == 3 and all(e >= 0 for e in enc)
                and self.dac_bits >= 0 and self.process_noise_V >= 0 and self.u_saturation_V > 0):
            raise ContourError(f"R^3 rig settings out of range: {self}")

    @property
    def dac_lsb_V(self) -> float:
        """One DAC step, V (0: no quantisation)."""
        return 2 * self.u_saturation_V / 2 ** self.dac_bits if self.dac_bits > 0 else 0.0

    def to_dict(self) -> dict:
        """JSON form, units in the names."""
        return {"sample_time_s": self.sample_time_s, "substeps": self.substeps,
                "encoder_resolution_mm": list(self.encoder_resolution_mm), "dac_bits": self.dac_bits,
                "process_noise_V": self.process_noise_V, "u_saturation_V": self.u_saturation_V}


@dataclass(frozen=True, eq=False)
class R3Run:
    """One simulated R^3 run; (n, 3) signals have X, Y, Z in columns 0, 1, 2.

    estimate_mm: the outer loop's error in the frame (e_t, eps_n, eps_b), mm (eq. 103 or 108).
    saturated: (n,) True where some axis's command reached +-u_saturation_V.
    """

    t_s: np.ndarray
    reference_mm: np.ndarray
    x_mm: np.ndarray
    x_meas_mm: np.ndarray
    u_V: np.ndarray
    estimate_mm: np.ndarray
    saturated: np.ndarray
    disturbance_V: np.ndarray

    @property
    def saturated_samples(self) -> int:
        """Number of samples on which some axis saturated."""
        return int(np.count_nonzero(self.saturated))


@njit(**JIT)
def _r3_loop(dt, substeps, plant, orders, ha, hb, hq, x_start,
             frames, rp, rv, ra, speed, arc, kp, kd, b_nom, c_nom, substitute, v_min,
             ismc, g_gain, gi_gain, gs_gain,
             encoder_res, dac_lsb, u_sat, dist,
             x_out, xm_out, u_out, eps_out, sat_out):
    """Run the three axes over the n reference samples (module docstring of `r3_control` for the law).

    plant (3, N_PLANT); orders, ha, hb, hq (3, H); x_start (3,) mm (at rest, relaxed bristles).
    frames (n + 2, 3, 3): F_{k} at row k + 1, rows 0 and n + 1 repeat the ends. rp, rv, ra (n, 3)
    reference mm, mm/s, mm/s^2; speed (n,) its feedrate mm/s; arc (n,) its
    arc length mm (non-decreasing). kp (3,) 1/s^2, kd (3,) 1/s in
    (t, n, b); b_nom (3,) mm/(s^2 V), c_nom (3,) 1/s. substitute: 1 for the estimate of ch. 4.3,
    0 for eq. 103. ismc: 1 adds eq. 124 with g_gain, gi_gain (3,) 1/s, gs_gain (3,) mm/s^3.
    encoder_res (3,) mm; dac_lsb, u_sat V; dist (n, 3) V.
    Outputs (n, 3): true x, encoder x_m, command u (V, as applied), estimate (t, n, b) mm; sat_out (n,).
    """
    n = rp.shape[0]
    p0 = _prepare(plant[0], hq[0], dt, substeps)
    p1 = _prepare(plant[1], hq[1], dt, substeps)
    p2 = _prepare(plant[2], hq[2], dt, substeps)
    x = x_start.copy()
    v = np.zeros(3)
    vp = np.zeros(3)
    z = np.zeros(3)
    xm = np.zeros(3)
    xm1 = np.zeros(3)
    err = np.zeros(3)
    e = np.zeros(3)
    eps = np.zeros(3)
    eps1 = np.zeros(3)
    eta = np.zeros(3)
    eta1 = np.zeros(3)
    eta2 = np.zeros(3)
    deps = np.zeros(3)
    deta = np.zeros(3)
    ddeta = np.zeros(3)
    w1m = np.zeros((3, 3))
    w2m = np.zeros((3, 3))
    uc = np.zeros(3)
    u_outer = np.zeros(3)
    u_cmd = np.zeros(3)
    p_hat = np.zeros(3)
    # ISMC states: nominal model position and velocity, int gamma (= x_r - x_m), int S, int sign(S)
    xr = x_start.copy()
    vr = np.zeros(3)
    gam_int1 = np.zeros(3)
    s_int1 = np.zeros(3)
    sgn_int = np.zeros(3)
    saturated = 0
    for k in range(n):
        for i in range(3):
            xm[i] = _encoder(x[i], encoder_res[i])
        if k == 0:
            for i in range(3):
                xm1[i] = xm[i]
        fk = frames[k + 1]
        fn = frames[k + 2]
        fp = frames[k]
        for i in range(3):
            err[i] = rp[k, i] - xm[i]
        for a in range(3):
            s = 0.0
            for i in range(3):
                s += fk[i, a] * err[i]
            e[a] = s
        eps[0] = e[0]
        eps[1] = e[1]
        eps[2] = e[2]
        if substitute and speed[k] >= v_min:
            # P: the reference where its arc length is sigma_D - e_t (eq. 105-106 in arc length)
            target = arc[k] - e[0]
            if target <= arc[0]:
                tau = 0.0
            elif target >= arc[n - 1]:
                tau = n - 1.0
            else:
                lo = 0
                hi = n - 1
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if arc[mid] <= target:
                        lo = mid
                    else:
                        hi = mid
                tau = lo + (target - arc[lo]) / (arc[hi] - arc[lo])
            j = int(math.floor(tau))
            if j > n - 2:
                j = n - 2
            s = tau - j
            h00 = 2 * s ** 3 - 3 * s ** 2 + 1
            h10 = s ** 3 - 2 * s ** 2 + s
            h01 = -2 * s ** 3 + 3 * s ** 2
            h11 = s ** 3 - s ** 2
            for i in range(3):
                p_hat[i] = h00 * rp[j, i] + h10 * dt * rv[j, i] + h01 * rp[j + 1, i] + h11 * dt * rv[j + 1, i]
            for a in (1, 2):
                s2 = 0.0
                for i in range(3):
                    s2 += fk[i, a] * (p_hat[i] - xm[i])
                eps[a] = s2
        for a in range(3):
            eta[a] = eps[a] - e[a]
        if k == 0:
            for a in range(3):
                eps1[a] = eps[a]
                eta1[a] = eta[a]
                eta2[a] = eta[a]
        for a in range(3):
            deps[a] = (eps[a] - eps1[a]) / dt
            deta[a] = (eta[a] - eta1[a]) / dt
            ddeta[a] = (eta[a] - 2.0 * eta1[a] + eta2[a]) / (dt * dt)
        # T F' and T F'' (T = F^T), F' = (F_{k+1} - F_k) / dt, F'' = (F_{k+1} - 2 F_k + F_{k-1}) / dt^2
        for a in range(3):
            for c in range(3):
                s1 = 0.0
                s2 = 0.0
                for i in range(3):
                    s1 += fk[i, a] * (fn[i, c] - fk[i, c])
                    s2 += fk[i, a] * (fn[i, c] - 2.0 * fk[i, c] + fp[i, c])
                w1m[a, c] = s1 / dt
                w2m[a, c] = s2 / (dt * dt)
        for a in range(3):
            s = kp[a] * eps[a] + kd[a] * deps[a] + ddeta[a]
            for c in range(3):
                s += -2.0 * w1m[a, c] * deps[c] - w2m[a, c] * eps[c] + 2.0 * w1m[a, c] * deta[c] + w2m[a, c] * eta[c]
            uc[a] = s
        for i in range(3):
            s = 0.0
            for a in range(3):
                s += fk[i, a] * uc[a]
            vhat = (xm[i] - xm1[i]) / dt
            u_outer[i] = (s + ra[k, i] + c_nom[i] * vhat) / b_nom[i]
            u_cmd[i] = u_outer[i]
        if ismc:
            for i in range(3):
                gam_int = xr[i] - xm[i]
                gam = (gam_int - gam_int1[i]) / dt
                s_int = -gam - g_gain[i] * gam_int
                if k > 0:
                    sv = (s_int - s_int1[i]) / dt
                    if sv > 0.0:
                        sgn_int[i] += dt
                    elif sv < 0.0:
                        sgn_int[i] -= dt
                u_cmd[i] = u_outer[i] + ((g_gain[i] - c_nom[i]) * gam - gi_gain[i] * s_int
                                         - gs_gain[i] * sgn_int[i]) / b_nom[i]
                gam_int1[i] = gam_int
                s_int1[i] = s_int
                # nominal model b / (s + c) under the held outer command, exact over the sample
                acc = b_nom[i] * u_outer[i]
                if c_nom[i] > 1e-9:
                    ec = math.exp(-c_nom[i] * dt)
                    v_inf = acc / c_nom[i]
                    xr[i] += v_inf * dt + (vr[i] - v_inf) * (1.0 - ec) / c_nom[i]
                    vr[i] = v_inf + (vr[i] - v_inf) * ec
                else:
                    xr[i] += vr[i] * dt + 0.5 * acc * dt * dt
                    vr[i] += acc * dt
        sat_here = False
        for i in range(3):
            total = u_cmd[i]
            if total >= u_sat or total <= -u_sat:
                sat_here = True
            u_cmd[i] = _drive_command(total, dac_lsb, u_sat)
            x_out[k, i] = x[i]
            xm_out[k, i] = xm[i]
            u_out[k, i] = u_cmd[i]
            eps_out[k, i] = eps[i]
            xm1[i] = xm[i]
            eps1[i] = eps[i]
            eta2[i] = eta1[i]
            eta1[i] = eta[i]
        sat_out[k] = sat_here
        if sat_here:
            saturated += 1
        plant_step(x, v, vp, z, 0, u_cmd[0], dist[k, 0], p0, substeps, orders, ha, hb)
        plant_step(x, v, vp, z, 1, u_cmd[1], dist[k, 1], p1, substeps, orders, ha, hb)
        plant_step(x, v, vp, z, 2, u_cmd[2], dist[k, 2], p2, substeps, orders, ha, hb)
    return saturated


def required_command_r3_V(axis: Params, velocity_mm_s, acceleration_mm_s2) -> float:
    """Largest |u| (V) the reference needs on ``axis`` by the model: |a| / K + static friction."""
    u = np.abs(np.asarray(acceleration_mm_s2, dtype=float)) / axis.motor.K
    fr = axis.friction
    if fr is not None:
        u = u + np.abs(fr.steady_state(np.asarray(velocity_mm_s, dtype=float))) + fr.a3
    return float(np.max(u)) if u.size else 0.0


def simulate_r3(axes, reference, frames, *, control: R3ControlSettings = R3ControlSettings(),
                rig: R3Rig = R3Rig(), rng: np.random.Generator | None = None) -> R3Run:
    """Simulate X, Y, Z following ``reference`` (a `feed.Reference` of a 3-axis path) in ``frames``.

    axes: three `Params` (X, Y, Z) with a ``motor`` section: the plant and, unchanged, the
    controllers' nominal b = K and c = K c_v. frames: a `frames.MovingFrames` or an (n, 3, 3)
    array, one frame per reference sample. rng: the process noise's generator (None: no noise).
    Raises ContourError for a planar reference, a wrong period or frame count, a missing motor
    section, or a reference the drives cannot follow (|a|/K + friction >= the saturation).
    """
    axes = tuple(axes)
    if len(axes) != 3:
        raise ContourError(f"the R^3 simulation needs three axes (X, Y, Z), got {len(axes)}")
    for name, axis in zip(AXES_R3, axes):
        if not isinstance(axis, Params) or axis.motor is None:
            raise ContourError(f"the {name} axis has no 'motor' section (K): it cannot be simulated")
    dt, rp, rv, ra = reference_arrays(reference, rig.sample_time_s, rig="the R^3 rig")
    n = rp.shape[0]
    if rp.shape != (n, 3) or n < 3:
        raise ContourError(f"the R^3 simulation needs an (n, 3) reference with n >= 3 samples, got {rp.shape}")
    f = np.asarray(getattr(frames, "frames", frames), dtype=float)
    if f.shape != (n, 3, 3) or not np.isfinite(f).all():
        raise ContourError(f"frames: expected {n} finite 3x3 frames (one per reference sample), got shape {f.shape}")
    for name, axis, i in zip(AXES_R3, axes, range(3)):
        need = required_command_r3_V(axis, rv[:, i], ra[:, i])
        if need >= rig.u_saturation_V:
            raise ContourError(f"the reference at {reference.feed_mm_s:g} mm/s needs {need:.2f} V on the {name} axis "
                               f"(|a|/K + friction), beyond the drive's +-{rig.u_saturation_V:g} V: lower the feed")
    speed = np.ascontiguousarray(reference.speed_mm_s if reference.speed_mm_s is not None
                                 else np.linalg.norm(rv, axis=1), dtype=float)
    arc = np.ascontiguousarray(reference.arc_mm if reference.arc_mm is not None
                               else np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(rp, axis=0), axis=1))]),
                               dtype=float)
    plant, orders, ha, hb, hq = stacked_plants(axes)
    nominal = np.array([nominal_model(p) for p in axes])
    padded = np.ascontiguousarray(np.concatenate([f[:1], f, f[-1:]]))
    dist = process_noise_V(rng, rig.process_noise_V, (n, 3))
    ism = control.ismc
    x, xm, u, eps = (np.zeros((n, 3)) for _ in range(4))
    sat = np.zeros(n, dtype=np.bool_)
    _r3_loop(dt, int(rig.substeps), plant, orders, ha, hb, hq, rp[0].copy(),
             padded, rp, rv, ra, speed, arc, control.gains.kp, control.gains.kd,
             np.ascontiguousarray(nominal[:, 0]), np.ascontiguousarray(nominal[:, 1]),
             control.estimate == "substitute", V_MIN_MM_S,
             control.uses_ismc, np.array(ism.G, float), np.array(ism.G_I, float), np.array(ism.G_S, float),
             np.array(rig.encoder_resolution_mm, float), rig.dac_lsb_V, rig.u_saturation_V, dist,
             x, xm, u, eps, sat)
    return R3Run(t_s=np.asarray(reference.t_s, dtype=float), reference_mm=rp, x_mm=x, x_meas_mm=xm, u_V=u,
                 estimate_mm=eps, saturated=sat, disturbance_V=dist)
