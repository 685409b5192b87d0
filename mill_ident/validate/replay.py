"""Replay a logged run on an identified plant, as the run was done (dissertation 2.6).

A closed-loop run (it has a controller and a reference r) is simulated in closed loop with
its own controller, reference and compensation; an open-loop run is free-run on its logged
command u. Both start from the measured initial state. The replay sees the rig as ideal
(no DAC quantisation, no noise) except for the encoder resolution when one is given.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping

import numpy as np

from .. import __version__
from ..campaign.model import Campaign, Run
from ..errors import StageError
from ..model import _kernels as kern
from ..model.params import Params
from ..model.simulate import LoopSettings, plant_arrays, simulate_closed_loop, simulate_open_loop
from ..units import CONTROLLER_CODES, RUN_KINDS, SUBSTEPS_DEFAULT, U_SATURATION_V, VB_DEFAULT_MM_S
from .metrics import FitMetrics, compare, finite_or_none
from .oscillation import ENVELOPE_CYCLES, HYSTERESIS_FRACTION, StepMetrics, analyse_step
from .tracking import SETTLE_S, TrackingMetrics, analyse_tracking

#: Largest departure of any sample interval from the median, as a fraction of it, that a
#: replay (which assumes one sample time) accepts.
SAMPLE_TIME_TOLERANCE = 0.05

#: mm/s: an initial velocity estimate under this is taken as rest (the asymmetry ramp vb).
REST_VELOCITY = VB_DEFAULT_MM_S

MODE_CLOSED_LOOP = "closed_loop"
MODE_OPEN_LOOP = "open_loop"


@dataclass(frozen=True, eq=False)
class Replay:
    """Measured and replayed signals of one run, sample by sample (t s, x and r mm, u V)."""

    t: np.ndarray
    x_measured: np.ndarray
    x_replayed: np.ndarray  # as the encoder reads it (quantised when a resolution is given)
    u_measured: np.ndarray
    u_replayed: np.ndarray  # the command the replay sent (= u_measured for an open-loop run)
    r: np.ndarray | None
    u_comp_replayed: np.ndarray | None  # V, feedforward part of u_replayed (closed loop)
    u_comp_measured: np.ndarray | None  # V, the run's logged feedforward, when it has one
    mode: str  # "closed_loop" or "open_loop"
    compensation_source: str  # "logged" (the run's u_comp), "model" (params as feedforward) or "none"
    sample_time: float  # s
    x0: float  # mm, initial position of the replay
    v0: float  # mm/s, initial velocity of the replay


def is_closed_loop(run: Run) -> bool:
    """A run is replayed in closed loop when it names a controller and logs a reference."""
    return run.controller is not None and run.r is not None


def uniform_sample_time(run: Run) -> float:
    """The run's sample time (s); raises StageError when the sampling is not uniform enough to replay."""
    if run.n_samples < 2:
        raise StageError(f"{run.file}: a replay needs at least 2 samples, got {run.n_samples}")
    dt = np.diff(run.t)
    sample_time = float(np.median(dt))
    if not sample_time > 0:
        raise StageError(f"{run.file}: time must increase, median sample interval is {sample_time} s")
    worst = float(np.max(np.abs(dt - sample_time)))
    if worst > SAMPLE_TIME_TOLERANCE * sample_time:
        raise StageError(f"{run.file}: sampling is not uniform (an interval departs by {worst:.3g} s from the "
                         f"median {sample_time:.6g} s); a replay needs one sample time")
    return sample_time


def initial_velocity(run: Run, params: Params, sample_time: float, *, encoder_resolution: float = 0.0) -> float:
    """Velocity at t[0] (mm/s): the first sample's displacement less what the held u[0] added.

    Over the first sample x1 - x0 = v0 T + K (sat(u0) - F(v) - offset) T²/2 (ZOH), so
    v0 = (x1 - x0)/T - K (sat(u0) - F - offset) T/2, with F the steady-state friction of
    ``params`` (ripple left out). A run whose first step is at most one encoder count, or
    whose estimate is under ``REST_VELOCITY`` or two counts per sample (what quantisation
    alone can produce), starts at rest: 0. Differences over more samples are not used: a
    closed-loop run can start with a strong transient that bends x within a few samples.
    """
    if run.n_samples < 2:
        return 0.0
    step = float(run.x[1] - run.x[0])
    if abs(step) <= encoder_resolution * (1 + 1e-6) + 1e-12:
        return 0.0
    forward = step / sample_time
    motor = params.motor
    if params.friction is not None:
        friction = float(params.friction.steady_state(forward))
    else:
        friction = math.copysign(motor.f_c, forward) + motor.c_v * forward
    u0 = min(max(float(run.u[0]), -U_SATURATION_V), U_SATURATION_V)
    velocity = forward - motor.K * (u0 - friction - motor.offset) * sample_time / 2
    if abs(velocity) < max(REST_VELOCITY, 2 * encoder_resolution / sample_time):
        return 0.0
    return velocity


