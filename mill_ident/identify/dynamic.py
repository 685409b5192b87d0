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
from typing import Any, Literal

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
from ..model.threads import numba_threads
from ..schema import names
from ..units import U_SATURATION_V
from . import pso as _pso
from ._filters import filtered_derivatives, lowpass_zero_phase
from ._settings import check_type
from .dynamic_settings import DynamicSettings
from .known import NO_KNOWN, KnownParameters, hold_in_boxes, mark_fixed
from .presliding import (QUICK_DRIFT_STD_V, PreslidingObjective, burst_basis, burst_statistics, estimate_noise, find_bursts,
                         hold_point, statistic_spread)
from .pso import SwarmSettings
from .result import (StageBase, StageProgress, StageRng, StageResult, stage_base, stage_generator,
                     swarm_optimiser)
from .warnings import stage_warnings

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
#: The presliding runs' central-difference half-steps before `_adapted_steps`, relative to
#: (sigma0, sigma1, a3_dyn).
PRESLIDING_RELATIVE_STEPS = (0.02, 0.05, 0.05)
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
class DynamicRunFit:
    """One run's outcome in the dynamic stage, at the estimate (`DynamicResult.runs`).

    file: the run's file; kind: "dynamic" (open loop, eq. 33) or "presliding" (closed loop);
    n_samples: its samples. cost: its term of the joint cost J (normalised: a chi-square, 1).
    An open-loop run's sse_mm2 (g_j = sum_k (x_k - x'_k)^2 of eq. 33, mm^2) and
    rms_position_error_mm (sqrt(g_j / n_samples), mm); a presliding run's chi2 (sum_i w_i
    (s_d,i - s̄_i)^2 over its burst statistics, 1), n_statistics (6 per burst), burst_chi2
    (each burst's share of chi2, 1), hold_point_mm (the held position x0, mm) and noise_std_V
    (the process-noise level its replays ran with, V per sample). None (or empty) where a field
    does not apply to the run's kind.
    """

    file: str
    kind: Literal["dynamic", "presliding"]
    n_samples: int
    cost: float
    sse_mm2: float | None = None
    rms_position_error_mm: float | None = None
    chi2: float | None = None
    n_statistics: int | None = None
    burst_chi2: tuple[float, ...] = ()
    hold_point_mm: float | None = None
    noise_std_V: float | None = None


@dataclass(frozen=True, eq=False, kw_only=True)
class DynamicResult(StageResult):
    """Outcome of the dynamic stage.

    params: sigma0 (V/mm), sigma1 (V s/mm), a3_dyn (V), the fitted LuGre dynamics (eq. 38).
    uncertainty: their standard deviations (delta method, see the module docstring; None where
    the runs do not determine one). intervals: their 0.95 intervals. friction: the whole LuGre
    set, the static part from the base it was fitted on (a0, a1 as released, if they were).
    pso: the swarm's own result, its ``x`` in the physical units above. released: the static
    parameters (a0, a1) the stage refined, their values in ``friction`` (diagnostics "released").

    The fields other modules read (the diagnostics dict says the same for people):
    runs: each fitted run's outcome (`DynamicRunFit`), open-loop runs first, then presliding.
    runs_used: the files of the runs fitted, in the order the stage was given them.
    bounds: the search box per fitted parameter (plain name -> (low, high): sigma0 V/mm, sigma1
    V s/mm, a3_dyn V, a released a0, a1 V). at_bounds: the parameters of sigma0, sigma1,
    a3_dyn that ended on an edge of it. noise_std_V: each presliding run's process-noise level
    (file -> V per sample; empty without a presliding run). joint_cost: J at the estimate
    (a chi-square, 1; the swarm's eq. 33 in mm^2 is ``pso.fun``). warnings: the stage's own
    (`warnings.stage_warnings`), after the known parameters are written (`known.mark_fixed`).
    """

    friction: FrictionParams
    pso: _pso.PSOResult
    released: tuple[str, ...] = ()
    runs: tuple[DynamicRunFit, ...]
    noise_std_V: Mapping[str, float]
    joint_cost: float

    @property
    def rms_position_error_mm(self) -> float | None:
        """The first open-loop run's RMS position error (mm; its stick-slip figure), None without one."""
        return next((r.rms_position_error_mm for r in self.runs if r.kind == "dynamic"), None)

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
    check_type("fit_dynamic", "settings", settings, DynamicSettings)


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


def _seed(base: Params, bounds: Sequence[tuple[float, float]], released: Sequence[str]) -> np.ndarray:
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


# --- fit_dynamic in steps: setup -> screen -> rounds -> consistency -> sensitivity, covariance ---
# --- -> outputs -> result; each step a function of the problem and the steps before it ----------

class _Clock:
    """The stage's wall times (diagnostics "seconds": s per step, "wall_time_s": s in all)."""

    def __init__(self) -> None:
        self.started = self.last = time.perf_counter()
        self.seconds: dict[str, float] = {}

    def tick(self, label: str) -> None:
        """Record the seconds since the previous tick under ``label``."""
        now = time.perf_counter()
        self.seconds[label] = round(now - self.last, 3)
        self.last = now

    def elapsed(self) -> float:
        """Seconds since the stage started."""
        return time.perf_counter() - self.started


@dataclass(frozen=True, eq=False)
class DynamicProblem:
    """What every step of `fit_dynamic` works on, fixed once by `_setup`.

    runs: the runs fitted, in the order given; open_runs the ``dynamic`` (open-loop) ones,
    presliding_runs the ``presliding`` ones. base: what the stage holds (K, offset, ripple,
    static friction). settings: `DynamicSettings`. upstream: the finite positive standard
    deviations of what it holds, by qualified name ("motor.K", "friction.a0", ...; each in its
    parameter's unit). released: the static parameters it refines (a0, a1; V). bounds: the
    box of theta = (sigma0 V/mm, sigma1 V s/mm, a3_dyn V, released ... V), (low, high) per
    parameter; lo, hi: the same as arrays. prior: the released parameters' Gaussian prior
    (`JointObjective` fields prior_index, prior_centre V, prior_std V). open_loop: each
    open-loop run's eq. 33 (`DynamicObjective`); presliding: each presliding run's ensemble
    cost (`PreslidingObjective`: its M common-random-number members drawn, weights 1).
    notes: what the setup has to say (a parameter it could not release). rng: the generator
    every draw of the stage comes from. start: the warm start (plain names -> values) or None.
    intervals: compute the covariance, intervals and flags. progress: the swarm's callback.
    """

    runs: tuple[Run, ...]
    open_runs: tuple[Run, ...]
    presliding_runs: tuple[Run, ...]
    base: Params
    settings: DynamicSettings
    upstream: Mapping[str, float]
    released: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    lo: np.ndarray
    hi: np.ndarray
    prior: Mapping[str, tuple[float, ...]]
    open_loop: tuple[DynamicObjective, ...]
    presliding: tuple[PreslidingObjective, ...]
    notes: tuple[str, ...]
    rng: np.random.Generator
    start: Mapping[str, float] | None
    intervals: bool
    progress: Callable[[int, int], Any] | None

    @property
    def parameters(self) -> tuple[str, ...]:
        """The plant slots theta sets: PLANT_PARAMETERS, then the released parameters."""
        return PLANT_PARAMETERS + self.released

    @property
    def names(self) -> tuple[str, ...]:
        """Theta's plain parameter names: PARAM_NAMES, then the released parameters."""
        return PARAM_NAMES + self.released

    @property
    def have_presliding(self) -> bool:
        """The campaign has a presliding run."""
        return bool(self.presliding_runs)

    def static_values(self) -> list[float]:
        """The released parameters' values from the static stage (V)."""
        return [float(getattr(self.base.friction, name)) for name in self.released]


