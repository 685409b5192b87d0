"""Force-ripple stage (dissertation 2.3, eq. 16-17; model.md "Force ripple").

Input: the ``ripple`` runs of a campaign, constant-speed jogs (~4 mm/s) under a stabilising
position controller, one run per constant load. While the axis moves at constant speed the
controller's output balances friction, load and ripple, so the variation of u along x is the
ripple (eq. 16-17):

    u(x) ~ c + f_r(x, u),  f_r(x, u) = sum_n (a_n u + b_n) sin(2 pi n x / P + q_n)

Steps of `fit_ripple`:

1. steady-state window of each jog (`_steady.find_steady_window`: start transient and a
   final stop left out);
2. equal-distance resampling: u averaged in bins of ``resample_step_mm`` along x, each
   command u[k] placed where it acts (the middle of x_k -> x_k+1, it is held over the
   sample) and each bin at the mean x of its samples;
3. amplitude spectra (Hann window, Fig. 16); significant peaks stand above ``peak_ratio``
   times the median amplitude of the band around them and above ``min_amplitude_V``; the
   fundamental f1 = 1/P is the largest spacing that puts the significant peaks of all runs
   on integer multiples (so a weak or absent fundamental is no obstacle); the candidate
   orders are the multiples that carry a significant peak, limited to 1..max_order;
4. the period refined by variable projection (linear harmonic fits per run over a grid
   of P), then nonlinear least squares (`scipy.optimize.least_squares`) on the resampled
   data of all runs with a shared period, a shared phase per order and a signed amplitude
   per run and order (plus per run an offset and a linear trend in x); each run's own fit
   (own period, free phase per order) fills Table 1 as a diagnostic;
5. eq. 17: the per-run signed amplitudes regressed on the runs' nominal control (the mean
   of u over whole periods) give a_n, b_n; the final fit refines P, a_n, b_n, q_n with
   the amplitude driven by the commanded u, as the plant and the compensator use it
   (model.md). That form also explains the products of harmonics that a constant
   amplitude would leave as spurious orders (a_2 u carries the order-1 ripple of u and
   shows up at orders 1 and 3). An order is kept only if in this final fit its amplitude,
   at the nominal control of at least one run, exceeds ``significance_sigma`` standard
   deviations;
6. residual RMS of u minus the model per run.

Sign convention of model.md: every harmonic reported with b_n >= 0, q_n in [0, 2 pi).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import Harmonic, Params, RippleParams
from . import _spectrum as spec
from ._steady import SteadySettings, SteadyWindow, find_steady_window

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class RippleSettings:
    """Numerical choices of the ripple stage (units in the names).

    max_order: highest harmonic order considered (orders 1..max_order).
    resample_step_mm: bin width of the equal-distance resampling; well below the shortest
        period of interest (P / max_order).
    steady: how the steady-speed window of a jog is found; ``skip_s`` always skipped.
    min_periods: a steady window must cover at least this many fundamental periods.
    period_range_mm: optional (min, max) prior on the fundamental period P, e.g. from the
        motor's pole pitch. Without it the fundamental is the largest common spacing of the
        peaks, so a ripple with only even orders is reported at P/2.
    peak_ratio: a spectral peak is significant above this multiple of the median amplitude
        within ``noise_band_bins`` resolution bins (1/L) around it ...
    min_amplitude_V: ... and above this absolute floor (about one 16-bit DAC step over ±10 V).
    significance_sigma: final-fit amplitude, in standard deviations, for an order to be kept.
    zero_padding: FFT length as a multiple of the longest resampled window.
    max_frequency_per_mm: highest spatial frequency searched for peaks.
    min_control_spread_V: below this spread of the runs' nominal controls (or with one
        run) the amplitude slopes a_n are fixed at 0.
    max_raw_points: decimation limit of the raw time series kept for the figures.
    """

    max_order: int = 12
    resample_step_mm: float = 0.02
    steady: SteadySettings = SteadySettings(skip_s=1.0)
    min_periods: float = 3.0
    period_range_mm: tuple[float, float] | None = None
    peak_ratio: float = 6.0
    noise_band_bins: float = 25.0
    min_amplitude_V: float = 3e-4
    significance_sigma: float = 4.0
    zero_padding: int = 8
    max_frequency_per_mm: float = 5.0
    min_control_spread_V: float = 0.05
    max_raw_points: int = 5000

    def check(self) -> None:
        """Raise StageError naming the first setting out of its allowed range."""
        if not (isinstance(self.max_order, int) and 1 <= self.max_order <= 200):
            raise StageError(f"max_order must be an integer in 1..200, got {self.max_order!r}")
        positive = ("resample_step_mm", "min_periods", "peak_ratio", "noise_band_bins",
                    "significance_sigma", "max_frequency_per_mm")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise StageError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("min_amplitude_V", "min_control_spread_V"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise StageError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.noise_band_bins <= spec.MAIN_LOBE_BINS + 2:
            raise StageError(f"noise_band_bins must exceed {spec.MAIN_LOBE_BINS + 2}, got "
                             f"{self.noise_band_bins}")
        if not (isinstance(self.zero_padding, int) and self.zero_padding >= 1):
            raise StageError(f"zero_padding must be an integer >= 1, got {self.zero_padding!r}")
        if not (isinstance(self.max_raw_points, int) and self.max_raw_points >= 10):
            raise StageError(f"max_raw_points must be an integer >= 10, got {self.max_raw_points!r}")
        if self.period_range_mm is not None:
            lo, hi = self.period_range_mm
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise StageError(f"period_range_mm must be (min, max) with 0 < min < max mm, "
                                 f"got {self.period_range_mm!r}")
        self.steady.check()


@dataclass(frozen=True)
class RippleRunRow:
    """One row of Table 1: a jog and its own fit.

    nominal_control_V: mean of u over whole periods of the final P (eq. 17's u_nominal).
    period_mm: the run's own period. amplitude_V / phase_rad: per order, the run's own fit
    with a free phase (amplitude >= 0, phase in [0, 2 pi)). signed_amplitude_V (and its
    std): the run's amplitude against the shared phase q_n of the final model (Fig. 17).
    residual_rms_V: RMS of u minus the final model over the raw samples of the window.
    """

    label: str
    load: str | None
    nominal_control_V: float
    period_mm: float
    amplitude_V: Mapping[int, float]
    phase_rad: Mapping[int, float]
    signed_amplitude_V: Mapping[int, float]
    signed_amplitude_std_V: Mapping[int, float]
    residual_rms_V: float
    speed_mm_s: float
    window_s: tuple[float, float]
    periods_covered: float

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for key in ("amplitude_V", "phase_rad", "signed_amplitude_V", "signed_amplitude_std_V"):
            out[key] = {str(k): float(v) for k, v in getattr(self, key).items()}
        out["window_s"] = [float(v) for v in self.window_s]
        return out


@dataclass(frozen=True)
class RippleResult:
    """Result of `fit_ripple`.

    params: the identified ripple (eq. 16-17, canonical signs). orders: its harmonic orders.
    table: Table 1, one `RippleRunRow` per run. uncertainty: standard deviations of P and of
    a_n, b_n, q_n from the Jacobian. diagnostics: JSON-serialisable details (criterion,
    peaks, orders considered and rejected, residuals). artifacts: arrays for the figures.
    """

    params: RippleParams
    orders: tuple[int, ...]
    table: tuple[RippleRunRow, ...]
    uncertainty: dict[str, Any]
    diagnostics: dict[str, Any]
    artifacts: dict[str, np.ndarray] = field(repr=False)
    success: bool = True
    message: str = ""


# --------------------------------------------------------------------------------------
# metric


def ripple_function_error(fitted: RippleParams | Params | None, truth: RippleParams | Params, *,
                          u_range_V: tuple[float, float] = (-1.5, 1.5), n_x: int = 512,
                          n_u: int = 31) -> float:
    """Relative RMS error of a ripple function: RMS(f_fit - f_true) / RMS(f_true).

    Both evaluated (eq. 16-17) on a grid of x over one period of the truth, [0, P_true)
    mm, and of u over ``u_range_V``. ``fitted`` None means no ripple (error 1.0).
    """
    true_ripple = truth.ripple if isinstance(truth, Params) else truth
    fit_ripple_ = fitted.ripple if isinstance(fitted, Params) else fitted
    if true_ripple is None:
        raise StageError("ripple_function_error: the truth has no ripple")
    x = np.linspace(0.0, true_ripple.period, n_x, endpoint=False)
    u = np.linspace(u_range_V[0], u_range_V[1], n_u)
    xx, uu = np.meshgrid(x, u)
    f_true = true_ripple.force(xx, uu)
    rms_true = float(np.sqrt(np.mean(f_true ** 2)))
    if not rms_true > 0:
        raise StageError("ripple_function_error: the true ripple is zero on the grid")
    f_fit = fit_ripple_.force(xx, uu) if fit_ripple_ is not None else np.zeros_like(f_true)
    return float(np.sqrt(np.mean((f_fit - f_true) ** 2)) / rms_true)


# --------------------------------------------------------------------------------------
# data preparation


@dataclass
class _Jog:
    """A ripple run reduced to its steady window and resampled on a uniform x grid."""

    index: int
    run: Run
    label: str
    window: SteadyWindow
    x: np.ndarray  # mm, mean x of each bin's samples (centre of an empty bin), pitch ~ step
    u: np.ndarray  # V, bin means (empty bins interpolated): equally spaced for the spectrum
    count: np.ndarray  # samples per bin
    x_mid: float  # mm, centre of the window (trend reference)
    length_mm: float
    sigma_V: float = float("nan")  # per-sample noise, from the first linear fit
    nominal_V: float = float("nan")

    @property
    def resolution_per_mm(self) -> float:
        return 1.0 / self.length_mm


def _prepare(run: Run, index: int, settings: RippleSettings) -> _Jog:
    label = run.label or run.file or f"ripple run {index}"
    t = np.asarray(run.t, dtype=float)
    u = np.asarray(run.u, dtype=float)
    x = np.asarray(run.x, dtype=float)
    if t.ndim != 1 or t.shape != u.shape or t.shape != x.shape:
        raise StageError(f"{label}: t, u and x must be 1-D arrays of the same length")
    if t.size < 10 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(u)) and np.all(np.isfinite(x))):
        raise StageError(f"{label}: needs at least 10 finite samples of t, u and x")
    window = find_steady_window(t, x, settings.steady, name=label)
    sl = slice(window.start, window.stop)
    xw, uw = _hold_positions(x, window.start, window.stop), u[sl]
    step = settings.resample_step_mm
    direction = 1.0 if window.speed_mm_s > 0 else -1.0
    backtrack = np.maximum.accumulate(direction * xw) - direction * xw
    if backtrack.max() > step:
        raise StageError(f"{label}: x is not monotone in the steady window ({window.t_start_s:.3g}-"
                         f"{window.t_stop_s:.3g} s): it moves back by {backtrack.max():.3g} mm, more "
                         f"than the resampling step {step} mm")
    x_lo, x_hi = float(xw.min()), float(xw.max())
    n_bins = int(math.floor((x_hi - x_lo) / step))
    if n_bins < 16:
        raise StageError(f"{label}: the steady window covers only {x_hi - x_lo:.3g} mm of travel")
    k = np.clip(((xw - x_lo) / step).astype(np.int64), 0, n_bins - 1)
    count = np.bincount(k, minlength=n_bins).astype(float)
    u_sums = np.bincount(k, weights=uw, minlength=n_bins)
    x_sums = np.bincount(k, weights=xw, minlength=n_bins)
    centres = x_lo + (np.arange(n_bins) + 0.5) * step
    # the partly covered end bins are dropped
    count, u_sums, x_sums, centres = count[1:-1], u_sums[1:-1], x_sums[1:-1], centres[1:-1]
    filled = count > 0
    u_grid = np.empty(centres.size)
    u_grid[filled] = u_sums[filled] / count[filled]
    if not filled.all():
        u_grid[~filled] = np.interp(centres[~filled], centres[filled], u_grid[filled])
    # a bin's mean u belongs to its samples' mean x, not to its centre: samples on a regular
    # pitch start at the first bin's left edge, so centres would misplace them by ~half a pitch
    x_grid = centres.copy()
    x_grid[filled] = x_sums[filled] / count[filled]
    length = float(centres[-1] - centres[0] + step)
    return _Jog(index=index, run=run, label=label, window=window, x=x_grid, u=u_grid, count=count,
                x_mid=float(0.5 * (centres[0] + centres[-1])), length_mm=length)


def _hold_positions(x: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Where each command u[k] of ``start:stop`` acts: the middle of the travel x_k -> x_k+1, mm.

    u[k] is held over [t_k, t_k + T) (campaign sample convention) while the axis moves from
    x_k to x_k+1, so it balances the ripple averaged over that stretch; placing it at x_k
    would shift every phase by 2 pi n v T / (2 P).
    """
    nxt = x[start + 1:stop + 1]
    if nxt.size < stop - start:  # the window ends at the last sample: extrapolate one step
        nxt = np.append(nxt, 2.0 * x[stop - 1] - x[stop - 2])
    return 0.5 * (x[start:stop] + nxt)


def _whole_period_mean(jog: _Jog, period_mm: float) -> tuple[float, int]:
    """Mean of the resampled u over the largest whole number of periods, centred in the window."""
    n_periods = int(math.floor(jog.length_mm / period_mm))
    if n_periods < 1:
        return float(np.mean(jog.u)), 0
    half = 0.5 * n_periods * period_mm
    inside = np.abs(jog.x - jog.x_mid) < half
    return float(np.mean(jog.u[inside])), n_periods


# --------------------------------------------------------------------------------------
# least squares pieces


class _Stack:
    """The resampled data of all runs stacked for the joint fits (weights sqrt(count)/sigma)."""

    def __init__(self, jogs: Sequence[_Jog], x_ref: float) -> None:
        self.n_runs = len(jogs)
        self.x = np.concatenate([j.x for j in jogs])
        self.u = np.concatenate([j.u for j in jogs])
        self.run = np.concatenate([np.full(j.x.size, i) for i, j in enumerate(jogs)])
        self.xc = np.concatenate([j.x - j.x_mid for j in jogs])
        sigma = np.array([j.sigma_V for j in jogs])
        self.w = np.concatenate([np.sqrt(j.count) for j in jogs]) / sigma[self.run]
        self.x_ref = x_ref
        self.n_used = int(np.count_nonzero(self.w > 0))


def _linear_fit(x: np.ndarray, u: np.ndarray, w: np.ndarray, x_mid: float, x_ref: float, period: float,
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
    coef, _ = _solve_normal(a, u * w)
    res = u * w - a @ coef
    coef[1] /= half_length
    return coef, res, float(res @ res)


def _solve_normal(a: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of a tall, well-conditioned system by the normal equations.

    Returns (coefficients, (A^T A)^-1). The products go through einsum, not BLAS: these
    problems are small, and a threaded BLAS on a busy machine costs more than it saves.
    """
    ata = np.einsum("ki,kj->ij", a, a)
    aty = np.einsum("ki,k->i", a, y)
    inv = np.linalg.pinv(ata)
    return inv @ aty, inv


def _refine_period(jogs: Sequence[_Jog], period0: float, orders: Sequence[int]) -> float:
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
        return sum(_linear_fit(j.x, j.u, np.sqrt(j.count), j.x_mid, j.x_mid, period, orders)[2]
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


def _covariance(jac: np.ndarray, residual: np.ndarray, stack: _Stack) -> tuple[np.ndarray, float, float]:
    """(covariance, residual variance scale s^2, autocorrelation factor) of a weighted fit."""
    dof = max(stack.n_used - jac.shape[1], 1)
    s2 = float(residual @ residual) / dof
    factor = _autocorrelation_factor(residual, stack.run, stack.n_runs)
    cov = np.linalg.pinv(np.einsum("ki,kj->ij", jac, jac)) * s2 * factor
    return cov, s2, factor


@dataclass
class _SharedPhaseFit:
    period: float
    phase_ref: np.ndarray  # (H,) phase at x_ref
    amplitude: np.ndarray  # (R, H) signed
    amplitude_std: np.ndarray
    offset: np.ndarray
    slope: np.ndarray
    nfev: int


def _fit_shared_phase(stack: _Stack, orders: Sequence[int], period0: float, phase0: np.ndarray,
                      amplitude0: np.ndarray, offset0: np.ndarray, slope0: np.ndarray) -> _SharedPhaseFit:
    """Shared P, shared phase per order, signed amplitude per run and order (Table 1 -> eq. 17)."""
    n_ord = np.asarray(orders, dtype=float)
    h, r = n_ord.size, stack.n_runs
    dx = stack.x - stack.x_ref

    def unpack(p):
        return (p[0], p[1:1 + h], p[1 + h:1 + h + r * h].reshape(r, h),
                p[1 + h + r * h:1 + h + r * h + r], p[1 + h + r * h + r:])

    def model_parts(p):
        period, q, amp, c, e = unpack(p)
        phi = TWO_PI * np.outer(dx, n_ord) / period + q
        s, co = np.sin(phi), np.cos(phi)
        a_rows = amp[stack.run]
        m = c[stack.run] + e[stack.run] * stack.xc + np.sum(a_rows * s, axis=1)
        return period, a_rows, s, co, m

    def fun(p):
        *_, m = model_parts(p)
        return stack.w * (stack.u - m)

    def jac(p):
        period, a_rows, s, co, _ = model_parts(p)
        j = np.zeros((stack.x.size, p.size))
        dphi_dp = -TWO_PI * np.outer(dx, n_ord) / period ** 2
        j[:, 0] = np.sum(a_rows * co * dphi_dp, axis=1)
        j[:, 1:1 + h] = a_rows * co
        base = 1 + h
        for k in range(r):
            rows = stack.run == k
            j[rows, base + k * h:base + (k + 1) * h] = s[rows]
            j[rows, base + r * h + k] = 1.0
            j[rows, base + r * h + r + k] = stack.xc[rows]
        return -stack.w[:, None] * j

    p0 = np.concatenate([[period0], phase0, amplitude0.ravel(), offset0, slope0])
    sol = least_squares(fun, p0, jac=jac, x_scale="jac", method="lm")
    cov, *_ = _covariance(sol.jac, sol.fun, stack)
    period, q, amp, c, e = unpack(sol.x)
    amp_std = np.sqrt(np.clip(np.diag(cov)[1 + h:1 + h + r * h], 0, None)).reshape(r, h)
    return _SharedPhaseFit(float(period), q.copy(), amp.copy(), amp_std, c.copy(), e.copy(), int(sol.nfev))


@dataclass
class _FinalFit:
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


def _fit_final(stack: _Stack, orders: Sequence[int], period0: float, phase0: np.ndarray, a0: np.ndarray,
               b0: np.ndarray, offset0: np.ndarray, slope0: np.ndarray, slope_free: bool) -> _FinalFit:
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
        phi = TWO_PI * np.outer(dx, n_ord) / period + q
        s, co = np.sin(phi), np.cos(phi)
        g = np.outer(stack.u, a) + b
        m = c[stack.run] + e[stack.run] * stack.xc + np.sum(g * s, axis=1)
        return period, g, s, co, m

    def fun(p):
        *_, m = parts(p)
        return stack.w * (stack.u - m)

    def jac(p):
        period, g, s, co, _ = parts(p)
        j = np.zeros((stack.x.size, p.size))
        dphi_dp = -TWO_PI * np.outer(dx, n_ord) / period ** 2
        j[:, 0] = np.sum(g * co * dphi_dp, axis=1)
        j[:, 1:1 + h] = g * co
        if slope_free:
            j[:, 1 + h:1 + 2 * h] = stack.u[:, None] * s
        j[:, 1 + h + na:1 + 2 * h + na] = s
        base = 1 + 2 * h + na
        for k in range(r):
            rows = stack.run == k
            j[rows, base + k] = 1.0
            j[rows, base + r + k] = stack.xc[rows]
        return -stack.w[:, None] * j

    parts0 = [[period0], phase0] + ([a0] if slope_free else []) + [b0, offset0, slope0]
    p0 = np.concatenate(parts0)
    sol = least_squares(fun, p0, jac=jac, x_scale="jac", method="lm")
    cov, s2, factor = _covariance(sol.jac, sol.fun, stack)
    period, q, a, b, c, e = unpack(sol.x)
    return _FinalFit(float(period), q.copy(), a.copy(), b.copy(), c.copy(), e.copy(), cov, slope_free,
                     s2, factor, int(sol.nfev), sol.fun)


def _final_harmonics(fit: _FinalFit, orders: Sequence[int],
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


def _order_significance(fit: _FinalFit, orders: Sequence[int], nominal: np.ndarray) -> np.ndarray:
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


def _own_fit(jog: _Jog, orders: Sequence[int],
             period0: float) -> tuple[float, dict[int, float], dict[int, float]]:
    """A run's own fit (Table 1): its period, per order amplitude >= 0 and phase at x = 0."""
    w = np.sqrt(jog.count)
    x_ref = jog.x_mid
    n_ord = np.asarray(orders, dtype=float)
    coef, *_ = _linear_fit(jog.x, jog.u, w, jog.x_mid, x_ref, period0, orders)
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


def _signed_amplitudes(jog: _Jog, ripple: RippleParams) -> tuple[np.ndarray, np.ndarray, float, float]:
    """A run's amplitudes against the shared phases (Fig. 17): LS of u on [1, x, sin(theta_n + q_n)].

    Returns (amplitude V, std V, offset V, slope V/mm).
    """
    w = np.sqrt(jog.count)
    half_length = 0.5 * jog.length_mm
    cols = [np.ones_like(jog.x), (jog.x - jog.x_mid) / half_length]
    for hm in ripple.harmonics:
        cols.append(np.sin(TWO_PI * hm.order * jog.x / ripple.period + hm.phase))
    a = np.column_stack(cols) * w[:, None]
    coef, inv = _solve_normal(a, jog.u * w)
    res = jog.u * w - a @ coef
    dof = max(int(np.count_nonzero(w)) - a.shape[1], 1)
    std = np.sqrt(np.clip(np.diag(inv) * float(res @ res) / dof, 0, None))
    return coef[2:], std[2:], float(coef[0]), float(coef[1] / half_length)


# --------------------------------------------------------------------------------------
# the stage


def fit_ripple(runs: Sequence[Run], *, settings: RippleSettings = RippleSettings()) -> RippleResult:
    """Identify the force ripple (eq. 16-17) from the ``ripple`` runs among ``runs``.

    See the module docstring for the steps. Raises StageError when there are no ripple
    runs, when a run's steady window covers fewer than ``settings.min_periods`` periods
    (or shows significant content at a longer period), or when nothing significant is
    found (the pipeline then skips ripple compensation).
    """
    settings.check()
    ripple_runs = [r for r in runs if r.kind == "ripple"]
    if not ripple_runs:
        raise StageError("ripple stage: the campaign has no 'ripple' runs (constant-speed jogs)")
    jogs = [_prepare(run, i, settings) for i, run in enumerate(ripple_runs)]
    search = _spectral_search(jogs, settings)
    models = _fit_models(jogs, search, settings)
    return _result(jogs, search, models, settings)


@dataclass
class _Search:
    """Step 3: spectra, significant peaks, the fundamental and the candidate orders."""

    frequency: np.ndarray  # cycles/mm, common to every run
    spectra: list[np.ndarray]  # amplitude V per run
    peaks: list[spec.SpectralPeak]
    fundamental: spec.Fundamental
    candidates: list[int]
    criterion: str

    @property
    def period_mm(self) -> float:
        return 1.0 / self.fundamental.frequency_per_mm


def _spectral_search(jogs: Sequence[_Jog], settings: RippleSettings) -> _Search:
    step = settings.resample_step_mm
    length_min = min(j.length_mm for j in jogs)
    n_fft = 1 << int(math.ceil(math.log2(settings.zero_padding * max(j.x.size for j in jogs))))
    spectra = [spec.amplitude_spectrum(j.u, step, n_fft)[1] for j in jogs]
    freq = np.fft.rfftfreq(n_fft, step)
    pooled = np.mean(spectra, axis=0)
    peak_kw = dict(f_max_per_mm=min(settings.max_frequency_per_mm, 0.4 / step), ratio=settings.peak_ratio,
                   floor_V=settings.min_amplitude_V, band_bins=settings.noise_band_bins)
    peaks: list[spec.SpectralPeak] = []
    for j, amp in zip(jogs, spectra):
        peaks += spec.significant_peaks(freq, amp, resolution_per_mm=j.resolution_per_mm,
                                        f_min_per_mm=1.5 * j.resolution_per_mm, source=j.index, **peak_kw)
    peaks += spec.significant_peaks(freq, pooled, resolution_per_mm=1.0 / length_min,
                                    f_min_per_mm=1.5 / length_min, source=-1, **peak_kw)
    criterion = (f"spectral peak > {settings.peak_ratio:g} x median amplitude within "
                 f"{settings.noise_band_bins:g} resolution bins (1/L) around it and > "
                 f"{settings.min_amplitude_V:g} V, in at least one run or in the mean spectrum; "
                 f"then in the final least-squares fit |a_n u + b_n| > {settings.significance_sigma:g} "
                 f"standard deviations at the nominal control of at least one run")
    if not peaks:
        raise StageError("ripple stage: no significant ripple found: no spectral peak of u along x "
                         f"passes the criterion ({criterion})")

    # the fundamental: at least min_periods periods in the shortest window, within the prior
    f_low = settings.min_periods / length_min
    f_high = peak_kw["f_max_per_mm"]
    prior = settings.period_range_mm
    if prior is not None:
        f_low, f_high = max(f_low, 1.0 / prior[1]), min(f_high, 1.0 / prior[0])
    shortest = min(jogs, key=lambda j: j.length_mm)
    if f_low >= f_high:
        raise StageError(f"ripple stage: the shortest steady window ({length_min:.4g} mm, run "
                         f"'{shortest.label}') covers fewer than {settings.min_periods:g} periods of "
                         f"every period allowed by period_range_mm={prior}")
    peak_f = np.array([p.frequency_per_mm for p in peaks])
    fund = spec.fundamental_frequency(peak_f, np.array([0.6 * p.resolution_per_mm for p in peaks]),
                                      np.array([p.amplitude_V for p in peaks]), f_low_per_mm=f_low,
                                      f_high_per_mm=f_high, max_order=settings.max_order)
    if fund is None:
        raise StageError(f"ripple stage: no fundamental period fits the significant peaks at "
                         f"{_fmt_freqs(peak_f)} cycles/mm within the periods "
                         f"{1 / f_high:.4g}..{1 / f_low:.4g} mm")
    too_long = [p for p, n in zip(peaks, fund.orders) if n == 0 and p.frequency_per_mm < f_low
                and (prior is None or p.frequency_per_mm >= 1.0 / prior[1])]
    if too_long:
        worst = max(too_long, key=lambda p: p.ratio)
        long_period = 1.0 / worst.frequency_per_mm
        raise StageError(f"ripple stage: significant content at a period of {long_period:.4g} mm "
                         f"({worst.amplitude_V:.3g} V, {worst.ratio:.3g} x the noise floor) is longer than "
                         f"1/{settings.min_periods:g} of the shortest steady window ({length_min:.4g} mm, "
                         f"{length_min / long_period:.3g} periods, run '{shortest.label}'): the runs cover "
                         f"fewer than {settings.min_periods:g} periods of it; use longer jogs (or state "
                         f"period_range_mm)")
    period = 1.0 / fund.frequency_per_mm
    for j in jogs:
        if j.length_mm < settings.min_periods * period:
            raise StageError(f"ripple stage: run '{j.label}' covers {j.length_mm / period:.3g} periods of "
                             f"{period:.4g} mm in steady state, fewer than {settings.min_periods:g} periods")
    candidates = sorted({int(n) for n in fund.orders if n > 0})
    if period / candidates[-1] < 8 * step:
        raise StageError(f"ripple stage: resample_step_mm={step} is not well below the shortest period "
                         f"of interest ({period / candidates[-1]:.3g} mm, order {candidates[-1]}); "
                         f"use a step below {period / candidates[-1] / 8:.3g} mm")
    return _Search(freq, spectra, peaks, fund, candidates, criterion)


@dataclass
class _Models:
    """Steps 4-5: the fits, from the period refinement to the final model."""

    final: _FinalFit
    orders: list[int]
    x_ref: float
    slope_free: bool
    regression: dict[str, dict[str, float]]
    rejected: list[dict]
    significance: dict[int, float]
    nfev: int


def _fit_models(jogs: Sequence[_Jog], search: _Search, settings: RippleSettings) -> _Models:
    candidates = search.candidates
    h = len(candidates)
    # per-run linear fits at the refined period: noise levels and starting values
    period = _refine_period(jogs, search.period_mm, candidates)
    x_ref = float(np.mean(np.concatenate([j.x for j in jogs])))
    coefs = []
    for j in jogs:
        w = np.sqrt(j.count)
        coef, _, ssr = _linear_fit(j.x, j.u, w, j.x_mid, x_ref, period, candidates)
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
    stack = _Stack(jogs, x_ref)
    shared = _fit_shared_phase(stack, candidates, period, phase0, amp0, coefs[:, 0], coefs[:, 1])

    # eq. 17 on the nominal controls (means over whole periods)
    for j in jogs:
        j.nominal_V = _whole_period_mean(j, shared.period)[0]
    nominal = np.array([j.nominal_V for j in jogs])
    slope_free = len(jogs) > 1 and float(np.ptp(nominal)) >= settings.min_control_spread_V
    reg_a, reg_b = _regress_amplitudes(shared.amplitude, shared.amplitude_std, nominal, slope_free)
    regression = {str(n): {"a": float(reg_a[i]), "b": float(reg_b[i])} for i, n in enumerate(candidates)}

    # the final model, dropping the least significant order until every order is significant
    orders = list(candidates)
    start = (shared.period, shared.phase_ref, reg_a, reg_b, shared.offset, shared.slope)
    rejected: list[dict] = []
    significance: dict[int, float] = {}
    nfev = shared.nfev
    while True:
        final = _fit_final(stack, orders, *start, slope_free=slope_free)
        nfev += final.nfev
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
    return _Models(final, orders, x_ref, slope_free, regression, rejected, significance, nfev)


def _result(jogs: Sequence[_Jog], search: _Search, models: _Models, settings: RippleSettings) -> RippleResult:
    """Step 6 and the report: canonical parameters, Table 1, residuals, artifacts, diagnostics."""
    final, orders = models.final, models.orders
    harmonics, harmonic_std = _final_harmonics(final, orders, models.x_ref)
    params = RippleParams(period=final.period, harmonics=tuple(harmonics))
    freq = search.frequency
    shown = freq <= min(freq[-1], (settings.max_order + 2) / params.period)
    rows, artifacts = [], {}
    amplitude = np.zeros((len(jogs), len(orders)))
    amplitude_std = np.zeros_like(amplitude)
    residual_rms, resampled_rms, windows = {}, {}, {}
    for j in jogs:
        j.nominal_V, n_periods = _whole_period_mean(j, params.period)
        own_period, own_amp, own_phase = _own_fit(j, orders, params.period)
        amplitude[j.index], amplitude_std[j.index], _, _ = _signed_amplitudes(j, params)
        offset, slope = final.offset[j.index], final.slope[j.index]
        x_raw = _hold_positions(np.asarray(j.run.x, dtype=float), j.window.start, j.window.stop)
        u_raw = np.asarray(j.run.u, dtype=float)[j.window.start:j.window.stop]
        raw_model = offset + slope * (x_raw - j.x_mid) + params.force(x_raw, u_raw)
        grid_model = offset + slope * (j.x - j.x_mid) + params.force(j.x, j.u)
        residual_rms[j.label] = float(np.sqrt(np.mean((u_raw - raw_model) ** 2)))
        resampled_rms[j.label] = float(np.sqrt(np.mean((j.u - grid_model)[j.count > 0] ** 2)))
        windows[j.label] = {**j.window.to_dict(), "length_mm": j.length_mm,
                            "periods_covered": j.length_mm / params.period,
                            "whole_periods_averaged": n_periods}
        rows.append(RippleRunRow(
            label=j.label, load=j.run.load, nominal_control_V=float(j.nominal_V), period_mm=own_period,
            amplitude_V=own_amp, phase_rad=own_phase,
            signed_amplitude_V={int(n): float(v) for n, v in zip(orders, amplitude[j.index])},
            signed_amplitude_std_V={int(n): float(v) for n, v in zip(orders, amplitude_std[j.index])},
            residual_rms_V=residual_rms[j.label], speed_mm_s=float(j.window.speed_mm_s),
            window_s=(float(j.window.t_start_s), float(j.window.t_stop_s)),
            periods_covered=float(j.length_mm / params.period)))
        prefix = f"ripple/{j.index}"
        stride = max(1, int(math.ceil(j.run.t.size / settings.max_raw_points)))
        artifacts.update({
            f"{prefix}/x_mm": j.x.copy(),
            f"{prefix}/u_V": j.u.copy(),
            f"{prefix}/model_V": grid_model,
            f"{prefix}/t_s": np.asarray(j.run.t, dtype=float)[::stride].copy(),
            f"{prefix}/u_raw_V": np.asarray(j.run.u, dtype=float)[::stride].copy(),
            f"{prefix}/spectrum_frequency_per_mm": freq[shown].copy(),
            f"{prefix}/spectrum_amplitude_V": search.spectra[j.index][shown].copy(),
        })
    artifacts["ripple/nominal_u_V"] = np.array([j.nominal_V for j in jogs])
    artifacts["ripple/amplitude_V"] = amplitude
    artifacts["ripple/amplitude_std_V"] = amplitude_std
    artifacts["ripple/orders"] = np.array(orders, dtype=float)

    diagnostics = _diagnostics(jogs, search, models, settings)
    diagnostics.update({
        "period_mm": float(params.period),
        "residual_rms_V": residual_rms,
        "resampled_residual_rms_V": resampled_rms,
        "windows": windows,
        "runs": [row.to_dict() for row in rows],
    })
    uncertainty = {
        "period_mm": float(math.sqrt(max(final.cov[0, 0], 0.0))),
        "harmonics": harmonic_std,
        "method": "standard deviations from the Jacobian of the final weighted least-squares fit, "
                  "scaled by the residual variance and a lag-1 autocorrelation factor",
    }
    message = (f"period {params.period:.5g} mm, orders {list(orders)}, residual RMS at most "
               f"{max(residual_rms.values()):.3g} V")
    return RippleResult(params=params, orders=tuple(int(n) for n in orders), table=tuple(rows),
                        uncertainty=uncertainty, diagnostics=diagnostics, artifacts=artifacts,
                        success=True, message=message)


def _diagnostics(jogs: Sequence[_Jog], search: _Search, models: _Models, settings: RippleSettings) -> dict:
    """Orders considered and rejected (with their significance), peaks, fit details; JSON-ready."""
    f1 = search.fundamental.frequency_per_mm
    considered, rejected = [], list(models.rejected)
    for n in range(1, settings.max_order + 1):
        best_amp, best_ratio = 0.0, 0.0
        for j, amp in zip(jogs, search.spectra):
            a_n, floor = spec.amplitude_near(search.frequency, amp, n * f1, j.resolution_per_mm,
                                             settings.noise_band_bins)
            if floor > 0 and a_n / floor > best_ratio:
                best_amp, best_ratio = a_n, a_n / floor
        considered.append({"order": n, "spectral_amplitude_V": float(best_amp),
                           "spectral_ratio": float(best_ratio), "spectral_candidate": n in search.candidates,
                           "least_squares_sigma": models.significance.get(n), "kept": n in models.orders})
        if n not in search.candidates:
            rejected.append({"order": n, "stage": "spectrum", "spectral_ratio": float(best_ratio),
                             "spectral_amplitude_V": float(best_amp)})
    labels = {j.index: j.label for j in jogs}
    orders_of_peaks = search.fundamental.orders
    return {
        "criterion": search.criterion,
        "n_runs": len(jogs),
        "fundamental_frequency_per_mm": float(f1),
        "period_spectral_mm": float(search.period_mm),
        "period_range_mm": list(settings.period_range_mm) if settings.period_range_mm else None,
        "resample_step_mm": float(settings.resample_step_mm),
        "spectral_resolution_per_mm": float(max(j.resolution_per_mm for j in jogs)),
        "peaks": [_peak_dict(p, int(n), labels) for p, n in zip(search.peaks, orders_of_peaks)],
        "unexplained_peaks": [_peak_dict(p, 0, labels)
                              for p, n in zip(search.peaks, orders_of_peaks) if n == 0],
        "orders_candidate": list(search.candidates),
        "orders": [int(n) for n in models.orders],
        "orders_considered": considered,
        "orders_rejected": sorted(rejected, key=lambda e: e["order"]),
        "amplitude_model": "g_n(u) = a_n u + b_n driven by the commanded u (model.md); a per-run "
                           "offset and linear trend in x absorb friction, load and drift",
        "amplitude_slope_fixed_zero": not models.slope_free,
        "eq17_regression": models.regression,
        "noise_rms_V": {j.label: float(j.sigma_V) for j in jogs},
        "covariance_scale": float(models.final.s2),
        "autocorrelation_factor": float(models.final.autocorrelation_factor),
        "nfev": int(models.nfev),
    }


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


def _peak_dict(p: spec.SpectralPeak, order: int, labels: Mapping[int, str]) -> dict[str, Any]:
    return {"frequency_per_mm": p.frequency_per_mm, "amplitude_V": p.amplitude_V,
            "noise_floor_V": p.noise_floor_V, "ratio": p.ratio, "order": order,
            "source": "mean spectrum" if p.source < 0 else labels.get(p.source, str(p.source))}


def _fmt_freqs(f: np.ndarray) -> str:
    return ", ".join(f"{v:.4g}" for v in np.sort(f)[:12])
