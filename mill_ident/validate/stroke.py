"""Effects along the stroke: does the steady friction depend on position (issue 22, item 3)?

model.md takes the friction map F_ss(v) (eq. 37) and the offset as the same everywhere on the
stroke; only the force ripple (eq. 16-17) depends on x. A guideway preloaded unevenly scales the
dry friction with position, a cable or an incline adds a force that depends on position. The
``static`` runs (constant-speed jogs at many speeds, each over its own stretch of the stroke) can
test both.

The data: one number per static run
-----------------------------------
On each run's steady window (`identify._steady.find_steady_window`, the static stage's settings)
and over whole ripple periods of it (`whole_period_slice`, as the static stage averages), the
force the model leaves over (V)::

    e_i = mean(u - f_r(x, u)) - F_ss(v_i) - offset                      (eq. 16-17, 37)

with v_i the window's encoder speed. These are the static map's residuals at the identified
parameters. The runs are independent experiments, so the e_i are independent; the samples
within one run are not (closed-loop process noise, a slow drift), which is why the test works
on the run means: a between-run test needs no model of the noise's colour.

The offset: the static runs cannot tell a constant offset from a0 and a3 (model.md, "An offset
the rigid stage could not identify"), but the dry friction's scaling multiplies g = a0 + a1 e^(..),
so the split matters here: an offset of 0.025 V wrongly put on the motor inflates a ±35 % scaling
by 18 %. With ``offset_known`` False (the default) the test takes the offset as 0 and lets a0 and
a3 (signed) take the constant, model.md's reading when the rigid stage could not identify it;
with True (the rigid runs moved both ways) the params' offset is subtracted.

The regression (linearised joint refit)
---------------------------------------
With xi the position scaled to [-1, 1] over the stroke the windows cover, and P_k the Legendre
polynomials::

    e_i = J_i . dtheta + sum_k c_k <sign(v) g(v_i) P_k(xi)>_i + sum_k p_k <P_k(xi)>_i + eps_i

- J_i = dF_ss(v_i)/dtheta: the map's own parameters (a0, a1, v0, a2, a3, and the richer forms'
  ones), refitted with the position terms because the static stage absorbed part of any
  position effect into them (linearised and iterated: Gauss-Newton, g and J at the current map);
- c(x) = sum_k c_k P_k, k = 1..d_c: the relative change of the dry friction g(v) = a0 + a1
  e^(-(v/v0)^2) with position (preload), which flips sign with the direction of travel;
- p(x) = sum_k p_k P_k, k = 1..d_p: a force that depends on position only (V; a cable, gravity
  on an incline); smoother by default (d_p <= 2) than c, so that what c cannot draw of a
  dry-friction wave does not turn into a position force;
- <.>_i: the mean over the samples averaged in run i (exact for a model linear in the terms).

P_0 is left out of both: a constant scaling of g is a0 and a1, a constant force the offset.
The largest degrees allowed are those, up to ``dry_degree`` and ``force_degree``, whose shortest
feature (2 S / d over the covered span S) is longer than ``min_wavelength_periods`` ripple
periods, so the ripple's own harmonics stay out, and that leave ``min_dof`` residual degrees of
freedom; among them (1 <= d_p <= d_c) the lowest BIC of the full model chooses: a smooth trend
under a run-to-run scatter (a slow drift) is fitted by a line, not by a quartic that spends the
test's power on the scatter.

The tests
---------
Each family (dry-friction scaling, position force) by the partial F-test of the full model
against the model without that family::

    F = ((RSS_without - RSS_full) / q) / (RSS_full / (n - r))       ~ F(q, n - r) under H0

(q the terms dropped, r the full model's rank, n the runs). A family fails when F exceeds the
(1 - ``alpha``) quantile. Its size, on a grid over the covered span: for the dry friction the
half-range of g (1 + c(x)) relative to its mean level over the span, (c_max - c_min) / 2 /
(1 + mean c) ("changes by ±35 %": it ranges over its mean level ± 35 %; P_1.. have mean 0, so
mean c is about 0); for the force the half-range (p_max - p_min) / 2 in V; each with the
positions of its extremes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np
from numpy.polynomial import legendre

from ..errors import StageError
from ..identify._settings import CheckedSettings, setting
from ..identify._steady import SteadySettings, find_steady_window, whole_period_slice
from ..model.params import FrictionParams, Params
from .adequacy import Finding, Quantity

TEST_DRY = "stroke.dry_friction"
TEST_FORCE = "stroke.position_force"
#: The friction-map parameters the refit may move (those present in the map), in this order.
MAP_PARAMETERS = ("a0", "a1", "v0", "a2", "a3", "a0_neg", "a1_neg", "v0_neg", "a2_neg", "delta")
_GAUSS_NEWTON_STEPS = 8
#: The map's parameters that enter F_ss nonlinearly (held in the scan of `start_map`), and those
#: that must stay > 0.
_NONLINEAR = ("v0", "v0_neg", "delta")
_POSITIVE = ("v0", "v0_neg", "delta")
#: Points of the Stribeck-velocity scan of `start_map`.
V0_GRID_POINTS = 40


@dataclass(frozen=True)
class StrokeSettings(CheckedSettings):
    """Settings of the stroke test (module docstring).

    steady: the steady window of each static run (the static stage's `SteadySettings`).
    dry_degree, force_degree: highest Legendre order of c(x) and of p(x).
    min_wavelength_periods: shortest feature the basis may draw, in ripple periods (2 S / d).
    period_mm: the ripple period to use when ``params`` has no ripple, mm (the shipped axis').
    min_runs: fewest usable static runs (both directions) for the test to run.
    min_dof: fewest residual degrees of freedom the full model must leave.
    alpha: size of each partial F-test.
    grid_points: points of the grid over the covered span where c(x), p(x) are evaluated.
    select_degrees: choose the degrees up to those by the lowest BIC (`select_degrees`); False:
        the largest allowed.
    """

    steady: SteadySettings = setting(SteadySettings(), "type", kind=SteadySettings)
    dry_degree: int = setting(4, "int", minimum=1, maximum=8)
    force_degree: int = setting(2, "int", minimum=1, maximum=8)
    min_wavelength_periods: float = setting(2.5, "float", minimum=0.0)
    period_mm: float = setting(31.93, "float", minimum=0.0, strict_minimum=True)
    min_runs: int = setting(8, "int", minimum=4)
    min_dof: int = setting(4, "int", minimum=1)
    alpha: float = setting(0.001, "float", minimum=0.0, maximum=0.5, strict_minimum=True)
    grid_points: int = setting(201, "int", minimum=3)
    select_degrees: bool = setting(True, "bool")


@dataclass(frozen=True)
class StrokeRun:
    """One static run's contribution: its steady part's speed, where it was, what is left over.

    speed_mm_s: encoder speed of the window. x_from_mm, x_to_mm: the stretch averaged over.
    residual_V: e_i (module docstring) at the identified parameters. dry_friction_V: g(v_i).
    n_averaged: samples averaged.
    """

    file: str
    speed_mm_s: float
    x_from_mm: float
    x_to_mm: float
    residual_V: float
    dry_friction_V: float
    n_averaged: int


@dataclass(frozen=True)
class PositionTerm:
    """One family's fit and test: the dry-friction scaling c(x) (unit "%": of g) or the force p(x) (V).

    f_statistic, threshold: the partial F and its (1 - alpha) quantile; p_value; dof: (q, n - r).
    half_range: the size over the covered span, in ``unit``: for the dry friction (c_max - c_min)
    / 2 / (1 + mean c) in % (`relative_half_range`), for the force (p_max - p_min) / 2 in V.
    x_lowest_mm, x_highest_mm: where the curve is lowest and highest. curve: its values on
    `StrokeFriction.grid_mm`, in ``unit``.
    """

    f_statistic: float
    threshold: float
    p_value: float
    dof: tuple[int, int]
    half_range: float
    unit: str
    x_lowest_mm: float
    x_highest_mm: float
    curve: np.ndarray

    @property
    def significant(self) -> bool:
        """True when F exceeds its threshold: the data show the family."""
        return self.f_statistic > self.threshold


@dataclass(frozen=True)
class StrokeFriction:
    """The stroke test's result (module docstring).

    ran: False when the data cannot test it, ``reason`` says why (then every other field but
    ``runs`` is empty). runs: the static runs used. skipped: (file, reason) of those left out.
    span_mm: (from, to) of the stroke the windows cover. degrees: the Legendre degrees (d_c,
    d_p) used, (0, 0) when not run. grid_mm: positions where the curves are evaluated. dry: the
    dry-friction scaling's `PositionTerm` (half_range in % of g's mean level over the span).
    force: the position force's (V). refitted: the map refitted with them. offset_known: whether the params' offset was subtracted (module
    docstring). coulomb_V: a0 of the refitted map (V), the scale of ``force`` in the message.
    residual_std_V: standard deviation of the full model's residuals e_i (V, on n - r degrees
    of freedom).
    """

    ran: bool
    reason: str
    runs: tuple[StrokeRun, ...]
    skipped: tuple[tuple[str, str], ...] = ()
    span_mm: tuple[float, float] = (math.nan, math.nan)
    degrees: tuple[int, int] = (0, 0)
    grid_mm: np.ndarray = field(default_factory=lambda: np.empty(0))
    dry: PositionTerm | None = None
    force: PositionTerm | None = None
    refitted: FrictionParams | None = None
    offset_known: bool = False
    coulomb_V: float = math.nan
    residual_std_V: float = math.nan

    def findings(self) -> tuple[Finding, ...]:
        """One `Finding` per family: ``stroke.dry_friction`` and ``stroke.position_force``."""
        if not self.ran or self.dry is None or self.force is None:
            return tuple(Finding(test, None, math.nan, math.nan, None, self.reason)
                         for test in (TEST_DRY, TEST_FORCE))
        return (_dry_finding(self), _force_finding(self))


# --- the run means ----------------------------------------------------------------------------

def stroke_run(run, params: Params, settings: StrokeSettings, offset_V: float = 0.0) -> tuple[StrokeRun, np.ndarray]:
    """The run's `StrokeRun` (e_i with the constant ``offset_V`` taken out) and the positions (mm)
    of the samples averaged; StageError when the run has no steady window."""
    name = run.label or run.file or "static run"
    commanded = None if run.speed is None else float(run.speed)
    window = find_steady_window(run.t, run.x, settings.steady, name=name, commanded_speed=commanded)
    x = np.asarray(run.x, dtype=float)
    u = np.asarray(run.u, dtype=float)
    ripple = params.ripple
    compensated = u - ripple.force(x, u) if ripple is not None else u
    period = ripple.period if ripple is not None else settings.period_mm
    sl, _ = whole_period_slice(x, window.start, window.stop, period)
    speed = window.speed_mm_s
    residual = float(np.mean(compensated[sl])) - float(params.friction.steady_state(np.array([speed]))[0]) - offset_V
    dry = float(params.friction.stribeck(np.array([speed]))[0])
    xs = x[sl]
    return (StrokeRun(file=run.file, speed_mm_s=float(speed), x_from_mm=float(xs[0]), x_to_mm=float(xs[-1]),
                      residual_V=residual, dry_friction_V=dry, n_averaged=int(xs.size)), xs)


# --- the regression ---------------------------------------------------------------------------

def legendre_means(positions: Sequence[np.ndarray], span_mm: tuple[float, float], degree: int) -> np.ndarray:
    """<P_k(xi)>_i, k = 1..degree: the mean over each run's positions (mm) of the Legendre
    polynomials of xi = 2 (x - from) / (to - from) - 1. Shape (runs, degree)."""
    lo, hi = span_mm
    out = np.empty((len(positions), degree))
    for i, xs in enumerate(positions):
        xi = 2.0 * (np.asarray(xs, dtype=float) - lo) / (hi - lo) - 1.0
        out[i] = legendre.legvander(xi, degree)[:, 1:].mean(axis=0)
    return out


def map_jacobian(friction: FrictionParams, speed_mm_s: np.ndarray,
                 held: Sequence[str] = ()) -> tuple[np.ndarray, tuple[str, ...]]:
    """dF_ss(v)/dtheta (V per unit of each parameter) at ``speed_mm_s`` by central differences,
    over the map's parameters present (`MAP_PARAMETERS`, None ones left out) but ``held``.
    Shape (runs, params)."""
    speed = np.asarray(speed_mm_s, dtype=float)
    present = tuple(n for n in MAP_PARAMETERS if getattr(friction, n) is not None and n not in held)
    columns = []
    for name in present:
        value = float(getattr(friction, name))
        step = 1e-6 * max(abs(value), 1e-3)
        up = replace(friction, **{name: value + step}).steady_state(speed)
        down = replace(friction, **{name: value - step}).steady_state(speed)
        columns.append((up - down) / (2.0 * step))
    return np.column_stack(columns), present


def _rss(y: np.ndarray, design: np.ndarray) -> tuple[float, int, np.ndarray]:
    """Least squares of y on design: (RSS, rank, coefficients)."""
    coef, _, rank, _ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    return float(resid @ resid), int(rank), coef


@dataclass(frozen=True)
class _Design:
    """The regression of the run means: y (V), the map's Jacobian, the two families' columns."""

    y: np.ndarray
    nuisance: np.ndarray
    dry: np.ndarray
    force: np.ndarray

    @property
    def full(self) -> np.ndarray:
        return np.hstack([self.nuisance, self.dry, self.force])


@dataclass(frozen=True)
class _Data:
    """What the refit fits: each run's speed (mm/s), mean(u - f_r) - offset (V), and its means of
    the Legendre terms of the two families (`legendre_means`)."""

    speed: np.ndarray
    means: np.ndarray
    dry_basis: np.ndarray
    force_basis: np.ndarray


def _data(runs: Sequence[StrokeRun], positions: Sequence[np.ndarray], base: FrictionParams,
          span_mm: tuple[float, float], degrees: tuple[int, int]) -> _Data:
    """The refit's data, the runs' residuals computed at the map ``base``."""
    speed = np.array([r.speed_mm_s for r in runs])
    basis = legendre_means(positions, span_mm, max(degrees))
    return _Data(speed, np.array([r.residual_V for r in runs]) + base.steady_state(speed),
                 basis[:, :degrees[0]], basis[:, :degrees[1]])


def _design(data: _Data, friction: FrictionParams, held: Sequence[str] = ()) -> tuple[_Design, tuple[str, ...]]:
    """The design at the map ``friction`` (the refit's current point)."""
    y = data.means - friction.steady_state(data.speed)
    jac, names_ = map_jacobian(friction, data.speed, held)
    dry = (np.sign(data.speed) * friction.stribeck(data.speed))[:, None] * data.dry_basis
    return _Design(y, jac, dry, data.force_basis), names_


def _step(current: FrictionParams, names_: Sequence[str], delta: np.ndarray, scale: float) -> FrictionParams:
    """``current`` moved by ``scale`` times the Gauss-Newton step ``delta`` (v0, v0_neg kept > 0)."""
    moved = {}
    for name, d in zip(names_, delta):
        value = float(getattr(current, name)) + scale * float(d)
        if name in _POSITIVE:
            value = max(value, 0.05 * float(getattr(current, name)))
        moved[name] = value
    return replace(current, **moved)


def refit(runs: Sequence[StrokeRun], positions: Sequence[np.ndarray], friction: FrictionParams,
          span_mm: tuple[float, float], degrees: tuple[int, int], *, start: FrictionParams | None = None,
          held: Sequence[str] = ()) -> tuple[_Design, FrictionParams, np.ndarray]:
    """Gauss-Newton refit (steps halved until the RSS falls) of the map's parameters but ``held``,
    with both position families (module docstring), from ``start`` (default ``friction``, the map
    the runs' residuals were computed with).

    Returns the design at the refitted map, the refitted map and the families' coefficients
    (c_1..c_dc, then p_1..p_dp)."""
    data = _data(runs, positions, friction, span_mm, degrees)
    current = friction if start is None else start
    design, names_ = _design(data, current, held)
    rss, _, coef = _rss(design.y, design.full)
    for _ in range(_GAUSS_NEWTON_STEPS):
        for scale in (1.0, 0.5, 0.25, 0.125):
            trial = _step(current, names_, coef[:len(names_)], scale)
            trial_design, _ = _design(data, trial, held)
            trial_rss, _, trial_coef = _rss(trial_design.y, trial_design.full)
            if trial_rss <= rss:
                current, design, rss, coef = trial, trial_design, trial_rss, trial_coef
                break
        else:
            break
    return design, current, coef[len(names_):]


def start_map(runs: Sequence[StrokeRun], positions: Sequence[np.ndarray], friction: FrictionParams,
              span_mm: tuple[float, float], degrees: tuple[int, int]) -> FrictionParams:
    """The refit's start: the identified map, or the best of a scan of the Stribeck velocity
    (`V0_GRID_POINTS` log-spaced over 0.1 v_min .. 2 v_max, v0_neg with it, the linear terms refitted)
    when that explains the runs better: a map the static stage left degenerate (a1 = 0, v0 on its
    bound) has a Jacobian that cannot find the Stribeck curve again."""
    speed = np.abs([r.speed_mm_s for r in runs])
    design, _ = _design(_data(runs, positions, friction, span_mm, degrees), friction)
    best, best_rss = friction, _rss(design.y, design.full)[0]
    held = tuple(n for n in _NONLINEAR if getattr(friction, n) is not None)
    for v0 in np.geomspace(0.1 * speed.min(), 2.0 * speed.max(), V0_GRID_POINTS):
        trial = replace(friction, v0=float(v0), **({"v0_neg": float(v0)} if friction.v0_neg is not None else {}))
        design, fitted, _ = refit(runs, positions, friction, span_mm, degrees, start=trial, held=held)
        rss = _rss(design.y, design.full)[0]
        if rss < best_rss:
            best, best_rss = fitted, rss
    return best


def partial_f(design: _Design, family: str, alpha: float) -> tuple[float, float, float, tuple[int, int]]:
    """Partial F-test of ``family`` ("dry" or "force"): (F, threshold, p-value, (q, n - r))."""
    other = design.force if family == "dry" else design.dry
    rss_full, rank_full, _ = _rss(design.y, design.full)
    rss_without, rank_without, _ = _rss(design.y, np.hstack([design.nuisance, other]))
    q = rank_full - rank_without
    dof = design.y.size - rank_full
    if q <= 0 or dof <= 0:
        return math.nan, math.nan, math.nan, (q, dof)
    f = ((rss_without - rss_full) / q) / max(rss_full / dof, np.finfo(float).tiny)
    from scipy import stats  # on first use: scipy.stats costs every CLI start ~0.4 s

    return float(f), float(stats.f.ppf(1.0 - alpha, q, dof)), float(stats.f.sf(f, q, dof)), (q, dof)


def legendre_curve(coef: np.ndarray, grid_mm: np.ndarray, span_mm: tuple[float, float]) -> np.ndarray:
    """sum_k coef[k-1] P_k(xi) on ``grid_mm`` (k from 1: no constant term)."""
    lo, hi = span_mm
    xi = 2.0 * (np.asarray(grid_mm, dtype=float) - lo) / (hi - lo) - 1.0
    return legendre.legvander(xi, coef.size)[:, 1:] @ coef


def relative_half_range(scaling: np.ndarray) -> float:
    """(c_max - c_min) / 2 / (1 + mean c): the half-range of the scaling 1 + c (on an even grid)
    relative to its mean level over the grid (fraction)."""
    high, low = float(np.max(scaling)), float(np.min(scaling))
    return 0.5 * (high - low) / (1.0 + float(np.mean(scaling)))


def _term(design: _Design, family: str, coef: np.ndarray, grid_mm: np.ndarray, span_mm: tuple[float, float],
          alpha: float) -> PositionTerm:
    """The family's `PositionTerm`: its test, its curve on the grid (dry: % of g, force: V) and size."""
    f, threshold, p_value, dof = partial_f(design, family, alpha)
    curve = legendre_curve(coef, grid_mm, span_mm)
    if family == "dry":
        half_range, unit, curve = 100.0 * relative_half_range(curve), "%", 100.0 * curve
    else:
        half_range, unit = float(0.5 * (curve.max() - curve.min())), "V"
    return PositionTerm(f_statistic=f, threshold=threshold, p_value=p_value, dof=dof, half_range=half_range,
                        unit=unit, x_lowest_mm=float(grid_mm[int(np.argmin(curve))]),
                        x_highest_mm=float(grid_mm[int(np.argmax(curve))]), curve=curve)


# --- the test ---------------------------------------------------------------------------------

def stroke_friction(campaign, params: Params, settings: StrokeSettings = StrokeSettings(), *,
                    offset_known: bool = False) -> StrokeFriction:
    """Does the steady friction depend on position along the stroke? (module docstring).

    campaign: a `Campaign` or a sequence of `Run` (its ``static`` runs are used). params: the
    identified parameters (friction map, ripple, offset). offset_known: subtract the params'
    offset (True: the rigid stage identified it) or take it as 0 and let the map's a0, a3 carry
    the constant (False, module docstring). Returns a `StrokeFriction`; one that did not run
    (too few static runs, too little stroke covered, no friction map) says why.
    """
    if not isinstance(settings, StrokeSettings):
        raise StageError(f"stroke test: settings must be a StrokeSettings, got {type(settings).__name__}")
    if not isinstance(params, Params):
        raise StageError(f"stroke test: params must be a Params, got {type(params).__name__}")
    if params.friction is None:
        return StrokeFriction(False, "the parameters have no friction map (static stage) to test", ())
    offset = params.motor.offset if (offset_known and params.motor is not None) else 0.0
    used, positions, skipped = _usable_runs(tuple(getattr(campaign, "runs", campaign)), params, settings, offset)
    reason = _not_testable(used, settings)
    if reason:
        return StrokeFriction(False, reason, tuple(used), tuple(skipped), offset_known=offset_known)
    span = (float(min(p.min() for p in positions)), float(max(p.max() for p in positions)))
    n_map = map_jacobian(params.friction, np.array([r.speed_mm_s for r in used]))[0].shape[1]
    degrees = _degrees(span, len(used), n_map, params, settings)
    if min(degrees) < 1:
        return StrokeFriction(False, f"too little stroke or too few runs to fit a position trend: the static "
                              f"runs cover {_mm(span[0])}..{_mm(span[1])} mm with {len(used)} runs",
                              tuple(used), tuple(skipped), span, offset_known=offset_known)
    start = start_map(used, positions, params.friction, span, degrees)
    if settings.select_degrees:
        degrees = select_degrees(used, positions, params.friction, span, degrees, start)
    design, friction, coef = refit(used, positions, params.friction, span, degrees, start=start)
    grid = np.linspace(span[0], span[1], settings.grid_points)
    dry = _term(design, "dry", coef[:degrees[0]], grid, span, settings.alpha)
    force = _term(design, "force", coef[degrees[0]:], grid, span, settings.alpha)
    rss, rank, _ = _rss(design.y, design.full)
    return StrokeFriction(True, "", tuple(used), tuple(skipped), span, degrees, grid, dry, force,
                          refitted=friction, offset_known=offset_known, coulomb_V=float(friction.a0),
                          residual_std_V=math.sqrt(rss / max(design.y.size - rank, 1)))


def select_degrees(runs: Sequence[StrokeRun], positions: Sequence[np.ndarray], friction: FrictionParams,
                   span_mm: tuple[float, float], largest: tuple[int, int],
                   start: FrictionParams | None = None) -> tuple[int, int]:
    """The degrees (d_c, d_p), 1 <= d_p <= d_c, each at most ``largest``'s, of the lowest BIC of the
    full model refitted from ``start``, n ln(RSS / n) + r ln n (fewer terms on a tie)."""
    n = len(runs)
    best, best_bic = (1, 1), math.inf
    for dry in range(1, largest[0] + 1):
        for force in range(1, min(dry, largest[1]) + 1):
            design, _, _ = refit(runs, positions, friction, span_mm, (dry, force), start=start)
            rss, rank, _ = _rss(design.y, design.full)
            bic = n * math.log(max(rss, np.finfo(float).tiny) / n) + rank * math.log(n)
            if bic < best_bic - 1e-9:
                best, best_bic = (dry, force), bic
    return best


def _usable_runs(runs, params: Params, settings: StrokeSettings, offset_V: float = 0.0):
    """The static runs with a steady window: (StrokeRuns, their positions, (file, reason) skipped)."""
    used, positions, skipped = [], [], []
    for run in runs:
        if run.kind != "static":
            continue
        try:
            entry, xs = stroke_run(run, params, settings, offset_V)
        except StageError as exc:
            skipped.append((run.file, str(exc)))
            continue
        used.append(entry)
        positions.append(xs)
    return used, positions, skipped


def _not_testable(used, settings: StrokeSettings) -> str:
    """Why the runs cannot test the stroke ('' when they can): too few, or a direction missing."""
    n_pos = sum(r.speed_mm_s > 0 for r in used)
    n_neg = sum(r.speed_mm_s < 0 for r in used)
    if len(used) < settings.min_runs or n_pos == 0 or n_neg == 0:
        return (f"too few static runs to test the friction along the stroke: {len(used)} usable "
                f"({n_pos} positive, {n_neg} negative), needs {settings.min_runs} with both directions")
    return ""


def _degrees(span_mm: tuple[float, float], n_runs: int, n_map: int, params: Params,
             settings: StrokeSettings) -> tuple[int, int]:
    """The Legendre degrees (d_c, d_p) (module docstring): 2 S / d >= min_wavelength_periods P, at
    most the settings', d_p <= d_c, and n - n_map - d_c - d_p >= min_dof (the larger lowered first,
    the force's on a tie); (0, 0) when that leaves no d >= 1."""
    period = params.ripple.period if params.ripple is not None else settings.period_mm
    length = span_mm[1] - span_mm[0]
    if not length > 0:
        return (0, 0)
    by_span = settings.dry_degree if settings.min_wavelength_periods == 0 else \
        int(math.floor(2.0 * length / (settings.min_wavelength_periods * period)))
    dry = min(settings.dry_degree, by_span)
    force = min(settings.force_degree, dry)
    while dry >= 1 and force >= 1 and n_runs - n_map - dry - force < settings.min_dof:
        if force >= dry:
            force -= 1
        else:
            dry -= 1
    return (dry, force) if dry >= 1 and force >= 1 else (0, 0)


# --- findings ---------------------------------------------------------------------------------

def _mm(x_mm: float) -> str:
    """A position for a message, whole mm (never "-0")."""
    return f"{int(round(x_mm))}"


def _span_text(result: StrokeFriction) -> str:
    return f"{_mm(result.span_mm[0])}..{_mm(result.span_mm[1])} mm"


def _common_quantities(result: StrokeFriction, term: PositionTerm) -> tuple[Quantity, ...]:
    return (Quantity("F", term.f_statistic, "1"), Quantity("p_value", term.p_value, "1"),
            Quantity("stroke_from", result.span_mm[0], "mm"), Quantity("stroke_to", result.span_mm[1], "mm"),
            Quantity("lowest_at", term.x_lowest_mm, "mm"), Quantity("highest_at", term.x_highest_mm, "mm"),
            Quantity("dry_degree", result.degrees[0], "1"), Quantity("force_degree", result.degrees[1], "1"),
            Quantity("runs", len(result.runs), "1"),
            Quantity("residual_std", result.residual_std_V, "V"))


def _dry_finding(result: StrokeFriction) -> Finding:
    term = result.dry
    if term.significant:
        message = (f"the dry friction (Coulomb level) changes by ±{term.half_range:.0f} % over the stroke "
                   f"({_span_text(result)}), lowest at {_mm(term.x_lowest_mm)} mm, highest at "
                   f"{_mm(term.x_highest_mm)} mm")
    else:
        message = (f"the dry friction does not change measurably along the stroke ({_span_text(result)}, "
                   f"{len(result.runs)} static runs; F = {term.f_statistic:.3g} <= {term.threshold:.3g})")
    return Finding(TEST_DRY, None, term.f_statistic, term.threshold, not term.significant, message,
                   (Quantity("dry_friction_change", term.half_range, "%"),) + _common_quantities(result, term))


def _force_finding(result: StrokeFriction) -> Finding:
    term = result.force
    relative = 100.0 * term.half_range / result.coulomb_V if result.coulomb_V > 0 else math.nan
    if term.significant:
        message = (f"a force that depends on position, ±{term.half_range:.3g} V ({relative:.0f} % of the "
                   f"Coulomb level), over the stroke ({_span_text(result)}), lowest at {_mm(term.x_lowest_mm)} mm, "
                   f"highest at {_mm(term.x_highest_mm)} mm")
    else:
        message = (f"no force that depends on position along the stroke ({_span_text(result)}, "
                   f"{len(result.runs)} static runs; F = {term.f_statistic:.3g} <= {term.threshold:.3g})")
    return Finding(TEST_FORCE, None, term.f_statistic, term.threshold, not term.significant, message,
                   (Quantity("position_force", term.half_range, "V"),
                    Quantity("position_force_relative", relative, "%")) + _common_quantities(result, term))
