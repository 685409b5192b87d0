"""Static friction stage (dissertation section 2.5.3, eq. 32 and 37 as settled in model.md).

Each ``static`` run holds the axis at a constant commanded speed under closed loop. In its
steady state the mean control balances the friction (eq. 32), once the force ripple is
taken out (eq. 16-17) and any constant offset (rigid stage) subtracted::

    F_i = mean(u - f_r(x, u)) - offset      over whole ripple periods of the steady window
    v_i = least-squares slope of x over t   in the same window

The points (v_i, F_i) are the static speed-friction map. It is fitted with the steady-state
LuGre friction of model.md (eq. 37 for |v| >= vb)::

    F_ss(v) = sign(v) g(v) + a2 v - a3 s(v),   g(v) = a0 + a1 exp(-(v/v0)^2),
    s(v) = clip(-v/vb, 0, 1)

by minimising g_static = sum_i (F_ss(v_i) - F_i)^2 (V^2) with the particle swarm of eq. 34-36
over (a0, a1, v0, a2, a3), all >= 0 and v0 > 0, followed by a bounded local least-squares
polish from the swarm's optimum (the way ``differential_evolution`` polishes).

Search box, derived from the map (F_max = max |F_i|, v_min / v_max = min / max |v_i|):

    a0 in [0, F_max]            a Coulomb level cannot exceed the largest friction seen
    a1 in [0, 3 F_max]          g(v_min) >= a1 exp(-1) whenever v0 >= v_min, so an
                                observable Stribeck excess is below e F_max
    v0 in [0.1 v_min, 2 v_max]  below 0.1 v_min the Stribeck term is invisible in the data
    a2 in [0, 2 F_max / v_max]  a2 v_max <= F_max, with a factor 2 of margin
    a3 in [0, F_max]            a3 = |F(v<0)| - g - a2 |v| <= F_max
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from ..errors import StageError
from ..model import friction as _friction
from ..model.params import FrictionParams, Params, RippleParams
from ..model.registry import parameters_of
from ..schema import names
from ..units import VB_DEFAULT_MM_S
from . import pso as _pso
from ._settings import check_bool, check_float, check_int, check_type
from ._steady import SteadySettings, SteadyWindow, find_steady_window, mean_over_periods
from .pso import SwarmSettings
from .result import StageResult, swarm_optimiser

if TYPE_CHECKING:
    from ..campaign.model import Run

#: Parameter order of the fit vector: the static stage's parameters of the registry.
PARAM_NAMES = tuple(p.name for p in parameters_of("static"))


@dataclass(frozen=True)
class StaticSettings:
    """Settings of the static stage.

    steady: how the steady window of each run is found (`SteadySettings`).
    swarm: the particle swarm (`SwarmSettings`, eq. 34-36; 20 particles and 200 iterations
        in the dissertation).
    polish: refine the swarm's optimum with bounded least squares (trust-region reflective).
    period_mm: spatial period over which to average when no ripple model is given (mm);
        with a ripple model its period is used.
    offset_V: constant disturbance (V, rigid stage) subtracted from every map point.
    vb_mm_s: width of the asymmetry ramp s(v), mm/s (chosen, not fitted).
    min_runs: fewest usable static runs (with both signs of speed) the fit accepts.
    curve_points: points of the fitted curve in the artifacts.
    """

    steady: SteadySettings = SteadySettings()
    swarm: SwarmSettings = SwarmSettings()
    polish: bool = True
    period_mm: float | None = None
    offset_V: float = 0.0
    vb_mm_s: float = VB_DEFAULT_MM_S
    min_runs: int = 4
    curve_points: int = 401

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_type(owner, "steady", self.steady, SteadySettings)
        check_type(owner, "swarm", self.swarm, SwarmSettings)
        check_bool(owner, "polish", self.polish)
        if self.period_mm is not None:
            check_float(owner, "period_mm", self.period_mm, minimum=0.0, strict_minimum=True)
        check_float(owner, "offset_V", self.offset_V)
        check_float(owner, "vb_mm_s", self.vb_mm_s, minimum=0.0, strict_minimum=True)
        check_int(owner, "min_runs", self.min_runs, minimum=2)
        check_int(owner, "curve_points", self.curve_points, minimum=2)


@dataclass(frozen=True)
class StaticPoint:
    """One point of the static map: the steady part of one static run.

    speed_mm_s: measured (encoder) speed. friction_V: mean ripple-compensated control minus
    offset. commanded_speed_mm_s: ``Run.speed`` (None if absent). n_periods: whole ripple
    periods averaged over (0: the whole window was used). n_averaged: samples averaged.
    """

    file: str
    label: str | None
    commanded_speed_mm_s: float | None
    speed_mm_s: float
    friction_V: float
    window: SteadyWindow
    n_periods: int
    n_averaged: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the window as its own dict)."""
        return {"file": self.file, "label": self.label,
                "commanded_speed_mm_s": self.commanded_speed_mm_s, "speed_mm_s": self.speed_mm_s,
                "friction_V": self.friction_V, "n_periods": self.n_periods,
                "n_averaged": self.n_averaged, "window": self.window.to_dict()}