def _checked_runs(runs: Run | Sequence[Run], base: Params, settings: DynamicSettings) -> tuple[Run, ...]:
    """The runs as a tuple, after checking them, ``base`` and ``settings`` (StageError naming what is wrong)."""
    run_list = [runs] if isinstance(runs, Run) else list(runs)
    _check_common(base, settings)
    if not run_list:
        raise StageError("dynamic stage: no dynamic or presliding run to fit")
    for run in run_list:
        if run.kind not in ("dynamic", "presliding"):
            raise StageError(f"{run.file}: the dynamic stage fits 'dynamic' and 'presliding' runs, not {run.kind!r}")
        _check_run(run, closed_loop=run.kind == "presliding")
    return tuple(run_list)


def _release(base: Params, settings: DynamicSettings, upstream: Mapping[str, float], have_presliding: bool):
    """(theta's box, the static parameters released, a note per one that could not be).

    The box is `search_bounds` and, per released a0, a1 (`DynamicSettings.release_static`),
    +- ``release_band_se`` static standard deviations about the static value (V, above 1e-9).
    """
    release = settings.release_static if settings.release_static is not None else have_presliding
    bounds = search_bounds(base, settings)
    released: list[str] = []
    notes: list[str] = []
    if release:
        for name in RELEASABLE:
            sd = upstream.get(f"friction.{name}")
            if sd is None:
                notes.append(f"{name} not released: the static stage gave no standard deviation")
                continue
            value = float(getattr(base.friction, name))
            half = settings.release_band_se * sd
            bounds.append((max(value - half, 1e-9), value + half))
            released.append(name)
    return tuple(bounds), tuple(released), tuple(notes)


def _setup(runs: Run | Sequence[Run], stage: StageBase, settings: DynamicSettings, known: KnownParameters,
           rng: np.random.Generator | int | None, progress: Callable[[int, int], Any] | None) -> DynamicProblem:
    """Check the inputs and fix the `DynamicProblem` (`fit_dynamic`'s arguments, same meaning).

    A fixed sigma0, sigma1 or a3_dyn of ``known`` is held in its search box (`known.hold_in_boxes`).
    Draws each presliding run's M = ``settings.members`` common-random-number members
    (standard normal, one row per member) from ``rng``, in the runs' order: the stage's first draws.
    """
    check_type("fit_dynamic", "settings", settings, DynamicSettings)
    check_type("fit_dynamic", "known", known, KnownParameters)
    base, settings = stage.params, hold_in_boxes(settings, known)
    run_list = _checked_runs(runs, base, settings)
    open_runs = tuple(r for r in run_list if r.kind == "dynamic")
    pres_runs = tuple(r for r in run_list if r.kind == "presliding")
    upstream = {k: float(v) for k, v in stage.std.items() if v is not None and math.isfinite(v) and v > 0}
    bounds, released, notes = _release(base, settings, upstream, bool(pres_runs))
    parameters = PLANT_PARAMETERS + released
    fr = base.friction
    prior = {"prior_index": tuple(range(len(PLANT_PARAMETERS), len(parameters))),
             "prior_centre": tuple(float(getattr(fr, name)) for name in released),
             "prior_std": tuple(upstream[f"friction.{name}"] for name in released)}
    plant = _base_plant(base)
    resolution = _encoder_resolution(pres_runs, stage.encoder_resolution_mm) if pres_runs else 0.0
    open_objs = tuple(dynamic_cost(r, base, settings, parameters=parameters) for r in open_runs)
    rng = stage_generator(rng)
    generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    members = int(settings.members)
    pres_objs = tuple(_presliding_objective(r, plant, parameters, settings, resolution,
                                            generator.standard_normal((members, r.n_samples))) for r in pres_runs)
    return DynamicProblem(runs=run_list, open_runs=open_runs, presliding_runs=pres_runs, base=base, settings=settings,
                          upstream=upstream, released=released, bounds=bounds, lo=np.array([b[0] for b in bounds]),
                          hi=np.array([b[1] for b in bounds]), prior=prior, open_loop=open_objs,
                          presliding=pres_objs, notes=notes, rng=generator, start=_warm_start(stage.warm_start),
                          intervals=not stage.replicate, progress=progress)


def _warm_start(start: Params | None) -> dict[str, float] | None:
    """The warm start (plain names -> values: sigma0 V/mm, sigma1 V s/mm, a3_dyn V) of a bootstrap
    replicate's point-fit parameters ``start``; None without them (or without a fitted sigma0)."""
    fr = start.friction if start is not None else None
    if fr is None or fr.sigma0 is None:
        return None
    values = {"sigma0": fr.sigma0, "sigma1": fr.sigma1, "a3_dyn": fr.a3_dyn}
    return {k: float(v) for k, v in values.items() if v is not None}


# --- step 1: the screening swarm ------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _Screened:
    """The swarm's outcome (`_screen`).

    theta: its estimate (sigma0 V/mm, sigma1 V s/mm, a3_dyn V; the released parameters at their
    static values). swarm: its `PSOResult`, ``x`` in those units. seed_noise_std_V: each
    presliding run's quick noise level at the seed (V per sample) its weights used; empty when
    the swarm did not run.
    """

    theta: np.ndarray
    swarm: _pso.PSOResult
    seed_noise_std_V: tuple[float, ...] = ()


def _seed_points(problem: DynamicProblem) -> tuple[np.ndarray, np.ndarray]:
    """(the swarm's seed particles (1, 3), with the warm start clipped into the box as a second
    row; theta0: the last of them with the released parameters at their static values)."""
    seed = _seed(problem.base, problem.bounds[:3], ())
    if problem.start is not None:
        extra = np.array([[float(problem.start.get(name, seed[0, k])) for k, name in enumerate(PARAM_NAMES)]])
        seed = np.vstack([seed, np.clip(extra, problem.lo[:3], problem.hi[:3])])
    theta0 = np.concatenate([seed[-1], problem.static_values()])
    return seed, theta0


def _swarm_settings(settings: DynamicSettings, have_presliding: bool) -> SwarmSettings:
    """``settings.swarm``; with a presliding run at most ``presliding_particles`` particles and
    ``presliding_iterations`` iterations, without the stall stop (the swarm only screens)."""
    swarm_settings = settings.swarm
    if have_presliding:
        swarm_settings = replace(swarm_settings,
                                 n_particles=min(swarm_settings.n_particles, settings.presliding_particles),
                                 max_iter=min(swarm_settings.max_iter, settings.presliding_iterations),
                                 stall_iterations=max(swarm_settings.stall_iterations,
                                                      settings.presliding_iterations))
    return swarm_settings


