"""Two-axis contouring on the full model of each axis (model.md), under the PID or the DSMCC (dissertation 3.4).

`simulate_contour(x_axis, y_axis, reference, angles, controller=..., case=...)` checks its
arguments, builds the plant of each axis (`model.simulate.plant_arrays`), the case's
changes (payload on Y's K, step disturbance on X) and the rig's noise, and runs
`_contour_sim_kernels._contour_loop`. The result, `ContourRun`, holds every signal.

Cases (3.4.4): ``nominal``; ``payload``, 4 kg on the Y axis (`axes.payload_params`: the
plant's K only, the controllers keep the identified K); ``step``, 3.0 V (1.05 A through
the 0.35 A/V drive) injected into X's current loop from 0.083 s to 0.75 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..errors import ContourError
from ..model.params import Params
from ..model.simulate import compensator_arrays, plant_arrays
from ..units import DAC_BITS, SUBSTEPS_DEFAULT, U_SATURATION_V
from . import axes as _axes
from ._contour_sim_kernels import _contour_loop
from .dsmcc import DSMCCSettings
from .pid import DISSERTATION_PID, PIDGains

CASES = ("nominal", "payload", "step")
CONTROLLERS = ("pid", "dsmcc")
_CTRL_CODE = {"pid": 0, "dsmcc": 1}


@dataclass(frozen=True)
class StepDisturbance:
    """Case C of 3.4.4: ``level_V`` added to the command of ``axis`` (into its current loop) on [t_on, t_off)."""

    axis: str = "X"
    level_V: float = 3.0  # 1.05 A / 0.35 A/V
    t_on_s: float = 0.083
    t_off_s: float = 0.75


@dataclass(frozen=True)
class RigSettings:
    """The rig of both axes: control period s, sub-steps, encoder mm, DAC bits, process noise V, saturation V."""

    sample_time_s: float = _axes.CONTROL_PERIOD_S
    substeps: int = SUBSTEPS_DEFAULT
    encoder_resolution_mm: float = _axes.ENCODER_RESOLUTION_MM
    dac_bits: int = DAC_BITS
    process_noise_V: float = _axes.PROCESS_NOISE_V
    u_saturation_V: float = U_SATURATION_V

    def __post_init__(self) -> None:
        if not self.sample_time_s > 0 or self.substeps < 1 or self.encoder_resolution_mm < 0 \
                or self.dac_bits < 0 or self.process_noise_V < 0 or not self.u_saturation_V > 0:
            raise ContourError(f"rig settings out of range: {self}")

    @property
    def dac_lsb_V(self) -> float:
        """One DAC step, V (0: no quantisation)."""
        return 2 * self.u_saturation_V / 2 ** self.dac_bits if self.dac_bits > 0 else 0.0


@dataclass(frozen=True)
class ContourSettings:
    """Everything of a contour run but the axes, the reference and the seed.

    compensation: add the identified friction and ripple feedforward (model.md, eq. 16-17, 37)
    to either controller. payload_kg on ``payload_axis`` of mass ``axis_mass_kg`` (case payload).
    """

    rig: RigSettings = RigSettings()
    pid: Mapping[str, PIDGains] = field(default_factory=lambda: dict(DISSERTATION_PID))
    dsmcc: DSMCCSettings = DSMCCSettings()
    compensation: bool = False
    payload_kg: float = _axes.PAYLOAD_KG
    payload_axis: str = _axes.PAYLOAD_AXIS
    axis_mass_kg: float = _axes.AXIS_MASS_KG[_axes.PAYLOAD_AXIS]
    step: StepDisturbance = StepDisturbance()

    def to_dict(self) -> dict:
        """The settings as JSON (contour.json ``settings``), units in the names."""
        r = self.rig
        return {
            "sample_time_s": r.sample_time_s, "substeps": r.substeps, "encoder_resolution_mm": r.encoder_resolution_mm,
            "dac_bits": r.dac_bits, "process_noise_V": r.process_noise_V, "u_saturation_V": r.u_saturation_V,
            "pid": {a: {"kp_V_per_mm": g.kp, "ki_V_per_mm_s": g.ki, "kd_V_s_per_mm": g.kd} for a, g in self.pid.items()},
            "dsmcc": {"c1p": list(self.dsmcc.c1p), "q_per_s": list(self.dsmcc.q), "eta_mm_s2": list(self.dsmcc.eta),
                      "width_mm_s": list(self.dsmcc.width),
                      "lowpass_hz": None if math.isinf(self.dsmcc.lowpass_hz) else self.dsmcc.lowpass_hz,
                      "bounds": self.dsmcc.bounds, "filter_midpoint": self.dsmcc.filter_midpoint},
            "compensation": self.compensation,
            "payload": {"axis": self.payload_axis, "payload_kg": self.payload_kg, "axis_mass_kg": self.axis_mass_kg},
            "step": {"axis": self.step.axis, "level_V": self.step.level_V, "t_on_s": self.step.t_on_s,
                     "t_off_s": self.step.t_off_s},
        }


@dataclass(frozen=True, eq=False)
class ContourRun:
    """One simulated run; (n, 2) signals have X in column 0 and Y in column 1."""

    controller: str
    case: str
    t_s: np.ndarray
    reference_mm: np.ndarray
    x_mm: np.ndarray  # true position
    x_meas_mm: np.ndarray  # encoder
    u_V: np.ndarray  # command as applied (DAC, saturation)
    u_ff_V: np.ndarray  # feedforward part of u
    s_mm_s: np.ndarray  # DSMCC sliding variable (t, n); zeros for PID
    disturbance_V: np.ndarray  # eq. 14's d per axis: the step (negated: it adds to the drive) and the noise
    saturated_samples: int


def required_command_V(axis: Params, velocity_mm_s: np.ndarray, acceleration_mm_s2: np.ndarray) -> float:
    """Largest |u| (V) the reference needs on ``axis`` by the model: |a| / K + static friction (eq. 37)."""
    u = np.abs(acceleration_mm_s2) / axis.motor.K
    fr = axis.friction
    if fr is not None:
        u = u + np.abs(fr.steady_state(velocity_mm_s)) + fr.a3
    else:
        u = u + axis.motor.f_c + axis.motor.c_v * np.abs(velocity_mm_s)
    return float(np.max(u)) if u.size else 0.0


def check_feed(x_axis: Params, y_axis: Params, reference, *, u_saturation_V: float = U_SATURATION_V,
               what: str = "the reference") -> None:
    """ContourError before simulating when the reference needs more than the drive's +-u_saturation_V."""
    for i, (name, axis) in enumerate(zip(_axes.AXES, (x_axis, y_axis))):
        need = required_command_V(axis, reference.velocity_mm_s[:, i], reference.acceleration_mm_s2[:, i])
        if need >= u_saturation_V:
            raise ContourError(f"{what} at {reference.feed_mm_s:g} mm/s needs {need:.2f} V on the {name} axis "
                               f"(|a|/K + friction), beyond the drive's +-{u_saturation_V:g} V: lower --feed")