def _initial_bristle(params: Params, velocity: float) -> float:
    """Bristle state z (mm) of steady sliding at ``velocity`` (0 at rest)."""
    if velocity == 0.0:
        return 0.0
    plant = plant_arrays(params).plant
    g = plant[kern.I_A0] + plant[kern.I_A1] * math.exp(-(velocity / plant[kern.I_V0]) ** 2)
    return math.copysign(g / plant[kern.I_SIGMA0], velocity)


def replay_run(run: Run, params: Params, *, encoder_resolution: float = 0.0, dac_bits: int = 0,
               substeps: int = SUBSTEPS_DEFAULT) -> Replay:
    """Simulate ``params`` through ``run`` as the run was done.

    Closed loop (`is_closed_loop`): the run's controller type and gains, its logged reference,
    and its compensation — the logged u_comp where present (switched by ``compensation`` /
    ``compensation_from`` when the manifest gives either), else ``params`` as feedforward on
    the samples where compensation was on. Open loop: a free run on the logged u.
    ``encoder_resolution`` (mm per count, 0: none) and ``dac_bits`` (0: none) set the replayed rig.
    """
    sample_time = uniform_sample_time(run)
    if encoder_resolution < 0:
        raise StageError(f"encoder_resolution must be >= 0 mm, got {encoder_resolution}")
    if substeps < 1:
        raise StageError(f"substeps must be >= 1, got {substeps}")
    if params.motor is None:
        raise StageError("a replay needs the motor constant K ('motor' section of the parameters)")
    x0 = float(run.x[0])
    v0 = initial_velocity(run, params, sample_time, encoder_resolution=encoder_resolution)
    z0 = _initial_bristle(params, v0)
    if not is_closed_loop(run):
        free = simulate_open_loop(params, run.u, sample_time, x0=x0, v0=v0, z0=z0, substeps=substeps)
        return Replay(t=run.t, x_measured=run.x, x_replayed=free.x, u_measured=run.u,
                      u_replayed=np.array(run.u, dtype=float), r=run.r, u_comp_replayed=None,
                      u_comp_measured=run.u_comp,
                      mode=MODE_OPEN_LOOP, compensation_source="none", sample_time=sample_time, x0=x0, v0=v0)

    controller = run.controller
    if controller.type not in CONTROLLER_CODES or controller.type == "none":
        raise StageError(f"{run.file}: cannot replay controller type {controller.type!r}")
    switch_stated = run.compensation is not None or run.compensation_from is not None
    if run.u_comp is not None:
        compensation = run.compensation_mask() if switch_stated else np.ones(run.n_samples, dtype=bool)
        source = "logged" if compensation.any() else "none"
        u_comp_given, compensator = np.asarray(run.u_comp, dtype=float), None
    else:
        compensation = run.compensation_mask()
        source = "model" if compensation.any() else "none"
        u_comp_given, compensator = None, params
    settings = LoopSettings(encoder_resolution=float(encoder_resolution), dac_bits=int(dac_bits),
                            u_saturation=U_SATURATION_V, substeps=int(substeps))
    loop = simulate_closed_loop(params, sample_time=sample_time, reference=run.r,
                                controller_type=controller.type, kp=controller.kp, ki=controller.ki,
                                kd=controller.kd, kv=controller.kv, compensation=compensation,
                                compensator=compensator, u_comp_given=u_comp_given, settings=settings,
                                x0=x0, v0=v0, z0=z0)
    return Replay(t=run.t, x_measured=run.x, x_replayed=loop.x_meas, u_measured=run.u, u_replayed=loop.u,
                  r=run.r, u_comp_replayed=loop.u_comp, u_comp_measured=run.u_comp, mode=MODE_CLOSED_LOOP,
                  compensation_source=source,
                  sample_time=sample_time, x0=x0, v0=v0)