def _screening_cost(problem: DynamicProblem, theta0: np.ndarray) -> tuple[JointObjective, tuple[float, ...]]:
    """The swarm's cost over (sigma0, sigma1, a3_dyn) with a0, a1 at the static result, and each
    presliding run's quick noise level at theta0 (V per sample).

    Each presliding run is matched by ONE noise-free replay without quantiser or DAC (a quarter
    of the ensemble's cost, smooth; biased by a few percent in sigma1, which the polish on the
    ensemble removes), weighted by an ensemble at theta0 (``weight_members`` records drawn from
    the rng per run); the open-loop runs' eq. 33 is normalised by c_j at theta0 with a
    presliding run, by 1 without (the dissertation's eq. 33).
    """
    settings = problem.settings
    screens, levels = [], []
    for obj, r in zip(problem.presliding, problem.presliding_runs):
        ideal = LoopSettings(encoder_resolution=0.0, dac_bits=0, substeps=int(settings.substeps),
                             u_saturation=obj.rig.u_saturation)  # the run's drive limit
        q, _, _ = _noise_level(obj, r, theta0, settings, quick=True)
        w, _ = _weights(obj.with_(noise_std_V=q), theta0, problem.rng, settings.weight_members)
        screens.append(obj.with_(parameters=PLANT_PARAMETERS, weights=w, noise_std_V=0.0, rig=ideal,
                                 noise=np.zeros((1, r.n_samples))))
        levels.append(q)
    scales0 = ([c for c, _, _ in _open_loop_scales(problem.open_loop, theta0)] if problem.have_presliding
               else [1.0] * len(problem.open_loop))
    scales0 = [c if math.isfinite(c) else 1.0 for c in scales0]
    screen = JointObjective(PLANT_PARAMETERS, tuple(replace(o, parameters=PLANT_PARAMETERS) for o in problem.open_loop),
                            tuple(scales0), tuple(screens))
    return screen, tuple(levels)


def _swarm(problem: DynamicProblem, seed: np.ndarray, theta0: np.ndarray, clock: _Clock) -> _Screened:
    """The particle swarm (eq. 34-36) on `_screening_cost`, over log10(sigma0) when
    ``settings.log_sigma0``; StageError when no particle got a finite cost."""
    settings, lo, hi = problem.settings, problem.lo, problem.hi
    swarm_settings = _swarm_settings(settings, problem.have_presliding)
    log = settings.log_sigma0
    screen, levels = _screening_cost(problem, theta0)

    def report(state: _pso.SwarmState) -> None:
        if problem.progress is not None:
            problem.progress(state.iteration, swarm_settings.max_iter)

    box = [tuple(b) for b in problem.bounds[:3]]
    if log:
        box[0] = (math.log10(problem.bounds[0][0]), math.log10(problem.bounds[0][1]))
    init = _to_search(seed, log) if settings.seed_particle else None
    clock.tick("screen_setup")
    swarm = _pso.minimize_pso(lambda p: screen(_to_physical(p, log)), box, **swarm_settings.kwargs(),
                              rng=problem.rng, init=init, callback=report)
    if not math.isfinite(swarm.fun):
        raise StageError(f"dynamic stage: the swarm found no finite cost ({swarm.message}); every "
                         f"simulation diverged — check K, the static friction and the bounds")
    theta = np.concatenate([np.clip(_to_physical(swarm.x, log), lo[:3], hi[:3]), problem.static_values()])
    swarm = replace(swarm, x=theta[:3].copy(),
                    settings={**swarm.settings, "search_space": ("log10(sigma0)" if log else "sigma0")
                              + ", sigma1, a3_dyn",
                              "cost": ("presliding runs against one noise-free replay each, open-loop "
                                       "runs eq. 33 normalised at the seed" if problem.have_presliding
                                       else "eq. 33")})
    return _Screened(theta=theta, swarm=swarm, seed_noise_std_V=levels)


def _screen(problem: DynamicProblem, clock: _Clock) -> _Screened:
    """The swarm (`DynamicSettings.swarm_search`, no warm start), or the seed / warm start as it is."""
    seed, theta0 = _seed_points(problem)
    if problem.settings.swarm_search and problem.start is None:
        return _swarm(problem, seed, theta0, clock)
    swarm = _pso.PSOResult(x=theta0[:3].copy(), fun=math.nan, success=True,
                           message="no swarm: the polish started from the warm start or the seed",
                           nfev=0, nit=0, history=np.zeros(0), settings={"search": "warm start"})
    return _Screened(theta=theta0.copy(), swarm=swarm)


# --- step 2: the rounds (noise level, weights, normalisations; polish) -----------------------------

@dataclass(frozen=True, eq=False)
class _Refined:
    """After the rounds (`_rounds`).

    theta: the estimate. joint: the last round's `JointObjective` (its presliding
    runs at the last noise level, weights and members). spreads: each presliding run's
    independent records (weight_members, 6 B) at its last weights. open_stats: each open-loop
    run's (c_j mm^2, s_j^2 mm^2, tau_j samples) at the last round's start. rounds: the rounds'
    records (diagnostics "rounds"). levels: each presliding run's last (noise V, drift V or None,
    nll or None); level: their kind ("quick", "full", "given"). steps_open, steps_presliding:
    the finite-difference half-steps at theta (physical units; the presliding ones adapted).
    """

    theta: np.ndarray
    joint: JointObjective
    spreads: tuple[np.ndarray, ...]
    open_stats: tuple[tuple[float, float, float], ...]
    rounds: tuple[dict[str, Any], ...]
    levels: tuple[tuple[float, float | None, float | None], ...]
    level: str
    steps_open: np.ndarray
    steps_presliding: np.ndarray


