"""Ripple stage, steps 4-5: the least-squares fits of eq. 16-17 on the resampled jogs.

- per run, linear harmonic fits at a grid of periods refine P (variable projection);
- a shared period, a shared phase per order and a signed amplitude per run and order (plus
  per run an offset and a linear trend in x): `_fit_shared_phase`, Table 1 -> Fig. 17;
- eq. 17: those amplitudes regressed on the runs' nominal controls give a_n, b_n;
- the final fit refines P, a_n, b_n, q_n with the amplitude driven by the commanded u
  (`_fit_final`), dropping the least significant order until every order exceeds
  ``significance_sigma`` standard deviations (`fit_models`);
- a run's own fit (own period, free phases: Table 1) and its amplitudes against the shared
  phases (Fig. 17) for the report.

Every nonlinear fit is `scipy.optimize.least_squares` (Levenberg-Marquardt); whether each
converged is kept, so the stage can say when its model is not a converged fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from ..errors import StageError
from ..model.params import Harmonic, RippleParams
from .ripple_grid import Jog, whole_period_mean
from .ripple_settings import RippleSettings
from .ripple_spectrum import SpectralSearch

TWO_PI = 2.0 * math.pi


class Stack:
    """The resampled data of all runs stacked for the joint fits (weights sqrt(count)/sigma)."""

    def __init__(self, jogs: Sequence[Jog], x_ref: float) -> None:
        self.n_runs = len(jogs)
        self.x = np.concatenate([j.x for j in jogs])
        self.u = np.concatenate([j.u for j in jogs])
        self.run = np.concatenate([np.full(j.x.size, i) for i, j in enumerate(jogs)])
        self.xc = np.concatenate([j.x - j.x_mid for j in jogs])
        sigma = np.array([j.sigma_V for j in jogs])
        self.w = np.concatenate([np.sqrt(j.count) for j in jogs]) / sigma[self.run]
        self.x_ref = x_ref
        self.n_used = int(np.count_nonzero(self.w > 0))


def linear_fit(x: np.ndarray, u: np.ndarray, w: np.ndarray, x_mid: float, x_ref: float, period: float,
               orders: Sequence[int]) -> tuple[np.ndarray, np.ndarray, float]:
    """Weighted LS of u on [1, x - x_mid, sin, cos of each order] (phase origin x_ref).

    Returns (coefficients, weighted residuals, weighted SSR).
    """
    half_length = max(0.5 * float(np.ptp(x)), 1e-9)
    cols = [np.ones_like(x), (x - x_mid) / half_length]
    for n in orders:
        phi = TWO_PI * n * (x - x_ref) / period
        cols += [np.sin(phi), np.cos(phi)]
    a = np.column_stack(cols) * w[:, None]
    coef, _ = solve_normal(a, u * w)
    res = u * w - a @ coef
    coef[1] /= half_length
    return coef, res, float(res @ res)


def solve_normal(a: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of a tall, well-conditioned system by the normal equations.

    Returns (coefficients, (A^T A)^-1). The products go through einsum, not BLAS: these
    problems are small, and a threaded BLAS on a busy machine costs more than it saves.
    """
    ata = np.einsum("ki,kj->ij", a, a)
    aty = np.einsum("ki,k->i", a, y)
    inv = np.linalg.pinv(ata)
    return inv @ aty, inv


def refine_period(jogs: Sequence[Jog], period0: float, orders: Sequence[int]) -> float:
    """Period minimising the joint SSR of per-run linear harmonic fits (variable projection).

    Scans a grid of P around the spectral estimate (step small enough that the highest
    order's phase moves < 0.3 rad over the longest window), then a bounded 1-D search.
    """
    length = max(j.length_mm for j in jogs)
    n_max = max(orders)
    half_width = 0.3 * period0 / min(j.length_mm for j in jogs)
    step = 0.3 / (TWO_PI * n_max * length / period0)
    grid = period0 * (1.0 + np.arange(-half_width, half_width + step, step))

    def ssr(period: float) -> float:
        return sum(linear_fit(j.x, j.u, np.sqrt(j.count), j.x_mid, j.x_mid, period, orders)[2]
                   for j in jogs)

    values = np.array([ssr(p) for p in grid])
    k = int(np.argmin(values))
    lo = grid[max(k - 1, 0)]
    hi = grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(ssr, bounds=(lo, hi), method="bounded", options={"xatol": period0 * 1e-7})
    return float(res.x) if res.fun <= values[k] else float(grid[k])