# --- validation of runs and campaigns -----------------------------------------------------

#: Run kinds validated by default: the 2.6 experiments, and the rigid and dynamic runs as free runs.
DEFAULT_KINDS = ("step", "tracking", "rigid", "dynamic")


@dataclass(frozen=True)
class ValidateSettings:
    """How `validate_campaign` replays and judges runs.

    ``encoder_resolution`` (mm): None takes the campaign's (none when it gives none); the
    replayed rig is otherwise ideal (``dac_bits`` 0: no DAC quantisation).
    ``envelope_tolerance_per_cycle``: largest |growth per cycle - ideal growth per cycle|
    (fractions: 0.05 is five percent per cycle), judged over the first ``envelope_cycles``
    cycles after the step, that passes the oscillation test (2.6.1). The default leaves room
    for a rig compensator a few percent off: on the thesis-x twin (2 % parameter errors) the
    measured envelope departs from the ideal by up to 0.04 per cycle, while K -20 % or
    a0 x 2 make the replay depart by 0.07-0.28 per cycle.
    ``frequency_tolerance_percent`` likewise for the oscillation frequency (K -20 %: +11 %).
    ``tracking_settle_s``: loop transient left out after the start and after the switch.
    """

    kinds: tuple[str, ...] = DEFAULT_KINDS
    encoder_resolution: float | None = None
    dac_bits: int = 0
    substeps: int = SUBSTEPS_DEFAULT
    envelope_tolerance_per_cycle: float = 0.05
    envelope_cycles: float = ENVELOPE_CYCLES
    frequency_tolerance_percent: float = 2.0
    hysteresis_fraction: float = HYSTERESIS_FRACTION
    tracking_settle_s: float = SETTLE_S

    def __post_init__(self) -> None:
        unknown = [k for k in self.kinds if k not in RUN_KINDS]
        if unknown or not self.kinds:
            raise StageError(f"kinds must be a non-empty subset of {', '.join(RUN_KINDS)}, got {self.kinds}")
        if self.encoder_resolution is not None and self.encoder_resolution < 0:
            raise StageError(f"encoder_resolution must be >= 0 mm, got {self.encoder_resolution}")
        if self.dac_bits < 0 or self.substeps < 1:
            raise StageError(f"dac_bits must be >= 0 and substeps >= 1, got {self.dac_bits}, {self.substeps}")
        if not self.envelope_tolerance_per_cycle > 0 or not self.frequency_tolerance_percent > 0:
            raise StageError("envelope_tolerance_per_cycle and frequency_tolerance_percent must be > 0")
        if not self.envelope_cycles >= 1:
            raise StageError(f"envelope_cycles must be >= 1, got {self.envelope_cycles}")
        if not 0 < self.hysteresis_fraction < 1:
            raise StageError(f"hysteresis_fraction must be in (0, 1), got {self.hysteresis_fraction}")
        if self.tracking_settle_s < 0:
            raise StageError(f"tracking_settle_s must be >= 0 s, got {self.tracking_settle_s}")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["kinds"] = list(self.kinds)
        return out


