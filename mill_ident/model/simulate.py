"""Public simulation of the plant (model.md eq. 14-17, 29, 38): checks, prepares, calls the kernels.

Sample convention: row k holds x measured at t_k and the command u[k] held over
[t_k, t_k + T) (zero-order hold). See `_kernels` for the integrator (a second-order
linearly implicit exponential midpoint scheme, ``SUBSTEPS_DEFAULT`` sub-steps per sample) and
`reference` for its plain-Python twin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import StageError
from ..units import DAC_BITS, SUBSTEPS_DEFAULT, U_SATURATION_V, CONTROLLER_CODES
from . import _kernels as kern
from .params import FrictionParams, Params

#: Pre-sliding displacement (mm) assumed for bristle stiffness when a parameter set has
#: no dynamic stage: sigma0 = (a0 + a1) / this (a near-Coulomb, stiff-bristle friction).
DEFAULT_PRESLIDING_MM = 1e-3

_EMPTY = np.zeros(0)


@dataclass(frozen=True)
class PlantArrays:
    """A parameter set flattened for the kernels."""

    plant: np.ndarray  # layout of _kernels (N_PLANT)
    orders: np.ndarray
    ha: np.ndarray
    hb: np.ndarray
    hq: np.ndarray


def plant_arrays(params: Params, *, dynamic_asymmetry: bool = True) -> PlantArrays:
    """Flatten ``params`` for simulation.

    Needs ``motor``. Friction: the LuGre set; without it, Coulomb + viscous from the
    rigid stage; without sigma0/sigma1, stiff bristles (sigma0 = (a0+a1)/1 µm, sigma1 = 0).
    The asymmetry term uses a3_dyn where present (eq. 38) unless ``dynamic_asymmetry`` is False.
    """
    if params.motor is None:
        raise StageError("simulation needs the motor constant K ('motor' section of the parameters)")
    fr = params.friction
    if fr is None:
        fr = FrictionParams(a0=max(params.motor.f_c, 0.0), a1=0.0, v0=1.0,
                            a2=max(params.motor.c_v, 0.0), a3=0.0)
    sigma0 = fr.sigma0 if fr.sigma0 is not None else max(fr.a0 + fr.a1, 1e-6) / DEFAULT_PRESLIDING_MM
    sigma1 = fr.sigma1 if fr.sigma1 is not None else 0.0
    a3 = fr.a3_dyn if (dynamic_asymmetry and fr.a3_dyn is not None) else fr.a3
    ripple = params.ripple
    period = ripple.period if ripple is not None else 1.0
    plant = np.zeros(kern.N_PLANT)
    plant[kern.I_K] = params.motor.K
    plant[kern.I_OFFSET] = params.motor.offset
    plant[kern.I_P] = period
    plant[kern.I_A0] = fr.a0
    plant[kern.I_A1] = fr.a1
    plant[kern.I_V0] = fr.v0
    plant[kern.I_A2] = fr.a2
    plant[kern.I_A3] = a3
    plant[kern.I_SIGMA0] = sigma0
    plant[kern.I_SIGMA1] = sigma1
    plant[kern.I_VB] = fr.vb
    if ripple is not None and ripple.harmonics:
        orders, ha, hb, hq = ripple.arrays()
        if np.any(orders < 1) or np.any(orders != np.round(orders)):
            raise StageError(f"ripple harmonic orders must be positive integers, got {orders.tolist()}")
    else:
        orders = ha = hb = hq = _EMPTY
    return PlantArrays(plant, orders, ha, hb, hq)


def compensator_arrays(params: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The feedforward of ``params`` for `_kernels._feedforward`: (comp, orders, a, b, phase).

    Ripple (eq. 16-17), static friction F_ss (eq. 37, with a3) and the constant offset.
    Missing parts contribute nothing.
    """
    comp = np.zeros(8)
    comp[0] = 1.0
    comp[3] = 1.0
    comp[6] = 0.05
    if params.ripple is not None:
        comp[0] = params.ripple.period
    fr = params.friction
    if fr is not None:
        comp[1:7] = [fr.a0, fr.a1, fr.v0, fr.a2, fr.a3, fr.vb]
    elif params.motor is not None:
        comp[1] = params.motor.f_c
        comp[4] = params.motor.c_v
    if params.motor is not None:
        comp[7] = params.motor.offset
    if params.ripple is not None and params.ripple.harmonics:
        orders, ha, hb, hq = params.ripple.arrays()
    else:
        orders = ha = hb = hq = _EMPTY
    return comp, orders, ha, hb, hq


@dataclass(frozen=True)
class OpenLoopResult:
    x: np.ndarray  # mm, at each sample instant
    v: np.ndarray  # mm/s