def _autocorrelation_factor(residual: np.ndarray, run: np.ndarray, n_runs: int) -> float:
    """Variance inflation (1 + rho) / (1 - rho) for the residuals' lag-1 autocorrelation rho >= 0."""
    rhos = []
    for r in range(n_runs):
        e = residual[run == r]
        e = e[e != 0.0]
        if e.size > 10:
            rhos.append(float(np.dot(e[1:], e[:-1]) / np.dot(e, e)))
    rho = min(max(float(np.mean(rhos)) if rhos else 0.0, 0.0), 0.9)
    return (1.0 + rho) / (1.0 - rho)


def _covariance(jac: np.ndarray, residual: np.ndarray, stack: Stack) -> tuple[np.ndarray, float, float]:
    """(covariance, residual variance scale s^2, autocorrelation factor) of a weighted fit."""
    dof = max(stack.n_used - jac.shape[1], 1)
    s2 = float(residual @ residual) / dof
    factor = _autocorrelation_factor(residual, stack.run, stack.n_runs)
    cov = np.linalg.pinv(np.einsum("ki,kj->ij", jac, jac)) * s2 * factor
    return cov, s2, factor


def _harmonic_model(stack: Stack, dx: np.ndarray, n_ord: np.ndarray, period: float, q: np.ndarray,
                    amplitude: np.ndarray, offset: np.ndarray, slope: np.ndarray):
    """(sin, cos, model u) of eq. 16 at every stacked sample: each run's offset and slope plus
    sum_n amplitude_n sin(2 pi n dx / P + q_n), amplitude (samples, H) in V."""
    phi = TWO_PI * np.outer(dx, n_ord) / period + q
    s, co = np.sin(phi), np.cos(phi)
    m = offset[stack.run] + slope[stack.run] * stack.xc + np.sum(amplitude * s, axis=1)
    return s, co, m


def _period_phase_columns(stack: Stack, dx: np.ndarray, n_ord: np.ndarray, period: float,
                          amplitude: np.ndarray, co: np.ndarray, n_params: int) -> np.ndarray:
    """A Jacobian of the model with its period (column 0) and phase (1..H) columns filled."""
    j = np.zeros((stack.x.size, n_params))
    dphi_dp = -TWO_PI * np.outer(dx, n_ord) / period ** 2
    j[:, 0] = np.sum(amplitude * co * dphi_dp, axis=1)
    j[:, 1:1 + n_ord.size] = amplitude * co
    return j


def _run_columns(j: np.ndarray, stack: Stack, offset_column: int, slope_column: int) -> None:
    """Fill each run's offset (1) and slope (x - x_mid) columns of a Jacobian, in place."""
    for k in range(stack.n_runs):
        rows = stack.run == k
        j[rows, offset_column + k] = 1.0
        j[rows, slope_column + k] = stack.xc[rows]


@dataclass
class _SharedPhaseFit:
    period: float
    phase_ref: np.ndarray  # (H,) phase at x_ref
    amplitude: np.ndarray  # (R, H) signed
    amplitude_std: np.ndarray
    offset: np.ndarray
    slope: np.ndarray
    nfev: int
    converged: bool  # least_squares met a tolerance (not the evaluation budget)
    status: str


