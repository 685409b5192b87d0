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

The offset the rigid stage could not see
-----------------------------------------
When every rigid run moves one way, the rigid stage cannot tell a constant offset from f_c: it
fixes the offset to 0 and f_c absorbs it (model.md, eq. 22). The map then sees

    u(+v) = g(v) + a2 v + offset,      -u(-v) = g(v) + a2 |v| + a3 - offset      (|v| >= vb)

so steady runs determine a0 + offset and a3 - 2 offset, not the two apart. A load larger than
a3/2 makes the negative side lighter than the positive one, which a3 >= 0 cannot express: the
fit puts a3 on its bound 0 and splits the difference in a0, 2 (offset - a3/2) wrong in each
direction (on the acceptance axis with a 0.01 V load, 2.6 fit points lost by the closed-loop
tracking replay). So when the pipeline says the offset was not identified
(``fit_static(offset_direction=...)``) and a3 ends on 0, the map is refitted with a3 free of
its sign (`apparent_offset`); if that a3' is negative, the smallest offset that explains the
map, -a3'/2, is taken out of the map points (a3 = 0, a0 = a0' + a3'/2) and put on the motor,
f_c given back what it absorbed (`StaticResult.apply`). Its standard deviation, and a0's, come
from the free fit's covariance; a3 has none, and the interval step flags the offset, a3, a3_dyn
and sigma1 (`bootstrap.asymmetry_flags`): the true offset may be larger, with a3 = 2 (offset -
the apparent one). On a map that shows no offset (a3' >= 0) nothing changes.

Static map forms and the information criterion (model.md "Static map forms")
----------------------------------------------------------------------------
``[static] map`` chooses the form of F_ss (`model.friction`, general form per direction d):

    "model"        model.md's map above (a0, a1 >= 0, v0, a2, a3): the default
    "asymmetric"   per-direction a0, a1, v0, a2 and a0_neg, a1_neg, v0_neg, a2_neg (a3 = 0)
    "generalized"  model.md's map with the Stribeck exponent delta free: exp(-|v/v0|^delta)
    "auto"         all three fitted to the same map points; the information criterion picks

In the two richer forms a1 (a1_neg) may be negative, down to -F_max: a breakaway level below
Coulomb, friction rising from low speed. g_d(0) = a0_d + a1_d must stay >= 1 % of F_max (the
bristle model divides by g), enforced by a penalty residual; delta in [0.25, 6].

The criterion (``[static] criterion``, default "bic") scores a form with k free parameters
and residual sum of squares RSS on the n map points, Gaussian errors of unknown variance:

    BIC = n ln(RSS/n) + k ln n,   AIC = n ln(RSS/n) + 2 k   (AICc = AIC + 2k(k+1)/(n-k-1))

BIC is the default because the question is which form is *true* (BIC is consistent: it
picks the true form with probability -> 1 as points are added; AIC is made for prediction
and keeps a fixed chance of an over-rich form), and a static map has 20-40 points, where
ln n = 3-3.7 per parameter guards against the richer forms fitting the noise. A richer form
must moreover beat the simplest form within ``criterion_margin`` (default 2) of the lowest
score: the form with the fewest parameters among those within the margin is chosen (a BIC
difference below 2 is "not worth more than a bare mention", Kass & Raftery 1995). The scores
of every form fitted, the choice and why are in ``diagnostics["static_map"]``.

Known parameters and priors (`identify.known`): a fixed parameter is held at its value and
left out of the swarm and the polish (standard deviation 0); a prior N(mean, std^2) adds the
residual s (value - mean) / std to the least squares, s^2 the residual variance of the fit
without the prior, so the polish is the MAP estimate and the standard deviations (from the
Jacobian with the prior's rows) reflect data and prior together. The criterion counts only
the free parameters and only the data residuals.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from ..errors import StageError
from ..model import friction as _friction
from ..model.params import FrictionParams, Params, RippleParams
from ..schema import names
from ..units import VB_DEFAULT_MM_S
from . import pso as _pso
from ._settings import check_type
from ._steady import SteadyWindow, find_steady_window, mean_over_periods
from .known import NO_KNOWN, KnownParameters
from .result import (SkippedRun, StageBase, StageProgress, StageRng, StageResult, stage_base, stage_generator,
                     swarm_optimiser)
from .static_settings import MAP_FORMS, StaticSettings
from .warnings import stage_warnings

if TYPE_CHECKING:
    from ..campaign.model import Run

#: Parameter order of the fit vector of model.md's map (the "model" form).
PARAM_NAMES = ("a0", "a1", "v0", "a2", "a3")
#: The fitted parameters of each form, in fit-vector order (registry names).
FORM_PARAMETERS = {
    "model": PARAM_NAMES,
    "asymmetric": ("a0", "a1", "v0", "a2", "a0_neg", "a1_neg", "v0_neg", "a2_neg"),
    "generalized": ("a0", "a1", "v0", "a2", "a3", "delta"),
}
#: Smallest breakaway level g_d(0) = a0_d + a1_d of the richer forms, as a fraction of F_max.
MIN_BREAKAWAY_FRACTION = 0.01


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
        """JSON-ready form: every field in field order, the window last, as its own dict."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "window"}
        return {**out, "window": self.window.to_dict()}


@dataclass(frozen=True, eq=False, kw_only=True)
class StaticResult(StageResult):
    """Static friction parameters (Table 3 of the dissertation) and how they were found.

    params: a0, a1 (V), v0 (mm/s), a2 (V s/mm), a3 (V). uncertainty: their standard
    deviations from the least-squares Jacobian at the optimum (None where the map has no
    more points than parameters). friction: the static part of the LuGre set (sigma0,
    sigma1, a3_dyn left to the dynamic stage; vb the chosen ramp width). map_points: the
    map, one `StaticPoint` per usable run. pso: the swarm's own result (before the polish).
    apparent_offset_V: the offset (V) the map showed where the rigid stage could not identify
    one (module docstring, "The offset the rigid stage could not see"), taken out of the map
    points and put on the motor by `apply`; 0 when none. offset_direction: the rigid runs'
    direction (+1, -1) that f_c absorbed it in, 0 when none.
    map_selection: the map form identified and why (`MapSelection`; ``diagnostics["static_map"]``
    when another form than model.md's was asked for or found).
    bounds: the search box (low, high) of every free parameter, registry units (a0 V, v0
    mm/s, a2 V s/mm, ...). at_bounds: the free parameters that ended on an edge of it.
    skipped_runs: the static runs left out of the map, each with its reason (`SkippedRun`).
    notes: the stage's notes (speed off its command, breakaway level <= 0), one sentence each.
    runs_used: the file of every run in the map, in map order.
    warnings: the stage's own (`warnings.stage_warnings`): stage_failed, the skipped runs,
        parameters on a bound, its notes.
    """

    friction: FrictionParams
    map_points: tuple[StaticPoint, ...]
    pso: _pso.PSOResult
    map_selection: MapSelection
    notes: tuple[str, ...]
    apparent_offset_V: float = 0.0
    offset_direction: int = 0

    @property
    def x(self) -> np.ndarray:
        """The fitted parameters of the chosen form (`FORM_PARAMETERS`; model.md: a0, a1, v0, a2, a3) as an array."""
        return np.array([self.params[n] for n in FORM_PARAMETERS[self.map_form]])

    @property
    def map_form(self) -> str:
        """The static map form identified (`MAP_FORMS`)."""
        return self.map_selection.form

    def steady_state(self, v_mm_s: np.ndarray) -> np.ndarray:
        """F_ss(v), V (eq. 37 for |v| >= vb)."""
        return self.friction.steady_state(v_mm_s)

    def apply(self, params: Params) -> Params:
        """``params`` with the static friction (any dynamic parameters dropped), and the apparent
        offset (module docstring, "The offset the rigid stage could not see") on the motor: its
        offset raised by ``apparent_offset_V`` and its f_c, which absorbed it, lowered by it in
        the rigid runs' direction (f_c reported = f_c + offset sign(v))."""
        out = params.with_(friction=self.friction)
        if self.apparent_offset_V != 0.0 and params.motor is not None:
            out = out.with_(motor=params.motor.with_offset_moved(self.apparent_offset_V, self.offset_direction))
        return out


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
    commanded = None if run.speed is None else float(run.speed)
    window = find_steady_window(run.t, run.x, settings.steady, name=name, commanded_speed=commanded)
    u = np.asarray(run.u, dtype=float)
    x = np.asarray(run.x, dtype=float)
    compensated = u - ripple.force(x, u) if ripple is not None else u
    period = ripple.period if ripple is not None else settings.period_mm
    mean, n_periods, sl = mean_over_periods(compensated, x, window, period)
    return StaticPoint(file=run.file, label=run.label, commanded_speed_mm_s=commanded,
                       speed_mm_s=window.speed_mm_s, friction_V=mean - settings.offset_V,
                       window=window, n_periods=n_periods, n_averaged=int(sl.stop - sl.start))


#: Grid of the variable-projection search of the richer forms: Stribeck velocities per decade
#: of the map's speed range (log-spaced over the v0 box) and exponents (log-spaced over the delta box).
V0_GRID_POINTS = 240
DELTA_GRID_POINTS = 48
#: The linear parameters of each direction of the richer forms (eq. 37 is linear in them at
#: fixed v0 and delta), and the nonlinear ones.
_LINEAR = ("a0", "a1", "a2", "a3")


def _projected_search(speed: np.ndarray, friction: np.ndarray, vb_mm_s: float, names_: Sequence[str],
                      fixed: Mapping[str, float], box: Mapping[str, tuple[float, float]],
                      suffix: str = "") -> tuple[dict[str, float], float, int]:
    """Variable projection over one direction's (or a symmetric form's) map points.

    ``names_``: the parameters in play (a0, a1, v0, a2[, a3][, delta], each with ``suffix``).
    For every v0 (and delta) of a log-spaced grid the linear parameters (a0, a1, a2, a3) come
    from least squares in closed form (fixed ones moved to the right-hand side); the grid
    point with the smallest residual wins. Returns (values by name, its cost V^2, grid size).
    """
    name = lambda base: base + suffix  # noqa: E731
    v = np.asarray(speed, dtype=float)
    sg = np.sign(v)
    ramp = np.clip(-v / vb_mm_s, 0.0, 1.0)
    v0_lo, v0_hi = box[name("v0")]
    v0s = (np.array([fixed[name("v0")]]) if name("v0") in fixed
           else np.geomspace(v0_lo, v0_hi, V0_GRID_POINTS))
    if "delta" in names_:
        d_lo, d_hi = box["delta"]
        deltas = (np.array([fixed["delta"]]) if "delta" in fixed
                  else np.geomspace(d_lo, d_hi, DELTA_GRID_POINTS))
    else:
        deltas = np.array([_friction.DELTA_MODEL])
    q = np.abs(v)[None, None, :] / v0s[None, :, None]
    e = np.exp(-q ** deltas[:, None, None])  # (D, G, n)
    shape = e.shape
    cols = {"a0": np.broadcast_to(sg, shape), "a1": sg * e, "a2": np.broadcast_to(v, shape),
            "a3": np.broadcast_to(-ramp, shape)}
    linear = [b for b in _LINEAR if name(b) in names_ or (b == "a3" and "a3" in names_)]
    key = lambda b: "a3" if b == "a3" else name(b)  # noqa: E731
    rhs = np.broadcast_to(friction, shape).copy()
    free_linear = []
    for b in linear:
        if key(b) in fixed:
            rhs -= fixed[key(b)] * cols[b]
        else:
            free_linear.append(b)
    # the sign constraints of the box (a0, a2, a3 >= 0; a1 too where its box starts at 0), exactly:
    # every subset of them held at 0 is solved, and each grid point keeps its best feasible one
    nonneg = [b for b in free_linear if box.get(key(b), (0.0, 0.0))[0] >= 0.0]
    best_cost = np.full(shape[:2], np.inf)
    beta = np.zeros(shape[:2] + (len(free_linear),))
    for dropped in itertools.product((False, True), repeat=len(nonneg)):
        zero = {b for b, drop in zip(nonneg, dropped) if drop}
        kept = [b for b in free_linear if b not in zero]
        if kept:
            X = np.stack([cols[b] for b in kept], axis=-1)  # (D, G, n, p)
            xtx = np.einsum("dgnp,dgnq->dgpq", X, X)
            xty = np.einsum("dgnp,dgn->dgp", X, rhs)
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                coef = (np.linalg.pinv(xtx, hermitian=True) @ xty[..., None])[..., 0]
            resid = rhs - np.einsum("dgnp,dgp->dgn", X, coef)
        else:
            coef = np.zeros(shape[:2] + (0,))
            resid = rhs
        cost_here = np.sum(resid ** 2, axis=-1)
        feasible = np.ones(shape[:2], dtype=bool)
        for i, b in enumerate(kept):
            if b in nonneg:
                feasible &= coef[..., i] >= 0.0
        better = feasible & (cost_here < best_cost)
        best_cost = np.where(better, cost_here, best_cost)
        full = np.zeros(shape[:2] + (len(free_linear),))
        for i, b in enumerate(kept):
            full[..., free_linear.index(b)] = coef[..., i]
        beta = np.where(better[..., None], full, beta)
    cost = best_cost
    d, g = np.unravel_index(int(np.argmin(cost)), cost.shape)
    values = {key(b): float(beta[d, g, i]) for i, b in enumerate(free_linear)}
    values.update({k: v for k, v in fixed.items() if k in names_})
    values[name("v0")] = float(v0s[g])
    if "delta" in names_:
        values["delta"] = float(deltas[d])
    return values, float(cost[d, g]), int(cost.size)


def _projected_start(objective: MapObjective, box: Mapping[str, tuple[float, float]]) -> tuple[Any, np.ndarray]:
    """The richer forms' global search (variable projection, `_projected_search`), as a `PSOResult`.

    asymmetric: one search per direction on that direction's points; generalized: one over
    every point with (v0, delta) gridded. The start is clipped into the search box; the result
    records the grid size as nfev and the joined cost as fun.
    """
    speed, friction, form = objective.speed_mm_s, objective.friction_V, objective.form
    fixed = dict(objective.held)
    values: dict[str, float] = {}
    n_grid = 0
    if form == "asymmetric":
        for suffix, mask in (("", speed >= 0), ("_neg", speed < 0)):
            names_ = tuple(n + suffix for n in ("a0", "a1", "v0", "a2"))
            found, _, size = _projected_search(speed[mask], friction[mask], objective.vb_mm_s, names_,
                                               {k: v for k, v in fixed.items() if k in names_}, box, suffix)
            values.update(found)
            n_grid += size
    else:
        values, _, n_grid = _projected_search(speed, friction, objective.vb_mm_s, FORM_PARAMETERS[form],
                                              fixed, box)
    theta = np.array([np.clip(values[n], box[n][0], box[n][1]) for n in objective.free])
    fun = float(objective(theta))
    result = _pso.PSOResult(x=theta.copy(), fun=fun, success=bool(math.isfinite(fun)),
                            message=(f"variable projection: {n_grid} grid points of the Stribeck velocity"
                                     + (" and exponent" if form == "generalized" else "")
                                     + ", the linear terms by least squares at each"),
                            nfev=n_grid, nit=1, history=np.array([fun]),
                            settings={"method": "variable projection", "v0_grid_points": V0_GRID_POINTS,
                                      "delta_grid_points": DELTA_GRID_POINTS if form == "generalized" else 0})
    return result, theta


# --- the stage --------------------------------------------------------------------------------

# --- the richer map forms ---------------------------------------------------------------------

def form_values(form: str, theta_columns: Mapping[str, Any]) -> dict[str, Any]:
    """The arguments of `model.friction.steady_state_friction` for ``form`` from named values.

    ``theta_columns``: name -> value (scalars or (m, 1) columns) of every parameter of the
    form; a3 is 0 where the form has none; the general map's names missing from the form
    stay None (model.md's).
    """
    args: dict[str, Any] = {name: theta_columns[name] for name in ("a0", "a1", "v0", "a2")}
    args["a3"] = theta_columns.get("a3", 0.0)
    for name in _friction.GENERAL_NAMES:
        args[name] = theta_columns.get(name)
    return args


def form_friction(form: str, values: Mapping[str, Any], v_mm_s: np.ndarray,
                  vb_mm_s: float = VB_DEFAULT_MM_S) -> np.ndarray:
    """F_ss(v), V, of map ``form`` with parameters ``values`` (name -> value) at speeds v (mm/s)."""
    args = form_values(form, values)
    general = {name: args.pop(name) for name in _friction.GENERAL_NAMES}
    return _friction.steady_state_friction(args["a0"], args["a1"], args["v0"], args["a2"], args["a3"],
                                           np.asarray(v_mm_s, dtype=float), vb_mm_s, **general)


def form_bounds(form: str, speed_mm_s: np.ndarray, friction_V: np.ndarray) -> dict[str, tuple[float, float]]:
    """The search box of ``form`` by parameter name (module docstring)."""
    model = dict(zip(PARAM_NAMES, search_bounds(speed_mm_s, friction_V)))
    if form == "model":
        return model
    f_max = float(np.max(np.abs(friction_V)))
    rich = {**model, "a1": (-f_max, 3.0 * f_max), "delta": (0.25, 6.0)}
    for name in ("a0", "a1", "v0", "a2"):
        rich[f"{name}_neg"] = rich[name]
    return {name: rich[name] for name in FORM_PARAMETERS[form]}


@dataclass(frozen=True, eq=False)
class MapObjective:
    """g_static (V^2) of eq. 32 for any map form, with fixed parameters held and priors as residuals.

    positions (m, k) over the ``free`` parameters -> cost (m,). The residual vector is the
    map residuals F_ss(v_i) - F_i (V), then the richer forms' breakaway penalty
    (``penalty_weight`` times how far g_d(0) falls below `MIN_BREAKAWAY_FRACTION` F_max), then
    one row ``prior_scale (value - mean) / std`` per prior. A plain picklable object (module-level
    class over arrays), so it can also be handed to process pools (``differential_evolution(
    workers=...)``) and to other optimisers.

    analytic_jacobian: the closed-form dF_ss/d(a0, a1, v0, a2, a3) (`steady_state_jacobian`)
    instead of central differences; model.md's map only, every parameter free and no prior.
    The stage's swarm-fitted model.md map uses it.
    """

    form: str
    speed_mm_s: np.ndarray
    friction_V: np.ndarray
    vb_mm_s: float
    free: tuple[str, ...]
    held: Mapping[str, float]
    priors: tuple[tuple[str, float, float], ...] = ()  # (name, mean, std)
    prior_scale: float = 0.0  # V: the residual standard deviation s
    penalty_weight: float = 1e3
    analytic_jacobian: bool = False

    def __post_init__(self) -> None:
        if self.analytic_jacobian and (self.form != "model" or tuple(self.free) != PARAM_NAMES or self.priors):
            raise StageError(f"MapObjective: analytic_jacobian needs the 'model' map with every parameter of "
                             f"{PARAM_NAMES} free and no prior, got form {self.form!r}, free {tuple(self.free)}")

    def _named(self, pos: np.ndarray) -> dict[str, Any]:
        cols = {name: pos[:, i:i + 1] for i, name in enumerate(self.free)}
        cols.update({name: float(value) for name, value in self.held.items()})
        return cols

    def residual_rows(self, positions: np.ndarray) -> np.ndarray:
        """Every residual for each position row: (m, n_points + penalties + priors)."""
        pos = np.atleast_2d(np.asarray(positions, dtype=float))
        named = self._named(pos)
        parts = [form_friction(self.form, named, self.speed_mm_s[None, :], self.vb_mm_s)
                 - self.friction_V[None, :]]
        if self.form != "model":
            floor = MIN_BREAKAWAY_FRACTION * float(np.max(np.abs(self.friction_V)))
            pairs = [("a0", "a1")] + ([("a0_neg", "a1_neg")] if self.form == "asymmetric" else [])
            for a0, a1 in pairs:
                breakaway = np.broadcast_to(named[a0] + named[a1], (pos.shape[0], 1))
                parts.append(self.penalty_weight * np.maximum(0.0, floor - breakaway))
        for name, mean, std in self.priors:
            value = np.broadcast_to(named[name], (pos.shape[0], 1))
            parts.append(self.prior_scale * (value - mean) / std)
        return np.concatenate(parts, axis=1)

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        pos = np.asarray(positions, dtype=float)
        cost = np.sum(self.residual_rows(pos) ** 2, axis=1)
        return cost[0] if pos.ndim == 1 else cost

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        """The residual vector at one position (V)."""
        return self.residual_rows(np.asarray(theta, dtype=float)[None, :])[0]

    def data_residuals(self, theta: np.ndarray) -> np.ndarray:
        """F_ss(v_i) - F_i, V: the map residuals only."""
        return self.residuals(theta)[:self.speed_mm_s.size]

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """d(residuals)/d(free parameters), (n_residuals, k): closed form with ``analytic_jacobian``,
        else by central differences."""
        if self.analytic_jacobian:
            return steady_state_jacobian(theta, self.speed_mm_s, self.vb_mm_s)
        th = np.asarray(theta, dtype=float)
        k = th.size
        step = 1e-6 * np.maximum(np.abs(th), 1e-3)
        rows = np.concatenate([th[None, :] + np.diag(step), th[None, :] - np.diag(step)])
        r = self.residual_rows(rows)
        return ((r[:k] - r[k:]) / (2.0 * step[:, None])).T


@dataclass(frozen=True)
class FormFit:
    """One map form fitted to the map points: its parameters, costs and information criteria.

    values: every parameter of the form (fixed ones included), registry units. free: the
    fitted ones. rss_V2: sum of squared map residuals (V^2). aic, aicc, bic: the criteria
    (module docstring; aicc None when n <= k + 1).
    """

    form: str
    values: Mapping[str, float]
    free: tuple[str, ...]
    fixed: Mapping[str, float]
    rss_V2: float
    n_points: int
    aic: float
    aicc: float | None
    bic: float
    theta: np.ndarray
    bounds: tuple[tuple[float, float], ...]
    objective: MapObjective
    swarm: _pso.PSOResult
    polish_info: Mapping[str, Any]
    polish_ok: bool
    polish_nfev: int

    @property
    def k(self) -> int:
        """Free parameters."""
        return len(self.free)

    def score(self, criterion: str) -> float:
        """The criterion's value ("bic" or "aic")."""
        return self.bic if criterion == "bic" else self.aic

    def scores(self) -> dict[str, Any]:
        """JSON-ready: k, rss_V2, aic, aicc, bic."""
        return {"k": self.k, "rss_V2": float(self.rss_V2), "aic": float(self.aic),
                "aicc": None if self.aicc is None else float(self.aicc), "bic": float(self.bic)}


def information_criteria(rss_V2: float, n_points: int, k: int, f_max_V: float) -> tuple[float, float | None, float]:
    """(AIC, AICc, BIC) of a least-squares fit with Gaussian errors of unknown variance (module docstring).

    RSS is floored at n (1e-12 F_max)^2, so an exact fit scores finitely.
    """
    n = n_points
    rss = max(float(rss_V2), n * (1e-12 * f_max_V) ** 2, 1e-300)
    base = n * math.log(rss / n)
    aic = base + 2 * k
    aicc = aic + 2 * k * (k + 1) / (n - k - 1) if n > k + 1 else None
    return aic, aicc, base + k * math.log(n)


def _fit_form(form: str, speed: np.ndarray, friction: np.ndarray, settings: StaticSettings,
              generator: np.random.Generator, known: KnownParameters,
              report: Callable[[_pso.SwarmState], None]) -> FormFit:
    """Swarm, polish (and the prior's MAP polish) of one map form on the map points."""
    names_ = FORM_PARAMETERS[form]
    fixed = {n: float(v) for n, v in known.fixed.items() if n in names_}
    priors = {n: p for n, p in known.priors.items() if n in names_}
    free = tuple(n for n in names_ if n not in fixed)
    box = form_bounds(form, speed, friction)
    projected = form != "model" or settings.map == "auto"
    # model.md's map fitted by the swarm with every parameter free: the closed-form Jacobian
    analytic = form == "model" and not fixed and not priors and not projected
    objective = MapObjective(form, speed, friction, float(settings.vb_mm_s), free, fixed, analytic_jacobian=analytic)
    bounds = [box[n] for n in free]
    if not free:
        raise StageError(f"static stage: every parameter of the {form!r} map is fixed "
                         f"({', '.join(sorted(fixed))}); nothing to fit")
    if projected:
        # linear in a0, a1, a2, a3 at fixed v0, delta: a grid search over those, the rest exact. Every
        # candidate of "auto" (model.md's map too) is searched the same way, so none loses by its optimiser.
        swarm, theta = _projected_start(objective, box)
    else:
        swarm = _pso.minimize_pso(objective, bounds, **settings.swarm.kwargs(), rng=generator, callback=report)
        theta = swarm.x.copy()
    if not math.isfinite(swarm.fun):
        raise StageError(f"static stage: the swarm found no finite cost ({swarm.message})")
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
    n = speed.size
    if priors:
        # the MAP polish: the prior's rows weighted by the residual scale of the data-only fit
        rss0 = float(np.sum(objective.data_residuals(theta) ** 2))
        scale = math.sqrt(rss0 / (n - len(free))) if n > len(free) else math.sqrt(rss0 / n)
        scale = max(scale, 1e-9 * float(np.max(np.abs(friction))))
        objective = MapObjective(form, speed, friction, float(settings.vb_mm_s), free, fixed,
                                 priors=tuple((nm, p.mean, p.std) for nm, p in priors.items()),
                                 prior_scale=scale)
        ls = least_squares(objective.residuals, theta, jac=objective.jacobian, bounds=(lo, hi),
                           method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        theta = np.clip(ls.x, lo, hi)
        polish_info.update({"prior_scale_V": scale, "prior_polish_message": str(ls.message)})
        polish_nfev += int(ls.nfev)
    rss = float(np.sum(objective.data_residuals(theta) ** 2))
    aic, aicc, bic = information_criteria(rss, n, len(free), float(np.max(np.abs(friction))))
    values = {name: (fixed[name] if name in fixed else float(theta[free.index(name)])) for name in names_}
    return FormFit(form=form, values=values, free=free, fixed=fixed, rss_V2=rss, n_points=n, aic=aic,
                   aicc=aicc, bic=bic, theta=theta, bounds=tuple(bounds), objective=objective, swarm=swarm,
                   polish_info=polish_info, polish_ok=polish_ok, polish_nfev=polish_nfev)


@dataclass(frozen=True)
class ApparentOffset:
    """The offset the map shows when the rigid stage could not (module docstring).

    offset_V: the smallest constant offset that explains the map with a3 >= 0 (V, > 0).
    theta: the map's free parameters with a3 = 0 and a0 lowered by it (the fit vector).
    uncertainty: standard deviations of the free parameters and of ``offset`` (V) from the
    unconstrained fit's covariance, a3's None (the map determines only offset - a3/2).
    apparent_a3_V: the unconstrained map's a3 (a3 - 2 offset, V, < 0). rss_V2: its residual
    sum of squares; rss_clipped_V2: the a3 >= 0 fit's.
    """

    offset_V: float
    theta: np.ndarray
    uncertainty: Mapping[str, float | None]
    apparent_a3_V: float
    rss_V2: float
    rss_clipped_V2: float


def apparent_offset(fit: FormFit, lo: np.ndarray, hi: np.ndarray) -> ApparentOffset | None:
    """Refit model.md's map with a3 free of its sign, when a3 sits on its bound 0 (module docstring).

    ``fit``: the chosen "model" form; lo, hi its bounds over ``fit.free``. Returns None when
    a0 or a3 is not free (fixed or given a prior), a3 is inside its box, or the map's best a3
    is not negative. Otherwise a3' < 0 is what the steady runs say of offset - a3/2 with the
    offset taken as 0: u(+v) = g + offset and -u(-v) = g + a3 - offset. The smallest offset
    with a3 >= 0 is then -a3'/2, with a0 = a0' + a3'/2.
    """
    free = fit.free
    priors = {name for name, _, _ in fit.objective.priors}
    if fit.form != "model" or "a3" not in free or "a0" not in free or {"a0", "a3"} & priors:
        return None
    i3, i0 = free.index("a3"), free.index("a0")
    span = max(hi[i3] - lo[i3], 1e-300)
    if not np.isclose(fit.theta[i3], lo[i3], rtol=0, atol=1e-9 * span) or lo[i3] != 0.0:
        return None
    lo_free = lo.copy()
    lo_free[i3] = -hi[i3]
    objective = fit.objective
    ls = least_squares(objective.residuals, fit.theta, jac=objective.jacobian, bounds=(lo_free, hi),
                       method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    theta = np.clip(ls.x, lo_free, hi)
    n = fit.n_points
    rss = float(np.sum(objective.data_residuals(theta) ** 2))
    if not theta[i3] < 0.0 or not rss < fit.rss_V2:
        return None
    offset = -0.5 * float(theta[i3])
    shifted = theta.copy()
    shifted[i0] -= offset
    shifted[i3] = 0.0
    if shifted[i0] < 0.0:
        return None  # more offset than Coulomb friction: not this explanation
    jac = np.asarray(objective.jacobian(theta))
    p = jac.shape[1]
    uncertainty: dict[str, float | None] = {name: None for name in free}
    uncertainty["offset"] = None
    if n > p:
        cov = rss / (n - p) * np.linalg.pinv(jac.T @ jac)
        # a0 = a0' + a3'/2, offset = -a3'/2: first-order propagation
        transform = np.eye(p)
        transform[i0, i3] = 0.5
        transform[i3] = 0.0
        transform[i3, i3] = -0.5
        moved = transform @ cov @ transform.T
        sd = np.sqrt(np.clip(np.diag(moved), 0.0, None))
        uncertainty = {name: float(sd[k]) for k, name in enumerate(free)}
        uncertainty["offset"] = uncertainty.pop("a3")
        uncertainty["a3"] = None
    return ApparentOffset(offset_V=offset, theta=shifted, uncertainty=uncertainty, apparent_a3_V=float(theta[i3]),
                          rss_V2=rss, rss_clipped_V2=float(fit.rss_V2))


# --- the stage --------------------------------------------------------------------------------

def fit_static(runs: Sequence[Run], base: StageBase | Params = StageBase(), *,
               settings: StaticSettings = StaticSettings(), known: KnownParameters = NO_KNOWN,
               rng: StageRng = None, progress: StageProgress = None) -> StaticResult:
    """Fit the static map F_ss (eq. 37; ``settings.map``'s form) to the map of the ``static`` runs (eq. 32).

    Parameters
    ----------
    runs
        Campaign runs; those of kind ``static`` are used (others ignored). Each is a constant
        commanded speed under closed loop (``Run.speed`` mm/s, optional).
    base
        `StageBase` (or a `Params`, read as ``StageBase(params=base)``). ``params.ripple``: the
        identified force ripple (eq. 16-17) taken out of the control before averaging; None
        averages the raw control (over whole periods of ``settings.period_mm`` if set).
        ``params.motor``: its offset (V) is ``settings.offset_V`` when that is 0 (the rigid
        stage's constant disturbance is not friction). ``offset_direction``: +1 or -1 when the
        rigid stage could not identify the offset (every rigid run moved in that direction, so
        the offset was fixed to 0 and its f_c absorbed it); 0 when the offset is known.
        Nonzero lets the map show the offset (module docstring, "The offset the rigid stage
        could not see"; `StaticResult.apparent_offset_V`).
    settings
        `StaticSettings` (``map``: the form or "auto"; ``criterion`` for "auto").
    known
        Fixed parameters and priors (`identify.known`); the static map's names are used, and a
        fixed ``vb`` (mm/s) is ``settings.vb_mm_s`` (the ramp's width is chosen, not fitted).
    rng
        Generator or int seed for the swarm; None: ``default_rng(0)``.
    progress
        Optional ``progress(iterations_done, max_iter)`` after each swarm iteration (a progress bar).

    Raises
    ------
    StageError
        Fewer than ``settings.min_runs`` usable static runs, or not both signs of speed.
        Runs whose steady window cannot be found are skipped and listed in
        ``diagnostics["skipped_runs"]`` with the reason; the error message names them too.
    """
    base = stage_base(base, "static")
    ripple, offset_direction = base.params.ripple, base.offset_direction
    generator = _checked_generator(settings, known, offset_direction, rng)
    settings = _stage_settings(settings, base.params, known)
    static_map = _static_map(runs, ripple, settings)
    speed = np.array([p.speed_mm_s for p in static_map.points])
    friction = np.array([p.friction_V for p in static_map.points])
    forms = MAP_FORMS if settings.map == "auto" else (settings.map,)
    static_known = known.for_names(set().union(*(FORM_PARAMETERS[f] for f in forms)))
    fits = _fit_forms(forms, speed, friction, settings, generator, static_known, progress)
    selection = _map_selection(fits, forms, settings, len(static_map.points))
    chosen = selection.form
    sel = _chosen_fit(fits[chosen], static_map.points, friction, offset_direction)
    residuals = sel.objective.data_residuals(sel.theta)
    cost = float(np.sum(residuals ** 2))
    uncertainty = _chosen_uncertainty(sel, cost)
    values = {n: float(sel.fit.values[n]) for n in FORM_PARAMETERS[chosen]}
    if "a3" not in values:
        values["a3"] = 0.0  # not part of the form: the negative direction has its own terms
    for name in sel.fit.fixed:
        uncertainty[name] = 0.0
    if "a3" not in uncertainty:
        uncertainty["a3"] = 0.0
    notes = _map_notes(sel.points, values, chosen)
    friction_params = FrictionParams(
        a0=values["a0"], a1=values["a1"], v0=values["v0"], a2=values["a2"], a3=values["a3"],
        vb=float(settings.vb_mm_s), **{n: values[n] for n in _friction.GENERAL_NAMES if n in values})
    bounds = {n: (float(a), float(b)) for n, (a, b) in zip(sel.fit.free, sel.fit.bounds)}
    at_bounds = _at_bounds(sel)
    diagnostics = _diagnostics(static_map, sel, selection, settings, residuals, cost, bounds, at_bounds, notes,
                               ripple, static_known, offset_direction)
    artifacts = _artifacts(speed, sel.friction_V, residuals, friction_params, sel.fit.swarm, settings)
    swarm, fit, apparent = sel.fit.swarm, sel.fit, sel.apparent
    success = bool(swarm.success and fit.polish_ok)
    message = f"swarm: {swarm.message}"
    if settings.polish:
        message += f"; polish: {fit.polish_info['polish_message'].rstrip('.')}"
    message += f"; residual RMS {diagnostics['residual_rms_V']:.3g} V over {len(sel.points)} map points"
    if "static_map" in diagnostics:
        message += f"; map {chosen} ({selection.reason})"
    if apparent is not None:
        message += (f"; apparent offset {apparent.offset_V:.3g} V (the rigid stage could not identify it; "
                    f"a3 would be {apparent.apparent_a3_V:.3g} V)")
    intervals = {n: (float(v), float(v)) for n, v in fit.fixed.items()}
    warnings = stage_warnings("static", success=success, message=message, skipped_runs=static_map.skipped,
                              params=values, bounds=bounds, at_bounds=at_bounds, notes=notes)
    nfev = sum(int(f.swarm.nfev) + f.polish_nfev for f in fits.values())
    nit = sum(int(f.swarm.nit) for f in fits.values())
    return StaticResult(stage="static", success=success, message=message, nit=nit,
                        nfev=nfev, params=values, uncertainty=uncertainty, intervals=intervals,
                        diagnostics=diagnostics, artifacts=artifacts, optimiser=swarm_optimiser(swarm),
                        friction=friction_params, map_points=tuple(sel.points), pso=swarm,
                        apparent_offset_V=0.0 if apparent is None else apparent.offset_V,
                        offset_direction=int(offset_direction) if apparent is not None else 0,
                        map_selection=selection, bounds=bounds, at_bounds=tuple(at_bounds),
                        skipped_runs=static_map.skipped, notes=tuple(notes),
                        runs_used=tuple(p.file for p in sel.points), warnings=warnings)


def _stage_settings(settings: StaticSettings, base: Params, known: KnownParameters) -> StaticSettings:
    """``settings`` with what the earlier stages and ``known`` decide: a fixed ``vb`` (mm/s) as
    ``vb_mm_s`` (the asymmetry ramp's width is chosen, not fitted), and the motor's offset (V)
    as ``offset_V`` when that is 0 (the rigid stage's constant disturbance is not friction:
    kept out of the map)."""
    if "vb" in known.fixed:
        settings = replace(settings, vb_mm_s=known.fixed["vb"])
    if base.motor is not None and settings.offset_V == 0.0:
        settings = replace(settings, offset_V=base.motor.offset)
    return settings


def _checked_generator(settings: StaticSettings, known: KnownParameters, offset_direction: int,
                       rng: np.random.Generator | int) -> np.random.Generator:
    """The arguments of `fit_static` checked (StageError naming the bad one); the swarm's generator."""
    check_type("fit_static", "settings", settings, StaticSettings)
    if not isinstance(known, KnownParameters):
        raise StageError(f"known must be a KnownParameters, got {type(known).__name__}")
    if offset_direction not in (-1, 0, 1):
        raise StageError(f"static stage: offset_direction must be -1, 0 or 1, got {offset_direction!r}")
    try:
        generator, _ = _pso.as_generator(stage_generator(rng))
    except ValueError as exc:
        raise StageError(f"static stage: {exc}") from None
    return generator


@dataclass(frozen=True)
class _StaticMap:
    """The map points of the usable static runs, the skipped runs, and the counts (speeds > 0, < 0, runs)."""

    points: list[StaticPoint]
    skipped: tuple[SkippedRun, ...]
    n_positive: int
    n_negative: int
    n_static_runs: int


def _static_map(runs: Sequence[Run], ripple: RippleParams | None, settings: StaticSettings) -> _StaticMap:
    """One map point per usable ``static`` run (eq. 32); StageError when fewer than
    ``settings.min_runs`` are usable or one sign of speed is missing (naming the skipped runs)."""
    static_runs = [r for r in runs if r.kind == "static"]
    points: list[StaticPoint] = []
    skipped: list[SkippedRun] = []
    for run in static_runs:
        try:
            points.append(map_point(run, ripple=ripple, settings=settings))
        except StageError as exc:
            skipped.append(SkippedRun(run.file, str(exc)))
    n_pos = sum(p.speed_mm_s > 0 for p in points)
    n_neg = sum(p.speed_mm_s < 0 for p in points)
    if len(points) < settings.min_runs or n_pos == 0 or n_neg == 0:
        detail = f"; skipped: {'; '.join(s.reason for s in skipped)}" if skipped else ""
        raise StageError(f"static stage needs at least {settings.min_runs} usable 'static' runs with "
                         f"both positive and negative speeds; got {len(points)} ({n_pos} positive, "
                         f"{n_neg} negative) of {len(static_runs)} static runs{detail}")
    return _StaticMap(points, tuple(skipped), int(n_pos), int(n_neg), len(static_runs))


def _fit_forms(forms: Sequence[str], speed: np.ndarray, friction: np.ndarray, settings: StaticSettings,
               generator: np.random.Generator, known: KnownParameters,
               progress: Callable[[int, int], Any] | None) -> dict[str, FormFit]:
    """Every form of ``forms`` fitted to the map (`_fit_form`), in order, from one generator;
    ``progress`` counts the swarm iterations of all of them."""
    fits: dict[str, FormFit] = {}
    for i, form in enumerate(forms):
        def report(state: _pso.SwarmState, _offset: int = i * settings.swarm.max_iter) -> None:
            if progress is not None:
                progress(_offset + state.iteration, len(forms) * settings.swarm.max_iter)
        fits[form] = _fit_form(form, speed, friction, settings, generator, known, report)
    return fits


@dataclass(frozen=True)
class MapSelection:
    """Which static map form was identified and why (module docstring, "Static map forms").

    form: the form identified (`MAP_FORMS`). choice: what ``[static] map`` asked for
    (`static_settings.MAP_CHOICES`). criterion: "bic" or "aic". n_points: the map points scored. scores: by
    form fitted, its k (free parameters), rss_V2 (V^2) and aic, aicc, bic (unit-free).
    criterion_margin: unit-free (criterion points). reason: one line on the choice.
    """

    form: str
    choice: str
    criterion: str
    n_points: int
    scores: Mapping[str, Mapping[str, Any]]
    criterion_margin: float
    reason: str

    @property
    def reported(self) -> bool:
        """The diagnostics carry it (``static_map``): a form was asked for or found other than model.md's."""
        return self.choice != "model" or self.form != "model"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``diagnostics["static_map"]``."""
        return {"form": self.form, "choice": self.choice, "criterion": self.criterion, "n_points": self.n_points,
                "scores": dict(self.scores), "criterion_margin": self.criterion_margin, "reason": self.reason}


def _map_selection(fits: Mapping[str, FormFit], forms: Sequence[str], settings: StaticSettings,
                   n_points: int) -> MapSelection:
    """The simplest form within ``settings.criterion_margin`` of the best score: a richer form must
    earn its terms (module docstring)."""
    best = min(fits[f].score(settings.criterion) for f in forms)
    close = [f for f in forms if fits[f].score(settings.criterion) <= best + settings.criterion_margin]
    chosen = min(close, key=lambda f: (fits[f].k, fits[f].score(settings.criterion), MAP_FORMS.index(f)))
    ranked = sorted(forms, key=lambda f: fits[f].score(settings.criterion))
    return MapSelection(form=chosen, choice=settings.map, criterion=settings.criterion, n_points=n_points,
                        scores={f: fits[f].scores() for f in forms},
                        criterion_margin=float(settings.criterion_margin),
                        reason=_choice_reason(settings, fits, ranked, chosen))


@dataclass(frozen=True)
class _ChosenFit:
    """The chosen form's fit with the apparent offset (if any) taken out of the map.

    fit: the `FormFit` (its values and theta shifted). points, friction_V (V): the map. objective:
    the map's objective over them. theta: the fit vector. apparent: the `ApparentOffset`, or None.
    """

    fit: FormFit
    points: list[StaticPoint]
    friction_V: np.ndarray
    objective: MapObjective
    theta: np.ndarray
    apparent: ApparentOffset | None


def _chosen_fit(fit: FormFit, points: list[StaticPoint], friction: np.ndarray, offset_direction: int) -> _ChosenFit:
    """``fit`` as is, or (``offset_direction`` nonzero and the map shows one) with the apparent offset
    taken out of the map points, as the rigid stage's would be (module docstring)."""
    lo = np.array([b[0] for b in fit.bounds])
    hi = np.array([b[1] for b in fit.bounds])
    apparent = apparent_offset(fit, lo, hi) if offset_direction else None
    if apparent is None:
        return _ChosenFit(fit, points, friction, fit.objective, fit.theta, None)
    # the offset is not friction: out of the map points, as the rigid stage's would be
    friction = friction - apparent.offset_V
    points = [replace(p, friction_V=p.friction_V - apparent.offset_V) for p in points]
    objective = replace(fit.objective, friction_V=friction)
    theta = apparent.theta
    values = dict(fit.values)
    values.update({name: float(theta[k]) for k, name in enumerate(fit.free)})
    return _ChosenFit(replace(fit, values=values, theta=theta), points, friction, objective, theta, apparent)


def _chosen_uncertainty(sel: _ChosenFit, cost: float) -> dict[str, float | None]:
    """Standard deviations of the free parameters (registry units): from the free fit's covariance
    with an apparent offset (a3 has none: only offset - a3/2 is determined), else `_uncertainty`."""
    free = sel.fit.free
    if sel.apparent is not None:
        uncertainty = {name: sel.apparent.uncertainty[name] for name in free}
        uncertainty["motor.offset"] = sel.apparent.uncertainty["offset"]  # a motor parameter (names.stage_key)
        return uncertainty
    objective = sel.objective
    jac = objective.jacobian(sel.theta)
    # with a prior, the data's residual variance is the one of the fit without it (the prior's scale)
    scale = objective.prior_scale if objective.priors else 0.0
    return _uncertainty(jac, cost, len(sel.points), free, s2=scale ** 2 if scale > 0 else None)


def _at_bounds(sel: _ChosenFit) -> list[str]:
    """The free parameters on an edge of their search box (within 1e-9 of its width)."""
    lo = np.array([b[0] for b in sel.fit.bounds])
    hi = np.array([b[1] for b in sel.fit.bounds])
    return [name for name, value, a, b in zip(sel.fit.free, sel.theta, lo, hi)
            if np.isclose(value, a, rtol=0, atol=1e-9 * max(b - a, 1e-300))
            or np.isclose(value, b, rtol=0, atol=1e-9 * max(b - a, 1e-300))]


def _map_notes(points: Sequence[StaticPoint], values: Mapping[str, float], form: str) -> list[str]:
    """Warnings on the map: a run's measured speed 10 % off its command; a breakaway level <= 0."""
    notes = []
    for p in points:
        c = p.commanded_speed_mm_s
        if c is not None and abs(p.speed_mm_s - c) > 0.1 * abs(c):
            notes.append(f"{p.file}: measured speed {p.speed_mm_s:.4g} mm/s differs from the "
                         f"commanded {c:.4g} mm/s by more than 10%")
    g0 = [values["a0"] + values["a1"]] + ([values["a0_neg"] + values["a1_neg"]] if form == "asymmetric" else [])
    if min(g0) <= 0:
        notes.append(f"the {form} map's breakaway level a0 + a1 is {min(g0):.3g} <= 0 in one direction")
    return notes


def _diagnostics(static_map: _StaticMap, sel: _ChosenFit, selection: MapSelection, settings: StaticSettings,
                 residuals: np.ndarray, cost: float, bounds: Mapping[str, tuple[float, float]],
                 at_bounds: Sequence[str], notes: Sequence[str], ripple: RippleParams | None,
                 static_known: KnownParameters, offset_direction: int) -> dict[str, Any]:
    """The JSON-ready diagnostics of the stage (params.json)."""
    swarm, fit, apparent, points = sel.fit.swarm, sel.fit, sel.apparent, sel.points
    diagnostics = {
        "residual_rms_V": float(math.sqrt(cost / len(points))),
        "residual_max_V": float(np.max(np.abs(residuals))),
        "cost_V2": cost,
        "n_points": len(points),
        "n_positive": static_map.n_positive,
        "n_negative": static_map.n_negative,
        "n_static_runs": static_map.n_static_runs,
        "bounds": {n: [a, b] for n, (a, b) in bounds.items()},
        "at_bounds": list(at_bounds),
        "pso_fun_V2": float(swarm.fun),
        "pso_x": {n: float(v) for n, v in zip(fit.free, swarm.x)},
        "pso_nit": int(swarm.nit),
        "pso_nfev": int(swarm.nfev),
        "pso_message": swarm.message,
        **fit.polish_info,
        "ripple_compensated": ripple is not None,
        "offset_V": float(settings.offset_V),
        "apparent_offset": None if apparent is None else _apparent_offset_dict(apparent, offset_direction),
        "vb_mm_s": float(settings.vb_mm_s),
        "map": [p.to_dict() for p in points],
        "skipped_runs": [s.to_dict() for s in static_map.skipped],
        "warnings": list(notes),
    }
    if selection.reported:
        diagnostics["static_map"] = selection.to_dict()
    if not static_known.empty:
        diagnostics["known"] = {"fixed": {n: float(v) for n, v in fit.fixed.items()},
                                "priors": {n: p.to_dict() for n, p in static_known.priors.items()
                                           if n in FORM_PARAMETERS[selection.form]},
                                "source": static_known.source}
    return diagnostics


def _apparent_offset_dict(apparent: ApparentOffset, offset_direction: int) -> dict[str, Any]:
    """``diagnostics["apparent_offset"]``: the offset taken out of the map (V) and why."""
    return {
        "offset_V": apparent.offset_V, "offset_std_V": apparent.uncertainty["offset"],
        "apparent_a3_V": apparent.apparent_a3_V, "rss_V2": apparent.rss_V2,
        "rss_a3_nonnegative_V2": apparent.rss_clipped_V2, "rigid_direction": int(offset_direction),
        "note": (f"the map's negative direction has {-apparent.apparent_a3_V:.3g} V less friction than its "
                 f"positive one, which a3 >= 0 cannot express: the rigid stage could not identify the "
                 f"offset, so the smallest offset that explains it, {apparent.offset_V:.3g} V, is taken out "
                 f"of the map (a3 = 0) and put on the motor (f_c adjusted); only offset - a3/2 is "
                 f"determined by steady runs")}


def _artifacts(speed: np.ndarray, friction: np.ndarray, residuals: np.ndarray, friction_params: FrictionParams,
               swarm: _pso.PSOResult, settings: StaticSettings) -> dict[str, np.ndarray]:
    """fit.h5's static arrays: the map by speed (mm/s, V, V), the fitted curve and the swarm's history (V^2)."""
    v_max = float(np.max(np.abs(speed)))
    curve_v = np.linspace(-1.05 * v_max, 1.05 * v_max, settings.curve_points)
    curve_f = friction_params.steady_state(curve_v)
    order = np.argsort(speed)
    return {
        names.STATIC_SPEED: speed[order],
        names.STATIC_FRICTION: friction[order],
        names.STATIC_RESIDUAL: residuals[order],
        names.STATIC_CURVE_SPEED: curve_v,
        names.STATIC_CURVE_FRICTION: curve_f,
        names.STATIC_PSO_HISTORY: swarm.history.copy(),
    }


def _choice_reason(settings: StaticSettings, fits: Mapping[str, FormFit], ranked: Sequence[str], chosen: str) -> str:
    """One line on why ``chosen`` is the map (diagnostics, CLI message)."""
    if settings.map != "auto":
        return f"user choice [static] map = {settings.map!r}"
    crit = settings.criterion.upper()
    score = {f: fits[f].score(settings.criterion) for f in ranked}
    if ranked[0] == chosen:
        nxt = ranked[1] if len(ranked) > 1 else None
        after = f" ({nxt} {score[nxt] - score[chosen]:.3g} higher)" if nxt else ""
        return f"lowest {crit} of {', '.join(ranked)}{after}"
    return (f"{crit} within {settings.criterion_margin:g} of the lowest ({ranked[0]}, "
            f"{score[chosen] - score[ranked[0]]:.3g} lower) with fewer parameters")


def _uncertainty(jac: np.ndarray, cost: float, n_points: int,
                 keys: Sequence[str] = PARAM_NAMES, s2: float | None = None) -> dict[str, float | None]:
    """Standard deviations sqrt(diag(s^2 (J^T J)^-1)), s^2 = cost / (n - p), by parameter name.

    ``jac`` may carry a prior's rows (`MapObjective`) below the map's: then the covariance is
    the posterior's (data and prior), with ``s2`` the residual variance of the fit without the
    prior (the rows' scale). p is the number of columns (free parameters).
    """
    p = jac.shape[1]
    keys = list(keys)
    if n_points <= p and s2 is None:
        return {k: None for k in keys}
    if s2 is None:
        s2 = cost / (n_points - p)
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return {k: float(v) for k, v in zip(keys, sd)}