def simulate_contour(x_axis: Params, y_axis: Params, reference, angles_rad: np.ndarray, *, controller: str,
                     case: str = "nominal", settings: ContourSettings = ContourSettings(),
                     rng: np.random.Generator | None = None) -> ContourRun:
    """Simulate both axes following ``reference`` under ``controller`` ("pid" or "dsmcc") in ``case``.

    x_axis, y_axis: the axes' `Params` (need ``motor``), plant and controller model at once.
    reference: a sampled reference (`feed.Reference`: position_mm, velocity_mm_s,
    acceleration_mm_s2 (n, 2), t_s, sample_time_s), sampled at the rig's control period.
    angles_rad: the path tangent's angle at each sample (eq. 60; `dsmcc.tangent_angles`), (n,).
    rng: the process noise's generator (none: no process noise).
    """
    if controller not in CONTROLLERS:
        raise ContourError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
    if case not in CASES:
        raise ContourError(f"unknown case {case!r}; expected one of {', '.join(CASES)}")
    rig = settings.rig
    dt, rp, rv, ra = reference_arrays(reference, rig.sample_time_s)
    n = rp.shape[0]
    if rp.shape != (n, 2) or rv.shape != (n, 2) or ra.shape != (n, 2) or n < 3:
        raise ContourError(f"the reference must be planar (n, 2) with n >= 3 samples, got {rp.shape}")
    angles = np.asarray(angles_rad, dtype=float)
    if angles.shape != (n,) or not np.all(np.isfinite(angles)):
        raise ContourError(f"angles_rad must be {n} finite tangent angles, got shape {angles.shape}")
    if controller == "dsmcc":
        settings.dsmcc.check_period(dt)
    for name, axis in zip(_axes.AXES, (x_axis, y_axis)):
        if axis.motor is None:
            raise ContourError(f"the {name} axis has no 'motor' section (K)")
    plants = [x_axis, y_axis]
    if case == "payload":
        i = _axes.AXES.index(settings.payload_axis)
        plants[i] = _axes.payload_params(plants[i], axis_mass_kg=settings.axis_mass_kg, payload_kg=settings.payload_kg)
    plant, orders, ha, hb, hq = stacked_plants(plants)
    comps = [compensator_arrays(p) for p in (x_axis, y_axis)]
    comp = np.stack([c[0] for c in comps])
    corders, cha, chb, chq = _padded([c[1:] for c in comps])

    dist = process_noise_V(rng, rig.process_noise_V, (n, 2))
    t = np.asarray(reference.t_s, dtype=float)
    if case == "step":
        st = settings.step
        on = (t >= st.t_on_s) & (t < st.t_off_s)
        dist[on, _axes.AXES.index(st.axis)] -= st.level_V  # injected current: d = -level (eq. 14)
    theta = np.concatenate([angles, angles[-1:], angles[-1:]])
    pid = np.array([[settings.pid[a].kp, settings.pid[a].ki, settings.pid[a].kd] for a in _axes.AXES])
    ds = settings.dsmcc
    k_nom = np.array([x_axis.motor.K, y_axis.motor.K])
    outs = [np.zeros((n, 2)) for _ in range(5)]
    saturated = _contour_loop(
        dt, int(rig.substeps), plant, orders, ha, hb, hq, rp[0].copy(),
        _CTRL_CODE[controller], pid, k_nom, np.array(ds.c1p, float), np.array(ds.q, float),
        np.array(ds.eta, float), np.array(ds.width, float), ds.lowpass_alpha(dt), ds.bounds == "last-sample",
        bool(ds.filter_midpoint),
        rp, rv, ra, theta,
        bool(settings.compensation), comp, corders, cha, chb, chq,
        np.full(2, rig.encoder_resolution_mm), np.zeros((n, 2)), rig.dac_lsb_V, rig.u_saturation_V, dist, *outs)
    x, xm, u, uff, s = outs
    return ContourRun(controller=controller, case=case, t_s=t, reference_mm=rp, x_mm=x, x_meas_mm=xm, u_V=u,
                      u_ff_V=uff, s_mm_s=s, disturbance_V=dist, saturated_samples=int(saturated))