def _weighted_problem(stack: Stack, dx: np.ndarray, n_ord: np.ndarray, parts, amplitude_columns,
                      run_base: int):
    """The weighted residual w (u - model) and its Jacobian for `least_squares`, for either fit.

    parts(p) -> (period, amplitude per sample and order, sin, cos, model); amplitude_columns(j, sin)
    fills the amplitude parameters' columns; the run offsets and slopes start at column ``run_base``.
    """

    def fun(p):
        *_, model = parts(p)
        return stack.w * (stack.u - model)

    def jac(p):
        period, amplitude, s, co, _ = parts(p)
        j = _period_phase_columns(stack, dx, n_ord, period, amplitude, co, p.size)
        amplitude_columns(j, s)
        _run_columns(j, stack, run_base, run_base + stack.n_runs)
        return -stack.w[:, None] * j

    return fun, jac


def _fit_shared_phase(stack: Stack, orders: Sequence[int], period0: float, phase0: np.ndarray,
                      amplitude0: np.ndarray, offset0: np.ndarray, slope0: np.ndarray, *,
                      max_nfev: int | None = None) -> _SharedPhaseFit:
    """Shared P, shared phase per order, signed amplitude per run and order (Table 1 -> eq. 17)."""
    n_ord = np.asarray(orders, dtype=float)
    h, r = n_ord.size, stack.n_runs
    dx = stack.x - stack.x_ref

    def unpack(p):
        return (p[0], p[1:1 + h], p[1 + h:1 + h + r * h].reshape(r, h),
                p[1 + h + r * h:1 + h + r * h + r], p[1 + h + r * h + r:])

    def model_parts(p):
        period, q, amp, c, e = unpack(p)
        a_rows = amp[stack.run]
        return (period, a_rows, *_harmonic_model(stack, dx, n_ord, period, q, a_rows, c, e))

    def amplitude_columns(j, s):
        for k in range(r):
            j[stack.run == k, 1 + h + k * h:1 + h + (k + 1) * h] = s[stack.run == k]

    fun, jac = _weighted_problem(stack, dx, n_ord, model_parts, amplitude_columns, 1 + h + r * h)

    p0 = np.concatenate([[period0], phase0, amplitude0.ravel(), offset0, slope0])
    sol = least_squares(fun, p0, jac=jac, x_scale="jac", method="lm", max_nfev=max_nfev)
    cov, *_ = _covariance(sol.jac, sol.fun, stack)
    period, q, amp, c, e = unpack(sol.x)
    amp_std = np.sqrt(np.clip(np.diag(cov)[1 + h:1 + h + r * h], 0, None)).reshape(r, h)
    return _SharedPhaseFit(float(period), q.copy(), amp.copy(), amp_std, c.copy(), e.copy(), int(sol.nfev),
                           bool(sol.status > 0), str(sol.message))


@dataclass
class FinalFit:
    """The final model of eq. 16-17 (phases at x_ref) with its covariance and fit statistics."""

    period: float
    phase_ref: np.ndarray
    a: np.ndarray
    b: np.ndarray
    offset: np.ndarray
    slope: np.ndarray
    cov: np.ndarray  # over [P, q (H), a (H if free), b (H), offsets, slopes]
    slope_free: bool
    s2: float
    autocorrelation_factor: float
    nfev: int
    residual: np.ndarray
    converged: bool  # least_squares met a tolerance (not the evaluation budget)
    status: str