def simulate_open_loop(params: Params, u: np.ndarray, sample_time: float, *, x0: float = 0.0,
                       v0: float = 0.0, z0: float = 0.0, substeps: int = SUBSTEPS_DEFAULT,
                       disturbance: np.ndarray | None = None) -> OpenLoopResult:
    """Free-run the plant on a command u (V) sampled every ``sample_time`` s (eq. 14, 38)."""
    u = np.ascontiguousarray(u, dtype=np.float64)
    if u.ndim != 1 or u.size == 0:
        raise StageError("u must be a non-empty 1-D array")
    if not sample_time > 0:
        raise StageError(f"sample_time must be > 0 s, got {sample_time}")
    if substeps < 1:
        raise StageError(f"substeps must be >= 1, got {substeps}")
    pa = plant_arrays(params)
    dist = np.zeros(u.size) if disturbance is None else np.ascontiguousarray(disturbance, dtype=np.float64)
    x = np.empty(u.size)
    v = np.empty(u.size)
    kern._open_loop(u, float(sample_time), int(substeps), pa.plant, pa.orders, pa.ha, pa.hb, pa.hq,
                    float(x0), float(v0), float(z0), dist, x, v)
    return OpenLoopResult(x, v)


@dataclass(frozen=True)
class LoopSettings:
    """Rig imperfections of a closed-loop run (all optional: zero means ideal)."""

    encoder_resolution: float = 0.0  # mm per count
    dac_bits: int = DAC_BITS  # 0: no quantisation
    u_saturation: float = U_SATURATION_V  # V
    substeps: int = SUBSTEPS_DEFAULT


@dataclass(frozen=True)
class ClosedLoopResult:
    x_meas: np.ndarray  # mm, as the encoder reads it
    u: np.ndarray  # V, total command sent to the drive (after DAC and saturation)
    u_comp: np.ndarray  # V, feedforward part
    x: np.ndarray  # mm, true position
    v: np.ndarray  # mm/s, true velocity


def simulate_closed_loop(params: Params, *, sample_time: float, reference: np.ndarray,
                         controller_type: str = "none", kp: float = 0.0, ki: float = 0.0,
                         kd: float = 0.0, kv: float = 0.0, u_open: np.ndarray | None = None,
                         compensation: np.ndarray | None = None,
                         compensator: Params | None = None, u_comp_given: np.ndarray | None = None,
                         settings: LoopSettings = LoopSettings(), x0: float = 0.0, v0: float = 0.0,
                         z0: float = 0.0, measurement_noise: np.ndarray | None = None,
                         disturbance: np.ndarray | None = None) -> ClosedLoopResult:
    """Run the plant ``params`` under a sampled controller (campaign-format.md controller types).

    u = u_open + u_fb(r - x_meas) + u_ff, where u_ff (V) is, on samples where
    ``compensation`` is True, ``u_comp_given`` if given, else the model feedforward of
    ``compensator`` (ripple + static friction + offset, eq. 16-17, 37).
    """
    r = np.ascontiguousarray(reference, dtype=np.float64)
    n = r.size
    if controller_type not in kern_codes():
        raise StageError(f"unknown controller type {controller_type!r}; expected one of "
                         f"{', '.join(kern_codes())}")
    pa = plant_arrays(params)

    def arr(a, default=0.0):
        if a is None:
            return np.full(n, default, dtype=np.float64)
        a = np.ascontiguousarray(a, dtype=np.float64)
        if a.shape != (n,):
            raise StageError(f"array of shape {a.shape} given where ({n},) was expected")
        return a

    comp_on = np.zeros(n, dtype=np.bool_) if compensation is None else np.ascontiguousarray(compensation, dtype=np.bool_)
    if u_comp_given is not None:
        ff_mode = 1
    elif compensator is not None:
        ff_mode = 2
    else:
        ff_mode = 0
    comp, corders, cha, chb, chq = compensator_arrays(compensator if compensator is not None else Params())
    lsb = 2 * settings.u_saturation / 2 ** settings.dac_bits if settings.dac_bits > 0 else 0.0
    outs = [np.empty(n) for _ in range(5)]
    kern._closed_loop(float(sample_time), int(settings.substeps), pa.plant, pa.orders, pa.ha, pa.hb, pa.hq,
                      float(x0), float(v0), float(z0), CONTROLLER_CODES[controller_type], float(kp),
                      float(ki), float(kd), float(kv), r, arr(u_open), comp_on, ff_mode, arr(u_comp_given),
                      comp, corders, cha, chb, chq, float(settings.encoder_resolution),
                      arr(measurement_noise), float(lsb), float(settings.u_saturation), arr(disturbance),
                      *outs)
    return ClosedLoopResult(*outs)


def kern_codes() -> tuple[str, ...]:
    return tuple(CONTROLLER_CODES)