def _difference_steps(problem: DynamicProblem, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(open-loop, presliding) central-difference half-steps at theta, before adaptation (`_steps`):
    ``sensitivity_step`` and `PRESLIDING_RELATIVE_STEPS` of the values."""
    relative_open = [problem.settings.sensitivity_step] * 3
    steps_open = _steps(theta, problem.parameters, problem.lo, problem.hi, relative_open, problem.upstream)
    steps_pres = _steps(theta, problem.parameters, problem.lo, problem.hi, PRESLIDING_RELATIVE_STEPS,
                        problem.upstream)
    return steps_open, steps_pres


def _final_round(problem: DynamicProblem, presliding: list[PreslidingObjective], levels: list[tuple], level: str,
                 theta: np.ndarray) -> tuple[list[PreslidingObjective], list[tuple], str]:
    """The last round's (presliding runs, levels, level kind): the full noise level at theta when
    ``estimate_drift`` (in place of a quick one), and ``final_members - members`` more members
    per run drawn from the rng (a smoother cost)."""
    settings = problem.settings
    if settings.estimate_drift and level == "quick":
        levels = [_noise_level(obj, r, theta, settings) for obj, r in zip(presliding, problem.presliding_runs)]
        level = "full"
    extra = settings.final_members - settings.members
    if extra > 0:
        presliding = [obj.with_(noise=np.vstack([obj.noise, problem.rng.standard_normal((extra, r.n_samples))]))
                      for obj, r in zip(presliding, problem.presliding_runs)]
    return presliding, levels, level


def _reweighted(problem: DynamicProblem, presliding: list[PreslidingObjective], levels: Sequence[tuple],
                theta: np.ndarray) -> tuple[list[PreslidingObjective], list[np.ndarray]]:
    """Each presliding run at its level ``levels[i][0]`` (V) with its weights 1/var at theta
    (``weight_members`` independent records from the rng), and those records' statistics."""
    out, spreads = [], []
    for obj, (q, _, _) in zip(presliding, levels):
        obj = obj.with_(noise_std_V=q)
        w, spread = _weights(obj, theta, problem.rng, problem.settings.weight_members)
        out.append(obj.with_(weights=w))
        spreads.append(spread)
    return out, spreads


def _round_objective(problem: DynamicProblem, presliding: Sequence[PreslidingObjective],
                     theta: np.ndarray) -> tuple[JointObjective, list[tuple[float, float, float]]]:
    """J of a round: the open-loop runs normalised by c_j = s_j^2 tau_j at theta (1 where the run
    diverged there), and each open-loop run's (c_j, s_j^2, tau_j)."""
    open_stats = _open_loop_scales(problem.open_loop, theta)
    scales = [c if math.isfinite(c) else 1.0 for c, _, _ in open_stats]
    joint = JointObjective(problem.parameters, problem.open_loop, tuple(scales), tuple(presliding), **problem.prior)
    return joint, open_stats


def _rounds(problem: DynamicProblem, screened: _Screened, clock: _Clock) -> _Refined:
    """The rounds of `DynamicSettings.rounds`: the noise level, the weights and the open-loop
    normalisations at the current estimate, then the polish from it; quick levels while they
    move by more than `QUICK_ROUND_TOLERANCE`, then a last round on the full one."""
    settings = problem.settings
    theta = screened.theta.copy()
    presliding = list(problem.presliding)
    levels = [_noise_level(obj, r, theta, settings, quick=True) for obj, r in zip(presliding, problem.presliding_runs)]
    level = "quick" if settings.noise_std_V is None else "given"
    final = not presliding or settings.noise_std_V is not None
    adapted = None
    records: list[dict[str, Any]] = []
    for round_index in range(settings.rounds):
        final = final or round_index == settings.rounds - 1
        if final and presliding:
            presliding, levels, level = _final_round(problem, presliding, levels, level, theta)
        presliding, spreads = _reweighted(problem, presliding, levels, theta)
        joint, open_stats = _round_objective(problem, presliding, theta)
        cost = float(joint(theta[None, :])[0])
        steps_open, steps_pres = _difference_steps(problem, theta)
        if presliding:
            adapted = (_adapted_steps(joint, theta, steps_open, steps_pres, problem.lo, problem.hi)
                       if adapted is None or final else adapted)
            steps_pres = adapted
        record: dict[str, Any] = {"start": {n: float(v) for n, v in zip(problem.names, theta)},
                                  "noise_std_V": [o.noise_std_V for o in presliding], "level": level,
                                  "members": [o.members for o in presliding], "cost": cost}
        if settings.polish:
            # a round on a provisional (quick) level only needs to bring the estimate near
            budget = settings.polish_max_nfev if final else min(INTERIM_POLISH_NFEV, settings.polish_max_nfev)
            theta, _, polish_info = _polish(joint, theta, problem.lo, problem.hi, steps_open, steps_pres, budget,
                                            central=final)
            record["polish"] = {**polish_info, "ran": True}
        records.append(record)
        clock.tick(f"round{round_index}")
        if final:
            break
        new = [_noise_level(obj, r, theta, settings, quick=True) for obj, r in zip(presliding, problem.presliding_runs)]
        record["noise_std_V_after"] = [lv[0] for lv in new]
        final = _moved(new, presliding) <= QUICK_ROUND_TOLERANCE
        levels = new
    steps_open, steps_pres = _difference_steps(problem, theta)
    if presliding:
        steps_pres = _adapted_steps(joint, theta, steps_open, steps_pres, problem.lo, problem.hi)
    return _Refined(theta=theta, joint=joint, spreads=tuple(spreads), open_stats=tuple(open_stats),
                    rounds=tuple(records), levels=tuple(levels), level=level, steps_open=steps_open,
                    steps_presliding=steps_pres)


# --- step 3: the consistency test of the open-loop runs --------------------------------------------

@dataclass(frozen=True, eq=False)
class _Consistent:
    """After the consistency test (`_consistency`).

    theta: the estimate; cost: J there; run_costs: each run's term of J (`JointObjective.costs`
    order). joint: J with the inconsistent runs' c_j scaled. jac, res: the runs' weighted
    Jacobians and residuals at theta (`_jacobians`; None when neither the test nor the
    intervals need them). tests: per open-loop run (file, score T_j, threshold, scale_factor).
    after_consistency: the polish after the rescaling (`_polish`'s info), or None.
    """

    theta: np.ndarray
    cost: float
    run_costs: np.ndarray
    joint: JointObjective
    jac: list[np.ndarray] | None
    res: list[np.ndarray] | None
    tests: tuple[dict[str, Any], ...]
    after_consistency: dict[str, Any] | None


def _consistency_tests(problem: DynamicProblem, jac: Sequence[np.ndarray], res: Sequence[np.ndarray]):
    """Per open-loop run: its score statistic T_j = g'_j H_j^-1 g'_j (Gauss-Newton) against the
    chi-square quantile `CONSISTENCY_QUANTILE` of p degrees of freedom, and the Birge ratio T_j / p
    its c_j is scaled by where T_j exceeds it (1 elsewhere)."""
    p = len(problem.parameters)
    threshold = float(_stats.chi2.ppf(CONSISTENCY_QUANTILE, p))
    out = []
    for j, obj in enumerate(problem.open_loop):
        g = jac[j].T @ res[j]
        h = jac[j].T @ jac[j]
        score = float(g @ np.linalg.pinv(h) @ g) if np.all(np.isfinite(h)) else math.nan
        factor = score / p if math.isfinite(score) and score > threshold else 1.0
        out.append({"file": obj.file, "score": score, "threshold": threshold, "scale_factor": factor})
    return tuple(out)


def _consistency(problem: DynamicProblem, refined: _Refined) -> _Consistent:
    """The consistency test (module docstring) when there are open-loop runs and another run:
    an inconsistent run's c_j is scaled by its Birge ratio and the polish repeated."""
    theta, joint, lo, hi = refined.theta, refined.joint, problem.lo, problem.hi
    steps = (refined.steps_open, refined.steps_presliding)
    tested = bool(problem.open_loop) and joint.n_runs > 1
    jac = res = None
    if problem.intervals or tested:
        jac, res = _jacobians(joint, theta, *steps, lo, hi)
    tests: tuple[dict[str, Any], ...] = ()
    again = None
    if tested:
        tests = _consistency_tests(problem, jac, res)
        if any(t["scale_factor"] > 1.0 for t in tests):
            joint = joint.with_scales([c * t["scale_factor"] if t["scale_factor"] > 1.0 else c
                                       for c, t in zip(joint.open_loop_scale, tests)])
            if problem.settings.polish:
                theta, _, again = _polish(joint, theta, lo, hi, *steps, problem.settings.polish_max_nfev)
            jac, res = _jacobians(joint, theta, *steps, lo, hi)
    return _Consistent(theta=theta, cost=float(joint(theta[None, :])[0]), run_costs=joint.costs(theta[None, :])[0],
                       joint=joint, jac=jac, res=res, tests=tests, after_consistency=again)


# --- step 4: sensitivity and covariance ------------------------------------------------------------

def _sensitivity_step(value: float, low: float, high: float, step: float) -> float:
    """The sensitivity report's change of one parameter: ``step`` of its value, of its box at ~0."""
    return step * abs(value) if abs(value) > 1e-6 * (high - low) else step * (high - low)


def _sensitivity(problem: DynamicProblem, fit: _Consistent) -> tuple[dict[str, Any], list[str]]:
    """J at +-``sensitivity_step`` about the estimate (diagnostics "sensitivity", relative to J;
    None where the step leaves the box), and the parameters whose smallest such rise is below
    `WEAK_SENSITIVITY` ("insensitive")."""
    theta, cost, lo, hi = fit.theta, fit.cost, problem.lo, problem.hi
    step = problem.settings.sensitivity_step
    trials, inside = [], []
    for k in range(3):
        for sign in (-1.0, 1.0):
            trial = theta.copy()
            trial[k] = theta[k] + sign * _sensitivity_step(theta[k], lo[k], hi[k], step)
            inside.append(bool(lo[k] <= trial[k] <= hi[k]))
            trials.append(trial if inside[-1] else theta.copy())
    trial_costs = fit.joint(np.array(trials))
    sensitivity: dict[str, Any] = {}
    insensitive = []
    floor = max(cost, 1e-300)
    for k, name in enumerate(PARAM_NAMES):
        sides = [(float(trial_costs[2 * k + s]) - cost) / floor if inside[2 * k + s] else None for s in (0, 1)]
        sensitivity[name] = {"step": float(_sensitivity_step(theta[k], lo[k], hi[k], step)),
                             "relative_cost_increase_minus": sides[0], "relative_cost_increase_plus": sides[1]}
        taken = [v for v in sides if v is not None]
        if not taken or min(taken) < WEAK_SENSITIVITY:
            insensitive.append(name)
    return sensitivity, insensitive


@dataclass(frozen=True)
class _Covariance:
    """The delta method's outcome (`_covariance`): standard deviations (plain name -> value in
    its unit, None where not determined), 0.95 intervals, poorly_determined, and diagnostics
    "covariance" (empty without intervals)."""

    uncertainty: dict[str, float | None]
    intervals: dict[str, tuple[float, float]]
    flags: dict[str, str]
    info: dict[str, Any]


def _meat(problem: DynamicProblem, fit: _Consistent, spreads: Sequence[np.ndarray]):
    """The sandwich's B (module docstring: open-loop J'J, the prior's J'J, and each presliding
    run's score covariance times (1 + c/M) and its chi-square factor), and those factors per run."""
    p = len(problem.parameters)
    n_open = len(problem.open_loop)
    jac, res = fit.jac, fit.res
    meat = np.zeros((p, p))
    for j in range(n_open):
        meat += jac[j].T @ jac[j]
    if fit.joint.prior_index:  # the static stage's errors of the released parameters
        meat += jac[-1].T @ jac[-1]
    scale_factors = {}
    for i, obj in enumerate(fit.joint.presliding):
        jp = jac[n_open + i]
        scores = (spreads[i] - spreads[i].mean(axis=0)) * np.sqrt(obj.weights)
        g = scores @ jp  # (members, p)
        # the data vary more than the replays when the noise level or the model is off:
        # scale by the run's reduced chi-square where it exceeds its expectation (never below 1)
        expected = (obj.basis.n_stats - p) * (1.0 + 1.0 / obj.members)
        factor = max(1.0, float(np.sum(res[n_open + i] ** 2)) / expected) if expected > 0 else 1.0
        scale_factors[obj.file] = factor
        meat += factor * (1.0 + SIMULATION_VARIANCE_FACTOR / obj.members) * (g.T @ g) / max(g.shape[0] - 1, 1)
    return meat, scale_factors


def _covariance(problem: DynamicProblem, fit: _Consistent, spreads: Sequence[np.ndarray]) -> _Covariance:
    """Covariance (the sandwich H^-1 B H^-1 plus the held parameters' propagated errors),
    standard deviations, 0.95 intervals and flags (module docstring); none without intervals."""
    uncertainty: dict[str, float | None] = {name: None for name in PARAM_NAMES}
    if not problem.intervals:
        return _Covariance(uncertainty, {}, {}, {})
    theta, joint, jac, lo, hi = fit.theta, fit.joint, fit.jac, problem.lo, problem.hi
    p = len(problem.parameters)
    h = sum(j.T @ j for j in jac)
    h_inv, determined = _safe_inverse(h)
    meat, scale_factors = _meat(problem, fit, spreads)
    cov = h_inv @ meat @ h_inv if determined.all() else _masked_sandwich(h_inv, meat, determined)
    propagated, cov = _propagate(joint, theta, jac, h_inv, determined, cov, problem.upstream, problem.released, lo, hi)
    sd = [math.sqrt(cov[k, k]) if determined[k] and math.isfinite(cov[k, k]) and cov[k, k] >= 0 else None
          for k in range(p)]
    dsd = np.array([s if s else np.nan for s in sd])
    correlation = cov / np.outer(dsd, dsd)
    correlation[~np.isfinite(correlation)] = 0.0
    interval_map: dict[str, tuple[float, float]] = {}
    for k, name in enumerate(PARAM_NAMES):
        uncertainty[name] = sd[k]
        iv = _interval(name, float(theta[k]), sd[k], lo[k], hi[k])
        if iv is not None:
            interval_map[name] = iv
    flags = _flags(problem.parameters, theta, sd, {n: interval_map.get(n) for n in PARAM_NAMES}, correlation,
                   lo, hi, problem.have_presliding, ", ".join(r.file for r in problem.runs))
    info = {"parameters": list(PARAM_NAMES[:3]) + list(problem.released),
            "matrix": [[float(v) if math.isfinite(v) else None for v in row] for row in cov],
            "correlation": correlation.tolist(), "propagated": propagated,
            "sandwich_members_factor": {o.file: 1.0 + SIMULATION_VARIANCE_FACTOR / o.members
                                        for o in joint.presliding},
            "chi2_scale_factor": scale_factors}
    return _Covariance(uncertainty, interval_map, flags, info)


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


# --- step 5: replays at the estimate: per-run outcomes and artifacts -------------------------------

@dataclass(frozen=True, eq=False)
class _Outputs:
    """The replays at the estimate (`_outputs`): fit.h5's artifacts, each run's typed outcome and
    its diagnostics entry (diagnostics "runs")."""

    artifacts: dict[str, np.ndarray]
    runs: tuple[DynamicRunFit, ...]
    entries: tuple[dict[str, Any], ...]


def _open_loop_artifacts(index: int, obj: DynamicObjective, run: Run, x_sim: np.ndarray,
                         v_sim: np.ndarray) -> dict[str, np.ndarray]:
    """fit.h5's series of the ``index``-th open-loop run (the first one's also v_sim)."""
    if index == 0:
        return {names.DYNAMIC_T: np.asarray(run.t, dtype=float).copy(), names.DYNAMIC_U: obj.u.copy(),
                names.DYNAMIC_X_MEASURED: obj.x_measured.copy(), names.DYNAMIC_X_SIMULATED: x_sim,
                names.DYNAMIC_V_SIMULATED: v_sim}
    return {names.dynamic_run(names.DYNAMIC_RUN_T, index): np.asarray(run.t, dtype=float).copy(),
            names.dynamic_run(names.DYNAMIC_RUN_U, index): obj.u.copy(),
            names.dynamic_run(names.DYNAMIC_RUN_X_MEASURED, index): obj.x_measured.copy(),
            names.dynamic_run(names.DYNAMIC_RUN_X_SIMULATED, index): x_sim}


def _open_loop_outputs(problem: DynamicProblem, refined: _Refined, fit: _Consistent):
    """(typed outcomes, diagnostics entries, artifacts) of the open-loop runs, each re-simulated at
    the estimate. An entry's max_position_error_mm is max |x - x'| (mm), its fraction_stuck the
    share of simulated samples with |v'| below ``settings.stuck_speed_mm_s``."""
    runs, entries, artifacts = [], [], {}
    stuck_speed_mm_s = problem.settings.stuck_speed_mm_s
    for j, (obj, r) in enumerate(zip(problem.open_loop, problem.open_runs)):
        x_sim, v_sim = obj.simulate(fit.theta)
        sse = float(np.sum((x_sim - obj.x_measured) ** 2))
        _, s2, tau = refined.open_stats[j]
        entries.append({"file": r.file, "kind": "dynamic", "n_samples": int(obj.x_measured.size),
                        "cost": float(fit.run_costs[j]), "sse_mm2": sse,
                        "scale_mm2": float(fit.joint.open_loop_scale[j]),
                        "residual_std_mm": float(math.sqrt(s2)) if math.isfinite(s2) else None,
                        "residual_correlation_samples": float(tau),
                        "travel_mm": float(np.ptp(obj.x_measured)),
                        "max_position_error_mm": float(np.max(np.abs(x_sim - obj.x_measured))),
                        "fraction_stuck": float(np.mean(np.abs(v_sim) < stuck_speed_mm_s))})
        runs.append(DynamicRunFit(file=r.file, kind="dynamic", n_samples=int(obj.x_measured.size),
                                  cost=float(fit.run_costs[j]), sse_mm2=sse,
                                  rms_position_error_mm=float(math.sqrt(sse / obj.x_measured.size))))
        artifacts.update(_open_loop_artifacts(j, obj, r, x_sim, v_sim))
    return runs, entries, artifacts


def _burst_entries(obj: PreslidingObjective, model_stats: np.ndarray, weighted: np.ndarray) -> list[dict[str, Any]]:
    """Per burst of a presliding run: its geometry, chi-square share and amplitudes [data, model]."""
    out = []
    for b_index, b in enumerate(obj.basis.bursts):
        s = slice(6 * b_index, 6 * b_index + 6)
        d, m = obj.data_stats[s], model_stats[s]
        out.append({**b.to_dict(), "chi2": float(np.sum(weighted[s])),
                    "u1_amplitude_V": [float(math.hypot(d[0], d[1])), float(math.hypot(m[0], m[1]))],
                    "u3_amplitude_V": [float(math.hypot(d[2], d[3])), float(math.hypot(m[2], m[3]))],
                    "e1_amplitude_mm": [float(math.hypot(d[4], d[5])), float(math.hypot(m[4], m[5]))]})
    return out


def _presliding_artifacts(problem: DynamicProblem, obj: PreslidingObjective, run: Run, theta: np.ndarray,
                          ensemble: Any, x_hold: float) -> dict[str, np.ndarray]:
    """fit.h5's series of a presliding run: the data, the replays' mean, the bursts, and the
    measured and noise-free model hysteresis (friction V against deflection mm)."""
    K, offset = float(problem.base.motor.K), float(problem.base.motor.offset)
    u_mean, x_mean = ensemble.u_V[0].mean(axis=0), ensemble.x_measured_mm[0].mean(axis=0)
    plant_hat = obj.plant.with_values(dict(zip(problem.parameters, theta)))
    clean = simulate_closed_loop(plant_hat, sample_time=obj.sample_time_s, reference=obj.reference_mm,
                                 controller_type=obj.controller_type, **obj.gains,
                                 settings=LoopSettings(encoder_resolution=0.0, dac_bits=0, substeps=obj.rig.substeps,
                                                       u_saturation=obj.rig.u_saturation), x0=obj.x0_mm)
    # the mean acceleration over each held sample (ZOH): the sample's mean friction, no kink spikes
    a_model = np.append(np.diff(clean.v), 0.0) / obj.sample_time_s
    a_model[-1] = a_model[-2] if a_model.size > 1 else 0.0
    u, x = np.asarray(run.u, dtype=float), np.asarray(run.x, dtype=float)
    return {names.PRESLIDING_T: np.asarray(run.t, dtype=float).copy(), names.PRESLIDING_R: obj.reference_mm.copy(),
            names.PRESLIDING_X_MEASURED: x.copy(), names.PRESLIDING_X_SIMULATED: x_mean,
            names.PRESLIDING_U_MEASURED: u.copy(), names.PRESLIDING_U_SIMULATED: u_mean,
            names.PRESLIDING_BURST_START: np.array([b.start for b in obj.basis.bursts], dtype=np.int64),
            names.PRESLIDING_BURST_LENGTH: np.array([b.length for b in obj.basis.bursts], dtype=np.int64),
            names.PRESLIDING_BURST_AMPLITUDE: np.array([b.amplitude_mm for b in obj.basis.bursts]),
            names.PRESLIDING_FRICTION_MEASURED: _friction_proxy(u, x, obj.sample_time_s, K, offset),
            names.PRESLIDING_FRICTION_MODEL: clean.u - a_model / K - offset,
            names.PRESLIDING_DEFLECTION_MODEL: clean.x - x_hold}


def _presliding_outputs(problem: DynamicProblem, fit: _Consistent, noise_info: Sequence[Mapping[str, Any]]):
    """(typed outcomes, diagnostics entries, artifacts) of the presliding runs, each replayed at
    the estimate by its ensemble."""
    runs, entries, artifacts = [], [], {}
    n_open = len(problem.open_loop)
    for i, (obj, r) in enumerate(zip(fit.joint.presliding, problem.presliding_runs)):
        ensemble = obj.replay(fit.theta[None, :])
        model_stats = burst_statistics(ensemble.u_V[0], ensemble.x_measured_mm[0], obj.reference_mm,
                                       obj.basis).mean(axis=0)
        weighted = obj.weights * (obj.data_stats - model_stats) ** 2
        x_hold = hold_point(obj.reference_mm)
        bursts = _burst_entries(obj, model_stats, weighted)
        cost = float(fit.run_costs[n_open + i])
        entries.append({"file": r.file, "kind": "presliding", "n_samples": int(r.n_samples), "cost": cost,
                        "chi2": float(np.sum(weighted)), "n_statistics": int(obj.basis.n_stats),
                        "members": obj.members, "weight_members": int(problem.settings.weight_members),
                        "hold_point_mm": x_hold, "encoder_resolution_mm": float(obj.rig.encoder_resolution),
                        "dac_bits": int(obj.rig.dac_bits), **noise_info[i], "bursts": bursts,
                        "burst_statistics": "per burst u1c, u1s, u3c, u3s (V), e1c, e1s (mm) over whole "
                                            "cycles; amplitudes [data, model]"})
        runs.append(DynamicRunFit(file=r.file, kind="presliding", n_samples=int(r.n_samples), cost=cost,
                                  chi2=float(np.sum(weighted)), n_statistics=int(obj.basis.n_stats),
                                  hold_point_mm=x_hold, noise_std_V=noise_info[i]["noise_std_V"],
                                  burst_chi2=tuple(b["chi2"] for b in bursts)))
        group = _presliding_artifacts(problem, obj, r, fit.theta, ensemble, x_hold)
        artifacts.update({names.presliding_run(k, i): v for k, v in group.items()})
    return runs, entries, artifacts


def _noise_info(screened: _Screened, refined: _Refined) -> list[dict[str, Any]]:
    """Per presliding run: the quick level at the seed the swarm's weights used (when it ran),
    and the last round's level (V per sample), drift (V), the EKF's nll and the level's kind."""
    out = []
    for i, (q, drift, nll) in enumerate(refined.levels):
        seed = {"seed_noise_std_V": screened.seed_noise_std_V[i]} if screened.seed_noise_std_V else {}
        out.append({**seed, "noise_std_V": q, "drift_std_V": drift, "nll": nll, "level": refined.level})
    return out


def _outputs(problem: DynamicProblem, screened: _Screened, refined: _Refined, fit: _Consistent) -> _Outputs:
    """Every run replayed at the estimate: the swarm's history, then the open-loop runs', then
    the presliding runs' series and outcomes."""
    open_runs, open_entries, open_artifacts = _open_loop_outputs(problem, refined, fit)
    pres_runs, pres_entries, pres_artifacts = _presliding_outputs(problem, fit, _noise_info(screened, refined))
    artifacts = {names.DYNAMIC_PSO_HISTORY: np.asarray(screened.swarm.history, dtype=float).copy(),
                 **open_artifacts, **pres_artifacts}
    return _Outputs(artifacts=artifacts, runs=tuple(open_runs + pres_runs), entries=tuple(open_entries + pres_entries))


# --- step 6: the result ----------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _Steps:
    """The outcomes of `fit_dynamic`'s steps, in their order."""

    screened: _Screened
    refined: _Refined
    fit: _Consistent
    sensitivity: dict[str, Any]
    insensitive: list[str]
    covariance: _Covariance
    outputs: _Outputs


def _released_entries(problem: DynamicProblem, theta: np.ndarray) -> dict[str, dict[str, Any]]:
    """diagnostics "released": per released parameter its static and fitted value (V), the
    change in V and in static standard deviations, and its band."""
    out = {}
    for k, name in enumerate(problem.released):
        value = float(theta[3 + k])
        static = float(getattr(problem.base.friction, name))
        sd = problem.upstream[f"friction.{name}"]
        out[name] = {"static": static, "fitted": value, "change": value - static,
                     "change_in_static_sd": (value - static) / sd, "band": list(problem.bounds[3 + k])}
    return out


def _notes(problem: DynamicProblem, released: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """diagnostics "notes": the setup's, and what the release did."""
    notes = list(problem.notes)
    if released:
        notes.append(f"released {', '.join(problem.released)} (the static result as a Gaussian prior, within "
                     f"±{problem.settings.release_band_se:g} of its standard deviations): "
                     + "; ".join(f"{n} {d['static']:.6g} -> {d['fitted']:.6g} V ({d['change_in_static_sd']:+.2f} sd)"
                                 for n, d in released.items()))
    return notes


def _at_bounds(theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[str]:
    """The dynamic parameters (sigma0, sigma1, a3_dyn) on an edge of the box (within 1e-9 of its width)."""
    return [name for k, name in enumerate(PARAM_NAMES)
            if math.isclose(theta[k], lo[k], abs_tol=1e-9 * (hi[k] - lo[k]))
            or math.isclose(theta[k], hi[k], abs_tol=1e-9 * (hi[k] - lo[k]))]


def _identifiability(problem: DynamicProblem, presliding_um: float, insensitive: Sequence[str],
                     at_bounds: Sequence[str]) -> str:
    """diagnostics "identifiability": what determines sigma0, sigma1 and a3_dyn on these runs."""
    settings = problem.settings
    note = (f"sigma0 acts through the pre-sliding displacement (a0+a1)/sigma0 = {presliding_um:.3g} µm, sigma1 "
            f"through the damping of the bristle deflection, a3_dyn through sliding in the negative direction. ")
    if problem.have_presliding:
        note += (f"{len(problem.presliding_runs)} presliding run(s) determine them through the per-burst harmonics "
                 f"of u and r - x against {settings.members} closed-loop replays. ")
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
    return note


def _round_records(refined: _Refined, after_consistency: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """diagnostics "rounds": the last round's polish also holds the polish after the consistency test."""
    rounds = list(refined.rounds)
    if after_consistency is not None:
        last = rounds[-1]
        rounds[-1] = {**last, "polish": {**last["polish"], "after_consistency": after_consistency}}
    return rounds


def _diagnostics(problem: DynamicProblem, steps: _Steps, released: dict[str, Any], at_bounds: list[str],
                 threads: int, clock: _Clock) -> dict[str, Any]:
    """The stage's diagnostics (params.json ``diagnostics.dynamic``): for people, nothing reads them back."""
    settings, fit, swarm = problem.settings, steps.fit, steps.screened.swarm
    entries = list(steps.outputs.entries)
    presliding_um = (problem.base.friction.a0 + problem.base.friction.a1) / fit.theta[0] * 1e3
    return {
        "presliding_displacement_um": float(presliding_um),
        "runs_used": [r.file for r in problem.runs],
        "runs": entries,
        "joint_cost": fit.cost,
        "prior_cost": float(np.sum(fit.joint.prior_residuals(fit.theta[None, :]) ** 2)),
        "members": int(settings.members) if problem.have_presliding else 0,
        "final_members": int(max(settings.final_members, settings.members)) if problem.have_presliding else 0,
        "noise_std_V": {d["file"]: d.get("noise_std_V") for d in entries if d["kind"] == "presliding"},
        "released": released,
        "substeps": int(settings.substeps),
        "evaluations": int(swarm.nfev),
        "pso_nit": int(swarm.nit),
        "pso_message": swarm.message,
        "swarm_estimate": {name: float(v) for name, v in zip(problem.names, steps.screened.theta)},
        "rounds": _round_records(steps.refined, fit.after_consistency),
        "consistency": list(fit.tests),
        "wall_time_s": float(clock.elapsed()),
        "seconds": clock.seconds,
        "threads": int(threads),
        "bounds": {name: [float(b[0]), float(b[1])] for name, b in zip(problem.names, problem.bounds)},
        "at_bounds": at_bounds,
        "sensitivity": steps.sensitivity,
        "insensitive": steps.insensitive,
        "intervals_method": "delta" if problem.intervals else "none",
        "covariance": steps.covariance.info,
        "notes": _notes(problem, released),
        "identifiability": _identifiability(problem, presliding_um, steps.insensitive, at_bounds),
    }


def _message(swarm: _pso.PSOResult, runs: Sequence[DynamicRunFit], entries: Sequence[Mapping[str, Any]]) -> str:
    """The result's one line: the swarm's outcome, each presliding run's chi-square, the first
    open-loop run's position error (µm) over its travel (mm)."""
    open_loop = next((r for r in runs if r.kind == "dynamic"), None)
    travel_mm = next((e["travel_mm"] for e in entries if e["kind"] == "dynamic"), None)
    rms_text = (f"position RMS error {1e3 * open_loop.rms_position_error_mm:.3g} µm over "
                f"{travel_mm:.3g} mm of travel" if open_loop is not None else "")
    pres_text = "; ".join(f"{r.file}: chi2 {r.chi2:.4g} over {r.n_statistics} burst statistics"
                          for r in runs if r.kind == "presliding")
    return f"swarm: {swarm.message}; " + "; ".join(t for t in (pres_text, rms_text) if t)


def _result(problem: DynamicProblem, steps: _Steps, threads: int, clock: _Clock) -> DynamicResult:
    """The `DynamicResult` of the steps' outcomes."""
    theta, swarm = steps.fit.theta, steps.screened.swarm
    values = {name: float(v) for name, v in zip(PARAM_NAMES, theta)}
    released = _released_entries(problem, theta)
    friction = replace(problem.base.friction, **values,
                       **{name: float(theta[3 + k]) for k, name in enumerate(problem.released)})
    at_bounds = _at_bounds(theta, problem.lo, problem.hi)
    diagnostics = _diagnostics(problem, steps, released, at_bounds, threads, clock)
    runs = steps.outputs.runs
    return DynamicResult(stage="dynamic", success=bool(swarm.success),
                         message=_message(swarm, runs, steps.outputs.entries), nit=int(swarm.nit),
                         nfev=int(swarm.nfev), params=values, uncertainty=steps.covariance.uncertainty,
                         intervals=steps.covariance.intervals, poorly_determined=steps.covariance.flags,
                         diagnostics=diagnostics, artifacts=steps.outputs.artifacts, optimiser=swarm_optimiser(swarm),
                         friction=friction, pso=swarm, released=problem.released, runs=runs,
                         runs_used=tuple(r.file for r in problem.runs),
                         bounds={name: (float(b[0]), float(b[1])) for name, b in zip(problem.names, problem.bounds)},
                         at_bounds=tuple(at_bounds), noise_std_V={r.file: r.noise_std_V for r in runs
                                                                  if r.kind == "presliding"},
                         joint_cost=steps.fit.cost)


def fit_dynamic(runs: Run | Sequence[Run], base: StageBase | Params = StageBase(), *,
                settings: DynamicSettings = DynamicSettings(), known: KnownParameters = NO_KNOWN,
                rng: StageRng = None, progress: StageProgress = None) -> DynamicResult:
    """Fit sigma0, sigma1 and a3_dyn (eq. 38) jointly on every dynamic and presliding run.

    Parameters
    ----------
    runs
        The campaign's ``dynamic`` (open loop: t s, u V, x mm) and ``presliding`` runs
        (closed loop: also r mm and the controller), or one run.
    base
        `StageBase` (a `Params` is read as ``StageBase(params=base)``). ``params``: everything
        identified before: ``motor`` (K, offset), ``ripple``, ``friction`` (a0, a1, v0, a2, a3,
        vb; sigma0/sigma1/a3_dyn, if present, are ignored). ``std``: standard deviations of what
        the stage holds, by qualified name ("motor.K", "friction.a0", ...): propagated into the
        intervals, and the release band of a0, a1. ``encoder_resolution_mm``: mm per count of
        the campaign (the presliding replays' quantiser and the EKF); None: the smallest step of
        the presliding runs' x. ``replicate``: skip the covariance, intervals and flags (a
        bootstrap replicate does not need them). ``warm_start``: a bootstrap replicate's point
        estimate (`Params`): the swarm is skipped and the polish starts at its sigma0, sigma1,
        a3_dyn. A replicate is cheapest with the point fit's noise level fixed
        (``settings.noise_std_V``): one round, no EKF.
    settings
        `DynamicSettings` (bounds, swarms, ensemble, release, sub-steps, threads).
    known
        Fixed parameters (`identify.known`): a fixed sigma0, sigma1 or a3_dyn is held in a
        search box of relative width 1e-9 at its value (`known.hold_in_boxes`), then written
        exactly with standard deviation 0 and a zero-width interval (`known.mark_fixed`).
    rng
        Generator or int seed (None: ``default_rng(0)``): the swarm, the ensembles' common
        random numbers and the weights' independent records all draw from it.
    progress
        Optional ``progress(iterations_done, max_iter)`` after each swarm iteration.

    Returns
    -------
    DynamicResult
        With ``intervals`` (0.95, delta method), ``uncertainty`` (their standard deviations)
        and ``poorly_determined`` (module docstring); each run's outcome, the box and J in
        its typed fields (``runs``, ``bounds``, ``joint_cost``, ...); ``warnings`` the stage's
        own (`warnings.stage_warnings`: stage_failed, on_bound, poorly_determined).

    Raises
    ------
    InvalidSetting
        ``settings`` is not a `DynamicSettings` (a StageError naming ``fit_dynamic`` and the argument).
    KnownParameterError
        A fixed sigma0, sigma1 or a3_dyn outside the parameter's range.
    StageError
        ``base`` lacks the rigid or static results, a run is unusable, the a3_dyn range is
        empty, or no particle produced a finite cost.
    """
    clock = _Clock()
    problem = _setup(runs, stage_base(base, "dynamic"), settings, known, rng, progress)
    clock.tick("prep")
    with numba_threads(settings.threads) as threads:
        screened = _screen(problem, clock)
        clock.tick("swarm")
        refined = _rounds(problem, screened, clock)
        fit = _consistency(problem, refined)
        clock.tick("consistency")
        sensitivity, insensitive = _sensitivity(problem, fit)
        clock.tick("sensitivity")
        covariance = _covariance(problem, fit, refined.spreads)
        clock.tick("covariance")
        outputs = _outputs(problem, screened, refined, fit)
        clock.tick("artifacts")
    steps = _Steps(screened, refined, fit, sensitivity, insensitive, covariance, outputs)
    result = mark_fixed(_result(problem, steps, threads, clock), known)
    return replace(result, warnings=stage_warnings("dynamic", success=result.success, message=result.message,
                                                   params=result.params, bounds=result.bounds,
                                                   at_bounds=result.at_bounds,
                                                   poorly_determined=result.poorly_determined))