@dataclass(frozen=True, eq=False, kw_only=True)
class StaticResult(StageResult):
    """Static friction parameters (Table 3 of the dissertation) and how they were found.

    params: a0, a1 (V), v0 (mm/s), a2 (V s/mm), a3 (V). uncertainty: their standard
    deviations from the least-squares Jacobian at the optimum (None where the map has no
    more points than parameters). friction: the static part of the LuGre set (sigma0,
    sigma1, a3_dyn left to the dynamic stage; vb the chosen ramp width). map_points: the
    map, one `StaticPoint` per usable run. pso: the swarm's own result (before the polish).
    """

    friction: FrictionParams
    map_points: tuple[StaticPoint, ...]
    pso: _pso.PSOResult

    @property
    def x(self) -> np.ndarray:
        """(a0, a1, v0, a2, a3) as an array."""
        return np.array([self.params[n] for n in PARAM_NAMES])

    def steady_state(self, v_mm_s: np.ndarray) -> np.ndarray:
        """F_ss(v), V (eq. 37 for |v| >= vb)."""
        return self.friction.steady_state(v_mm_s)

    def apply(self, params: Params) -> Params:
        """``params`` with the static friction (any dynamic parameters dropped)."""
        return params.with_(friction=self.friction)


# --- the model, vectorised over a swarm -------------------------------------------------------

def steady_state_friction(theta: np.ndarray, v_mm_s: np.ndarray, vb_mm_s: float = VB_DEFAULT_MM_S) -> np.ndarray:
    """F_ss(v) (V) for parameter rows ``theta`` (m, 5) = (a0, a1, v0, a2, a3) at speeds v (n,).

    Returns (m, n); a 1-D ``theta`` gives (n,). The formula is `model.friction.steady_state_friction`
    (as `FrictionParams.steady_state`), broadcast over the rows.
    """
    th = np.asarray(theta, dtype=float)
    one = th.ndim == 1
    th = np.atleast_2d(th)
    v = np.asarray(v_mm_s, dtype=float)[None, :]
    a0, a1, v0, a2, a3 = (th[:, i:i + 1] for i in range(5))
    out = _friction.steady_state_friction(a0, a1, v0, a2, a3, v, vb_mm_s)
    return out[0] if one else out


def steady_state_jacobian(theta: np.ndarray, v_mm_s: np.ndarray, vb_mm_s: float = VB_DEFAULT_MM_S) -> np.ndarray:
    """dF_ss/d(a0, a1, v0, a2, a3) at speeds v: (n, 5)."""
    a0, a1, v0, a2, a3 = (float(c) for c in theta)
    v = np.asarray(v_mm_s, dtype=float)
    sg = np.sign(v)
    e = np.exp(-(v / v0) ** 2)
    return np.column_stack([sg, sg * e, sg * a1 * e * 2.0 * v ** 2 / v0 ** 3, v,
                            -np.clip(-v / vb_mm_s, 0.0, 1.0)])


@dataclass(frozen=True, eq=False)
class StaticObjective:
    """g_static (V^2) of eq. 32 for a swarm: positions (m, 5) -> sum of squared residuals (m,).

    A plain picklable object (module-level class over arrays), so it can also be handed to
    process pools (``differential_evolution(workers=...)``) and to other optimisers.
    """

    speed_mm_s: np.ndarray
    friction_V: np.ndarray
    vb_mm_s: float = VB_DEFAULT_MM_S

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        pos = np.asarray(positions, dtype=float)
        one = pos.ndim == 1
        model = steady_state_friction(np.atleast_2d(pos), self.speed_mm_s, self.vb_mm_s)
        cost = np.sum((model - self.friction_V[None, :]) ** 2, axis=1)
        return cost[0] if one else cost

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        """F_ss(v_i) - F_i, V."""
        return steady_state_friction(theta, self.speed_mm_s, self.vb_mm_s) - self.friction_V

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """d(residuals)/d(a0, a1, v0, a2, a3) at ``theta``: (n_points, 5)."""
        return steady_state_jacobian(theta, self.speed_mm_s, self.vb_mm_s)