def _fit_final(stack: Stack, orders: Sequence[int], period0: float, phase0: np.ndarray, a0: np.ndarray,
               b0: np.ndarray, offset0: np.ndarray, slope0: np.ndarray, slope_free: bool, *,
               max_nfev: int | None = None) -> FinalFit:
    """Eq. 16-17 with the amplitude driven by the commanded u: u = c + e (x - x_mid) + f_r(x, u)."""
    n_ord = np.asarray(orders, dtype=float)
    h, r = n_ord.size, stack.n_runs
    dx = stack.x - stack.x_ref
    na = h if slope_free else 0

    def unpack(p):
        period = p[0]
        q = p[1:1 + h]
        a = p[1 + h:1 + h + na] if slope_free else np.zeros(h)
        b = p[1 + h + na:1 + 2 * h + na]
        c = p[1 + 2 * h + na:1 + 2 * h + na + r]
        e = p[1 + 2 * h + na + r:]
        return period, q, a, b, c, e

    def parts(p):
        period, q, a, b, c, e = unpack(p)
        g = np.outer(stack.u, a) + b
        return (period, g, *_harmonic_model(stack, dx, n_ord, period, q, g, c, e))

    def amplitude_columns(j, s):
        if slope_free:
            j[:, 1 + h:1 + 2 * h] = stack.u[:, None] * s
        j[:, 1 + h + na:1 + 2 * h + na] = s

    fun, jac = _weighted_problem(stack, dx, n_ord, parts, amplitude_columns, 1 + 2 * h + na)

    parts0 = [[period0], phase0] + ([a0] if slope_free else []) + [b0, offset0, slope0]
    p0 = np.concatenate(parts0)
    sol = least_squares(fun, p0, jac=jac, x_scale="jac", method="lm", max_nfev=max_nfev)
    cov, s2, factor = _covariance(sol.jac, sol.fun, stack)
    period, q, a, b, c, e = unpack(sol.x)
    return FinalFit(float(period), q.copy(), a.copy(), b.copy(), c.copy(), e.copy(), cov, slope_free,
                    s2, factor, int(sol.nfev), sol.fun, bool(sol.status > 0), str(sol.message))


def final_harmonics(fit: FinalFit, orders: Sequence[int],
                    x_ref: float) -> tuple[list[Harmonic], list[dict]]:
    """Canonical harmonics with their standard deviations (phases moved to the origin x = 0)."""
    h = len(orders)
    na = h if fit.slope_free else 0
    cov = fit.cov
    var_p = cov[0, 0]
    out, stds = [], []
    for i, n in enumerate(orders):
        iq = 1 + i
        ib = 1 + h + na + i
        # q_origin = q_ref - 2 pi n x_ref / P: gradient wrt (q_ref, P) is (1, 2 pi n x_ref / P^2)
        grad_p = TWO_PI * n * x_ref / fit.period ** 2
        var_q = cov[iq, iq] + grad_p ** 2 * var_p + 2 * grad_p * cov[iq, 0]
        q0 = fit.phase_ref[i] - TWO_PI * n * x_ref / fit.period
        harmonic = Harmonic(int(n), float(fit.a[i]), float(fit.b[i]), float(q0)).canonical()
        var_a = cov[1 + h + i, 1 + h + i] if fit.slope_free else 0.0
        out.append(harmonic)
        stds.append({"order": int(n), "a": float(math.sqrt(max(var_a, 0.0))),
                     "b": float(math.sqrt(max(cov[ib, ib], 0.0))),
                     "phase": float(math.sqrt(max(var_q, 0.0)))})
    return out, stds


def _order_significance(fit: FinalFit, orders: Sequence[int], nominal: np.ndarray) -> np.ndarray:
    """Per order: max over runs of |a_n u_r + b_n| / std, u_r the runs' nominal controls."""
    h = len(orders)
    na = h if fit.slope_free else 0
    z = np.zeros(h)
    for i in range(h):
        ib = 1 + h + na + i
        g = fit.a[i] * nominal + fit.b[i]
        var = np.full(nominal.shape, fit.cov[ib, ib])
        if fit.slope_free:
            ia = 1 + h + i
            var = var + nominal ** 2 * fit.cov[ia, ia] + 2 * nominal * fit.cov[ia, ib]
        z[i] = float(np.max(np.abs(g) / np.sqrt(np.clip(var, 1e-300, None))))
    return z


