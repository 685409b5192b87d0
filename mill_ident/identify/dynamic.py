"""Dynamic friction stage (dissertation 2.5.3, eq. 33 and 38): sigma0, sigma1, a3_dyn on every dynamic run.

Everything identified before is held: K and the offset (rigid stage), the ripple, the static
friction a0, a1, v0, a2 (static stage); a0 and a1 may be released in a narrow band (below).
The stage fits theta = (sigma0 V/mm, sigma1 V s/mm, a3_dyn V) jointly on every run of kind
``dynamic`` and ``presliding`` of the campaign, minimising the sum of the runs' normalised costs

    J(theta) = sum_presliding chi2_i(theta) + sum_dynamic g_j(theta) / c_j.

- A ``dynamic`` run (open loop, the stick-slip sinusoid) is re-simulated on its measured u
  from its x[0] at rest, and g_j = sum_k (x_k - x'_k)^2 (mm^2) is eq. 33. c_j = s_j^2 tau_j
  (mm^2) makes it a chi-square: s_j^2 its residual variance and tau_j its integrated
  autocorrelation time (samples), both at the swarm's estimate; the swarm itself uses
  c_j = 1 without a presliding run (eq. 33 as the dissertation has it) and the residual
  variance at the swarm's seed with one.
- A ``presliding`` run (closed loop, micro-reversals about a held point; model.md "the
  presliding experiment") costs the indirect-inference chi-square of `presliding`: its
  per-burst harmonics against the mean of M closed-loop replays (logged controller on the
  logged r, encoder quantiser, DAC, process noise at the level the EKF estimates, common
  random numbers drawn from the stage's rng), each statistic weighted by its inverse variance.
  The process-noise level and the weights are estimated at the seed for the swarm and again
  at the swarm's estimate for the polish.

A particle swarm (`SwarmSettings`, eq. 34-36) searches the box of `DynamicSettings` (log10
sigma0), one objective call simulating the whole swarm in one parallel kernel
(`model.swarm.open_loop_costs`, `model.ensemble.closed_loop_ensemble`); then
`scipy.optimize.least_squares` polishes theta on the stacked weighted residuals
[sqrt(w_i) (s_d - s̄(theta))_i ..., (x - x'(theta))_j / sqrt(c_j) ...].

Consistency. A run that disagrees with the others beyond its own noise (the open-loop run's
noise-free replay is biased by the process noise acting through the LuGre nonlinearity) would
pull theta and make the intervals lie. After the polish, each open-loop run's score statistic
T_j = g'_j H_j^-1 g'_j (its own cost's possible decrease, Gauss-Newton) is compared with the
chi-square quantile of 3 degrees of freedom at 0.99; a run above it has its c_j scaled by T_j/3
(the Birge ratio) and the polish is repeated. Said in diagnostics ("consistency").

Released static parameters. The large bursts of a presliding run see the breakaway a0 + a1, so
a0 and a1 can be refined too (`DynamicSettings.release_static`, off by default): the static
stage's estimate and standard deviation enter J as a Gaussian prior, sum_k ((a_k - a_k,static) /
sd_k)^2, inside a box of +-``release_band_se`` sd. Their shifts are in diagnostics
("released") and `DynamicResult.apply` writes them.

Intervals (0.95, "delta" method): the sandwich covariance of the estimator,
H^-1 (B_presliding (1 + c/M) + B_dynamic + B_prior) H^-1 with H = sum_runs J_r' J_r
(Gauss-Newton, J_r the weighted residuals' Jacobian by central differences, the prior's
included) and B the covariance of the runs' scores (presliding: over an independent ensemble of
records, scaled by the run's chi-square over its expectation (n_stats - p)(1 + 1/M) where that
exceeds 1; open loop: J' J, its noise correlation in c_j; the prior: its J' J). c/M is the
simulated mean's share: 1/M for the ensemble's own noise and as much again for the polish
stopping on the ensemble's rough surface (c = `SIMULATION_VARIANCE_FACTOR`; CRN restarts of the
fit scatter by about that). Added: the propagated covariance of what the stage holds, K (rigid),
v0, a2 (and a0, a1 when not released; static), each with its stage's standard deviation, and
each presliding run's noise level with a relative standard deviation `NOISE_LEVEL_RELATIVE_STD`
(the EKF's level was 20 % off on the study's twins). sigma0's interval is log-normal, the
others normal.

``poorly_determined`` (campaign-format.md) names each parameter whose interval spans more than
a factor of 2, reaches the search box, whose estimate is on the box, whose standard deviation
the runs do not give (the cost does not change with it), or that trades off against another
(|correlation| > `TRADE_OFF_CORRELATION`); each entry says why and which run would pin it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np
from scipy import stats as _stats
from scipy.optimize import least_squares

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import FrictionParams, Params
from ..model.registry import parameters_of
from ..model.replay import control_substeps
from ..model.simulate import (DEFAULT_PRESLIDING_MM, LoopSettings, PlantArrays, plant_arrays, simulate_closed_loop,
                              simulate_open_loop)
from ..model.swarm import open_loop_costs
from ..schema import names
from ..units import DAC_BITS, SUBSTEPS_DEFAULT, U_SATURATION_V
from . import pso as _pso
from ._filters import filtered_derivatives, lowpass_zero_phase
from ._settings import CheckedSettings, InvalidSetting, check_int, setting
from .presliding import (QUICK_DRIFT_STD_V, PreslidingObjective, burst_basis, burst_statistics, estimate_noise, find_bursts,
                         hold_point, statistic_spread)
from .pso import SwarmSettings
from .result import StageResult, swarm_optimiser

#: The dynamic stage's parameters of the registry, in the order of the swarm's positions.
PARAM_NAMES = tuple(p.name for p in parameters_of("dynamic"))
#: Plant parameters (model.simulate.PlantArrays names) the swarm's positions set, in PARAM_NAMES
#: order: the plant's asymmetry a3 is the a3_dyn of eq. 38.
PLANT_PARAMETERS = ("sigma0", "sigma1", "a3")
#: Static parameters the stage may release (plant names = friction names).
RELEASABLE = ("a0", "a1")
#: What the stage holds whose errors its intervals carry: (plant name, qualified parameter name).
UPSTREAM = (("K", "motor.K"), ("a0", "friction.a0"), ("a1", "friction.a1"), ("v0", "friction.v0"),
            ("a2", "friction.a2"))
#: A parameter whose +-10 % changes raise the cost by less than this (relative) is reported
#: as not determined by the runs (diagnostics "sensitivity").
WEAK_SENSITIVITY = 0.01
#: Probability of the stated intervals (campaign-format.md).
INTERVAL_LEVEL = 0.95
#: An interval wider than this ratio (high / low) marks a parameter as poorly determined.
SPAN_FACTOR = 2.0
#: |correlation| above this marks two parameters as trading off against each other.
TRADE_OFF_CORRELATION = 0.99
#: Relative standard deviation given to the EKF's process-noise level in the intervals
#: (experiments/README.md, "Presliding estimator study": -23 ... +20 % on three twins).
NOISE_LEVEL_RELATIVE_STD = 0.25
#: Central-difference steps of the presliding runs, in Gauss-Newton standard deviations, and
#: their bounds relative to the value (sigma0, sigma1, a3_dyn); see `_adapted_steps`.
STEP_IN_SD = 3.0
STEP_RELATIVE_MIN = (1e-3, 3e-3, 3e-3)
STEP_RELATIVE_MAX = 0.2
#: Evaluation budget of the polish in a round on a quick (provisional) noise level.
INTERIM_POLISH_NFEV = 8
#: Relative change of the quick noise level that calls for another round on it (before the full one).
QUICK_ROUND_TOLERANCE = 0.5
#: The ensemble mean's variance share is SIMULATION_VARIANCE_FACTOR / M of one record's: 1 for
#: its noise, 1 for the polish's scatter on the rough common-random-number cost.
SIMULATION_VARIANCE_FACTOR = 2.0
#: Quantile of the consistency test (chi-square, 3 degrees of freedom).
CONSISTENCY_QUANTILE = 0.99
#: Low-pass of the measured hysteresis loop's friction proxy (Hz): well above the bursts' 3rd harmonic.
FRICTION_PROXY_CUTOFF_HZ = 30.0
ADVICE_PRESLIDING = "add a presliding run (docs/campaign-format.md)"
#: The polish stops once a step lowers J (a chi-square) by less than this: far below one
#: standard deviation's worth (1), and above the ensemble's roughness at M = 4.
POLISH_COST_TOLERANCE = 0.5


@dataclass(frozen=True)
class DynamicSettings(CheckedSettings):
    """Settings of the dynamic stage.

    sigma0_bounds: search range of the bristle stiffness, V/mm. The default [1, 2000] spans
        pre-sliding displacements (a0+a1)/sigma0 from ~0.2 µm to ~0.4 mm.
    sigma1_bounds: search range of the bristle damping, V s/mm.
    a3_dyn_bounds: search range of the negative-direction excess a3', V; None: [0, a0 + a1]
        of the static stage (at most doubling the breakaway force in the negative direction).
    swarm: the particle swarm (`SwarmSettings`, eq. 34-36; 20 particles and 200 iterations in
        the dissertation).
    presliding_particles, presliding_iterations: with a presliding run the swarm only screens
        (each particle a closed-loop replay; the polish finishes): at most this many particles
        and iterations of ``swarm``, without its stall stop.
    members: M, closed-loop replays per candidate of a presliding run (common random numbers).
    final_members: M of the last round (more members smooth the cost the polish ends on: the
        fit's scatter over common-random-number draws halves from 4 to 8).
    weight_members: independent replays that give the weights and the score covariance.
    noise_std_V: process-noise level of the presliding replays, V per sample; None: estimated
        per run (EKF maximum likelihood, `model.ensemble.estimate_process_noise`).
    release_static: refine a0 and a1 with the static stage's result as a Gaussian prior (its
        estimate and standard deviation) inside a band; None: only with a presliding run. Off
        by default: on the twins it moved them away from the truth as often as towards it and
        did not improve sigma0, sigma1 (experiments/README.md, "Dynamic stage recovery").
    release_band_se: half-width of that band, in the static stage's standard deviations.
    dac_bits: the rig's DAC word length in the presliding replays (0: none).
    swarm_search: run the swarm (unless `fit_dynamic` gets a ``start``); False starts the polish
        from the seed particle.
    polish: least-squares polish after the swarm. polish_max_nfev: its evaluation budget.
    rounds: with a presliding run, at most this many rounds of (noise level, weights and
        open-loop normalisations at the current estimate; polish from it). The EKF's level
        depends on the estimate it is taken at, so interim rounds on the quick level (drift
        held at `presliding.QUICK_DRIFT_STD_V`; M members, forward differences, a short
        budget) follow while it moves by more than `QUICK_ROUND_TOLERANCE`; the last round
        runs on the full level with ``final_members`` and central differences.
    estimate_drift: the full level estimates the EKF's drift jointly with the white level (about
        ten times the filter passes; the quick level is 20-50 % low on the study's twins);
        False keeps the quick one.
    substeps: integrator sub-steps per sample (the same scheme as the twin and validation).
    log_sigma0: let the swarm search log10(sigma0) instead of sigma0 (the position responds to
        1/sigma0, so a log axis spreads the particles evenly over pre-sliding displacements).
    seed_particle: start one particle at a physical guess (sigma0 = (a0+a1)/1 µm, critically
        damped bristles, a3' = the static a3), clipped into the box.
    initial_velocity: "zero" (the run starts at rest, as the dynamic experiment does) or
        "encoder" (slope of a line through the first ``initial_velocity_samples`` positions).
    initial_velocity_samples: samples used by "encoder".
    stuck_speed_mm_s: |v| below which a simulated sample counts as stuck (diagnostics).
    sensitivity_step: relative parameter change of the sensitivity report and of the open-loop
        runs' Jacobian (0.1 = +-10 %).
    threads: numba threads for the swarm (None: numba's current setting); restored afterwards.
    """

    sigma0_bounds: tuple[float, float] = setting((1.0, 2000.0), "interval")  # low > 0 too
    sigma1_bounds: tuple[float, float] = setting((0.0, 5.0), "interval", minimum=0.0)
    a3_dyn_bounds: tuple[float, float] | None = setting(None, "interval", optional=True, minimum=0.0)
    swarm: SwarmSettings = setting(SwarmSettings(), "type", kind=SwarmSettings)
    presliding_particles: int = setting(12, "int", minimum=2)
    presliding_iterations: int = setting(20, "int", minimum=1)
    members: int = setting(4, "int", minimum=1)
    final_members: int = setting(8, "int", minimum=1)
    weight_members: int = setting(48, "int", minimum=8)
    noise_std_V: float | None = setting(None, "float", optional=True, minimum=0.0)
    release_static: bool | None = setting(False, "bool", optional=True)
    release_band_se: float = setting(5.0, "float", minimum=0.0, strict_minimum=True)
    dac_bits: int = setting(DAC_BITS, "int", minimum=0)
    swarm_search: bool = setting(True, "bool")
    polish: bool = setting(True, "bool")
    polish_max_nfev: int = setting(25, "int", minimum=1)
    rounds: int = setting(5, "int", minimum=1)
    estimate_drift: bool = setting(True, "bool")
    substeps: int = setting(SUBSTEPS_DEFAULT, "int", minimum=1)
    log_sigma0: bool = setting(True, "bool")
    seed_particle: bool = setting(True, "bool")
    initial_velocity: str = setting("zero", "choice", choices=("zero", "encoder"))
    initial_velocity_samples: int = setting(20, "int", minimum=2)
    stuck_speed_mm_s: float = setting(0.1, "float", minimum=0.0)
    sensitivity_step: float = setting(0.1, "float", minimum=0.0, maximum=1.0, strict_minimum=True,
                                      strict_maximum=True)
    threads: int | None = None  # checked in __post_init__: its maximum is numba's thread count when built

    def __post_init__(self) -> None:
        super().__post_init__()
        owner = type(self).__name__
        if not self.sigma0_bounds[0] > 0:
            raise InvalidSetting(owner, "sigma0_bounds", f"must have low > 0 (the bristle stiffness must stay > 0), "
                                                         f"got {self.sigma0_bounds!r}")
        if self.threads is not None:
            check_int(owner, "threads", self.threads, minimum=1, maximum=numba.config.NUMBA_NUM_THREADS)


@dataclass(frozen=True, eq=False, kw_only=True)
class DynamicResult(StageResult):
    """Outcome of the dynamic stage.

    params: sigma0 (V/mm), sigma1 (V s/mm), a3_dyn (V), the fitted LuGre dynamics (eq. 38).
    uncertainty: their standard deviations (delta method, see the module docstring; None where
    the runs do not determine one). intervals: their 0.95 intervals. friction: the whole LuGre
    set, the static part from the base it was fitted on (a0, a1 as released, if they were).
    pso: the swarm's own result, its ``x`` in the physical units above. released: the static
    parameters (a0, a1) the stage refined, their values in ``friction`` (diagnostics "released").
    """

    friction: FrictionParams
    pso: _pso.PSOResult
    released: tuple[str, ...] = ()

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
        """``params`` with sigma0, sigma1, a3_dyn (and a0, a1 where released) set on its friction."""
        if params.friction is None:
            raise StageError("dynamic result: the parameters have no static friction to add sigma0, "
                             "sigma1 and a3_dyn to")
        released = {k: getattr(self.friction, k) for k in self.released}
        return params.with_(friction=replace(params.friction, sigma0=self.sigma0, sigma1=self.sigma1,
                                             a3_dyn=self.a3_dyn, **released))


# --- open-loop runs (eq. 33) -------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class DynamicObjective:
    """Eq. 33 on one open-loop run: ``objective(positions (m, p)) -> costs (m,)`` in mm^2.

    positions hold the plant slots ``parameters`` per particle (default (sigma0 V/mm,
    sigma1 V s/mm, a3_dyn V)). A diverged run costs +inf. `simulate` gives one parameter
    set's trajectory, `residuals` x' - x (mm). The drive saturates u at +-``u_saturation`` (V:
    the run's ``u_limit``, `dynamic_cost`) in the swarm's costs, in `simulate` and so in the polish.
    """

    u: np.ndarray  # V, the run's measured command
    x_measured: np.ndarray  # mm
    sample_time: float  # s
    substeps: int
    plant: PlantArrays
    x0: float  # mm
    v0: float  # mm/s
    parameters: tuple[str, ...] = PLANT_PARAMETERS
    file: str = ""
    u_saturation: float = U_SATURATION_V  # V, the drive's limit (the run's u_limit)

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != len(self.parameters):
            raise StageError(f"dynamic cost: positions must have shape (m, {len(self.parameters)}), "
                             f"got {pos.shape}")
        return open_loop_costs(self.plant, self.u, self.x_measured, self.sample_time, pos,
                               parameters=self.parameters, x0=self.x0, v0=self.v0, substeps=self.substeps,
                               u_saturation=self.u_saturation)

    def simulate(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x mm, v mm/s) of the run re-simulated with theta (values of ``parameters``)."""
        plant = self.plant.with_values(dict(zip(self.parameters, np.asarray(theta, dtype=np.float64))))
        run = simulate_open_loop(plant, self.u, self.sample_time, x0=self.x0, v0=self.v0, substeps=self.substeps,
                                 u_saturation=self.u_saturation)
        return run.x, run.v

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        """x'(theta) - x (mm), +inf everywhere where the simulation diverged."""
        x, _ = self.simulate(theta)
        res = x - self.x_measured
        return res if np.all(np.isfinite(res)) else np.full(res.size, np.inf)


def _check_common(base: Params, settings: DynamicSettings) -> None:
    if base.motor is None:
        raise StageError("dynamic stage needs the motor constant K (rigid stage) in 'base'")
    if base.friction is None:
        raise StageError("dynamic stage needs the static friction a0, a1, v0, a2, a3 (static stage) in 'base'")
    if not isinstance(settings, DynamicSettings):
        raise StageError(f"settings must be a DynamicSettings, got {type(settings).__name__}")


def _check_run(run: Run, *, closed_loop: bool) -> None:
    u = np.asarray(run.u, dtype=float)
    x = np.asarray(run.x, dtype=float)
    t = np.asarray(run.t, dtype=float)
    if u.ndim != 1 or u.shape != x.shape or t.shape != x.shape:
        raise StageError(f"{run.file}: t, u and x must be 1-D arrays of one length")
    if x.size < 100:
        raise StageError(f"{run.file}: the {run.kind} run has {x.size} samples; at least 100 are needed")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        raise StageError(f"{run.file}: t, u and x must be finite")
    if not run.sample_time > 0:
        raise StageError(f"{run.file}: time must increase")
    if closed_loop:
        if run.r is None or np.asarray(run.r).shape != x.shape or not np.all(np.isfinite(run.r)):
            raise StageError(f"{run.file}: a presliding run needs its reference r (finite, one per sample)")
        if run.controller is None or run.controller.type == "none":
            raise StageError(f"{run.file}: a presliding run needs the controller it ran under ('controller' in "
                             f"campaign.toml)")
        if control_substeps(run, run.sample_time) > 1:
            # the ensemble replays close the loop once per logged sample (model.ensemble), unlike simulate_run
            raise StageError(f"{run.file}: the dynamic stage replays a presliding run's loop at its logged sample "
                             f"time ({run.sample_time:g} s); this run was logged slower than its loop "
                             f"(controller.period_s = {run.controller.period_s:g} s), which it does not support "
                             f"yet: log the presliding run at the loop's period")


def search_bounds(base: Params, settings: DynamicSettings) -> list[tuple[float, float]]:
    """The box of (sigma0, sigma1, a3_dyn) the swarm searches."""
    fr = base.friction
    a3 = settings.a3_dyn_bounds if settings.a3_dyn_bounds is not None else (0.0, float(fr.a0 + fr.a1))
    if not a3[1] > a3[0]:
        raise StageError(f"dynamic stage: empty a3_dyn search range {a3!r} (a0 + a1 of the static stage "
                         f"is {fr.a0 + fr.a1:g} V); set DynamicSettings.a3_dyn_bounds")
    return [tuple(map(float, settings.sigma0_bounds)), tuple(map(float, settings.sigma1_bounds)),
            (float(a3[0]), float(a3[1]))]


def _base_plant(base: Params) -> PlantArrays:
    fr = base.friction
    # The positions overwrite sigma0, sigma1 and a3; give plant_arrays a complete set meanwhile.
    guess = base.with_(friction=FrictionParams(a0=fr.a0, a1=fr.a1, v0=fr.v0, a2=fr.a2, a3=fr.a3,
                                            sigma0=1.0, sigma1=0.0, a3_dyn=None, vb=fr.vb,
                                            **fr.general))  # the static map form identified
    return plant_arrays(guess)


def dynamic_cost(run: Run, base: Params, settings: DynamicSettings = DynamicSettings(), *,
                 parameters: tuple[str, ...] = PLANT_PARAMETERS) -> DynamicObjective:
    """The objective of eq. 33 on the open-loop ``run`` with everything but ``parameters`` from ``base``.

    ``objective(positions (m, p)) -> costs (m,)`` in mm^2 (for the optimizer shootout). The drive
    saturates at the run's ``u_limit`` (V), else units.U_SATURATION_V (10 V).
    """
    _check_common(base, settings)
    _check_run(run, closed_loop=False)
    u = np.ascontiguousarray(run.u, dtype=np.float64)
    x = np.ascontiguousarray(run.x, dtype=np.float64)
    dt = run.sample_time
    v0 = 0.0
    if settings.initial_velocity == "encoder":
        k = min(settings.initial_velocity_samples, x.size)
        v0 = float(np.polyfit(np.arange(k) * dt, x[:k], 1)[0])
    return DynamicObjective(u=u, x_measured=x, sample_time=float(dt), substeps=int(settings.substeps),
                            plant=_base_plant(base), x0=float(x[0]), v0=v0, parameters=tuple(parameters),
                            file=run.file, u_saturation=run.drive_limit)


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


# --- the joint objective -----------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class JointObjective:
    """J(theta) = sum_i chi2_i (presliding runs) + sum_j g_j / c_j (open-loop runs) + prior.

    ``objective(positions (m, p)) -> J (m,)``; `costs` gives the per-run terms (m, runs) in
    the order open-loop runs then presliding runs; `residuals` the stacked weighted residual
    vector of one theta (the prior's last). positions hold the plant slots ``parameters``.
    prior: the released static parameters' Gaussian prior from the static stage, sum_k
    ((theta_k - centre_k) / sd_k)^2 over ``prior_index``.
    """

    parameters: tuple[str, ...]
    open_loop: tuple[DynamicObjective, ...]
    open_loop_scale: tuple[float, ...]  # c_j, mm^2
    presliding: tuple[PreslidingObjective, ...]
    prior_index: tuple[int, ...] = ()
    prior_centre: tuple[float, ...] = ()
    prior_std: tuple[float, ...] = ()

    def prior_residuals(self, positions: np.ndarray) -> np.ndarray:
        """(theta_k - centre_k) / sd_k of the released parameters at every position, (m, k)."""
        pos = np.atleast_2d(np.asarray(positions, dtype=float))
        if not self.prior_index:
            return np.zeros((pos.shape[0], 0))
        return (pos[:, list(self.prior_index)] - np.array(self.prior_centre)) / np.array(self.prior_std)

    def prior_jacobian(self) -> np.ndarray:
        """d prior_residuals / d theta, (k, p)."""
        out = np.zeros((len(self.prior_index), len(self.parameters)))
        for row, (k, sd) in enumerate(zip(self.prior_index, self.prior_std)):
            out[row, k] = 1.0 / sd
        return out

    @property
    def n_runs(self) -> int:
        """Open-loop plus presliding runs."""
        return len(self.open_loop) + len(self.presliding)

    def costs(self, positions: np.ndarray) -> np.ndarray:
        """Per-run normalised costs (m, runs); +inf where a simulation diverged."""
        pos = np.ascontiguousarray(np.atleast_2d(positions), dtype=np.float64)
        columns = [obj(pos) / c for obj, c in zip(self.open_loop, self.open_loop_scale)]
        columns += [obj(pos) for obj in self.presliding]
        out = np.stack(columns, axis=1)
        out[~np.isfinite(out)] = np.inf
        return out

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        return np.sum(self.costs(positions), axis=1) + np.sum(self.prior_residuals(positions) ** 2, axis=1)

    def run_residuals(self, positions: np.ndarray) -> list[np.ndarray]:
        """Each run's weighted residuals at every position: list of (m, n_r) arrays."""
        pos = np.ascontiguousarray(np.atleast_2d(positions), dtype=np.float64)
        out = [np.stack([obj.residuals(p) for p in pos]) / math.sqrt(c)
               for obj, c in zip(self.open_loop, self.open_loop_scale)]
        out += [obj.residuals(pos) for obj in self.presliding]
        return out

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        """The stacked weighted residual vector at theta (its sum of squares is J)."""
        theta = np.asarray(theta, dtype=float)[None, :]
        return np.concatenate([r[0] for r in self.run_residuals(theta)] + [self.prior_residuals(theta)[0]])

    def with_scales(self, scales: Sequence[float]) -> "JointObjective":
        """A copy with new open-loop normalisations c_j (mm^2)."""
        return replace(self, open_loop_scale=tuple(float(c) for c in scales))


def _difference_points(theta: np.ndarray, steps: np.ndarray, lo: np.ndarray, hi: np.ndarray, central: bool):
    """The points of a finite-difference Jacobian kept inside the box: [theta, theta + d_0 e_0,
    (theta - d_0 e_0,) ...], and per parameter the pair (index of the upper, of the lower point)
    and its width."""
    points = [theta]
    pairs = []
    widths = np.empty(theta.size)
    for k in range(theta.size):
        plus = theta.copy()
        plus[k] = min(theta[k] + steps[k], hi[k])
        minus = theta.copy()
        minus[k] = max(theta[k] - steps[k], lo[k])
        if central:
            points += [plus, minus]
            pairs.append((len(points) - 2, len(points) - 1))
            widths[k] = plus[k] - minus[k]
        elif plus[k] > theta[k]:
            points.append(plus)
            pairs.append((len(points) - 1, 0))
            widths[k] = plus[k] - theta[k]
        else:  # on the upper bound: backwards
            points.append(minus)
            pairs.append((0, len(points) - 1))
            widths[k] = theta[k] - minus[k]
    return np.array(points), pairs, widths


def _jacobians(objective: JointObjective, theta: np.ndarray, steps_open: np.ndarray,
               steps_presliding: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, central: bool = True,
               open_loop: list[np.ndarray] | None = None):
    """Per-run Jacobians of the weighted residuals at theta by finite differences (central, or
    forward; one-sided at the box) and the residuals there: (list of (n_r, p), list of (n_r,)),
    runs in `JointObjective` order, then the prior's block (exact) when there is one.

    Open-loop runs use ``steps_open``, presliding runs ``steps_presliding`` (each (p,), physical
    units); each presliding run evaluates its points in one ensemble call. ``open_loop``: the
    open-loop runs' Jacobians to reuse instead (their residuals are still evaluated at theta).
    """
    jac, res = [], []
    for kind, objective_runs, steps in (("open", objective.open_loop, steps_open),
                                        ("presliding", objective.presliding, steps_presliding)):
        if not objective_runs:
            continue
        if kind == "open" and open_loop is not None:
            for r, obj in enumerate(objective_runs):
                jac.append(open_loop[r])
                res.append(obj.residuals(theta) / math.sqrt(objective.open_loop_scale[r]))
            continue
        pts, pairs, widths = _difference_points(theta, steps, lo, hi, central)
        for r, obj in enumerate(objective_runs):
            if kind == "open":
                run_res = np.stack([obj.residuals(q) for q in pts]) / math.sqrt(objective.open_loop_scale[r])
            else:
                run_res = obj.residuals(pts)
            j = np.zeros((run_res.shape[1], theta.size))
            for k, (upper, lower) in enumerate(pairs):
                if widths[k] > 0:
                    j[:, k] = (run_res[upper] - run_res[lower]) / widths[k]
            jac.append(j)
            res.append(run_res[0])
    if objective.prior_index:
        jac.append(objective.prior_jacobian())
        res.append(objective.prior_residuals(theta)[0])
    return jac, res


def _safe_inverse(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pseudo-inverse, mask of the parameters the information matrix h determines)."""
    p = h.shape[0]
    d = np.sqrt(np.clip(np.diag(h), 0.0, None))
    determined = d > 0
    inv = np.full((p, p), np.nan)
    if not determined.any():
        return inv, determined
    idx = np.flatnonzero(determined)
    sub = h[np.ix_(idx, idx)] / np.outer(d[idx], d[idx])
    w, v = np.linalg.eigh(sub)
    keep = w > 1e-10 * max(float(w.max()), 1e-300)
    if not keep.all():
        # directions the runs do not fix: the parameters loading on them are not determined
        weak = np.abs(v[:, ~keep]).max(axis=1) > 0.1
        determined[idx[weak]] = False
    inv_sub = (v[:, keep] / w[keep]) @ v[:, keep].T
    inv[np.ix_(idx, idx)] = inv_sub / np.outer(d[idx], d[idx])
    inv[~determined, :] = np.nan
    inv[:, ~determined] = np.nan
    return inv, determined


# --- helpers of fit_dynamic --------------------------------------------------------------------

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


def _seed(base: Params, bounds: list[tuple[float, float]], released: Sequence[str]) -> np.ndarray:
    fr = base.friction
    sigma0 = (fr.a0 + fr.a1) / DEFAULT_PRESLIDING_MM
    sigma0 = min(max(sigma0, bounds[0][0]), bounds[0][1])
    sigma1 = 2.0 * math.sqrt(sigma0 / base.motor.K)  # critical damping of the stuck bristle (K sigma)
    guess = np.array([sigma0, sigma1, fr.a3] + [getattr(fr, name) for name in released])
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    return np.clip(guess, lo, hi)[None, :]


def _presliding_objective(run: Run, plant: PlantArrays, parameters: tuple[str, ...], settings: DynamicSettings,
                          encoder_resolution: float, noise: np.ndarray) -> PreslidingObjective:
    T = float(run.sample_time)
    r = np.ascontiguousarray(run.r, dtype=np.float64)
    bursts = find_bursts(r, T, where=run.file, encoder_resolution_mm=encoder_resolution)
    basis = burst_basis(bursts, r.size, T)
    ctrl = run.controller
    rig = LoopSettings(encoder_resolution=float(encoder_resolution), dac_bits=int(settings.dac_bits),
                       substeps=int(settings.substeps), u_saturation=run.drive_limit)
    return PreslidingObjective(
        file=run.file, plant=plant, parameters=tuple(parameters), sample_time_s=T, reference_mm=r,
        controller_type=ctrl.type, gains={"kp": float(ctrl.kp), "ki": float(ctrl.ki), "kd": float(ctrl.kd),
                                          "kv": float(ctrl.kv)},
        rig=rig, x0_mm=float(run.x[0]), basis=basis,
        data_stats=burst_statistics(run.u, run.x, r, basis), noise=noise,
        noise_std_V=float(settings.noise_std_V or 0.0), weights=np.ones(basis.n_stats))


def _encoder_resolution(runs: Sequence[Run], given: float | None) -> float:
    """The campaign's encoder resolution (mm), or the smallest step of the presliding runs' x."""
    if given is not None and given > 0:
        return float(given)
    steps = np.concatenate([np.abs(np.diff(np.asarray(run.x, dtype=float))) for run in runs])
    steps = steps[steps > 1e-12]
    return float(steps.min()) if steps.size else 0.0


def _noise_level(obj: PreslidingObjective, run: Run, theta: np.ndarray, settings: DynamicSettings, *,
                 quick: bool = False):
    """(noise std V, drift std V, nll): the EKF's maximum-likelihood level at theta, or the setting.

    quick: hold the drift at the generic `QUICK_DRIFT_STD_V` (a tenth of the filter passes)."""
    if settings.noise_std_V is not None:
        return float(settings.noise_std_V), None, None
    plant = obj.plant.with_values(dict(zip(obj.parameters, theta)))
    found = estimate_noise(plant, u_V=run.u, x_measured_mm=run.x, sample_time_s=obj.sample_time_s,
                           encoder_resolution_mm=obj.rig.encoder_resolution, x0_mm=obj.x0_mm,
                           drift_std_V=QUICK_DRIFT_STD_V if quick else None, u_saturation_V=obj.rig.u_saturation)
    return float(found.noise_std_V), float(found.drift_std_V), float(found.nll)


def _moved(levels: Sequence[tuple], objectives: Sequence[PreslidingObjective]) -> float:
    """Largest relative change |log(q_new / q_used)| of the noise levels, as a fraction."""
    return max((math.expm1(abs(math.log(max(lv[0], 1e-12) / max(o.noise_std_V, 1e-12))))
                for lv, o in zip(levels, objectives)), default=0.0)


def _variance_floor(obj: PreslidingObjective) -> np.ndarray:
    """Smallest variance a statistic is given (V^2, mm^2): one DAC step and one count, as white noise."""
    floor = np.empty(obj.basis.n_stats)
    u_step = max(obj.rig.dac_lsb, 1e-5)
    e_step = max(obj.rig.encoder_resolution, 1e-7)
    for j, b in enumerate(obj.basis.bursts):
        floor[6 * j:6 * j + 4] = 2.0 / b.length * u_step ** 2 / 12.0
        floor[6 * j + 4:6 * j + 6] = 2.0 / b.length * e_step ** 2 / 12.0
    return floor


def _weights(obj: PreslidingObjective, theta: np.ndarray, rng: np.random.Generator,
             members: int) -> tuple[np.ndarray, np.ndarray]:
    """(weights 1/var, the independent records' statistics (members, 6 B)) at theta."""
    spread = statistic_spread(obj, theta, rng.standard_normal((members, obj.basis.n_samples)))
    if not np.all(np.isfinite(spread)):
        raise StageError(f"{obj.file}: the closed-loop replay diverged at sigma0 = {theta[0]:.4g} V/mm, sigma1 = "
                         f"{theta[1]:.4g} V s/mm; check K, the static friction and the logged controller")
    var = np.maximum(spread.var(axis=0, ddof=1), _variance_floor(obj))
    return 1.0 / var, spread


def _open_loop_scales(runs: Sequence[DynamicObjective], theta: np.ndarray):
    """Per open-loop run at theta: (c = s^2 tau mm^2, s^2 mm^2, tau samples)."""
    out = []
    for obj in runs:
        res = obj.residuals(theta)
        if not np.all(np.isfinite(res)):
            out.append((math.inf, math.inf, 1.0))
            continue
        s2 = float(np.mean(res * res))
        tau = _correlation_time(res)
        out.append((max(s2 * tau, 1e-30), s2, tau))
    return out


def _steps(theta: np.ndarray, parameters: Sequence[str], lo: np.ndarray, hi: np.ndarray, relative: Sequence[float],
           upstream_sd: Mapping[str, float]) -> np.ndarray:
    """Central-difference half-steps per parameter (physical units)."""
    steps = np.empty(theta.size)
    for k, name in enumerate(parameters):
        if name in RELEASABLE:
            sd = upstream_sd.get(f"friction.{name}")
            steps[k] = sd if sd else 1e-3 * abs(theta[k])
        else:
            steps[k] = relative[k] * abs(theta[k])
        if not steps[k] > 1e-6 * (hi[k] - lo[k]):
            steps[k] = max(relative[min(k, len(relative) - 1)], 1e-3) * (hi[k] - lo[k])
    return steps


def _adapted_steps(objective: JointObjective, theta: np.ndarray, steps_open: np.ndarray, steps_presliding: np.ndarray,
                   lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The presliding runs' central-difference half-steps scaled to `STEP_IN_SD` standard deviations.

    A Jacobian with the given steps gives the Gauss-Newton standard deviations sd_k; the new
    step is STEP_IN_SD sd_k within [`STEP_RELATIVE_MIN`, `STEP_RELATIVE_MAX`] of the value (of
    the box for a0, a1, whose given step is their static standard deviation). Steps much larger
    than sd bend the Jacobian over the cost's curvature; much smaller ones see the ensemble's
    roughness (the quantiser's flips) instead of the slope.
    """
    jac, _ = _jacobians(objective, theta, steps_open, steps_presliding, lo, hi)
    h = sum(j.T @ j for j in jac)
    h_inv, determined = _safe_inverse(h)
    out = steps_presliding.copy()
    for k in range(theta.size):
        if k >= len(PLANT_PARAMETERS) or not determined[k] or not h_inv[k, k] > 0:
            continue
        size = abs(theta[k]) if abs(theta[k]) > 1e-6 * (hi[k] - lo[k]) else hi[k] - lo[k]
        out[k] = min(max(STEP_IN_SD * math.sqrt(h_inv[k, k]), STEP_RELATIVE_MIN[k] * size),
                     STEP_RELATIVE_MAX * size)
    return out


def _polish(objective: JointObjective, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, steps_open: np.ndarray,
            steps_presliding: np.ndarray, max_nfev: int, *, central: bool = True):
    """Least squares on the stacked weighted residuals from theta, in units of the steps; returns
    (theta, cost, info). Keeps theta where the polish does not lower J.

    With a presliding run the open-loop runs' Jacobians (their 10 % steps smooth the stick-slip
    kinks anyway) are taken once, at theta; ``central`` False takes forward differences for the
    presliding runs (a round on a provisional noise level).
    """
    scale = steps_presliding if objective.presliding else steps_open
    big = 1e8
    frozen = None
    if objective.presliding and objective.open_loop:
        frozen = _jacobians(replace(objective, presliding=(), prior_index=()), theta, steps_open, steps_presliding,
                            lo, hi)[0]

    def physical(y):
        return np.clip(theta + y * scale, lo, hi)

    def fun(y):
        r = objective.residuals(physical(y))
        return np.where(np.isfinite(r), r, big)

    def jac(y):
        j, _ = _jacobians(objective, physical(y), steps_open, steps_presliding, lo, hi, central=central,
                          open_loop=frozen)
        out = np.vstack(j) * scale[None, :]
        out[~np.isfinite(out)] = 0.0
        return out

    start_cost = float(objective(theta[None, :])[0])
    y_lo = (lo - theta) / scale
    y_hi = (hi - theta) / scale
    y0 = np.zeros(theta.size)
    # least_squares needs a strictly interior start
    y0 = np.clip(y0, y_lo + 1e-9 * (y_hi - y_lo), y_hi - 1e-9 * (y_hi - y_lo))
    found = least_squares(fun, y0, jac=jac, bounds=(y_lo, y_hi),
                          method="trf", x_scale=1.0, max_nfev=int(max_nfev), xtol=1e-3,
                          ftol=min(1e-2, max(1e-10, POLISH_COST_TOLERANCE / max(start_cost, 1e-300))))
    candidate = physical(found.x)
    cost = float(objective(candidate[None, :])[0])
    accepted = bool(np.isfinite(cost) and cost < start_cost)
    info = {"cost_before": start_cost, "cost_after": cost, "accepted": accepted, "nfev": int(found.nfev),
            "njev": int(found.njev or 0), "message": str(found.message)}
    return (candidate, cost, info) if accepted else (theta, start_cost, info)


def _interval(name: str, value: float, sd: float | None, lo: float, hi: float) -> tuple[float, float] | None:
    """The 0.95 interval of one parameter (sigma0 log-normal, the others normal), clipped to the box."""
    if sd is None or not math.isfinite(sd):
        return None
    z = float(_stats.norm.ppf(0.5 + INTERVAL_LEVEL / 2))
    if name == "sigma0" and value > 0:
        # a huge relative sd (an undetermined sigma0) spans the whole box rather than overflowing
        spread = min(z * sd / value, 700.0)
        low, high = value * math.exp(-spread), value * math.exp(spread)
    else:
        low, high = value - z * sd, value + z * sd
    return (max(low, lo), min(high, hi))


def _pin_advice(name: str, have_presliding: bool) -> str:
    if name in ("sigma0", "sigma1"):
        return ("a presliding run with more bursts inside the pre-sliding range (docs/campaign-format.md) would pin it"
                if have_presliding else ADVICE_PRESLIDING)
    if name == "a3_dyn":
        return "a dynamic run that slips in both directions (docs/campaign-format.md) would pin it"
    return "a longer static run series would pin it"


def _flags(parameters: Sequence[str], theta: np.ndarray, sd: Sequence[float | None],
           intervals: Mapping[str, tuple[float, float] | None], correlation: np.ndarray, lo: np.ndarray,
           hi: np.ndarray, have_presliding: bool, used: str) -> dict[str, str]:
    """poorly_determined of the stage (plain name -> why, and which run would pin it)."""
    out: dict[str, str] = {}
    for k, name in enumerate(parameters):
        if name in RELEASABLE:
            continue
        plain = PARAM_NAMES[k]
        reasons = []
        width = hi[k] - lo[k]
        on_edge = (math.isclose(theta[k], lo[k], abs_tol=1e-9 * width)
                   or math.isclose(theta[k], hi[k], abs_tol=1e-9 * width))
        if on_edge:
            reasons.append(f"the estimate {theta[k]:.4g} is on the edge of the search box [{lo[k]:g}, {hi[k]:g}]")
        if sd[k] is None:
            reasons.append(f"the cost of {used} does not change with it (no standard deviation)")
        else:
            low, high = intervals[plain]
            if low <= lo[k] + 1e-12 * width or high >= hi[k] - 1e-12 * width:
                reasons.append(f"its {INTERVAL_LEVEL:g} interval [{low:.4g}, {high:.4g}] reaches the search box "
                               f"[{lo[k]:g}, {hi[k]:g}]")
            elif low <= 0 or high / low > SPAN_FACTOR:
                reasons.append(f"its {INTERVAL_LEVEL:g} interval [{low:.4g}, {high:.4g}] spans more than a factor of "
                               f"{SPAN_FACTOR:g}")
            partners = [PARAM_NAMES[j] if j < len(PARAM_NAMES) else parameters[j]
                        for j in range(len(parameters)) if j != k and abs(correlation[k, j]) > TRADE_OFF_CORRELATION]
            if partners:
                reasons.append(f"it trades off against {', '.join(partners)} (|correlation| > "
                               f"{TRADE_OFF_CORRELATION:g})")
        if reasons:
            out[plain] = f"{'; '.join(reasons)}, on {used}: {_pin_advice(plain, have_presliding)}."
    return out


def _friction_proxy(u: np.ndarray, x: np.ndarray, sample_time: float, K: float, offset: float) -> np.ndarray:
    """u - a/K - offset (V) with u and a from the zero-phase low-passed encoder x (measured loop)."""
    try:
        _, _, a = filtered_derivatives(x, sample_time, FRICTION_PROXY_CUTOFF_HZ)
        u_f = lowpass_zero_phase(u, sample_time, FRICTION_PROXY_CUTOFF_HZ)
    except StageError:
        return np.full(u.size, np.nan)
    return u_f - a / K - offset


def fit_dynamic(runs: Run | Sequence[Run], base: Params, *, settings: DynamicSettings = DynamicSettings(),
                rng: np.random.Generator | int, progress: Callable[[int, int], Any] | None = None,
                upstream_std: Mapping[str, float | None] | None = None,
                encoder_resolution: float | None = None, intervals: bool = True,
                start: Mapping[str, float] | None = None) -> DynamicResult:
    """Fit sigma0, sigma1 and a3_dyn (eq. 38) jointly on every dynamic and presliding run.

    Parameters
    ----------
    runs
        The campaign's ``dynamic`` (open loop: t s, u V, x mm) and ``presliding`` runs
        (closed loop: also r mm and the controller), or one run.
    base
        Everything identified before: ``motor`` (K, offset), ``ripple``, ``friction``
        (a0, a1, v0, a2, a3, vb; sigma0/sigma1/a3_dyn, if present, are ignored).
    settings
        `DynamicSettings` (bounds, swarms, ensemble, release, sub-steps, threads).
    rng
        Generator or int seed: the swarm, the ensembles' common random numbers and the
        weights' independent records all draw from it.
    progress
        Optional ``progress(iterations_done, max_iter)`` after each swarm iteration.
    upstream_std
        Standard deviations of what the stage holds, by qualified name ("motor.K",
        "friction.a0", ...): propagated into the intervals, and the release band of a0, a1.
    encoder_resolution
        mm per count of the campaign (the presliding replays' quantiser and the EKF); None: the
        smallest step of the presliding runs' x.
    intervals
        False skips the covariance, intervals and flags (a bootstrap replicate does not need them).
    start
        Optional warm start (plain names -> values; a bootstrap replicate's point estimate):
        the swarm is skipped and the polish starts there. A replicate is cheapest with the
        point fit's noise level fixed (``settings.noise_std_V``): one round, no EKF.

    Returns
    -------
    DynamicResult
        With ``intervals`` (0.95, delta method), ``uncertainty`` (their standard deviations)
        and ``poorly_determined`` (module docstring).

    Raises
    ------
    StageError
        ``base`` lacks the rigid or static results, a run or the settings are unusable, or no
        particle produced a finite cost.
    """
    started = time.perf_counter()
    timings: dict[str, float] = {}
    last = [started]

    def _tick(label: str) -> None:
        now = time.perf_counter()
        timings[label] = round(now - last[0], 3)
        last[0] = now

    run_list = [runs] if isinstance(runs, Run) else list(runs)
    _check_common(base, settings)
    if not run_list:
        raise StageError("dynamic stage: no dynamic or presliding run to fit")
    for run in run_list:
        if run.kind not in ("dynamic", "presliding"):
            raise StageError(f"{run.file}: the dynamic stage fits 'dynamic' and 'presliding' runs, not {run.kind!r}")
        _check_run(run, closed_loop=run.kind == "presliding")
    open_runs = [r for r in run_list if r.kind == "dynamic"]
    pres_runs = [r for r in run_list if r.kind == "presliding"]
    have_presliding = bool(pres_runs)
    upstream = {k: float(v) for k, v in (upstream_std or {}).items() if v is not None and math.isfinite(v) and v > 0}
    fr = base.friction
    notes: list[str] = []

    # what is fitted, and the box
    release = settings.release_static if settings.release_static is not None else have_presliding
    released: list[str] = []
    bounds = search_bounds(base, settings)
    if release:
        for name in RELEASABLE:
            sd = upstream.get(f"friction.{name}")
            if sd is None:
                notes.append(f"{name} not released: the static stage gave no standard deviation")
                continue
            value = float(getattr(fr, name))
            half = settings.release_band_se * sd
            bounds.append((max(value - half, 1e-9), value + half))
            released.append(name)
    parameters = PLANT_PARAMETERS + tuple(released)
    prior = {"prior_index": tuple(range(len(PLANT_PARAMETERS), len(parameters))),
             "prior_centre": tuple(float(getattr(fr, name)) for name in released),
             "prior_std": tuple(upstream[f"friction.{name}"] for name in released)}
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    plant = _base_plant(base)
    resolution = _encoder_resolution(pres_runs, encoder_resolution) if pres_runs else 0.0

    threads_before = numba.get_num_threads()
    if settings.threads is not None:
        numba.set_num_threads(int(settings.threads))
    try:
        threads = numba.get_num_threads()
        open_objs = tuple(dynamic_cost(r, base, settings, parameters=parameters) for r in open_runs)
        members = int(settings.members)
        generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        pres_list = []
        for r in pres_runs:
            pres_list.append(_presliding_objective(r, plant, parameters, settings, resolution,
                                                   generator.standard_normal((members, r.n_samples))))
        _tick('prep')
        # The swarm searches (sigma0, sigma1, a3_dyn) with a0, a1 at the static result, on a
        # screening cost: each presliding run against ONE noise-free replay without quantiser or
        # DAC (a quarter of the ensemble's cost, smooth; biased by a few percent in sigma1, which
        # the polish on the ensemble removes), weighted by an ensemble at the seed.
        swarm_bounds = bounds[:3]
        seed = _seed(base, swarm_bounds, ())
        if start is not None:
            extra = np.array([[float(start.get(name, seed[0, k])) for k, name in enumerate(PARAM_NAMES)]])
            seed = np.vstack([seed, np.clip(extra, lo[:3], hi[:3])])
        theta0 = np.concatenate([seed[-1], [float(getattr(fr, name)) for name in released]])
        noise_info: list[dict[str, Any]] = [{} for _ in pres_list]
        swarm_settings = settings.swarm
        if have_presliding:
            swarm_settings = replace(swarm_settings,
                                     n_particles=min(swarm_settings.n_particles, settings.presliding_particles),
                                     max_iter=min(swarm_settings.max_iter, settings.presliding_iterations),
                                     stall_iterations=max(swarm_settings.stall_iterations,
                                                          settings.presliding_iterations))
        log = settings.log_sigma0
        if settings.swarm_search and start is None:
            screens = []
            for i, (obj, r) in enumerate(zip(pres_list, pres_runs)):
                ideal = LoopSettings(encoder_resolution=0.0, dac_bits=0, substeps=int(settings.substeps),
                                     u_saturation=obj.rig.u_saturation)  # the run's drive limit
                q, _, _ = _noise_level(obj, r, theta0, settings, quick=True)
                w, _ = _weights(obj.with_(noise_std_V=q), theta0, generator, settings.weight_members)
                screens.append(obj.with_(parameters=PLANT_PARAMETERS, weights=w, noise_std_V=0.0, rig=ideal,
                                         noise=np.zeros((1, r.n_samples))))
                noise_info[i]["seed_noise_std_V"] = q
            scales0 = ([c for c, _, _ in _open_loop_scales(open_objs, theta0)] if have_presliding
                       else [1.0] * len(open_objs))
            scales0 = [c if math.isfinite(c) else 1.0 for c in scales0]
            screen = JointObjective(PLANT_PARAMETERS,
                                    tuple(replace(o, parameters=PLANT_PARAMETERS) for o in open_objs),
                                    tuple(scales0), tuple(screens))

            def report(state: _pso.SwarmState) -> None:
                if progress is not None:
                    progress(state.iteration, swarm_settings.max_iter)

            box = [tuple(b) for b in swarm_bounds]
            if log:
                box[0] = (math.log10(bounds[0][0]), math.log10(bounds[0][1]))
            init = _to_search(seed, log) if settings.seed_particle else None
            _tick('screen_setup')
            swarm = _pso.minimize_pso(lambda p: screen(_to_physical(p, log)), box, **swarm_settings.kwargs(),
                                      rng=generator, init=init, callback=report)
            if not math.isfinite(swarm.fun):
                raise StageError(f"dynamic stage: the swarm found no finite cost ({swarm.message}); every "
                                 f"simulation diverged — check K, the static friction and the bounds")
            theta = np.concatenate([np.clip(_to_physical(swarm.x, log), lo[:3], hi[:3]),
                                    [float(getattr(fr, name)) for name in released]])
            swarm = replace(swarm, x=theta[:3].copy(),
                            settings={**swarm.settings, "search_space": ("log10(sigma0)" if log else "sigma0")
                                      + ", sigma1, a3_dyn",
                                      "cost": ("presliding runs against one noise-free replay each, open-loop "
                                               "runs eq. 33 normalised at the seed" if have_presliding
                                               else "eq. 33")})
        else:
            theta = theta0.copy()
            swarm = _pso.PSOResult(x=theta[:3].copy(), fun=math.nan, success=True,
                                   message="no swarm: the polish started from the warm start or the seed",
                                   nfev=0, nit=0, history=np.zeros(0), settings={"search": "warm start"})
        swarm_theta = theta.copy()

        _tick('swarm')
        # Rounds: the noise level, the weights and the open-loop normalisations at the current
        # estimate, then the polish from it (`DynamicSettings.rounds`).
        relative_pres = [0.02, 0.05, 0.05]
        relative_open = [settings.sensitivity_step] * 3
        rounds: list[dict[str, Any]] = []
        polish_info: dict[str, Any] = {"ran": False}
        spreads: list[np.ndarray] = []
        levels = [_noise_level(obj, r, theta, settings, quick=True) for obj, r in zip(pres_list, pres_runs)]
        phase = "quick" if settings.noise_std_V is None else "given"
        final = not pres_list or settings.noise_std_V is not None
        adapted = None
        for round_index in range(settings.rounds):
            final = final or round_index == settings.rounds - 1
            if final and pres_list:
                if settings.estimate_drift and phase == "quick":
                    levels = [_noise_level(obj, r, theta, settings) for obj, r in zip(pres_list, pres_runs)]
                    phase = "full"
                extra = settings.final_members - settings.members
                if extra > 0:  # more common random numbers for the last round: a smoother cost
                    pres_list = [obj.with_(noise=np.vstack([obj.noise, generator.standard_normal((extra, r.n_samples))]))
                                 for obj, r in zip(pres_list, pres_runs)]
            spreads = []
            for i, obj in enumerate(pres_list):
                q, drift, nll = levels[i]
                obj = obj.with_(noise_std_V=q)
                w, spread = _weights(obj, theta, generator, settings.weight_members)
                pres_list[i] = obj.with_(weights=w)
                spreads.append(spread)
                noise_info[i].update(noise_std_V=q, drift_std_V=drift, nll=nll, level=phase)
            open_stats = _open_loop_scales(open_objs, theta)
            scales = [c if math.isfinite(c) else 1.0 for c, _, _ in open_stats]
            joint = JointObjective(parameters, open_objs, tuple(scales), tuple(pres_list), **prior)
            cost = float(joint(theta[None, :])[0])
            steps_open = _steps(theta, parameters, lo, hi, relative_open, upstream)
            steps_pres = _steps(theta, parameters, lo, hi, relative_pres, upstream)
            if pres_list:
                adapted = (_adapted_steps(joint, theta, steps_open, steps_pres, lo, hi) if adapted is None or final
                           else adapted)
                steps_pres = adapted
            record: dict[str, Any] = {"start": {n: float(v) for n, v in zip(PARAM_NAMES + tuple(released), theta)},
                                      "noise_std_V": [o.noise_std_V for o in pres_list], "level": phase,
                                      "members": [o.members for o in pres_list], "cost": cost}
            if settings.polish:
                # a round on a provisional (quick) level only needs to bring the estimate near
                budget = settings.polish_max_nfev if final else min(INTERIM_POLISH_NFEV, settings.polish_max_nfev)
                theta, cost, polish_info = _polish(joint, theta, lo, hi, steps_open, steps_pres, budget,
                                                   central=final)
                polish_info["ran"] = True
                record["polish"] = polish_info
            rounds.append(record)
            _tick(f"round{round_index}")
            if final:
                break
            # quick levels (drift held) while they move; then the last round on the full one
            new = [_noise_level(obj, r, theta, settings, quick=True) for obj, r in zip(pres_list, pres_runs)]
            record["noise_std_V_after"] = [lv[0] for lv in new]
            final = _moved(new, pres_list) <= QUICK_ROUND_TOLERANCE
            levels = new
        steps_pres = _steps(theta, parameters, lo, hi, relative_pres, upstream)
        steps_open = _steps(theta, parameters, lo, hi, relative_open, upstream)
        if pres_list:
            steps_pres = _adapted_steps(joint, theta, steps_open, steps_pres, lo, hi)

        # consistency of the open-loop runs with the rest
        consistency: list[dict[str, Any]] = []
        jac = res = None
        if intervals or (open_objs and joint.n_runs > 1):
            jac, res = _jacobians(joint, theta, steps_open, steps_pres, lo, hi)
        if open_objs and joint.n_runs > 1:
            threshold = float(_stats.chi2.ppf(CONSISTENCY_QUANTILE, len(parameters)))
            inflated = False
            for j in range(len(open_objs)):
                g = jac[j].T @ res[j]
                h = jac[j].T @ jac[j]
                score = float(g @ np.linalg.pinv(h) @ g) if np.all(np.isfinite(h)) else math.nan
                factor = score / len(parameters) if math.isfinite(score) and score > threshold else 1.0
                consistency.append({"file": open_objs[j].file, "score": score, "threshold": threshold,
                                    "scale_factor": factor})
                if factor > 1.0:
                    scales[j] *= factor
                    inflated = True
            if inflated:
                joint = joint.with_scales(scales)
                if settings.polish:
                    theta, cost, again = _polish(joint, theta, lo, hi, steps_open, steps_pres,
                                                 settings.polish_max_nfev)
                    polish_info["after_consistency"] = again
                else:
                    cost = float(joint(theta[None, :])[0])
                jac, res = _jacobians(joint, theta, steps_open, steps_pres, lo, hi)
        cost = float(joint(theta[None, :])[0])
        run_costs = joint.costs(theta[None, :])[0]

        _tick('consistency')
        # sensitivity report: the joint cost at +-step about the estimate
        step = settings.sensitivity_step
        trials, inside = [], []
        for k in range(3):
            for sign in (-1.0, 1.0):
                d = step * abs(theta[k]) if abs(theta[k]) > 1e-6 * (hi[k] - lo[k]) else step * (hi[k] - lo[k])
                trial = theta.copy()
                trial[k] = theta[k] + sign * d
                inside.append(bool(lo[k] <= trial[k] <= hi[k]))
                trials.append(trial if inside[-1] else theta.copy())
        trial_costs = joint(np.array(trials))
        sensitivity: dict[str, Any] = {}
        insensitive = []
        floor = max(cost, 1e-300)
        for k, name in enumerate(PARAM_NAMES):
            sides = [(float(trial_costs[2 * k + s]) - cost) / floor if inside[2 * k + s] else None for s in (0, 1)]
            sensitivity[name] = {"step": float(step * abs(theta[k]) if abs(theta[k]) > 1e-6 * (hi[k] - lo[k])
                                               else step * (hi[k] - lo[k])),
                                 "relative_cost_increase_minus": sides[0], "relative_cost_increase_plus": sides[1]}
            taken = [v for v in sides if v is not None]
            if not taken or min(taken) < WEAK_SENSITIVITY:
                insensitive.append(name)

        _tick('sensitivity')
        # covariance (delta method), intervals, flags
        uncertainty: dict[str, float | None] = {name: None for name in PARAM_NAMES}
        interval_map: dict[str, tuple[float, float]] = {}
        flags: dict[str, str] = {}
        covariance_info: dict[str, Any] = {}
        used = ", ".join(r.file for r in run_list)
        if intervals:
            p = len(parameters)
            h = sum(j.T @ j for j in jac)
            h_inv, determined = _safe_inverse(h)
            meat = np.zeros((p, p))
            for j in range(len(open_objs)):
                meat += jac[j].T @ jac[j]
            if joint.prior_index:  # the static stage's errors of the released parameters
                meat += jac[-1].T @ jac[-1]
            scale_factors = {}
            for i, obj in enumerate(pres_list):
                jp = jac[len(open_objs) + i]
                scores = (spreads[i] - spreads[i].mean(axis=0)) * np.sqrt(obj.weights)
                g = scores @ jp  # (members, p)
                # the data vary more than the replays when the noise level or the model is off:
                # scale by the run's reduced chi-square where it exceeds its expectation (never below 1)
                expected = (obj.basis.n_stats - p) * (1.0 + 1.0 / obj.members)
                factor = max(1.0, float(np.sum(res[len(open_objs) + i] ** 2)) / expected) if expected > 0 else 1.0
                scale_factors[obj.file] = factor
                meat += factor * (1.0 + SIMULATION_VARIANCE_FACTOR / obj.members) * (g.T @ g) / max(g.shape[0] - 1, 1)
            cov = h_inv @ meat @ h_inv if determined.all() else _masked_sandwich(h_inv, meat, determined)
            propagated, cov = _propagate(joint, theta, jac, h_inv, determined, cov, upstream, released, lo, hi)
            sd = [math.sqrt(cov[k, k]) if determined[k] and math.isfinite(cov[k, k]) and cov[k, k] >= 0 else None
                  for k in range(p)]
            dsd = np.array([s if s else np.nan for s in sd])
            correlation = cov / np.outer(dsd, dsd)
            correlation[~np.isfinite(correlation)] = 0.0
            for k, name in enumerate(PARAM_NAMES):
                uncertainty[name] = sd[k]
                iv = _interval(name, float(theta[k]), sd[k], lo[k], hi[k])
                if iv is not None:
                    interval_map[name] = iv
            flags = _flags(parameters, theta, sd, {n: interval_map.get(n) for n in PARAM_NAMES}, correlation,
                           lo, hi, have_presliding, used)
            covariance_info = {"parameters": list(PARAM_NAMES[:3]) + released,
                               "matrix": [[float(v) if math.isfinite(v) else None for v in row] for row in cov],
                               "correlation": correlation.tolist(), "propagated": propagated,
                               "sandwich_members_factor": {o.file: 1.0 + SIMULATION_VARIANCE_FACTOR / o.members
                                                           for o in pres_list},
                               "chi2_scale_factor": scale_factors}

        _tick('covariance')
        # replays at the estimate for the artifacts and per-burst diagnostics
        artifacts: dict[str, np.ndarray] = {names.DYNAMIC_PSO_HISTORY: np.asarray(swarm.history, dtype=float).copy()}
        runs_diag: list[dict[str, Any]] = []
        legacy: dict[str, Any] = {}
        for j, (obj, r) in enumerate(zip(open_objs, open_runs)):
            x_sim, v_sim = obj.simulate(theta)
            sse = float(np.sum((x_sim - obj.x_measured) ** 2))
            c, s2, tau = open_stats[j]
            runs_diag.append({"file": r.file, "kind": "dynamic", "n_samples": int(obj.x_measured.size),
                              "cost": float(run_costs[j]), "sse_mm2": sse, "scale_mm2": float(scales[j]),
                              "residual_std_mm": float(math.sqrt(s2)) if math.isfinite(s2) else None,
                              "residual_correlation_samples": float(tau),
                              "travel_mm": float(np.ptp(obj.x_measured))})
            if j == 0:
                n = obj.x_measured.size
                legacy = {"cost_mm2": sse, "rms_position_error_mm": float(math.sqrt(sse / n)),
                          "max_position_error_mm": float(np.max(np.abs(x_sim - obj.x_measured))),
                          "travel_mm": float(np.ptp(obj.x_measured)),
                          "fraction_stuck": float(np.mean(np.abs(v_sim) < settings.stuck_speed_mm_s)),
                          "stuck_speed_mm_s": float(settings.stuck_speed_mm_s), "n_samples": int(n),
                          "sample_time_s": float(obj.sample_time), "initial_velocity_mm_s": float(obj.v0),
                          "residual_correlation_samples": float(tau)}
                artifacts.update({names.DYNAMIC_T: np.asarray(r.t, dtype=float).copy(), names.DYNAMIC_U: obj.u.copy(),
                                  names.DYNAMIC_X_MEASURED: obj.x_measured.copy(), names.DYNAMIC_X_SIMULATED: x_sim,
                                  names.DYNAMIC_V_SIMULATED: v_sim})
            else:
                artifacts.update({names.dynamic_run(names.DYNAMIC_RUN_T, j): np.asarray(r.t, dtype=float).copy(),
                                  names.dynamic_run(names.DYNAMIC_RUN_U, j): obj.u.copy(),
                                  names.dynamic_run(names.DYNAMIC_RUN_X_MEASURED, j): obj.x_measured.copy(),
                                  names.dynamic_run(names.DYNAMIC_RUN_X_SIMULATED, j): x_sim})
        K, offset = float(base.motor.K), float(base.motor.offset)
        for i, (obj, r) in enumerate(zip(pres_list, pres_runs)):
            ens = obj.replay(theta[None, :])
            u_mean, x_mean = ens.u_V[0].mean(axis=0), ens.x_measured_mm[0].mean(axis=0)
            model_stats = burst_statistics(ens.u_V[0], ens.x_measured_mm[0], obj.reference_mm, obj.basis).mean(axis=0)
            weighted = obj.weights * (obj.data_stats - model_stats) ** 2
            plant_hat = obj.plant.with_values(dict(zip(parameters, theta)))
            clean = simulate_closed_loop(plant_hat, sample_time=obj.sample_time_s, reference=obj.reference_mm,
                                         controller_type=obj.controller_type, **obj.gains,
                                         settings=LoopSettings(encoder_resolution=0.0, dac_bits=0,
                                                               substeps=obj.rig.substeps,
                                                               u_saturation=obj.rig.u_saturation), x0=obj.x0_mm)
            x_hold = hold_point(obj.reference_mm)
            # the mean acceleration over each held sample (ZOH): the sample's mean friction, no kink spikes
            a_model = np.append(np.diff(clean.v), 0.0) / obj.sample_time_s
            a_model[-1] = a_model[-2] if a_model.size > 1 else 0.0
            bursts_diag = []
            for b_index, b in enumerate(obj.basis.bursts):
                s = slice(6 * b_index, 6 * b_index + 6)
                d, m = obj.data_stats[s], model_stats[s]
                bursts_diag.append({**b.to_dict(), "chi2": float(np.sum(weighted[s])),
                                    "u1_amplitude_V": [float(math.hypot(d[0], d[1])), float(math.hypot(m[0], m[1]))],
                                    "u3_amplitude_V": [float(math.hypot(d[2], d[3])), float(math.hypot(m[2], m[3]))],
                                    "e1_amplitude_mm": [float(math.hypot(d[4], d[5])), float(math.hypot(m[4], m[5]))]})
            runs_diag.append({"file": r.file, "kind": "presliding", "n_samples": int(r.n_samples),
                              "cost": float(run_costs[len(open_objs) + i]), "chi2": float(np.sum(weighted)),
                              "n_statistics": int(obj.basis.n_stats), "members": obj.members,
                              "weight_members": int(settings.weight_members), "hold_point_mm": x_hold,
                              "encoder_resolution_mm": float(obj.rig.encoder_resolution),
                              "dac_bits": int(obj.rig.dac_bits), **noise_info[i],
                              "bursts": bursts_diag,
                              "burst_statistics": "per burst u1c, u1s, u3c, u3s (V), e1c, e1s (mm) over whole "
                                                  "cycles; amplitudes [data, model]"})
            group = {names.PRESLIDING_T: np.asarray(r.t, dtype=float).copy(), names.PRESLIDING_R: obj.reference_mm.copy(),
                     names.PRESLIDING_X_MEASURED: np.asarray(r.x, dtype=float).copy(),
                     names.PRESLIDING_X_SIMULATED: x_mean, names.PRESLIDING_U_MEASURED: np.asarray(r.u, dtype=float).copy(),
                     names.PRESLIDING_U_SIMULATED: u_mean,
                     names.PRESLIDING_BURST_START: np.array([b.start for b in obj.basis.bursts], dtype=np.int64),
                     names.PRESLIDING_BURST_LENGTH: np.array([b.length for b in obj.basis.bursts], dtype=np.int64),
                     names.PRESLIDING_BURST_AMPLITUDE: np.array([b.amplitude_mm for b in obj.basis.bursts]),
                     names.PRESLIDING_FRICTION_MEASURED: _friction_proxy(np.asarray(r.u, dtype=float),
                                                                         np.asarray(r.x, dtype=float),
                                                                         obj.sample_time_s, K, offset),
                     names.PRESLIDING_FRICTION_MODEL: clean.u - a_model / K - offset,
                     names.PRESLIDING_DEFLECTION_MODEL: clean.x - x_hold}
            artifacts.update({names.presliding_run(k, i): v for k, v in group.items()})
        _tick('artifacts')
    finally:
        if settings.threads is not None:
            numba.set_num_threads(threads_before)

    values = {name: float(v) for name, v in zip(PARAM_NAMES, theta)}
    released_diag = {}
    for k, name in enumerate(released):
        value = float(theta[3 + k])
        static = float(getattr(fr, name))
        sd = upstream[f"friction.{name}"]
        released_diag[name] = {"static": static, "fitted": value, "change": value - static,
                               "change_in_static_sd": (value - static) / sd, "band": list(bounds[3 + k])}
    friction = replace(fr, **values, **{name: float(theta[3 + k]) for k, name in enumerate(released)})
    if released:
        notes.append(f"released {', '.join(released)} (the static result as a Gaussian prior, within "
                     f"±{settings.release_band_se:g} of its standard deviations): "
                     + "; ".join(f"{n} {d['static']:.6g} -> {d['fitted']:.6g} V ({d['change_in_static_sd']:+.2f} sd)"
                                 for n, d in released_diag.items()))
    at_bounds = [name for k, name in enumerate(PARAM_NAMES)
                 if math.isclose(theta[k], lo[k], abs_tol=1e-9 * (hi[k] - lo[k]))
                 or math.isclose(theta[k], hi[k], abs_tol=1e-9 * (hi[k] - lo[k]))]
    presliding_um = (fr.a0 + fr.a1) / theta[0] * 1e3
    note = (f"sigma0 acts through the pre-sliding displacement (a0+a1)/sigma0 = {presliding_um:.3g} µm, sigma1 "
            f"through the damping of the bristle deflection, a3_dyn through sliding in the negative direction. ")
    if have_presliding:
        note += (f"{len(pres_runs)} presliding run(s) determine them through the per-burst harmonics of u and r - x "
                 f"against {settings.members} closed-loop replays. ")
    else:
        note += ("Without a presliding run only the stick-slip run constrains them, whose noise-free replay the "
                 "process noise biases: " + ADVICE_PRESLIDING + ". ")
    note += (f"Changing {', '.join(insensitive)} by ±{100 * settings.sensitivity_step:g}% raises the cost by less "
             f"than {100 * WEAK_SENSITIVITY:g}%: the runs do not determine it." if insensitive else
             f"Every parameter changes the cost by at least {100 * WEAK_SENSITIVITY:g}% when moved by "
             f"±{100 * settings.sensitivity_step:g}%.")
    if at_bounds:
        note += (f" {', '.join(at_bounds)} ended on the edge of the search box: the optimum may lie beyond it "
                 f"(or, at 0, the runs show no effect of it).")
    diagnostics: dict[str, Any] = {
        **legacy,
        "presliding_displacement_um": float(presliding_um),
        "runs_used": [r.file for r in run_list],
        "runs": runs_diag,
        "joint_cost": cost,
        "prior_cost": float(np.sum(joint.prior_residuals(theta[None, :]) ** 2)),
        "members": int(settings.members) if have_presliding else 0,
        "final_members": int(max(settings.final_members, settings.members)) if have_presliding else 0,
        "noise_std_V": {d["file"]: d.get("noise_std_V") for d in runs_diag if d["kind"] == "presliding"},
        "released": released_diag,
        "substeps": int(settings.substeps),
        "evaluations": int(swarm.nfev),
        "pso_nit": int(swarm.nit),
        "pso_message": swarm.message,
        "swarm_estimate": {name: float(v) for name, v in zip(PARAM_NAMES + tuple(released), swarm_theta)},
        "rounds": rounds,
        "consistency": consistency,
        "wall_time_s": float(time.perf_counter() - started),
        "seconds": timings,
        "threads": int(threads),
        "bounds": {name: [float(b[0]), float(b[1])] for name, b in zip(PARAM_NAMES + tuple(released), bounds)},
        "at_bounds": at_bounds,
        "sensitivity": sensitivity,
        "insensitive": insensitive,
        "intervals_method": "delta" if intervals else "none",
        "covariance": covariance_info,
        "notes": notes,
        "identifiability": note,
    }
    rms_text = (f"position RMS error {1e3 * legacy['rms_position_error_mm']:.3g} µm over "
                f"{legacy['travel_mm']:.3g} mm of travel" if legacy else "")
    pres_text = "; ".join(f"{d['file']}: chi2 {d['chi2']:.4g} over {d['n_statistics']} burst statistics"
                          for d in runs_diag if d["kind"] == "presliding")
    message = f"swarm: {swarm.message}; " + "; ".join(t for t in (pres_text, rms_text) if t)
    return DynamicResult(stage="dynamic", success=bool(swarm.success), message=message, nit=int(swarm.nit),
                         nfev=int(swarm.nfev), params=values, uncertainty=uncertainty, intervals=interval_map,
                         poorly_determined=flags, diagnostics=diagnostics, artifacts=artifacts,
                         optimiser=swarm_optimiser(swarm), friction=friction, pso=swarm,
                         released=tuple(released))


def _masked_sandwich(h_inv: np.ndarray, meat: np.ndarray, determined: np.ndarray) -> np.ndarray:
    """H^-1 B H^-1 over the determined parameters, NaN elsewhere."""
    p = h_inv.shape[0]
    out = np.full((p, p), np.nan)
    idx = np.flatnonzero(determined)
    if idx.size:
        sub = h_inv[np.ix_(idx, idx)]
        out[np.ix_(idx, idx)] = sub @ meat[np.ix_(idx, idx)] @ sub
    return out


def _propagate(joint: JointObjective, theta: np.ndarray, jac: list[np.ndarray], h_inv: np.ndarray,
               determined: np.ndarray, cov: np.ndarray, upstream: Mapping[str, float], released: Sequence[str],
               lo: np.ndarray, hi: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
    """Add the held parameters' errors (K, a0, a1, v0, a2; each presliding run's noise level):
    G diag(sd^2) G' with G = -H^-1 J' dr/dphi by central differences. Returns (sd contributions
    per source and parameter, the covariance)."""
    out: dict[str, Any] = {}
    idx = np.flatnonzero(determined)
    if not idx.size:
        return out, cov
    j_all = np.vstack(jac)
    total = cov.copy()
    sub = h_inv[np.ix_(idx, idx)]

    def add(label: str, dr: np.ndarray, sd: float) -> None:
        if not np.all(np.isfinite(dr)):
            out[label] = None
            return
        g = np.zeros(theta.size)
        g[idx] = -sub @ (j_all[:, idx].T @ dr)
        total[np.ix_(idx, idx)] += np.outer(g[idx], g[idx]) * sd * sd
        out[label] = {PARAM_NAMES[k] if k < len(PARAM_NAMES) else released[k - len(PARAM_NAMES)]: float(abs(g[k]) * sd)
                      for k in idx}

    held = [(plant_name, qualified) for plant_name, qualified in UPSTREAM
            if plant_name not in released and qualified in upstream]
    for plant_name, qualified in held:
        sd = upstream[qualified]
        value = joint.presliding[0].plant.value(plant_name) if joint.presliding else joint.open_loop[0].plant.value(plant_name)
        h = max(sd, 2e-3 * abs(value))
        extended = replace(joint, parameters=joint.parameters + (plant_name,),
                           open_loop=tuple(replace(o, parameters=o.parameters + (plant_name,)) for o in joint.open_loop),
                           presliding=tuple(o.with_(parameters=o.parameters + (plant_name,)) for o in joint.presliding))
        pts = np.array([np.append(theta, value + h), np.append(theta, value - h)])
        per_run = extended.run_residuals(pts)
        dr = np.concatenate([(r[0] - r[1]) / (2 * h) for r in per_run] + [np.zeros(len(joint.prior_index))])
        add(qualified, dr, sd)
    n_open = len(joint.open_loop)
    sizes = [j.shape[0] for j in jac]
    offsets = np.concatenate(([0], np.cumsum(sizes)))
    for i, obj in enumerate(joint.presliding):
        q = obj.noise_std_V
        if not q > 0:
            continue
        up = obj.with_(noise_std_V=q * (1 + NOISE_LEVEL_RELATIVE_STD)).residuals(theta[None, :])[0]
        down = obj.with_(noise_std_V=q * (1 - NOISE_LEVEL_RELATIVE_STD)).residuals(theta[None, :])[0]
        dr = np.zeros(offsets[-1])
        k = n_open + i
        dr[offsets[k]:offsets[k + 1]] = (up - down) / (2 * NOISE_LEVEL_RELATIVE_STD * q)
        add(f"noise_std_V[{obj.file}]", dr, NOISE_LEVEL_RELATIVE_STD * q)
    return out, total