def search_bounds(speed_mm_s: np.ndarray, friction_V: np.ndarray) -> list[tuple[float, float]]:
    """The PSO box over (a0, a1, v0, a2, a3) derived from the map (module docstring)."""
    f_max = float(np.max(np.abs(friction_V)))
    if not f_max > 0:
        raise StageError("static map is zero everywhere: no friction to fit")
    av = np.abs(speed_mm_s)
    v_min, v_max = float(av.min()), float(av.max())
    return [(0.0, f_max), (0.0, 3.0 * f_max), (0.1 * v_min, 2.0 * v_max),
            (0.0, 2.0 * f_max / v_max), (0.0, f_max)]


# --- the map ----------------------------------------------------------------------------------

def map_point(run: Run, *, ripple: RippleParams | None, settings: StaticSettings) -> StaticPoint:
    """One map point from one static run (steady window, encoder speed, period mean)."""
    name = run.label or run.file or "static run"
    window = find_steady_window(run.t, run.x, settings.steady, name=name)
    u = np.asarray(run.u, dtype=float)
    x = np.asarray(run.x, dtype=float)
    compensated = u - ripple.force(x, u) if ripple is not None else u
    period = ripple.period if ripple is not None else settings.period_mm
    mean, n_periods, sl = mean_over_periods(compensated, x, window, period)
    commanded = None if run.speed is None else float(run.speed)
    return StaticPoint(file=run.file, label=run.label, commanded_speed_mm_s=commanded,
                       speed_mm_s=window.speed_mm_s, friction_V=mean - settings.offset_V,
                       window=window, n_periods=n_periods, n_averaged=int(sl.stop - sl.start))


# --- the stage --------------------------------------------------------------------------------