@dataclass(frozen=True, eq=False)
class RunValidation:
    """One run replayed and scored. ``fit_signal`` names what ``fit_percent`` is computed on:

    ``"e"`` (tracking error r - x) for closed-loop runs that follow a moving reference
    (tracking, closed-loop rigid), where x alone is dominated by r; ``"x"`` otherwise.
    """

    file: str
    kind: str
    replay: Replay
    fit_signal: str
    x: FitMetrics
    e: FitMetrics | None  # tracking error r - x, mm (closed loop)
    u: FitMetrics | None  # command, V (closed loop; an open-loop replay reuses the logged u)
    step: StepMetrics | None = None
    tracking: TrackingMetrics | None = None
    x_ideal: np.ndarray | None = None  # mm, ideal sampled loop (step runs under P control)
    notes: tuple[str, ...] = ()

    @property
    def fit(self) -> FitMetrics:
        return self.e if self.fit_signal == "e" else self.x

    @property
    def fit_percent(self) -> float:
        return self.fit.fit_percent

    def to_dict(self) -> dict[str, Any]:
        fit = self.fit
        return {
            "file": self.file, "kind": self.kind,
            "fit_percent": finite_or_none(fit.fit_percent), "fit_signal": self.fit_signal,
            "rmse_mm": finite_or_none(fit.rmse), "nrmse": finite_or_none(fit.nrmse),
            "max_error_mm": finite_or_none(fit.max_error),
            "fit_x_percent": finite_or_none(self.x.fit_percent),
            "fit_e_percent": finite_or_none(self.e.fit_percent) if self.e is not None else None,
            "fit_u_percent": finite_or_none(self.u.fit_percent) if self.u is not None else None,
            "mode": self.replay.mode, "compensation_source": self.replay.compensation_source,
            "sample_time_s": self.replay.sample_time, "n_samples": int(self.replay.t.size),
            "initial_state": {"x0_mm": self.replay.x0, "v0_mm_per_s": self.replay.v0},
            "x": self.x.to_dict("mm"),
            "e": self.e.to_dict("mm") if self.e is not None else None,
            "u": self.u.to_dict("V") if self.u is not None else None,
            "step": self.step.to_dict() if self.step is not None else None,
            "tracking": self.tracking.to_dict() if self.tracking is not None else None,
            "notes": list(self.notes),
        }


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """Every validated run of a campaign, what was left out and why, and where it came from."""

    campaign: str
    runs: tuple[RunValidation, ...]
    skipped: tuple[tuple[str, str, str], ...]  # (file, kind, reason)
    settings: ValidateSettings
    provenance: Mapping[str, Any]

    def failing(self, fail_under_percent: float) -> tuple[RunValidation, ...]:
        """Runs whose fit % is under ``fail_under_percent`` (an undefined fit fails too)."""
        return tuple(r for r in self.runs
                     if not (math.isfinite(r.fit_percent) and r.fit_percent >= fail_under_percent))

    def to_dict(self) -> dict[str, Any]:
        fits = [r.fit_percent for r in self.runs if math.isfinite(r.fit_percent)]
        steps = [r.step for r in self.runs if r.step is not None and r.step.envelope_ok is not None]
        trackings = [r.tracking for r in self.runs if r.tracking is not None]
        worst = min(self.runs, key=lambda r: r.fit_percent if math.isfinite(r.fit_percent) else -math.inf)
        return {
            "schema": SCHEMA,
            "campaign": self.campaign,
            "fit_definition": FIT_DEFINITION,
            "runs": [r.to_dict() for r in self.runs],
            "skipped": [{"file": f, "kind": k, "reason": why} for f, k, why in self.skipped],
            "summary": {
                "n_runs": len(self.runs),
                "min_fit_percent": finite_or_none(min(fits)) if fits else None,
                "worst_run": worst.file,
                "envelope_ok": all(s.envelope_ok for s in steps) if steps else None,
                "frequency_ok": all(s.frequency_ok for s in steps) if steps else None,
                "tracking_reduction_measured": [finite_or_none(t.measured.reduction_rms) for t in trackings],
                "tracking_reduction_replayed": [finite_or_none(t.replayed.reduction_rms) for t in trackings],
            },
            "settings": self.settings.to_dict(),
            "provenance": dict(self.provenance),
        }


SCHEMA = "mill-ident/validate/1"
FIT_DEFINITION = ("fit_percent = 100 (1 - ||y - y_hat|| / ||y - mean(y)||) (MATLAB compare) of the replay against "
                  "the measurement, on the run's fit_signal: 'x' position (step and open-loop runs), 'e' tracking "
                  "error r - x (closed-loop runs following a moving reference: tracking, closed-loop rigid); "
                  "nrmse = ||y - y_hat|| / ||y - mean(y)||")


