"""Public simulation of the plant (model.md eq. 14-17, 29, 38): checks, prepares, calls the kernels.

Sample convention: row k holds x measured at t_k and the command u[k] held over
[t_k, t_k + T) (zero-order hold). See `_plant_kernels` for the integrator (a second-order
linearly implicit exponential midpoint scheme, ``SUBSTEPS_DEFAULT`` sub-steps per sample) and
`reference` for its plain-Python twin. Bad arguments raise `StageError` naming the argument;
no function here returns a trajectory of zeros for an unusable input.

- `simulate_open_loop`: a free run on a command u (V).
- `simulate_closed_loop`: a run under a sampled controller, feedforward and rig imperfections.
- `plant_arrays`, `PlantArrays`: a parameter set flattened once for repeated simulation
  (the dynamic stage overwrites a few of its values per particle, see `swarm`).
- `simulated_friction`: the complete friction set a simulation of ``params`` uses.

"Simulate a logged run as it was done" (initial state, compensation, open or closed loop)
is `replay.simulate_run`, built on these.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Collection, Mapping

import numpy as np

from ..errors import StageError
from ..units import CONTROLLER_CODES, DAC_BITS, SUBSTEPS_DEFAULT, U_SATURATION_V
from ._closed_loop_kernels import _closed_loop
from ._open_loop_kernels import _open_loop
from ._plant_kernels import N_PLANT, PLANT_NAMES, slot_index
from .friction import DELTA_MODEL

#: Plant slots of the negative direction's own static map terms (NaN: as the positive direction).
NEGATIVE_DIRECTION_SLOTS = ("a0_neg", "a1_neg", "v0_neg", "a2_neg")
from .params import FrictionParams, Params

#: Pre-sliding displacement (mm) assumed for bristle stiffness when a parameter set has
#: no dynamic stage: sigma0 = (a0 + a1) / this (a near-Coulomb, stiff-bristle friction).
DEFAULT_PRESLIDING_MM = 1e-3
#: Smallest Coulomb level (V) a simulation of a motor-only set uses: the bristle update
#: divides by g(v), so a fit that gives f_c <= 0 is simulated with this instead.
MIN_COULOMB_V = 1e-6

_EMPTY = np.zeros(0)


# --- argument checks (shared with `swarm` and `replay`) -----------------------------------------

def check_finite(name: str, value: float) -> float:
    """``value`` as a float; StageError naming ``name`` if it is not a finite number."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise StageError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def check_positive(name: str, value: float) -> float:
    """``value`` as a float; StageError naming ``name`` unless it is finite and > 0."""
    value = check_finite(name, value)
    if not value > 0:
        raise StageError(f"{name} must be > 0, got {value!r}")
    return value