def own_fit(jog: Jog, orders: Sequence[int],
            period0: float) -> tuple[float, dict[int, float], dict[int, float]]:
    """A run's own fit (Table 1): its period, per order amplitude >= 0 and phase at x = 0."""
    w = np.sqrt(jog.count)
    x_ref = jog.x_mid
    n_ord = np.asarray(orders, dtype=float)
    coef, *_ = linear_fit(jog.x, jog.u, w, jog.x_mid, x_ref, period0, orders)
    dx = jog.x - x_ref

    def fun(p):
        phi = TWO_PI * np.outer(dx, n_ord) / p[0]
        m = p[1] + p[2] * dx + np.sin(phi) @ p[3::2] + np.cos(phi) @ p[4::2]
        return w * (jog.u - m)

    def jac(p):
        phi = TWO_PI * np.outer(dx, n_ord) / p[0]
        s, co = np.sin(phi), np.cos(phi)
        dphi_dp = -phi / p[0]
        j = np.empty((dx.size, p.size))
        j[:, 0] = np.sum((co * p[3::2] - s * p[4::2]) * dphi_dp, axis=1)
        j[:, 1] = 1.0
        j[:, 2] = dx
        j[:, 3::2] = s
        j[:, 4::2] = co
        return -w[:, None] * j

    sol = least_squares(fun, np.concatenate([[period0], coef]), jac=jac, x_scale="jac", method="lm")
    period = float(sol.x[0])
    amps, phases = {}, {}
    for i, n in enumerate(orders):
        c, d = sol.x[3 + 2 * i], sol.x[4 + 2 * i]
        amps[int(n)] = float(math.hypot(c, d))
        phases[int(n)] = float((math.atan2(d, c) - TWO_PI * n * x_ref / period) % TWO_PI)
    return period, amps, phases


def signed_amplitudes(jog: Jog, ripple: RippleParams) -> tuple[np.ndarray, np.ndarray, float, float]:
    """A run's amplitudes against the shared phases (Fig. 17): LS of u on [1, x, sin(theta_n + q_n)].

    Returns (amplitude V, std V, offset V, slope V/mm).
    """
    w = np.sqrt(jog.count)
    half_length = 0.5 * jog.length_mm
    cols = [np.ones_like(jog.x), (jog.x - jog.x_mid) / half_length]
    for hm in ripple.harmonics:
        cols.append(np.sin(TWO_PI * hm.order * jog.x / ripple.period + hm.phase))
    a = np.column_stack(cols) * w[:, None]
    coef, inv = solve_normal(a, jog.u * w)
    res = jog.u * w - a @ coef
    dof = max(int(np.count_nonzero(w)) - a.shape[1], 1)
    std = np.sqrt(np.clip(np.diag(inv) * float(res @ res) / dof, 0, None))
    return coef[2:], std[2:], float(coef[0]), float(coef[1] / half_length)



@dataclass
class RippleModels:
    """Steps 4-5: the fits, from the period refinement to the final model.

    n_fits: nonlinear least-squares fits run (the shared-phase fit and each final fit);
    nfev: their residual evaluations. not_converged: one line per fit that stopped on the
    evaluation budget instead of a tolerance (empty when every fit converged).
    """

    final: FinalFit
    orders: list[int]
    x_ref: float
    slope_free: bool
    regression: dict[str, dict[str, float]]
    rejected: list[dict]
    significance: dict[int, float]
    nfev: int
    n_fits: int = 0
    not_converged: list[str] = field(default_factory=list)