def reference_arrays(reference, rig_sample_time_s: float, *, rig: str = "the rig"
                     ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(period s, position mm, velocity mm/s, acceleration mm/s^2) of a sampled reference, the
    signals as C-contiguous float arrays for the kernels (also `r3_simulate.simulate_r3`).

    ContourError, naming ``rig``, when the reference's period is not the rig's ``rig_sample_time_s``.
    """
    dt = float(reference.sample_time_s)
    if not math.isclose(dt, rig_sample_time_s, rel_tol=1e-9):
        raise ContourError(f"the reference is sampled every {dt} s, {rig} runs every {rig_sample_time_s} s")
    return (dt, np.ascontiguousarray(reference.position_mm, dtype=float),
            np.ascontiguousarray(reference.velocity_mm_s, dtype=float),
            np.ascontiguousarray(reference.acceleration_mm_s2, dtype=float))


def stacked_plants(axes) -> tuple[np.ndarray, ...]:
    """The kernels' plant of each axis (`model.simulate.plant_arrays`: ripple eq. 16-17, LuGre eq. 29/38):
    (plant (m, N_PLANT), orders, a, b, phase (m, H) from `_padded`) for m axes' `Params`."""
    pa = [plant_arrays(p) for p in axes]
    return (np.stack([p.plant for p in pa]), *_padded([(p.orders, p.ha, p.hb, p.hq) for p in pa]))


def process_noise_V(rng: np.random.Generator | None, sigma_V: float, shape: tuple[int, int]) -> np.ndarray:
    """White process noise of the rig (eq. 14's d), V, (n, axes): N(0, sigma_V) per sample and axis
    drawn from ``rng``; zeros when rng is None or sigma_V is 0."""
    dist = np.zeros(shape)
    if rng is not None and sigma_V > 0:
        dist += rng.normal(0.0, sigma_V, size=shape)
    return dist


def _padded(sets):
    """Per-axis harmonic arrays (orders, a, b, phase) as (axes, H) arrays, shorter rows padded with
    zero-amplitude first-order harmonics (which add nothing to the ripple)."""
    h = max(1, max(len(s[0]) for s in sets))
    out = [np.zeros((len(sets), h)) for _ in range(4)]
    out[0][:] = 1.0
    for i, s in enumerate(sets):
        m = len(s[0])
        for j in range(4):
            out[j][i, :m] = s[j]
    return tuple(np.ascontiguousarray(a) for a in out)