def validate_run(run: Run, params: Params, *, settings: ValidateSettings = ValidateSettings(),
                 encoder_resolution: float = 0.0) -> RunValidation:
    """Replay one run (`replay_run`) and score it: fits of x, e and u; the oscillation test for
    a step run (2.6.1), the tracking test for a tracking run (2.6.2).

    run: a campaign run; step and tracking runs must be closed loop (controller and r).
    params: the parameters under test (needs ``motor``).
    settings: `ValidateSettings` (its ``encoder_resolution`` is not read here).
    encoder_resolution: mm per count of the replayed encoder, 0 for none.

    A test that cannot be done on the run (no step in r, no compensation switch, a
    controller that is not P for the ideal loop) leaves a line in ``notes``, not an error.
    """
    if run.kind in ("step", "tracking") and not is_closed_loop(run):
        raise StageError(f"{run.file}: a {run.kind} run needs a controller and a logged reference r")
    replay = replay_run(run, params, encoder_resolution=encoder_resolution, dac_bits=settings.dac_bits,
                        substeps=settings.substeps)
    closed = replay.mode == MODE_CLOSED_LOOP
    x_fit = compare(replay.x_measured, replay.x_replayed)
    e_fit = u_fit = None
    if closed:
        e_fit = compare(replay.r - replay.x_measured, replay.r - replay.x_replayed)
        u_fit = compare(replay.u_measured, replay.u_replayed)
    fit_signal = "e" if closed and run.kind != "step" else "x"
    notes: list[str] = []
    step = tracking = x_ideal = None
    if not np.all(np.isfinite(replay.x_replayed)):
        notes.append("the replay diverged (non-finite position): no oscillation or tracking test")
    elif run.kind == "step":
        try:
            step, x_ideal = analyse_step(
                replay.t, replay.r, replay.x_measured, replay.x_replayed, controller_type=run.controller.type,
                kp=run.controller.kp, motor_constant=params.motor.K, sample_time=replay.sample_time,
                v0=replay.v0, envelope_tolerance_per_cycle=settings.envelope_tolerance_per_cycle,
                frequency_tolerance_percent=settings.frequency_tolerance_percent,
                envelope_cycles=settings.envelope_cycles, hysteresis_fraction=settings.hysteresis_fraction)
        except StageError as exc:
            notes.append(f"no oscillation test: {exc}")
        if step is not None and step.ideal is None:
            notes.append(f"no ideal loop: controller {run.controller.type!r} is not P (eq. 41)")
    elif run.kind == "tracking":
        try:
            tracking = analyse_tracking(replay.t, replay.r, replay.x_measured, replay.x_replayed,
                                        run.compensation_mask(), settle_s=settings.tracking_settle_s)
        except StageError as exc:
            notes.append(f"no before/after comparison: {exc}")
    return RunValidation(file=run.file, kind=run.kind, replay=replay, fit_signal=fit_signal, x=x_fit, e=e_fit,
                         u=u_fit, step=step, tracking=tracking, x_ideal=x_ideal, notes=tuple(notes))


def validate_campaign(campaign: Campaign, params: Params, *, settings: ValidateSettings = ValidateSettings(),
                      params_sha256: str | None = None) -> ValidationResult:
    """Replay every run of ``settings.kinds`` in ``campaign`` on ``params`` and score it (2.6).

    Raises StageError when ``params`` has no motor constant or the campaign has no run to
    validate. ``params_sha256`` (of the params file, when there is one) goes to the provenance.
    """
    if params.motor is None:
        raise StageError("validation needs the motor constant K ('motor' section of the parameters)")
    encoder = settings.encoder_resolution
    if encoder is None:
        encoder = campaign.encoder_resolution or 0.0
    runs, skipped = [], []
    for run in campaign.runs:
        if run.kind not in settings.kinds:
            skipped.append((run.file, run.kind, f"kind {run.kind!r} is not validated"))
            continue
        runs.append(validate_run(run, params, settings=settings, encoder_resolution=float(encoder)))
    if not runs:
        raise StageError(f"campaign {campaign.name!r} has no run of kind {', '.join(settings.kinds)} to validate")
    model = {k: v for k, v in params.to_dict().items() if k in ("schema", "campaign", "motor", "ripple", "friction")}
    provenance = {"tool": "mill-ident", "version": __version__, "campaign_root": str(campaign.root),
                  "input_hashes": campaign.input_hashes(), "params_sha256": params_sha256,
                  "params": model, "encoder_resolution_mm": float(encoder)}
    return ValidationResult(campaign=campaign.name, runs=tuple(runs), skipped=tuple(skipped), settings=settings,
                            provenance=provenance)