def fit_models(jogs: Sequence[Jog], search: SpectralSearch, settings: RippleSettings) -> RippleModels:
    """Steps 4-5 (module docstring): the period refined, the shared-phase fit, eq. 17 and the
    final model with only significant orders.

    Raises StageError when no candidate order stays significant in the final fit.
    """
    candidates = search.candidates
    h = len(candidates)
    # per-run linear fits at the refined period: noise levels and starting values
    period = refine_period(jogs, search.period_mm, candidates)
    x_ref = float(np.mean(np.concatenate([j.x for j in jogs])))
    coefs = []
    for j in jogs:
        w = np.sqrt(j.count)
        coef, _, ssr = linear_fit(j.x, j.u, w, j.x_mid, x_ref, period, candidates)
        j.sigma_V = max(math.sqrt(ssr / max(int(np.count_nonzero(w)) - coef.size, 1)), 1e-12)
        coefs.append(coef)
    coefs = np.array(coefs)
    c_sin, c_cos = coefs[:, 2::2], coefs[:, 3::2]  # (R, H)
    phase0 = np.empty(h)
    for i in range(h):
        # principal axis of the runs' (c, d) points: the shared phase up to pi, so the
        # amplitudes keep their sign where g_n(u) crosses zero between loads
        pts = np.column_stack([c_sin[:, i], c_cos[:, i]])
        vec = np.linalg.eigh(pts.T @ pts)[1][:, 1]
        phase0[i] = math.atan2(vec[1], vec[0])
    amp0 = c_sin * np.cos(phase0) + c_cos * np.sin(phase0)
    stack = Stack(jogs, x_ref)
    budget = settings.max_nfev
    shared = _fit_shared_phase(stack, candidates, period, phase0, amp0, coefs[:, 0], coefs[:, 1],
                               max_nfev=budget)
    not_converged = [] if shared.converged else [f"shared-phase fit: {shared.status}"]

    # eq. 17 on the nominal controls (means over whole periods)
    for j in jogs:
        j.nominal_V = whole_period_mean(j, shared.period)[0]
    nominal = np.array([j.nominal_V for j in jogs])
    slope_free = len(jogs) > 1 and float(np.ptp(nominal)) >= settings.min_control_spread_V
    reg_a, reg_b = _regress_amplitudes(shared.amplitude, shared.amplitude_std, nominal, slope_free)
    regression = {str(n): {"a": float(reg_a[i]), "b": float(reg_b[i])} for i, n in enumerate(candidates)}

    # the final model, dropping the least significant order until every order is significant
    orders = list(candidates)
    start = (shared.period, shared.phase_ref, reg_a, reg_b, shared.offset, shared.slope)
    rejected: list[dict] = []
    significance: dict[int, float] = {}
    nfev, n_fits = shared.nfev, 1
    while True:
        final = _fit_final(stack, orders, *start, slope_free=slope_free, max_nfev=budget)
        nfev += final.nfev
        n_fits += 1
        if not final.converged:
            not_converged.append(f"final fit of orders {orders}: {final.status}")
        z = _order_significance(final, orders, nominal)
        significance.update({n: float(zn) for n, zn in zip(orders, z)})
        k = int(np.argmin(z))
        if z[k] >= settings.significance_sigma:
            break
        rejected.append({"order": int(orders[k]), "stage": "least squares",
                         "significance_sigma": float(z[k])})
        keep = [i for i in range(len(orders)) if i != k]
        if not keep:
            raise StageError("ripple stage: no significant ripple found: the spectral candidates "
                             f"{candidates} all fall below {settings.significance_sigma:g} standard "
                             f"deviations in the least-squares fit ({search.criterion})")
        orders = [orders[i] for i in keep]
        start = (final.period, final.phase_ref[keep], final.a[keep], final.b[keep], final.offset, final.slope)
    return RippleModels(final, orders, x_ref, slope_free, regression, rejected, significance, nfev, n_fits,
                        not_converged)



def _regress_amplitudes(amplitude: np.ndarray, amplitude_std: np.ndarray, nominal: np.ndarray,
                        slope_free: bool) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 17: weighted LS of the signed amplitudes on the nominal control, per order."""
    h = amplitude.shape[1]
    a = np.zeros(h)
    b = np.zeros(h)
    for i in range(h):
        w = 1.0 / np.clip(amplitude_std[:, i], 1e-12, None)
        if slope_free:
            design = np.column_stack([nominal, np.ones_like(nominal)]) * w[:, None]
            coef, *_ = np.linalg.lstsq(design, amplitude[:, i] * w, rcond=None)
            a[i], b[i] = coef
        else:
            b[i] = float(np.sum(w ** 2 * amplitude[:, i]) / np.sum(w ** 2))
    return a, b

