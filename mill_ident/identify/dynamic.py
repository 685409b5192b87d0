"""Dynamic friction stage (dissertation 2.5.3, eq. 33 and 38): sigma0, sigma1, a3_dyn by PSO.

Everything identified before is held: K and the offset (rigid stage), the ripple, the static
friction a0, a1, v0, a2 (static stage). The open-loop ``dynamic`` run — a small, slow sinusoid
that makes the axis stick and slip — is re-simulated on its measured command u from its
measured x[0] at rest (v = 0, z = 0), and the swarm minimises eq. 33,

    g_dynamic(sigma0, sigma1, a3') = sum_i (x_i - x'_i)^2     (mm^2),

over the box of `DynamicSettings`. One objective call simulates the whole swarm in a single
parallel kernel (`model.swarm.open_loop_costs`, prange over particles; each particle independent, so
the result is the same for any thread count).

Identifiability: sigma0 acts through the pre-sliding displacement ~ (a0 + a1)/sigma0 (microns)
before each slip, sigma1 through the damping of the bristle oscillation while stuck, a3_dyn
through the slips in the negative direction. The result reports the cost's relative increase
for +-10 % in each parameter about the optimum, so a user sees which ones this run determines.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import FrictionParams, Params
from ..model.simulate import DEFAULT_PRESLIDING_MM, PlantArrays, plant_arrays, simulate_open_loop
from ..model.swarm import open_loop_costs
from ..model.registry import parameters_of
from ..schema import names
from ..units import SUBSTEPS_DEFAULT
from . import pso as _pso
from ._settings import (InvalidSetting, check_bool, check_choice, check_float, check_int, check_interval,
                        check_type)
from .pso import SwarmSettings
from .result import StageResult, swarm_optimiser

#: The dynamic stage's parameters of the registry, in the order of the swarm's positions.
PARAM_NAMES = tuple(p.name for p in parameters_of("dynamic"))
#: Plant parameters (model.simulate.PlantArrays names) the swarm's positions set, in PARAM_NAMES
#: order: the plant's asymmetry a3 is the a3_dyn of eq. 38.
PLANT_PARAMETERS = ("sigma0", "sigma1", "a3")
#: A parameter whose +-10 % changes raise the cost by less than this (relative) is reported
#: as not determined by the run.
WEAK_SENSITIVITY = 0.01


@dataclass(frozen=True)
class DynamicSettings:
    """Settings of the dynamic stage.

    sigma0_bounds: search range of the bristle stiffness, V/mm. The default [1, 2000] spans
        pre-sliding displacements (a0+a1)/sigma0 from ~0.2 µm to ~0.4 mm.
    sigma1_bounds: search range of the bristle damping, V s/mm.
    a3_dyn_bounds: search range of the negative-direction excess a3', V; None: [0, a0 + a1]
        of the static stage (at most doubling the breakaway force in the negative direction).
    swarm: the particle swarm (`SwarmSettings`, eq. 34-36; 20 particles and 200 iterations
        in the dissertation).
    substeps: integrator sub-steps per sample (the same scheme as the twin and validation).
    log_sigma0: let the swarm search log10(sigma0) instead of sigma0 (the position responds to
        1/sigma0, so a log axis spreads the particles evenly over pre-sliding displacements;
        a linear axis leaves the stiff end crowded and the swarm stalls in local minima).
    seed_particle: start one particle at a physical guess (sigma0 = (a0+a1)/1 µm, critically
        damped bristles, a3' = the static a3), clipped into the box.
    initial_velocity: "zero" (the run starts at rest, as the dynamic experiment does) or
        "encoder" (slope of a line through the first ``initial_velocity_samples`` positions).
    initial_velocity_samples: samples used by "encoder".
    stuck_speed_mm_s: |v| below which a simulated sample counts as stuck (diagnostics).
    sensitivity_step: relative parameter change of the sensitivity report (0.1 = +-10 %).
    threads: numba threads for the swarm (None: numba's current setting); restored afterwards.
    """

    sigma0_bounds: tuple[float, float] = (1.0, 2000.0)
    sigma1_bounds: tuple[float, float] = (0.0, 5.0)
    a3_dyn_bounds: tuple[float, float] | None = None
    swarm: SwarmSettings = SwarmSettings()
    substeps: int = SUBSTEPS_DEFAULT
    log_sigma0: bool = True
    seed_particle: bool = True
    initial_velocity: str = "zero"
    initial_velocity_samples: int = 20
    stuck_speed_mm_s: float = 0.1
    sensitivity_step: float = 0.1
    threads: int | None = None

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_interval(owner, "sigma0_bounds", self.sigma0_bounds)
        if not self.sigma0_bounds[0] > 0:
            raise InvalidSetting(owner, "sigma0_bounds", f"must have low > 0 (the bristle stiffness must stay > 0), "
                                                         f"got {self.sigma0_bounds!r}")
        check_interval(owner, "sigma1_bounds", self.sigma1_bounds, minimum=0.0)
        if self.a3_dyn_bounds is not None:
            check_interval(owner, "a3_dyn_bounds", self.a3_dyn_bounds, minimum=0.0)
        check_type(owner, "swarm", self.swarm, SwarmSettings)
        check_int(owner, "substeps", self.substeps, minimum=1)
        check_bool(owner, "log_sigma0", self.log_sigma0)
        check_bool(owner, "seed_particle", self.seed_particle)
        check_choice(owner, "initial_velocity", self.initial_velocity, ("zero", "encoder"))
        check_int(owner, "initial_velocity_samples", self.initial_velocity_samples, minimum=2)
        check_float(owner, "stuck_speed_mm_s", self.stuck_speed_mm_s, minimum=0.0)
        check_float(owner, "sensitivity_step", self.sensitivity_step, minimum=0.0, maximum=1.0,
                    strict_minimum=True, strict_maximum=True)
        if self.threads is not None:
            check_int(owner, "threads", self.threads, minimum=1, maximum=numba.config.NUMBA_NUM_THREADS)


@dataclass(frozen=True, eq=False, kw_only=True)
class DynamicResult(StageResult):
    """Outcome of the dynamic stage.

    params: sigma0 (V/mm), sigma1 (V s/mm), a3_dyn (V), the fitted LuGre dynamics (eq. 38).
    uncertainty: their 1-D curvature standard errors (see `fit_dynamic`). friction: the
    whole LuGre set, the static part from the base it was fitted on. pso: the swarm's own
    result, its ``x`` in the physical units above.
    """

    friction: FrictionParams
    pso: _pso.PSOResult

    @property
    def sigma0(self) -> float:
        """Bristle stiffness, V/mm."""
        return float(self.params["sigma0"])

    @property
    def sigma1(self) -> float:
        """Bristle damping, V s/mm."""
        return float(self.params["sigma1"])

    @property
    def a3_dyn(self) -> float:
        """Negative-direction excess of the dynamic run (a3'), V."""
        return float(self.params["a3_dyn"])

    @property
    def x(self) -> np.ndarray:
        """(sigma0, sigma1, a3_dyn) as an array."""
        return np.array([self.params[n] for n in PARAM_NAMES])

    def apply(self, params: Params) -> Params:
        """``params`` with sigma0, sigma1 and a3_dyn set on its friction (which must be there)."""
        if params.friction is None:
            raise StageError("dynamic result: the parameters have no static friction to add sigma0, "
                             "sigma1 and a3_dyn to")
        return params.with_(friction=replace(params.friction, sigma0=self.sigma0, sigma1=self.sigma1,
                                             a3_dyn=self.a3_dyn))


@dataclass(frozen=True, eq=False)
class DynamicObjective:
    """Eq. 33 on one run: ``objective(positions (m, 3)) -> costs (m,)`` in mm^2.

    positions hold (sigma0 V/mm, sigma1 V s/mm, a3_dyn V) per particle. A diverged run costs
    +inf. `simulate` gives one parameter set's trajectory.
    """

    u: np.ndarray  # V, the run's measured command
    x_measured: np.ndarray  # mm
    sample_time: float  # s
    substeps: int
    plant: PlantArrays
    x0: float  # mm
    v0: float  # mm/s

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != len(PARAM_NAMES):
            raise StageError(f"dynamic cost: positions must have shape (m, {len(PARAM_NAMES)}), "
                             f"got {pos.shape}")
        return open_loop_costs(self.plant, self.u, self.x_measured, self.sample_time, pos,
                               parameters=PLANT_PARAMETERS, x0=self.x0, v0=self.v0, substeps=self.substeps)

    def simulate(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x mm, v mm/s) of the run re-simulated with theta = (sigma0, sigma1, a3_dyn)."""
        plant = self.plant.with_values(dict(zip(PLANT_PARAMETERS, np.asarray(theta, dtype=np.float64))))
        run = simulate_open_loop(plant, self.u, self.sample_time, x0=self.x0, v0=self.v0, substeps=self.substeps)
        return run.x, run.v


def _check(run: Run, base: Params, settings: DynamicSettings) -> None:
    if base.motor is None:
        raise StageError("dynamic stage needs the motor constant K (rigid stage) in 'base'")
    if base.friction is None:
        raise StageError("dynamic stage needs the static friction a0, a1, v0, a2, a3 (static stage) in 'base'")
    u = np.asarray(run.u, dtype=float)
    x = np.asarray(run.x, dtype=float)
    t = np.asarray(run.t, dtype=float)
    if u.ndim != 1 or u.shape != x.shape or t.shape != x.shape:
        raise StageError(f"{run.file}: t, u and x must be 1-D arrays of one length")
    if x.size < 100:
        raise StageError(f"{run.file}: the dynamic run has {x.size} samples; at least 100 are needed")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        raise StageError(f"{run.file}: t, u and x must be finite")
    if not run.sample_time > 0:
        raise StageError(f"{run.file}: time must increase")
    if not isinstance(settings, DynamicSettings):
        raise StageError(f"settings must be a DynamicSettings, got {type(settings).__name__}")


def search_bounds(base: Params, settings: DynamicSettings) -> list[tuple[float, float]]:
    """The box of (sigma0, sigma1, a3_dyn) the swarm searches."""
    fr = base.friction
    a3 = settings.a3_dyn_bounds if settings.a3_dyn_bounds is not None else (0.0, float(fr.a0 + fr.a1))
    if not a3[1] > a3[0]:
        raise StageError(f"dynamic stage: empty a3_dyn search range {a3!r} (a0 + a1 of the static stage "
                         f"is {fr.a0 + fr.a1:g} V); set DynamicSettings.a3_dyn_bounds")
    return [tuple(map(float, settings.sigma0_bounds)), tuple(map(float, settings.sigma1_bounds)),
            (float(a3[0]), float(a3[1]))]


def dynamic_cost(run: Run, base: Params, settings: DynamicSettings = DynamicSettings()) -> DynamicObjective:
    """The objective of eq. 33 on ``run`` with everything but (sigma0, sigma1, a3_dyn) from ``base``.

    ``objective(positions (m, 3)) -> costs (m,)`` in mm^2 (for the optimizer shootout).
    """
    _check(run, base, settings)
    u = np.ascontiguousarray(run.u, dtype=np.float64)
    x = np.ascontiguousarray(run.x, dtype=np.float64)
    dt = run.sample_time
    v0 = 0.0
    if settings.initial_velocity == "encoder":
        k = min(settings.initial_velocity_samples, x.size)
        v0 = float(np.polyfit(np.arange(k) * dt, x[:k], 1)[0])
    fr = base.friction
    # The swarm overwrites sigma0, sigma1 and a3; give plant_arrays a complete set meanwhile.
    guess = base.with_(friction=FrictionParams(a0=fr.a0, a1=fr.a1, v0=fr.v0, a2=fr.a2, a3=fr.a3,
                                            sigma0=1.0, sigma1=0.0, a3_dyn=None, vb=fr.vb))
    return DynamicObjective(u=u, x_measured=x, sample_time=float(dt), substeps=int(settings.substeps),
                            plant=plant_arrays(guess), x0=float(x[0]), v0=v0)


def _to_search(theta: np.ndarray, log_sigma0: bool) -> np.ndarray:
    out = np.array(theta, dtype=float, copy=True)
    if log_sigma0:
        out[..., 0] = np.log10(out[..., 0])
    return out


def _to_physical(positions: np.ndarray, log_sigma0: bool) -> np.ndarray:
    out = np.array(positions, dtype=float, copy=True)
    if log_sigma0:
        out[..., 0] = 10.0 ** out[..., 0]
    return out


def _seed(base: Params, bounds: list[tuple[float, float]]) -> np.ndarray:
    fr = base.friction
    sigma0 = (fr.a0 + fr.a1) / DEFAULT_PRESLIDING_MM
    sigma0 = min(max(sigma0, bounds[0][0]), bounds[0][1])
    sigma1 = 2.0 * math.sqrt(sigma0 / base.motor.K)  # critical damping of the stuck bristle (K sigma)
    guess = np.array([sigma0, sigma1, fr.a3])
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    return np.clip(guess, lo, hi)[None, :]


def _sensitivity(objective: DynamicObjective, theta: np.ndarray, cost: float,
                 bounds: list[tuple[float, float]], step: float):
    """Cost at theta with each parameter moved by -+step (relative; of the box width where theta is ~0).

    A step that would leave the box is not taken (its entry is None); the curvature then
    comes from the one side inside, as a one-sided second difference.
    """
    deltas = []
    trials = []
    inside = []
    for j, (lo, hi) in enumerate(bounds):
        d = step * abs(theta[j])
        if d < 1e-6 * (hi - lo):
            d = step * (hi - lo)
        deltas.append(d)
        for sign in (-1.0, 1.0):
            trial = theta.copy()
            trial[j] = theta[j] + sign * d
            inside.append(lo <= trial[j] <= hi)
            trials.append(trial if inside[-1] else theta.copy())
    costs = objective(np.array(trials))
    report: dict[str, Any] = {}
    curvature_se: dict[str, float | None] = {}
    floor = max(cost, 1e-300)
    n = objective.x_measured.size
    s2 = cost / max(n - len(bounds), 1)
    weak = []
    for j, name in enumerate(PARAM_NAMES):
        sides = []
        for side in (0, 1):
            i = 2 * j + side
            sides.append((float(costs[i]) - cost) / floor if inside[i] else None)
        report[name] = {"step": float(deltas[j]), "relative_cost_increase_minus": sides[0],
                        "relative_cost_increase_plus": sides[1]}
        taken = [v for v in sides if v is not None]
        if not taken or min(taken) < WEAK_SENSITIVITY:
            weak.append(name)
        if len(taken) == 2:
            curvature = (float(costs[2 * j]) + float(costs[2 * j + 1]) - 2 * cost) / deltas[j] ** 2
        elif taken:
            curvature = 2 * taken[0] * floor / deltas[j] ** 2  # c(theta + d) - c ~ c'' d^2 / 2 at a bound
        else:
            curvature = math.nan
        curvature_se[name] = (float(math.sqrt(2 * s2 / curvature))
                                    if curvature > 0 and math.isfinite(curvature) else None)
    return report, curvature_se, weak


def _correlation_time(residual: np.ndarray) -> float:
    """Integrated autocorrelation time of a residual, samples: 1 + 2 sum rho_k up to the first rho_k <= 0."""
    r = np.asarray(residual, dtype=float) - float(np.mean(residual))
    n = r.size
    if n < 4 or not np.any(r):
        return 1.0
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    acf /= acf[0]
    first_nonpositive = np.flatnonzero(acf <= 0.0)
    stop = int(first_nonpositive[0]) if first_nonpositive.size else n
    return float(max(1.0, 1.0 + 2.0 * np.sum(acf[1:stop])))


def fit_dynamic(run: Run, base: Params, *, settings: DynamicSettings = DynamicSettings(),
                rng: np.random.Generator | int,
                progress: Callable[[int, int], Any] | None = None) -> DynamicResult:
    """Fit sigma0, sigma1 and a3_dyn (eq. 38) to the dynamic run by PSO on eq. 33.

    Parameters
    ----------
    run
        The open-loop ``dynamic`` run (t s, u V, x mm): re-simulated on its u from x[0] at rest.
    base
        Everything identified before: ``motor`` (K, offset), ``ripple``, ``friction``
        (a0, a1, v0, a2, a3, vb; sigma0/sigma1/a3_dyn, if present, are ignored).
    settings
        `DynamicSettings` (bounds, swarm, sub-steps, threads).
    rng
        Generator or int seed for the swarm.
    progress
        Optional ``progress(iterations_done, max_iter)`` after each swarm iteration.

    Returns
    -------
    DynamicResult
        ``uncertainty`` holds 1-D standard errors sqrt(2 s^2 tau / c'') from the cost's
        curvature c'' along each parameter, s^2 = cost / (n - 3), inflated by the residual's
        integrated autocorrelation time tau (samples): the position residual of stick-slip
        is strongly correlated in time, so n samples carry only about n / tau independent
        errors. They ignore the errors of the earlier stages' parameters: a lower bound.

    Raises
    ------
    StageError
        ``base`` lacks the rigid or static results, the run or the settings are unusable,
        or no particle produced a finite cost.
    """
    started = time.perf_counter()
    objective = dynamic_cost(run, base, settings)
    bounds = search_bounds(base, settings)
    threads_before = numba.get_num_threads()
    if settings.threads is not None:
        numba.set_num_threads(int(settings.threads))
    try:
        threads = numba.get_num_threads()

        def report(state: _pso.SwarmState) -> None:
            if progress is not None:
                progress(state.iteration, settings.swarm.max_iter)

        log = settings.log_sigma0
        box = [tuple(b) for b in bounds]
        if log:
            box[0] = (math.log10(bounds[0][0]), math.log10(bounds[0][1]))
        init = _to_search(_seed(base, bounds), log) if settings.seed_particle else None
        swarm = _pso.minimize_pso(lambda p: objective(_to_physical(p, log)), box,
                                  **settings.swarm.kwargs(), rng=rng,
                                  init=init, callback=report)
        if not math.isfinite(swarm.fun):
            raise StageError(f"dynamic stage: the swarm found no finite cost ({swarm.message}); every "
                             f"simulation diverged — check K, the static friction and the bounds")
        theta = np.clip(_to_physical(swarm.x, log), [b[0] for b in bounds], [b[1] for b in bounds])
        swarm = replace(swarm, x=theta.copy(),
                        settings={**swarm.settings, "search_space": "log10(sigma0), sigma1, a3_dyn" if log
                                  else "sigma0, sigma1, a3_dyn"})
        cost = float(swarm.fun)
        sensitivity, uncertainty, weak = _sensitivity(objective, theta, cost, bounds, settings.sensitivity_step)
    finally:
        if settings.threads is not None:
            numba.set_num_threads(threads_before)
    x_sim, v_sim = objective.simulate(theta)
    n = objective.x_measured.size
    correlation_time = _correlation_time(x_sim - objective.x_measured)
    uncertainty = {k: (v * math.sqrt(correlation_time) if v is not None else None) for k, v in uncertainty.items()}
    fr = base.friction
    travel = float(np.ptp(objective.x_measured))
    at_bounds = [name for name, value, (lo, hi) in zip(PARAM_NAMES, theta, bounds)
                 if math.isclose(value, lo, abs_tol=1e-9 * (hi - lo)) or math.isclose(value, hi, abs_tol=1e-9 * (hi - lo))]
    presliding_um = (fr.a0 + fr.a1) / theta[0] * 1e3
    note = (f"sigma0 acts through the pre-sliding displacement (a0+a1)/sigma0 = {presliding_um:.3g} µm before "
            f"each slip, sigma1 through the damping of the bristle oscillation while stuck "
            f"({100 * float(np.mean(np.abs(v_sim) < settings.stuck_speed_mm_s)):.0f}% of this run), a3_dyn "
            f"through the slips in the negative direction. ")
    note += (f"Changing {', '.join(weak)} by ±{100 * settings.sensitivity_step:g}% raises the cost by less than "
             f"{100 * WEAK_SENSITIVITY:g}%: this run does not determine it." if weak else
             f"Every parameter changes the cost by at least {100 * WEAK_SENSITIVITY:g}% when moved by "
             f"±{100 * settings.sensitivity_step:g}%.")
    if at_bounds:
        note += (f" {', '.join(at_bounds)} ended on the edge of the search box: the optimum may lie beyond it "
                 f"(or, at 0, the run shows no effect of it).")
    diagnostics: dict[str, Any] = {
        "cost_mm2": cost,
        "rms_position_error_mm": float(math.sqrt(cost / n)),
        "max_position_error_mm": float(np.max(np.abs(x_sim - objective.x_measured))),
        "travel_mm": travel,
        "fraction_stuck": float(np.mean(np.abs(v_sim) < settings.stuck_speed_mm_s)),
        "stuck_speed_mm_s": float(settings.stuck_speed_mm_s),
        "presliding_displacement_um": float(presliding_um),
        "n_samples": int(n),
        "sample_time_s": float(objective.sample_time),
        "initial_velocity_mm_s": float(objective.v0),
        "substeps": int(settings.substeps),
        "evaluations": int(swarm.nfev),
        "pso_nit": int(swarm.nit),
        "pso_message": swarm.message,
        "wall_time_s": float(time.perf_counter() - started),
        "threads": int(threads),
        "bounds": {name: [float(lo), float(hi)] for name, (lo, hi) in zip(PARAM_NAMES, bounds)},
        "at_bounds": at_bounds,
        "residual_correlation_samples": float(correlation_time),
        "sensitivity": sensitivity,
        "poorly_determined": weak,
        "identifiability": note,
    }
    artifacts = {
        names.DYNAMIC_T: np.asarray(run.t, dtype=float).copy(),
        names.DYNAMIC_U: objective.u.copy(),
        names.DYNAMIC_X_MEASURED: objective.x_measured.copy(),
        names.DYNAMIC_X_SIMULATED: x_sim,
        names.DYNAMIC_V_SIMULATED: v_sim,
        names.DYNAMIC_PSO_HISTORY: np.asarray(swarm.history, dtype=float).copy(),
    }
    values = {name: float(v) for name, v in zip(PARAM_NAMES, theta)}
    message = (f"swarm: {swarm.message}; position RMS error {1e3 * diagnostics['rms_position_error_mm']:.3g} µm "
               f"over {travel:.3g} mm of travel")
    return DynamicResult(stage="dynamic", success=bool(swarm.success), message=message, nit=int(swarm.nit),
                         nfev=int(swarm.nfev), params=values, uncertainty=uncertainty, diagnostics=diagnostics,
                         artifacts=artifacts, optimiser=swarm_optimiser(swarm),
                         friction=replace(fr, **values), pso=swarm)