def fit_static(runs: Sequence[Run], *, ripple: RippleParams | None = None,
               settings: StaticSettings = StaticSettings(),
               rng: np.random.Generator | int,
               progress: Callable[[int, int], Any] | None = None) -> StaticResult:
    """Fit a0, a1, v0, a2, a3 of F_ss (eq. 37) to the static map of the ``static`` runs (eq. 32).

    Parameters
    ----------
    runs
        Campaign runs; those of kind ``static`` are used (others ignored). Each is a constant
        commanded speed under closed loop (``Run.speed`` mm/s, optional).
    ripple
        Identified force ripple (eq. 16-17) taken out of the control before averaging; None
        averages the raw control (over whole periods of ``settings.period_mm`` if set).
    settings
        `StaticSettings`.
    rng
        Generator or int seed for the swarm.
    progress
        Optional ``progress(iterations_done, max_iter)`` after each swarm iteration (a progress bar).

    Raises
    ------
    StageError
        Fewer than ``settings.min_runs`` usable static runs, or not both signs of speed.
        Runs whose steady window cannot be found are skipped and listed in
        ``diagnostics["skipped_runs"]``; the error message names them too.
    """
    if not isinstance(settings, StaticSettings):
        raise StageError(f"settings must be a StaticSettings, got {type(settings).__name__}")
    try:
        generator, _ = _pso.as_generator(rng)
    except ValueError as exc:
        raise StageError(f"static stage: {exc}") from None
    static_runs = [r for r in runs if getattr(r, "kind", None) == "static"]
    points: list[StaticPoint] = []
    skipped: list[dict[str, str]] = []
    for run in static_runs:
        try:
            points.append(map_point(run, ripple=ripple, settings=settings))
        except StageError as exc:
            skipped.append({"file": run.file, "reason": str(exc)})
    n_pos = sum(p.speed_mm_s > 0 for p in points)
    n_neg = sum(p.speed_mm_s < 0 for p in points)
    if len(points) < settings.min_runs or n_pos == 0 or n_neg == 0:
        detail = f"; skipped: {'; '.join(s['reason'] for s in skipped)}" if skipped else ""
        raise StageError(f"static stage needs at least {settings.min_runs} usable 'static' runs with "
                         f"both positive and negative speeds; got {len(points)} ({n_pos} positive, "
                         f"{n_neg} negative) of {len(static_runs)} static runs{detail}")

    speed = np.array([p.speed_mm_s for p in points])
    friction = np.array([p.friction_V for p in points])
    objective = StaticObjective(speed, friction, settings.vb_mm_s)
    bounds = search_bounds(speed, friction)

    def report(state: _pso.SwarmState) -> None:
        if progress is not None:
            progress(state.iteration, settings.swarm.max_iter)

    swarm = _pso.minimize_pso(objective, bounds, **settings.swarm.kwargs(), rng=generator,
                              callback=report)
    if not math.isfinite(swarm.fun):
        raise StageError(f"static stage: the swarm found no finite cost ({swarm.message})")

    theta = swarm.x.copy()
    polish_info: dict[str, Any] = {"polish": bool(settings.polish)}
    polish_ok, polish_nfev = True, 0
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    if settings.polish:
        ls = least_squares(objective.residuals, theta, jac=objective.jacobian, bounds=(lo, hi),
                           method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        polished_cost = float(np.sum(ls.fun ** 2))
        polish_info.update({"polish_message": str(ls.message), "polish_nfev": int(ls.nfev),
                            "polished_cost_V2": polished_cost})
        if polished_cost <= swarm.fun:
            theta = np.clip(ls.x, lo, hi)
        polish_info["polish_improved"] = bool(polished_cost < swarm.fun)
        polish_ok, polish_nfev = bool(ls.success), int(ls.nfev)

    residuals = objective.residuals(theta)
    cost = float(np.sum(residuals ** 2))
    uncertainty = _uncertainty(objective.jacobian(theta), cost, len(points))
    at_bound = [name for name, value, a, b in zip(PARAM_NAMES, theta, lo, hi)
                if np.isclose(value, a, rtol=0, atol=1e-9 * max(b - a, 1e-300))
                or np.isclose(value, b, rtol=0, atol=1e-9 * max(b - a, 1e-300))]

    warnings = []
    for p in points:
        c = p.commanded_speed_mm_s
        if c is not None and abs(p.speed_mm_s - c) > 0.1 * abs(c):
            warnings.append(f"{p.file}: measured speed {p.speed_mm_s:.4g} mm/s differs from the "
                            f"commanded {c:.4g} mm/s by more than 10%")

    v_max = float(np.max(np.abs(speed)))
    curve_v = np.linspace(-1.05 * v_max, 1.05 * v_max, settings.curve_points)
    curve_f = steady_state_friction(theta, curve_v, settings.vb_mm_s)
    order = np.argsort(speed)

    diagnostics = {
        "residual_rms_V": float(math.sqrt(cost / len(points))),
        "residual_max_V": float(np.max(np.abs(residuals))),
        "cost_V2": cost,
        "n_points": len(points),
        "n_positive": int(n_pos),
        "n_negative": int(n_neg),
        "n_static_runs": len(static_runs),
        "bounds": {n: [float(a), float(b)] for n, (a, b) in zip(PARAM_NAMES, bounds)},
        "at_bounds": at_bound,
        "pso_fun_V2": float(swarm.fun),
        "pso_x": {n: float(v) for n, v in zip(PARAM_NAMES, swarm.x)},
        "pso_nit": int(swarm.nit),
        "pso_nfev": int(swarm.nfev),
        "pso_message": swarm.message,
        **polish_info,
        "ripple_compensated": ripple is not None,
        "offset_V": float(settings.offset_V),
        "vb_mm_s": float(settings.vb_mm_s),
        "map": [p.to_dict() for p in points],
        "skipped_runs": skipped,
        "warnings": warnings,
    }
    artifacts = {
        names.STATIC_SPEED: speed[order],
        names.STATIC_FRICTION: friction[order],
        names.STATIC_RESIDUAL: residuals[order],
        names.STATIC_CURVE_SPEED: curve_v,
        names.STATIC_CURVE_FRICTION: curve_f,
        names.STATIC_PSO_HISTORY: swarm.history.copy(),
    }
    values = {n: float(c) for n, c in zip(PARAM_NAMES, theta)}
    success = bool(swarm.success and polish_ok)
    message = f"swarm: {swarm.message}"
    if settings.polish:
        message += f"; polish: {polish_info['polish_message'].rstrip('.')}"
    message += f"; residual RMS {diagnostics['residual_rms_V']:.3g} V over {len(points)} map points"
    return StaticResult(stage="static", success=success, message=message, nit=int(swarm.nit),
                        nfev=int(swarm.nfev) + polish_nfev, params=values, uncertainty=uncertainty,
                        diagnostics=diagnostics, artifacts=artifacts, optimiser=swarm_optimiser(swarm),
                        friction=FrictionParams(**values, vb=float(settings.vb_mm_s)),
                        map_points=tuple(points), pso=swarm)


def _uncertainty(jac: np.ndarray, cost: float, n_points: int) -> dict[str, float | None]:
    """Standard deviations sqrt(diag(s^2 (J^T J)^-1)), s^2 = cost / (n - p), by parameter name."""
    p = jac.shape[1]
    keys = list(PARAM_NAMES)
    if n_points <= p:
        return {k: None for k in keys}
    s2 = cost / (n_points - p)
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return {k: float(v) for k, v in zip(keys, sd)}