def check_count(name: str, value: int, minimum: int) -> int:
    """``value`` as an int; StageError naming ``name`` unless it is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise StageError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_signal(name: str, values, n: int | None = None) -> np.ndarray:
    """``values`` as a contiguous float64 1-D array of finite numbers (of ``n`` samples if given)."""
    a = np.ascontiguousarray(values, dtype=np.float64)
    if a.ndim != 1 or a.size == 0:
        raise StageError(f"{name} must be a non-empty 1-D array, got shape {a.shape}")
    if n is not None and a.size != n:
        raise StageError(f"{name} has {a.size} samples where {n} were expected")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise StageError(f"{name} must be finite; sample {bad} is {a[bad]}")
    return a


# --- the plant flattened for the kernels --------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PlantArrays:
    """A parameter set flattened for the kernels: the plant vector and the ripple harmonics.

    Values are read and replaced by the names of `PLANT_NAMES` (model.md units): K, offset,
    period, a0, a1, v0, a2, a3 (the asymmetry the simulation uses: a3_dyn where the dynamic
    stage gave one), sigma0, sigma1, vb, and the general static map's a0_neg, a1_neg, v0_neg,
    a2_neg (NaN: as the positive direction, model.md's map) and delta (model.md: 2).
    """

    plant: np.ndarray  # (N_PLANT,), slots in PLANT_NAMES order
    orders: np.ndarray
    ha: np.ndarray
    hb: np.ndarray
    hq: np.ndarray

    names = PLANT_NAMES

    def value(self, name: str) -> float:
        """The plant parameter ``name`` (one of `PLANT_NAMES`)."""
        return float(self.plant[_slots((name,))[0]])

    def with_values(self, values: Mapping[str, float]) -> "PlantArrays":
        """A copy with the named plant parameters replaced, e.g. ``with_values({"sigma0": 300.0})``."""
        plant = self.plant.copy()
        if values:
            plant[_slots(tuple(values))] = [check_finite(name, v) for name, v in values.items()]
        return PlantArrays(plant, self.orders, self.ha, self.hb, self.hq)


def _slots(names: tuple[str, ...]) -> np.ndarray:
    try:
        return slot_index(names)
    except KeyError as exc:
        raise StageError(exc.args[0]) from None


def simulated_friction(params: Params) -> FrictionParams:
    """The complete friction set a simulation of ``params`` uses (needs ``motor`` if there is no friction).

    ``params.friction`` with the bristles filled in where the dynamic stage has not run
    (sigma0 = (a0 + a1) / `DEFAULT_PRESLIDING_MM`, sigma1 = 0); without friction, Coulomb
    max(f_c, `MIN_COULOMB_V`) and viscous max(c_v, 0) from the rigid stage.
    """
    fr = params.friction
    if fr is None:
        if params.motor is None:
            raise StageError("simulation needs the motor constant K ('motor' section of the parameters)")
        fr = FrictionParams(a0=max(params.motor.f_c, MIN_COULOMB_V), a1=0.0, v0=1.0,
                            a2=max(params.motor.c_v, 0.0), a3=0.0)
    sigma0 = fr.sigma0 if fr.sigma0 is not None else max(fr.a0 + fr.a1, 1e-6) / DEFAULT_PRESLIDING_MM
    sigma1 = fr.sigma1 if fr.sigma1 is not None else 0.0
    return FrictionParams(a0=fr.a0, a1=fr.a1, v0=fr.v0, a2=fr.a2, a3=fr.a3, sigma0=sigma0, sigma1=sigma1,
                          a3_dyn=fr.a3_dyn, vb=fr.vb, **fr.general)


def plant_arrays(params: Params, *, dynamic_asymmetry: bool = True) -> PlantArrays:
    """Flatten ``params`` for simulation.

    Needs ``motor``. Friction: `simulated_friction`. The asymmetry term uses a3_dyn where
    present (eq. 38) unless ``dynamic_asymmetry`` is False. Raises StageError for a
    non-finite parameter or ripple orders that are not positive integers.
    """
    if params.motor is None:
        raise StageError("simulation needs the motor constant K ('motor' section of the parameters)")
    fr = simulated_friction(params)
    a3 = fr.a3_dyn if (dynamic_asymmetry and fr.a3_dyn is not None) else fr.a3
    ripple = params.ripple
    period = ripple.period if ripple is not None else 1.0
    values = {"K": params.motor.K, "offset": params.motor.offset, "period": period, "a0": fr.a0, "a1": fr.a1,
              "v0": fr.v0, "a2": fr.a2, "a3": a3, "sigma0": fr.sigma0, "sigma1": fr.sigma1, "vb": fr.vb}
    # the general static map's slots (model.md "Static map forms"): NaN = as the positive direction
    values["delta"] = DELTA_MODEL if fr.delta is None else fr.delta
    plant = np.zeros(N_PLANT)
    for i, name in enumerate(PLANT_NAMES):
        if name in NEGATIVE_DIRECTION_SLOTS:
            value = getattr(fr, name)
            plant[i] = math.nan if value is None else check_finite(f"plant parameter {name}", value)
        else:
            plant[i] = check_finite(f"plant parameter {name}", values[name])
    if ripple is not None and ripple.harmonics:
        orders, ha, hb, hq = ripple.arrays()
        if np.any(orders < 1) or np.any(orders != np.round(orders)):
            raise StageError(f"ripple harmonic orders must be positive integers, got {orders.tolist()}")
        if not (np.all(np.isfinite(ha)) and np.all(np.isfinite(hb)) and np.all(np.isfinite(hq))):
            raise StageError("ripple harmonics must be finite (a, b, phase)")
    else:
        orders = ha = hb = hq = _EMPTY
    return PlantArrays(plant, orders, ha, hb, hq)


def as_plant(params: Params | PlantArrays) -> PlantArrays:
    """``params`` flattened (`plant_arrays`), or as given when it already is a `PlantArrays`."""
    return params if isinstance(params, PlantArrays) else plant_arrays(params)


def compensator_arrays(params: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The feedforward of ``params`` for `_closed_loop_kernels._feedforward`: (comp, orders, a, b, phase).

    Ripple (eq. 16-17), static friction F_ss (eq. 37, with a3, in the identified map's form:
    per-direction terms, exponent delta) and the constant offset. Missing parts contribute
    nothing. comp = [P, a0, a1, v0, a2, a3, vb, offset, a0_neg, a1_neg, v0_neg, a2_neg, delta],
    NaN where a negative-direction term is the positive one's.
    """
    comp = np.zeros(13)
    comp[0] = 1.0
    comp[3] = 1.0
    comp[6] = 0.05
    comp[8:12] = np.nan
    comp[12] = DELTA_MODEL
    if params.ripple is not None:
        comp[0] = params.ripple.period
    fr = params.friction
    if fr is not None:
        comp[1:7] = [fr.a0, fr.a1, fr.v0, fr.a2, fr.a3, fr.vb]
        comp[8:12] = [np.nan if value is None else value for value in (fr.a0_neg, fr.a1_neg, fr.v0_neg, fr.a2_neg)]
        comp[12] = DELTA_MODEL if fr.delta is None else fr.delta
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


# --- free runs ----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class OpenLoopResult:
    """A free run, sample by sample."""

    x: np.ndarray  # mm, at each sample instant
    v: np.ndarray  # mm/s


def simulate_open_loop(params: Params | PlantArrays, u: np.ndarray, sample_time: float, *, x0: float = 0.0,
                       v0: float = 0.0, z0: float = 0.0, substeps: int = SUBSTEPS_DEFAULT,
                       disturbance: np.ndarray | None = None,
                       u_saturation: float = U_SATURATION_V) -> OpenLoopResult:
    """Free-run the plant on a command u (V) sampled every ``sample_time`` s (eq. 14, 38).

    params: a parameter set (needs ``motor``) or one already flattened (`plant_arrays`).
    u: the held command, V, saturated at ±``u_saturation`` by the drive.
    x0 (mm), v0 (mm/s), z0 (mm, bristle): the state at the first sample.
    disturbance: process disturbance d (V) per sample (eq. 14), none by default.
    """
    u = check_signal("u", u)
    n = u.size
    sample_time = check_positive("sample_time", sample_time)
    substeps = check_count("substeps", substeps, 1)
    u_saturation = check_positive("u_saturation", u_saturation)
    x0, v0, z0 = check_finite("x0", x0), check_finite("v0", v0), check_finite("z0", z0)
    dist = np.zeros(n) if disturbance is None else check_signal("disturbance", disturbance, n)
    pa = as_plant(params)
    x = np.empty(n)
    v = np.empty(n)
    _open_loop(u, sample_time, substeps, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, x0, v0, z0, u_saturation,
               dist, x, v)
    return OpenLoopResult(x, v)


# --- closed loop --------------------------------------------------------------------------------

@dataclass(frozen=True)
class LoopSettings:
    """Rig imperfections of a closed-loop run (zero means ideal); checked when built.

    encoder_resolution: mm per count, >= 0 (0: no quantisation).
    dac_bits: DAC word length over ±u_saturation, >= 0 (0: no quantisation).
    u_saturation: drive saturation, V, > 0 (model.md sat(u)).
    substeps: integrator sub-steps per sample, >= 1.
    """

    encoder_resolution: float = 0.0
    dac_bits: int = DAC_BITS
    u_saturation: float = U_SATURATION_V
    substeps: int = SUBSTEPS_DEFAULT

    def __post_init__(self) -> None:
        resolution = check_finite("LoopSettings.encoder_resolution", self.encoder_resolution)
        if resolution < 0:
            raise StageError(f"LoopSettings.encoder_resolution must be >= 0 mm, got {resolution!r}")
        check_count("LoopSettings.dac_bits", self.dac_bits, 0)
        check_positive("LoopSettings.u_saturation", self.u_saturation)
        check_count("LoopSettings.substeps", self.substeps, 1)

    @property
    def dac_lsb(self) -> float:
        """One DAC step, V (0 without quantisation)."""
        return 2 * self.u_saturation / 2 ** self.dac_bits if self.dac_bits > 0 else 0.0


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """A closed-loop run, sample by sample."""

    x_meas: np.ndarray  # mm, as the encoder reads it
    u: np.ndarray  # V, total command sent to the drive (after DAC and saturation)
    u_comp: np.ndarray  # V, feedforward part
    x: np.ndarray  # mm, true position
    v: np.ndarray  # mm/s, true velocity


def check_loop_arguments(*, controller: tuple[str, Collection[str], str], settings: tuple[str, object],
                         reference: tuple[str, np.ndarray], sample_time: tuple[str, float],
                         gains: tuple[float, float, float, float], state: tuple[tuple[str, float], ...]
                         ) -> tuple[np.ndarray, float, tuple[float, ...], tuple[float, ...]]:
    """The argument checks shared by the closed-loop simulators (`simulate_closed_loop`,
    `ensemble.closed_loop_ensemble`); each argument is (its name in the caller, its value), so
    error messages name the caller's own argument.

    controller: (the controller type, the types the caller runs, the words its refusal starts
    with, e.g. "unknown"); settings: must be a `LoopSettings`; reference: r per sample (mm),
    finite; sample_time: s, > 0; gains: kp, ki, kd, kv (units.CONTROLLER_GAINS), finite; state:
    the initial state (mm, mm/s, mm), finite. Returns (r as float64 array, sample time s, gains,
    state values). Raises StageError.
    """
    controller_type, controllers, refusal = controller
    if controller_type not in controllers:
        raise StageError(f"{refusal} controller type {controller_type!r}; expected one of {', '.join(controllers)}")
    settings_name, settings_value = settings
    if not isinstance(settings_value, LoopSettings):
        raise StageError(f"{settings_name} must be a LoopSettings, got {type(settings_value).__name__}")
    r = check_signal(*reference)
    dt = check_positive(*sample_time)
    gain_values = tuple(check_finite(name, g) for name, g in zip(("kp", "ki", "kd", "kv"), gains))
    return r, dt, gain_values, tuple(check_finite(name, value) for name, value in state)


def feedforward_inputs(n: int, compensation: np.ndarray | None, compensator: Params | None,
                       u_comp_given: np.ndarray | None):
    """(comp_on, ff_mode, u_comp_given or zeros, `compensator_arrays`) of a closed-loop run of ``n``
    samples (`simulate_closed_loop`'s rules); StageError for a feedforward without its samples or both kinds."""
    if u_comp_given is not None and compensator is not None:
        raise StageError("give either u_comp_given (a logged feedforward) or compensator (a model), not both")
    if compensation is None:
        if u_comp_given is not None or compensator is not None:
            raise StageError("a feedforward (u_comp_given or compensator) needs compensation: the samples it acts on")
        comp_on = np.zeros(n, dtype=np.bool_)
    else:
        comp_on = np.ascontiguousarray(compensation, dtype=np.bool_)
        if comp_on.shape != (n,):
            raise StageError(f"compensation has shape {comp_on.shape} where ({n},) was expected")
    ff_mode = 1 if u_comp_given is not None else 2 if compensator is not None else 0
    given = np.zeros(n) if u_comp_given is None else check_signal("u_comp_given", u_comp_given, n)
    return comp_on, ff_mode, given, compensator_arrays(compensator if compensator is not None else Params())


def simulate_closed_loop(params: Params | PlantArrays, *, sample_time: float, reference: np.ndarray,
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
    ``compensator`` (ripple + static friction + offset, eq. 16-17, 37). A feedforward needs
    ``compensation``; give ``u_comp_given`` or ``compensator``, not both.

    reference r (mm), u_open (V), measurement_noise (mm, added before the encoder) and
    disturbance (V, process) are per sample; gains in the units of units.CONTROLLER_GAINS;
    x0 (mm), v0 (mm/s), z0 (mm) the state at the first sample.
    """
    r, sample_time, (kp, ki, kd, kv), (x0, v0, z0) = check_loop_arguments(
        controller=(controller_type, CONTROLLER_CODES, "unknown"), settings=("settings", settings),
        reference=("reference", reference), sample_time=("sample_time", sample_time), gains=(kp, ki, kd, kv),
        state=(("x0", x0), ("v0", v0), ("z0", z0)))
    n = r.size

    def signal(name, a):
        return np.zeros(n) if a is None else check_signal(name, a, n)

    comp_on, ff_mode, given, (comp, corders, cha, chb, chq) = feedforward_inputs(n, compensation, compensator,
                                                                                u_comp_given)
    pa = as_plant(params)
    outs = [np.empty(n) for _ in range(5)]
    _closed_loop(sample_time, int(settings.substeps), pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, x0, v0, z0,
                 CONTROLLER_CODES[controller_type], kp, ki, kd, kv, r, signal("u_open", u_open), comp_on, ff_mode,
                 given, comp, corders, cha, chb, chq,
                 float(settings.encoder_resolution), signal("measurement_noise", measurement_noise),
                 float(settings.dac_lsb), float(settings.u_saturation), signal("disturbance", disturbance), *outs)
    return ClosedLoopResult(*outs)
