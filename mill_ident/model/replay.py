"""Simulate a logged run as it was done (dissertation 2.4 instruments, 2.6 validation): one set of rules.

`simulate_run(run, params, rig=...)` re-creates a run on the plant ``params``:

- **Open or closed loop.** A run that names a controller (other than "none") and logs a
  reference r is simulated in closed loop with its own controller type, gains and
  reference; any other run is free-run on its logged command u (`is_closed_loop`).
- **Compensation** (closed loop). The run's logged u_comp where it has one, switched by
  ``compensation`` / ``compensation_from`` when the manifest states either (all samples
  otherwise); without a logged u_comp, ``params`` itself as the model feedforward (ripple,
  static friction, offset: eq. 16-17, 37) on the samples where compensation was on; else none.
- **Initial state.** x0 = the first measured position; v0 estimated from the first sample
  (`initial_velocity`) unless given; z0 the bristle of steady sliding at v0 unless given.
- **The rig** (`LoopSettings`): encoder resolution and DAC word length of the simulated
  loop, the drive's saturation, sub-steps. The drive saturates at the run's own ``u_limit``
  (campaign.toml: the run's, else the campaign's) when the run states one, else at the rig's
  ``u_saturation`` (units.U_SATURATION_V, 10 V, by default).
- **Known load** (model.md "known load": dv/dt = K (sat(u) - u_load(x) - f_r - F - offset - d)).
  A run's ``u`` is the effective command u - u_load and ``u_load`` the load the loader
  subtracted (None without a known load). An open-loop run is driven by its logged u_eff as it
  stands (the load is already in it). In closed loop the run's controller computes the command
  the drive is sent, so the load is applied to the simulated plant as the disturbance
  d = u_load (plus any process noise), with sat() acting on the command. The load is
  evaluated on the run's *logged* path x (``run.u_load``), not on the simulated one: a
  first-order approximation, exact for a constant load and as good as the replay's x
  elsewhere. ``RunSimulation.u`` is then the effective command, command - u_load, so it
  compares with the run's ``u``. Without a known load nothing changes.
- **Control period** (closed loop). A run whose controller states ``period_s`` shorter than
  its sample time T (a drive closing its loop at 1 ms, logged every 15 ms) is simulated at
  h = period_s, k = T / h control periods per logged sample (`control_substeps`), over the
  run's span, and returned at the logged instants (every k-th control period): the loop of
  the run, not a k times slower one. On the fine grid the reference r is a cubic spline
  through the logged r (its slope continuous: a chord-wise linear r kicks the D term by
  kd r'' T / 2 at every logged instant, 4.8 N m on the rotary twin's rigid run;
  ``reference_interpolation = "linear"`` for a reference that steps between samples, where a
  spline would ring); a logged u_comp, the known load u_load and the measurement noise are
  linearly interpolated; all are exact at the logged instants. The compensation switch and
  the process noise are held over the k periods that follow their sample. Holding keeps the
  noise's physical level: d is a force (V) applied over time, white at std q per logged
  sample of T s, i.e. the density q² T the noise level of the bootstrap assumes (its first
  guess q = sqrt(var / (2 T band))); the same value over the k periods gives each logged
  sample the same impulse K d T, so ``process_noise_V`` stays "V per logged sample" whatever
  the loop's period. Without ``period_s`` (or with period_s = T) the loop runs at T, as
  before. Open-loop runs are unaffected: their logged u is all that is known of the command.
- **Noise** (for re-simulating a run as it was done, e.g. a bootstrap replicate): none unless
  given. ``process_noise_V`` is the disturbance d of eq. 14 per sample (open and closed loop);
  ``measurement_noise_mm`` is added to the true position before the encoder (closed loop: inside
  the loop; open loop: x = the rig's encoder reading of x_true + noise).

The run is anything with the attributes of `mill_ident.campaign.Run` (t, u, x, r, u_comp,
u_load, u_limit, controller, compensation, compensation_from, compensation_mask(), file); model/ does not
import campaign/. Units: t s, x mm, v mm/s, u V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy import interpolate

from ..errors import StageError
from ..units import CONTROLLER_CODES, VB_DEFAULT_MM_S, control_periods_per_sample
from .params import Params
from .simulate import (LoopSettings, check_finite, check_positive, check_signal, simulate_closed_loop,
                       simulate_open_loop, simulated_friction)

if TYPE_CHECKING:  # a plain dataclass; imported for the annotations only, so model/ needs no campaign/
    from ..campaign.model import Run

#: Largest departure of any sample interval from the median, as a fraction of it, that a
#: simulation of a run (which assumes one sample time) accepts.
SAMPLE_TIME_TOLERANCE = 0.05
#: How a closed-loop run's logged reference reaches a shorter control period (`simulate_run`).
REFERENCE_INTERPOLATIONS = ("cubic", "linear")
#: mm/s: an initial velocity estimate under this is taken as rest (the asymmetry ramp vb).
REST_VELOCITY = VB_DEFAULT_MM_S

MODE_CLOSED_LOOP = "closed_loop"
MODE_OPEN_LOOP = "open_loop"

#: The rig of a replay: ideal (no DAC steps) unless the caller says otherwise.
IDEAL_RIG = LoopSettings(encoder_resolution=0.0, dac_bits=0)


@dataclass(frozen=True, eq=False)
class RunSimulation:
    """One run simulated as it was done, sample by sample.

    x: mm, the position as the simulated encoder reads it (closed loop; quantised when the
    rig has a resolution). An open-loop run has no encoder in its loop: x is x_true there,
    unless a measurement noise is given (then the rig's encoder reading of x_true + noise).
    u: V, the command the simulation applied (open loop: the logged u, which the drive
    saturates; closed loop under a known load: the command less the run's u_load, i.e. the
    effective command the run's ``u`` holds). u_comp: V, the feedforward part of the command
    (None for an open-loop run).
    """

    t: np.ndarray  # s
    x: np.ndarray  # mm, as the encoder reads it (see above)
    x_true: np.ndarray  # mm
    v: np.ndarray  # mm/s
    u: np.ndarray  # V
    u_comp: np.ndarray | None  # V
    mode: str  # MODE_CLOSED_LOOP or MODE_OPEN_LOOP
    compensation_source: str  # "logged", "model" or "none"
    sample_time: float  # s
    x0: float  # mm
    v0: float  # mm/s
    z0: float  # mm


def is_closed_loop(run: "Run") -> bool:
    """A run is simulated in closed loop when it names a controller (not "none") and logs a reference r."""
    return run.controller is not None and run.controller.type != "none" and run.r is not None


def uniform_sample_time(run: "Run") -> float:
    """The run's sample time (s): the median interval; StageError when sampling is not uniform enough."""
    if run.t.size < 2:
        raise StageError(f"{run.file}: a simulation of the run needs at least 2 samples, got {run.t.size}")
    dt = np.diff(run.t)
    sample_time = float(np.median(dt))
    if not sample_time > 0:
        raise StageError(f"{run.file}: time must increase, median sample interval is {sample_time} s")
    worst = float(np.max(np.abs(dt - sample_time)))
    if worst > SAMPLE_TIME_TOLERANCE * sample_time:
        raise StageError(f"{run.file}: sampling is not uniform (an interval departs by {worst:.3g} s from the "
                         f"median {sample_time:.6g} s); a replay needs one sample time")
    return sample_time


def control_substeps(run: "Run", sample_time: float) -> int:
    """Control periods per logged sample, k = T / controller.period_s (1 without a period).

    T: s, the run's sample time, a whole multiple of the period (`units.control_periods_per_sample`,
    the rule campaign/load.py checks at read), else StageError.
    """
    period = run.controller.period_s if run.controller is not None else None
    if period is None:
        return 1
    period = check_positive(f"{run.file}: controller.period_s", period)
    k = control_periods_per_sample(sample_time, period)
    if k is None:
        raise StageError(f"{run.file}: controller.period_s = {period:g} s does not divide the sample time "
                         f"{sample_time:.9g} s a whole number of times ({sample_time / period:.6g}); expected "
                         f"T / period_s a whole number >= 1")
    return k


def _fine(values: np.ndarray, k: int, *, how: str) -> np.ndarray:
    """Per-sample ``values`` on a grid k times finer, (n - 1) k + 1 points, equal at the samples:
    "hold" (each value over the k points from its sample), "linear" or "cubic" (scipy's
    not-a-knot `CubicSpline`: a continuous slope, which the D term of a loop differentiates)."""
    m = (values.size - 1) * k + 1
    if how == "hold":
        return np.ascontiguousarray(values[np.arange(m) // k])
    if how == "linear" or values.size < 3:
        return np.interp(np.arange(m) / k, np.arange(values.size), values)
    spline = interpolate.CubicSpline(np.arange(values.size, dtype=float), values)
    fine = spline(np.arange(m) / k)
    fine[::k] = values  # exact at the logged instants
    return np.ascontiguousarray(fine)


def initial_velocity(run: "Run", params: Params, sample_time: float, *, encoder_resolution: float = 0.0,
                     u_saturation: float | None = None) -> float:
    """Velocity at t[0] (mm/s): the first sample's displacement less what the held u[0] added.

    Over the first sample x1 - x0 = v0 T + K (sat(u0) - F(v) - offset) T²/2 (ZOH), so
    v0 = (x1 - x0)/T - K (sat(u0) - F - offset) T/2, with F the steady-state friction of
    ``params`` (eq. 37; ripple left out; Coulomb + viscous of the rigid stage without a
    friction set). A run whose first step is at most one encoder count, or whose first step or
    estimate is under ``REST_VELOCITY`` or two counts per sample (what quantisation alone can
    produce), starts at rest: 0. Differences over more samples are not used: a closed-loop run can
    start with a strong transient that bends x within a few samples. ``u_saturation``: V,
    the drive's limit (None: `LoopSettings`' default, units.U_SATURATION_V).
    """
    if run.t.size < 2:
        return 0.0
    if params.motor is None:
        raise StageError("the initial velocity needs the motor constant K ('motor' section of the parameters)")
    limit = LoopSettings().u_saturation if u_saturation is None else check_positive("u_saturation", u_saturation)
    step = float(run.x[1] - run.x[0])
    if abs(step) <= encoder_resolution * (1 + 1e-6) + 1e-12:
        return 0.0
    forward = step / sample_time
    if abs(forward) < max(REST_VELOCITY, 2 * encoder_resolution / sample_time):
        # creeping by a few counts: presliding, where the sliding friction of the correction below
        # does not act (at 2 ms it turned a 0.02 mm/s creep into a 0.14 mm/s slide)
        return 0.0
    motor = params.motor
    if params.friction is not None:
        friction = float(params.friction.steady_state(forward))
    else:
        friction = math.copysign(motor.f_c, forward) + motor.c_v * forward
    u0 = min(max(float(run.u[0]), -limit), limit)
    velocity = forward - motor.K * (u0 - friction - motor.offset) * sample_time / 2
    if abs(velocity) < max(REST_VELOCITY, 2 * encoder_resolution / sample_time):
        return 0.0
    return velocity


def initial_bristle(params: Params, velocity: float) -> float:
    """Bristle state z (mm) of steady sliding at ``velocity`` (mm/s) on the plant a simulation of
    ``params`` uses (`simulated_friction`); 0 at rest."""
    return simulated_friction(params).bristle_deflection(velocity)


def _encoder(x: np.ndarray, resolution: float) -> np.ndarray:
    """The encoder's reading of x (mm): whole counts of ``resolution`` as the closed-loop kernel rounds (0: exact)."""
    if resolution <= 0:
        return x
    return np.floor(x / resolution + 0.5) * resolution


def simulate_run(run: "Run", params: Params, *, rig: LoopSettings = IDEAL_RIG, sample_time: float | None = None,
                 v0: float | None = None, z0: float | None = None, process_noise_V: np.ndarray | None = None,
                 measurement_noise_mm: np.ndarray | None = None,
                 reference_interpolation: str = "cubic") -> RunSimulation:
    """Simulate ``params`` through ``run`` as the run was done (rules in the module docstring).

    run: a campaign run (t s, u V, x mm; r mm and controller for a closed-loop run).
    params: the plant (needs ``motor``); also the model feedforward of a compensated closed
        loop run that logged no u_comp.
    rig: the simulated rig (encoder resolution, DAC bits, saturation, sub-steps); the run's
        own ``u_limit`` (V, when not None) replaces ``rig.u_saturation``.
    sample_time: s; None takes the run's median interval and refuses non-uniform sampling
        (`uniform_sample_time`).
    v0: initial velocity, mm/s; None estimates it (`initial_velocity`).
    z0: initial bristle state, mm; None takes steady sliding at v0 (`initial_bristle`).
    process_noise_V: V per sample, the process disturbance d (eq. 14); None: none.
    measurement_noise_mm: mm per sample, added to the true position before the encoder; None:
        none. An open-loop run then reads x = the rig's encoder of (x_true + noise); without it
        an open-loop run's x is x_true, as before.

    reference_interpolation: "cubic" or "linear", how the logged r reaches the control periods
        of a run whose ``controller.period_s`` is shorter than its sample time (module
        docstring, "Control period"); no effect on any other run.

    A closed-loop run with a known load (``run.u_load`` not None) is driven against it (module
    docstring, "Known load").

    Raises StageError for a run or parameters that cannot be simulated (no motor constant,
    non-uniform sampling, an unknown controller type, non-finite or mismatched columns).
    """
    if params.motor is None:
        raise StageError("simulating a run needs the motor constant K ('motor' section of the parameters)")
    if not isinstance(rig, LoopSettings):
        raise StageError(f"rig must be a LoopSettings, got {type(rig).__name__}")
    if run.u_limit is not None and float(run.u_limit) != rig.u_saturation:
        rig = replace(rig, u_saturation=check_positive(f"{run.file}: u_limit", run.u_limit))
    t = np.asarray(run.t, dtype=float)
    n = t.size
    u = check_signal(f"{run.file}: u", run.u, n)
    x_measured = check_signal(f"{run.file}: x", run.x, n)
    if sample_time is None:
        sample_time = uniform_sample_time(run)
    sample_time = check_positive("sample_time", sample_time)
    x0 = float(x_measured[0])
    if v0 is None:
        v0 = initial_velocity(run, params, sample_time, encoder_resolution=rig.encoder_resolution,
                              u_saturation=rig.u_saturation)
    v0 = check_finite("v0", v0)
    z0 = initial_bristle(params, v0) if z0 is None else check_finite("z0", z0)
    if process_noise_V is not None:
        process_noise_V = check_signal(f"{run.file}: process_noise_V", process_noise_V, n)
    if measurement_noise_mm is not None:
        measurement_noise_mm = check_signal(f"{run.file}: measurement_noise_mm", measurement_noise_mm, n)

    if not is_closed_loop(run):
        free = simulate_open_loop(params, u, sample_time, x0=x0, v0=v0, z0=z0, substeps=rig.substeps,
                                  disturbance=process_noise_V, u_saturation=rig.u_saturation)
        x_read = free.x if measurement_noise_mm is None else _encoder(free.x + measurement_noise_mm,
                                                                      rig.encoder_resolution)
        return RunSimulation(t=t, x=x_read, x_true=free.x, v=free.v, u=u.copy(), u_comp=None, mode=MODE_OPEN_LOOP,
                             compensation_source="none", sample_time=sample_time, x0=x0, v0=v0, z0=z0)

    controller = run.controller
    if controller.type not in CONTROLLER_CODES:
        raise StageError(f"{run.file}: cannot simulate controller type {controller.type!r}; expected one of "
                         f"{', '.join(c for c in CONTROLLER_CODES if c != 'none')}")
    switch_stated = run.compensation is not None or run.compensation_from is not None
    if run.u_comp is not None:
        compensation = run.compensation_mask() if switch_stated else np.ones(n, dtype=bool)
        source = "logged" if compensation.any() else "none"
        u_comp_given, compensator = check_signal(f"{run.file}: u_comp", run.u_comp, n), None
    else:
        compensation = run.compensation_mask()
        source = "model" if compensation.any() else "none"
        u_comp_given, compensator = None, params
    # the known load on the logged path (module docstring): d = u_load (+ process noise), V per sample
    u_load = None if run.u_load is None else check_signal(f"{run.file}: u_load", run.u_load, n)
    reference = check_signal(f"{run.file}: r", run.r, n)
    k = control_substeps(run, sample_time)
    if reference_interpolation not in REFERENCE_INTERPOLATIONS:
        raise StageError(f"reference_interpolation must be one of {', '.join(REFERENCE_INTERPOLATIONS)}, "
                         f"got {reference_interpolation!r}")
    noise = process_noise_V
    if k > 1:  # the loop's own period (module docstring, "Control period")
        reference = _fine(reference, k, how=reference_interpolation)
        compensation = _fine(compensation, k, how="hold")
        if u_comp_given is not None:
            u_comp_given = _fine(u_comp_given, k, how="linear")
        if measurement_noise_mm is not None:
            measurement_noise_mm = _fine(measurement_noise_mm, k, how="linear")
        if noise is not None:
            noise = _fine(noise, k, how="hold")
    load_fine = None if u_load is None else (u_load if k == 1 else _fine(u_load, k, how="linear"))
    disturbance = noise
    if load_fine is not None:
        disturbance = load_fine if noise is None else load_fine + noise
    loop = simulate_closed_loop(params, sample_time=sample_time / k, reference=reference,
                                controller_type=controller.type, kp=controller.kp, ki=controller.ki,
                                kd=controller.kd, kv=controller.kv, compensation=compensation,
                                compensator=compensator, u_comp_given=u_comp_given, settings=rig,
                                x0=x0, v0=v0, z0=z0, measurement_noise=measurement_noise_mm,
                                disturbance=disturbance)
    x_meas, x_true, v, u_loop = loop.x_meas, loop.x, loop.v, loop.u
    u_comp_loop = loop.u_comp
    if k > 1:  # back at the logged instants: every k-th control period
        x_meas, x_true, v, u_loop = x_meas[::k], x_true[::k], v[::k], u_loop[::k]
        u_comp_loop = None if u_comp_loop is None else u_comp_loop[::k]
    u_effective = u_loop if u_load is None else u_loop - u_load
    return RunSimulation(t=t, x=x_meas, x_true=x_true, v=v, u=u_effective, u_comp=u_comp_loop,
                         mode=MODE_CLOSED_LOOP, compensation_source=source, sample_time=sample_time,
                         x0=x0, v0=v0, z0=z0)
