"""Rigid-body stage: equivalent motor constant K, viscous c_v, Coulomb f_c and offset (section 2.4).

The dissertation fits the discrete-time model of eq. 23-28,

    v[k+1] = p_d v[k] + theta2 + theta3 u[k],   p_d = exp(-T K c_v),
    theta3 = (1 - p_d) / c_v,                   theta2 = -theta3 (f_c sign(v) + offset),

by least squares on a velocity differenced from the encoder. That velocity is noisy and
sits on the regressor side, so theta1 = p_d is biased (errors in variables), and a
single-direction run cannot tell f_c from a constant offset. This stage fits instead the
inverse dynamic model of model.md ("Rigid body"), continuous in time (eq. 22 with the
offset):

    dv/dt = K (u' - c_v v - f_c sign(v) - offset),   u' = u - f_r(x, u)

as the linear regression (IDIM-LS)

    a = K u' - (K c_v) v - (K f_c) sign(v) - (K offset),   theta = [K, K c_v, K f_c, K offset]

on every ``rigid`` run together: the dissertation's open-loop single-direction runs and
closed-loop back-and-forth runs (the EMPS benchmark's recipe) alike. The ripple f_r is
subtracted when a ripple model is given (eq. 18: "compensated with the identified model");
otherwise it is left to average out over whole periods.

How the errors-in-variables bias is avoided
--------------------------------------------
* Position and control pass through the same zero-phase Butterworth low-pass (order 4,
  100 Hz by default, at most 0.4 of Nyquist; `scipy.signal.filtfilt`). Velocity and
  acceleration are central differences of the filtered position. Encoder quantisation and
  DAC noise are broadband; in the pass band, where the motion lives, they are attenuated
  far below the signal, so the regressors v, sign(v) and u' carry almost no noise.
* The acceleration, the noisiest signal (noise grows with frequency^2 under
  differentiation), is the dependent variable, where zero-mean noise causes no bias.
* Every column is then decimated (zero-phase anti-alias filter, down to ~100 Hz by
  default): the same linear filter on both sides keeps the equation exact ("parallel
  filtering") and removes the filtered noise that would otherwise be strongly correlated
  from sample to sample. sign(v) is formed at the full rate and filtered like the other
  columns, so Coulomb friction is smoothed exactly as the acceleration it produces.
* Samples below a small speed (1 % of the run's peak speed by default) are dropped: there
  sign(v) is ill-defined and the friction is not Coulomb + viscous (Stribeck, pre-sliding).
* Instrumental variables (IDIM-IV, ``estimator="iv"``, the default): the instruments are
  the same columns computed from the simulation of the current model on the measured u
  (open loop) or in the run's known feedback loop with its reference (closed loop),
  iterated from the LS estimate to convergence (3-4 iterations). Simulated signals carry
  neither measurement nor process noise, so the instruments are uncorrelated with the
  equation error even where feedback makes the measured u respond to it. On the EMPS
  benchmark IV gives K within 0.05 % of the published value (LS: 0.22 %), c_v +0.87 %
  (LS +1.01 %), f_c -0.50 % (LS -0.65 %), offset +2.3 % (both); on simulated runs it equals
  LS in open loop and is at least as good in closed loop with process noise.
  ``estimator="ls"`` skips it; when IV runs, the LS estimate is reported beside it
  (``diagnostics["ls"]``), and if a simulation fails the stage falls back to LS and says so.

Timing and gains
----------------
* The command u[k] is held over [t_k, t_k + T) (zero-order hold) while x[k] is read at t_k,
  so the sequence u lags the central-difference acceleration at t_k by T/2. The stage
  centres it, (u[k-1] + u[k]) / 2 (``zoh_alignment``), before the ripple is evaluated at the
  measured x. Without it c_v and f_c are biased in proportion to T (f_c +2 % at 2 ms on
  the twin); on EMPS and on the twin alike the residual is smallest at this half-sample
  shift.
* The decimation filter has unit gain at DC (`_filters.decimate_zero_phase`), so the
  constant offset column needs no filtering; scipy's (and MATLAB's) Chebyshev filter
  has 0.989 there, which would shrink the offset by 1.1 %.

Offset and Coulomb friction are collinear when every run moves in one direction (the
columns sign(v) and 1 coincide): then offset is fixed to 0, f_c absorbs it
(f_c_reported = f_c + offset * sign(v)), and the diagnostics say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import MotorParams, Params, RippleParams
from ..schema import names
from ..model.replay import IDEAL_RIG, simulate_run
from . import _filters as flt
from ._settings import check_type
from .known import NO_KNOWN, KnownParameters
from .result import StageBase, StageProgress, StageRng, StageResult, stage_base
from .rigid_settings import RigidSettings
from .warnings import stage_warnings

_CLOSED_LOOP_TYPES = ("p", "pi", "pd", "pid", "pv")
_THETA_NAMES = ("K", "K*c_v", "K*f_c", "K*offset")

EIV_NOTE = (
    "Regressors u', v and sign(v) come from the same zero-phase low-passed position and control "
    "(Butterworth), where encoder and DAC noise lie far below the signal; the noisiest signal, the "
    "acceleration, is the dependent variable; every column is decimated with the same zero-phase "
    "anti-alias filter, which keeps the equation exact and removes the sample-to-sample correlated "
    "filtered noise; samples below the speed threshold, where sign(v) is ill-defined, are dropped.")


@dataclass(frozen=True, eq=False, kw_only=True)
class RigidResult(StageResult):
    """Outcome of `fit_rigid`.

    params: K mm/(s^2 V), c_v V s/mm, f_c V, offset V (0 when not identifiable); ``motor``
        the same as `MotorParams`.
    uncertainty: standard deviations of K, c_v, f_c (and offset when identified), same units,
        by error propagation from the regression covariance.
    condition_number: of the column-normalised regressor matrix (unit-free).
    relative_error_percent: ||y - Phi theta|| / ||y|| in %, y the filtered acceleration.
    velocity_simulation: how the identified model was simulated on the figure's run (Fig. 23),
        or why it was not ("none: ..."). velocity_relative_error_percent: ||v - v_sim|| / ||v||
        in % on that run, v the filtered measured velocity; None without a simulation.
    nit: IDIM-IV iterations (0 with ``estimator="ls"``); nfev: regressions solved (1 + nit).
    success: False when IDIM-IV was asked for and did not converge (or failed and the LS
        estimate is returned); ``message`` says which.
    offset_identifiable: the offset was estimated apart from f_c (both directions sampled, not
        too collinear); False: it is fixed to 0 and f_c absorbs it (f_c + offset sign(v)).
    n_samples_positive_v, n_samples_negative_v: decimated samples in the regression with v > 0
        and with v < 0 (counts).
    estimator: the estimator whose estimate is returned, "ls" or "iv"; "ls" with
        ``settings.estimator == "iv"`` when IDIM-IV failed (``messages`` says why).
    settings: the `RigidSettings` the stage ran with.
    messages: how the offset and the estimator were handled, one sentence each.
    notes: the stage's warnings (skipped runs, weak excitation, poorly determined parameters),
        one sentence each.
    runs_used: the file of every rigid run in the regression, in campaign order.
    warnings: the stage's own (`warnings.stage_warnings`): stage_failed, the LS fallback when
        IDIM-IV was asked for and failed, poorly determined parameters, its notes.
    """

    motor: MotorParams
    condition_number: float
    relative_error_percent: float
    velocity_simulation: str
    velocity_relative_error_percent: float | None
    offset_identifiable: bool
    n_samples_positive_v: int
    n_samples_negative_v: int
    estimator: str
    settings: RigidSettings
    messages: tuple[str, ...]
    notes: tuple[str, ...]

    def apply(self, params: Params) -> Params:
        """``params`` with this motor."""
        return params.with_(motor=self.motor)

    def unidentified_offset_direction(self, known: KnownParameters) -> int:
        """The direction (+1, -1) every rigid run moved in when this stage fixed the offset to 0
        (its f_c absorbing it, model.md eq. 22); 0 when the offset is known: identified here, or
        fixed or given a prior in ``known``. The direction is the one with more samples."""
        if "offset" in known.fixed or "offset" in known.priors or self.offset_identifiable:
            return 0
        return 1 if self.n_samples_positive_v > self.n_samples_negative_v else -1


@dataclass
class _Columns:
    """Decimated regression columns of one run (mm, mm/s, mm/s^2, V)."""

    a: np.ndarray
    v: np.ndarray
    s: np.ndarray
    u: np.ndarray


@dataclass
class _Prepared:
    run: Run
    sample_time_s: float
    cutoff_hz: float
    factor: int
    edge: int
    keep: np.ndarray  # indices into the decimated arrays
    cols: _Columns  # already restricted to ``keep``
    t: np.ndarray  # decimated times of the kept samples, s
    v_full: np.ndarray  # filtered velocity at the full rate, mm/s
    threshold_mm_s: float
    peak_speed_mm_s: float
    closed_loop: bool
    can_simulate: bool


def _is_closed_loop(run: Run) -> bool:
    return run.controller is not None and run.controller.type != "none"


def _columns(x: np.ndarray, u_eff: np.ndarray, sample_time_s: float, factor: int,
             settings: RigidSettings) -> tuple[_Columns, np.ndarray]:
    """Filter, differentiate and decimate one run's x (mm) and u' (V); also the full-rate v."""
    kw = dict(max_fraction_of_nyquist=settings.max_cutoff_fraction_of_nyquist)
    _, v, a = flt.filtered_derivatives(x, sample_time_s, settings.cutoff_hz, settings.filter_order, **kw)
    u_f = flt.lowpass_zero_phase(u_eff, sample_time_s, settings.cutoff_hz, settings.filter_order, **kw)
    sign = np.sign(v)
    v_r = v
    if not settings.zoh_alignment:
        # u sampled, not held: the acceleration (np.gradient twice) is the triangle average of
        # half-width 2T of x''; put the right-hand side's columns through the same average
        u_f, v_r, sign = (triangle_average(y) for y in (u_f, v, sign))
    a_d = flt.decimate_zero_phase(a, factor)
    v_d = flt.decimate_zero_phase(v_r, factor)
    u_d = flt.decimate_zero_phase(u_f, factor)
    if settings.sign_regressor == "filtered":
        s_d = flt.decimate_zero_phase(sign, factor)
    else:
        s_d = np.sign(v_d)
    return _Columns(a_d, v_d, s_d, u_d), v


def triangle_average(y: np.ndarray) -> np.ndarray:
    """(y[k-1] + 2 y[k] + y[k+1]) / 4: the trapezoid rule of the triangle average of half-width 2T,
    which is what the acceleration of `_filters.filtered_derivatives` (central differences twice,
    gain sinc²(ωT)) makes of x''. Its gain cos²(ωT/2) matches that to second order in ωT."""
    y = np.asarray(y, dtype=np.float64)
    out = y.copy()
    out[1:-1] = 0.25 * (y[:-2] + 2.0 * y[1:-1] + y[2:])
    return out


def zoh_centred(u: np.ndarray) -> np.ndarray:
    """The held command u[k] (over [t_k, t_k + T)) as seen at the sample instants t_k.

    The mean of the zero-order-hold signal over [t_k - T/2, t_k + T/2]: (u[k-1] + u[k]) / 2,
    u[0] at the start. Without it u lags the central-difference acceleration at t_k by T/2,
    which biases c_v and f_c in proportion to T.
    """
    u = np.asarray(u, dtype=np.float64)
    out = u.copy()
    out[1:] = 0.5 * (u[1:] + u[:-1])
    return out


def _effective_u(x: np.ndarray, u: np.ndarray, ripple: RippleParams | None, settings: RigidSettings) -> np.ndarray:
    """u' = u - f_r(x, u), V (eq. 16-18), at the sample instants of x.

    The held command is centred on the sample instants first (`zoh_centred`, when
    ``settings.zoh_alignment``); the ripple, a function of the continuous position, is then
    evaluated at the measured x with that command.
    """
    u_c = zoh_centred(u) if settings.zoh_alignment else np.asarray(u, dtype=np.float64)
    if ripple is None or not ripple.harmonics:
        return u_c
    return u_c - ripple.force(x, u_c)


def _check_run(run: Run) -> None:
    n = run.t.size
    for name in ("t", "u", "x"):
        arr = getattr(run, name)
        if arr is None or np.ndim(arr) != 1 or arr.size != n:
            raise StageError(f"{run.file}: column '{name}' must be a 1-D array of {n} samples")
        if not np.all(np.isfinite(arr)):
            raise StageError(f"{run.file}: column '{name}' has non-finite values")
    if n < 3 or not np.all(np.diff(run.t) > 0):
        raise StageError(f"{run.file}: time must be strictly increasing with at least 3 samples")


def _prepare(run: Run, ripple: RippleParams | None, settings: RigidSettings,
             notes: list[str]) -> _Prepared | None:
    _check_run(run)
    T = run.sample_time
    jitter = float(np.max(np.abs(np.diff(run.t) - T)) / T)
    if jitter > 0.01:
        notes.append(f"{run.file}: sample interval varies by up to {100 * jitter:.1f} % of its median "
                     f"{T * 1e3:.4g} ms; the filters assume uniform sampling")
    factor = flt.decimation_factor(T, settings.decimated_rate_hz)
    u_eff = _effective_u(run.x, run.u, ripple, settings)
    try:
        cols, v_full = _columns(run.x, u_eff, T, factor, settings)
    except StageError as exc:
        raise StageError(f"{run.file}: {exc}") from None
    edge = flt.edge_samples(settings.edge_time_s, T * factor)
    n_dec = cols.a.size
    if n_dec <= 2 * edge:
        notes.append(f"{run.file}: skipped: {run.duration:.3g} s is shorter than twice the edge cut "
                     f"({settings.edge_time_s:g} s)")
        return None
    inner = np.arange(edge, n_dec - edge)
    peak = float(np.max(np.abs(cols.v[inner])))
    if peak < settings.min_peak_speed_mm_s:
        notes.append(f"{run.file}: skipped: too little motion (peak speed {peak:.3g} mm/s < "
                     f"{settings.min_peak_speed_mm_s:g} mm/s)")
        return None
    threshold = max(settings.min_speed_fraction * peak, settings.min_speed_mm_s)
    low = np.abs(v_full) <= threshold
    guard = int(round(settings.low_speed_guard_s / T))
    if guard > 0 and np.any(low):
        low = np.convolve(low.astype(float), np.ones(2 * guard + 1), mode="same") > 0.5
    low_dec = low[::factor]
    keep = inner[(np.abs(cols.v[inner]) > threshold) & ~low_dec[inner]]
    kept = _Columns(cols.a[keep], cols.v[keep], cols.s[keep], cols.u[keep])
    t_dec = run.t[::factor][keep]
    closed = _is_closed_loop(run)
    can_sim = (not closed) or (run.r is not None and run.controller.type in _CLOSED_LOOP_TYPES)
    return _Prepared(run, T, flt.effective_cutoff_hz(T, settings.cutoff_hz,
                                                       max_fraction_of_nyquist=settings.max_cutoff_fraction_of_nyquist),
                     factor, edge, keep, kept, t_dec, v_full, float(threshold), peak, closed, can_sim)


def _design(cols: Sequence[_Columns], with_offset: bool) -> tuple[np.ndarray, np.ndarray]:
    """Phi = [u', -v, -s, -1] (offset column only ``with_offset``), y = a."""
    u = np.concatenate([c.u for c in cols])
    v = np.concatenate([c.v for c in cols])
    s = np.concatenate([c.s for c in cols])
    y = np.concatenate([c.a for c in cols])
    columns = [u, -v, -s]
    if with_offset:
        columns.append(-np.ones_like(u))
    return np.column_stack(columns), y


def _scaled_condition(phi: np.ndarray) -> float:
    norms = np.linalg.norm(phi, axis=0)
    if np.any(norms == 0):
        return math.inf
    return float(np.linalg.cond(phi / norms))


def _theta_to_motor(theta: np.ndarray) -> MotorParams:
    K = float(theta[0])
    offset = float(theta[3] / K) if theta.size > 3 else 0.0
    return MotorParams(K=K, c_v=float(theta[1] / K), f_c=float(theta[2] / K), offset=offset)


def _motor_covariance(theta: np.ndarray, cov_theta: np.ndarray) -> np.ndarray:
    """Covariance of (K, c_v, f_c[, offset]) by first-order propagation from theta's."""
    p = theta.size
    K = theta[0]
    jac = np.zeros((p, p))
    jac[0, 0] = 1.0
    for i in range(1, p):
        jac[i, 0] = -theta[i] / K ** 2
        jac[i, i] = 1.0 / K
    return jac @ cov_theta @ jac.T


def _simulate(prep: _Prepared, motor: MotorParams,
              ripple: RippleParams | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rigid model (+ the given ripple) driven like the run: (x mm, v mm/s, u V).

    `simulate_run` on an ideal rig (no encoder, noise or DAC steps): open loop on the
    measured u, closed loop in the run's feedback loop with its reference and compensation.
    It starts from the filtered velocity with relaxed bristles (z0 = 0); a motor set's
    f_c <= 0 or c_v < 0 is simulated clipped (`simulated_friction`).
    """
    model = Params(motor=motor, ripple=ripple)
    sim = simulate_run(prep.run, model, rig=IDEAL_RIG, sample_time=prep.sample_time_s,
                       v0=float(prep.v_full[0]), z0=0.0)
    return sim.x_true, sim.v, sim.u


def _instruments(preps: Sequence[_Prepared], motor: MotorParams, ripple: RippleParams | None,
                 settings: RigidSettings) -> list[_Columns] | None:
    """IDIM-IV instruments: the regression columns of the simulated model, per run."""
    out = []
    for prep in preps:
        if not prep.can_simulate:
            out.append(prep.cols)  # no model of the loop: the run's rows stay least squares
            continue
        x_sim, _, u_sim = _simulate(prep, motor, ripple)
        if not (np.all(np.isfinite(x_sim)) and np.all(np.isfinite(u_sim))):
            return None
        if prep.closed_loop:
            u_inst = _effective_u(x_sim, u_sim, ripple, settings)
        else:
            u_inst = _effective_u(prep.run.x, prep.run.u, ripple, settings)  # exogenous: its own instrument
        cols, _ = _columns(x_sim, u_inst, prep.sample_time_s, prep.factor, settings)
        k = prep.keep
        out.append(_Columns(cols.a[k], cols.v[k], cols.s[k], cols.u[k]))
    return out


def _ls(phi: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    theta, *_ = np.linalg.lstsq(phi, y, rcond=None)
    n, p = phi.shape
    resid = y - phi @ theta
    sigma2 = float(resid @ resid) / max(n - p, 1)
    cov = sigma2 * np.linalg.inv(phi.T @ phi)
    return theta, cov


def _iv(phi: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    zp = z.T @ phi
    theta = np.linalg.solve(zp, z.T @ y)
    n, p = phi.shape
    resid = y - phi @ theta
    sigma2 = float(resid @ resid) / max(n - p, 1)
    zp_inv = np.linalg.inv(zp)
    cov = sigma2 * zp_inv @ (z.T @ z) @ zp_inv.T
    return theta, cov


def _motor_dict(m: MotorParams) -> dict[str, float]:
    return {"K": m.K, "c_v": m.c_v, "f_c": m.f_c, "offset": m.offset}


def discrete_time_form(motor: MotorParams, sample_time_s: float) -> dict[str, float]:
    """The dissertation's ZOH form (eq. 23-28; model.md) of ``motor`` at ``sample_time_s``.

    v[k+1] = p_d v[k] + theta2 + theta3 u[k] with p_d = exp(-T K c_v), theta3 = (1 - p_d)/c_v
    (mm/(s V); T K when c_v = 0) and theta2 = -theta3 (f_c sign(v) + offset) (mm/s), given for
    each direction.
    """
    T = float(sample_time_s)
    p_d = math.exp(-T * motor.K * motor.c_v)
    theta3 = (1.0 - p_d) / motor.c_v if motor.c_v != 0 else T * motor.K
    return {"sample_time_s": T, "p_d": p_d, "theta3_mm_per_s_V": theta3,
            "theta2_negative_v_mm_s": -theta3 * (-motor.f_c + motor.offset),
            "theta2_positive_v_mm_s": -theta3 * (motor.f_c + motor.offset)}


def fit_rigid(runs: Sequence[Run], base: StageBase | Params = StageBase(), *,
              settings: RigidSettings = RigidSettings(), known: KnownParameters = NO_KNOWN,
              rng: StageRng = None, progress: StageProgress = None) -> RigidResult:
    """Fit K, c_v, f_c and offset on every ``rigid`` run (section 2.4, eq. 21-28; model.md).

    runs: campaign runs; those of kind ``rigid`` are used, all in one regression.
    base: `StageBase` (or a `Params`): its ``params.ripple``, an identified ripple model, is
        subtracted from u (eq. 18); None leaves the ripple in.
    settings: `RigidSettings`.
    known: fixed parameters and priors (`identify.known.KnownParameters`) of K, c_v, f_c,
        offset; applied by `_constrained` on the final regression.
    rng, progress: accepted for the one stage signature (`result`) and unused: the regression
        draws nothing and has no iterations to report.

    Raises `StageError` when there is no rigid run, too little motion, or the regression is
    rank-deficient beyond the offset/Coulomb collinearity handled in the diagnostics.
    """
    check_type("fit_rigid", "settings", settings, RigidSettings)
    check_type("fit_rigid", "known", known, KnownParameters)
    ripple = stage_base(base, "rigid").params.ripple
    reg = _regression(_prepared_runs(runs, ripple, settings), settings)
    est = _estimate(reg, ripple, settings)
    _apply_known(reg, est, known, ripple, settings)
    _quality_notes(reg, est.motor, settings)
    uncertainty, values = _motor_uncertainty(reg, est, settings)
    fit = _fit_quality(reg, est)
    diagnostics = _diagnostics(reg, est, fit, uncertainty, ripple, settings)
    artifacts, figure = _figure(reg.preps, reg.phi, est.theta, est.motor, ripple)
    diagnostics["figure"] = figure
    # IDIM-IV asked for but not converged (or failed: LS returned instead) is not a success
    iterations = int(est.iv_info.get("iterations", 0))
    success = settings.estimator == "ls" or bool(est.iv_info.get("converged", False))
    message = (f"IDIM-{est.estimator.upper()} on {reg.y.size} samples of {len(reg.preps)} run(s): relative error "
               f"{fit.relative_error_percent:.3g} % of the acceleration")
    if settings.estimator == "iv" and not success:
        message += f"; IDIM-IV: {est.iv_info.get('message', 'not converged')}"
    warnings = stage_warnings("rigid", success=success, message=message,
                              fallbacks=_fallbacks(settings, est.estimator, reg.messages), notes=reg.notes)
    return RigidResult(stage="rigid", success=success, message=message, nit=iterations, nfev=1 + iterations,
                       params=values, uncertainty=uncertainty, diagnostics=diagnostics, artifacts=artifacts,
                       intervals={n: (values[n], values[n]) for n in est.fixed_names if n in values},
                       motor=est.motor, condition_number=reg.condition_number,
                       velocity_simulation=figure["velocity"],
                       velocity_relative_error_percent=figure.get("velocity_relative_error_percent"),
                       relative_error_percent=fit.relative_error_percent, offset_identifiable=reg.with_offset,
                       n_samples_positive_v=reg.n_positive_v, n_samples_negative_v=reg.n_negative_v,
                       estimator=est.estimator, settings=settings, messages=tuple(reg.messages),
                       notes=tuple(reg.notes), runs_used=tuple(p.run.file for p in reg.preps), warnings=warnings)


def _fallbacks(settings: RigidSettings, estimator: str, messages: Sequence[str]) -> tuple[str, ...]:
    """The ``fallback`` warning's sentence when the estimate returned is not the one asked for
    (LS when IDIM-IV failed), with the stage's messages as the reason; empty otherwise."""
    if estimator == settings.estimator:
        return ()
    why = "; ".join(str(m) for m in messages) or f"{settings.estimator} failed"
    return (f"{settings.estimator.upper()} was asked for, {estimator.upper()} was used: {why}",)


@dataclass
class _Regression:
    """The regression of `fit_rigid` (eq. 22 as IDIM-LS), shared by its steps.

    preps: the usable runs, prepared. notes: warnings of the stage (``diagnostics["warnings"]``);
    messages: how the offset and the estimator were handled (``diagnostics["messages"]``); both
    filled step by step. n_positive_v, n_negative_v: decimated samples used at v > 0 and v < 0.
    with_offset: the offset column is in the regression (identifiable apart from f_c).
    phi: regressors [u' V, -v mm/s, -sign(v), (-1)] by row; y: filtered acceleration, mm/s^2.
    condition_number: of the column-normalised phi (unit-free).
    """

    preps: list[_Prepared]
    notes: list[str]
    messages: list[str] = field(default_factory=list)
    n_positive_v: int = 0
    n_negative_v: int = 0
    with_offset: bool = False
    phi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    y: np.ndarray = field(default_factory=lambda: np.zeros(0))
    condition_number: float = math.nan


@dataclass
class _Estimate:
    """theta = [K, K c_v, K f_c(, K offset)] and how it was found, step by step.

    theta, cov: the estimate and its covariance (mm/s^2 units of eq. 22's rows). estimator:
    "ls" or "iv", the one whose estimate is returned. motor_ls: the LS estimate as motor
    parameters. iv_info: the IDIM-IV iterations (``diagnostics["iv"]``). known_info: the known
    parameters applied (``diagnostics["known"]``); fixed_names: the motor parameters held.
    known_offset: (value V, std V, "fixed" | "priors") of a known offset taken out of f_c on
    one-direction runs, else None. motor: the final motor parameters.
    """

    theta: np.ndarray
    cov: np.ndarray
    estimator: str
    motor_ls: MotorParams
    iv_info: dict[str, Any]
    known_info: dict[str, Any] = field(default_factory=dict)
    fixed_names: tuple[str, ...] = ()
    known_offset: tuple[float, float, str] | None = None
    motor: MotorParams | None = None


@dataclass(frozen=True)
class _FitQuality:
    """Residuals of the final regression: RMS mm/s^2, relative errors in % (acceleration side and,
    the EMPS benchmark's figure of merit, force side u'), and one JSON-ready entry per run."""

    residual: np.ndarray
    relative_error_percent: float
    relative_error_force_percent: float
    runs: list[dict[str, Any]]


def _prepared_runs(runs: Sequence[Run], ripple: RippleParams | None, settings: RigidSettings) -> _Regression:
    """The start of the regression: the ``rigid`` runs prepared (`_prepare`), the skipped ones noted;
    StageError when none is usable or they leave fewer than ``settings.min_samples`` decimated samples."""
    rigid_runs = [r for r in runs if r.kind == "rigid"]
    if not rigid_runs:
        raise StageError("the rigid-body stage needs at least one run of kind 'rigid'; the campaign has none")
    notes: list[str] = []
    preps = [p for p in (_prepare(r, ripple, settings, notes) for r in rigid_runs) if p is not None]
    if not preps:
        raise StageError("rigid-body stage: no usable rigid run: " + "; ".join(notes))
    n_total = sum(p.cols.a.size for p in preps)
    if n_total < settings.min_samples:
        raise StageError(f"rigid-body stage: too little motion: {n_total} decimated samples above the speed "
                         f"threshold, at least {settings.min_samples} needed")
    return _Regression(preps, notes)


def _regression(reg: _Regression, settings: RigidSettings) -> _Regression:
    """The design of eq. 22: the offset column only when both directions are sampled and it is not
    too collinear with sign(v); StageError when the regression is rank-deficient otherwise."""
    v_all = np.concatenate([p.cols.v for p in reg.preps])
    n_pos, n_neg = int(np.sum(v_all > 0)), int(np.sum(v_all < 0))
    with_offset = min(n_pos, n_neg) >= settings.min_samples_per_direction
    direction = "negative" if n_neg > n_pos else "positive"
    if not with_offset:
        reg.messages.append(
            f"runs move in one direction only ({n_pos} samples at v > 0, {n_neg} at v < 0; "
            f"{settings.min_samples_per_direction} needed in each): f_c and offset are collinear, so offset is "
            f"fixed to 0 and f_c absorbs it (f_c reported = f_c + offset*sign(v), v {direction})")
    phi, y = _design([p.cols for p in reg.preps], with_offset)
    cond = _scaled_condition(phi)
    if with_offset and cond > settings.max_condition_number:
        phi3, _ = _design([p.cols for p in reg.preps], False)
        cond3 = _scaled_condition(phi3)
        if cond3 <= settings.max_condition_number:
            reg.messages.append(f"f_c and offset are nearly collinear (condition number {cond:.3g} > "
                                f"{settings.max_condition_number:g} with the offset, {cond3:.3g} without): offset "
                                "fixed to 0 and absorbed in f_c")
            with_offset, phi, cond = False, phi3, cond3
    col_norms = np.linalg.norm(phi, axis=0)
    rank = int(np.linalg.matrix_rank(phi / col_norms)) if np.all(col_norms > 0) else 0
    if rank < phi.shape[1] or cond > settings.max_condition_number:
        raise StageError(
            f"rigid-body regression is rank-deficient (rank {rank} of {phi.shape[1]}, condition number "
            f"{cond:.3g} > {settings.max_condition_number:g}): the rigid runs do not excite u, v and sign(v) "
            "independently (constant speed or constant command?); use a run with a varying command")
    reg.n_positive_v, reg.n_negative_v, reg.with_offset = n_pos, n_neg, with_offset
    reg.phi, reg.y, reg.condition_number = phi, y, cond
    return reg


def _estimate(reg: _Regression, ripple: RippleParams | None, settings: RigidSettings) -> _Estimate:
    """IDIM-LS, then (``estimator="iv"``) IDIM-IV from it; LS kept, and said, when IV fails."""
    theta_ls, cov_ls = _ls(reg.phi, reg.y)
    if not theta_ls[0] > 0:
        raise StageError(f"rigid-body regression gives K = {theta_ls[0]:.4g} <= 0 mm/(s^2 V): the data do not "
                         "follow dv/dt = K (u - friction); check the sign of u against x")
    est = _Estimate(theta_ls, cov_ls, "ls", _theta_to_motor(theta_ls), {})
    if settings.estimator == "iv":
        theta_iv, cov_iv, est.iv_info = _refine_iv(reg.preps, reg.phi, reg.y, theta_ls, reg.with_offset, ripple,
                                                   settings)
        if theta_iv is not None:
            est.theta, est.cov, est.estimator = theta_iv, cov_iv, "iv"
        else:
            reg.messages.append("IDIM-IV failed (" + est.iv_info.get("message", "") + "); the LS estimate is returned")
    return est


def _apply_known(reg: _Regression, est: _Estimate, known: KnownParameters, ripple: RippleParams | None,
                 settings: RigidSettings) -> None:
    """Known motor parameters on the final regression (`_constrained`), then ``est.motor``; on
    one-direction runs a known offset is taken out of f_c (`_split_known_offset`)."""
    if not known.for_names(_THETA_MOTOR_NAMES).empty:
        z = reg.phi
        if est.estimator == "iv":
            inst = _instruments(reg.preps, _theta_to_motor(est.theta), ripple, settings)
            z = _design(inst, reg.with_offset)[0] if inst is not None else reg.phi
        est.theta, est.cov, est.known_info = _constrained(reg.phi, reg.y, z, est.theta, known, reg.with_offset)
        est.fixed_names = tuple(est.known_info["fixed"])
    est.motor = _theta_to_motor(est.theta)
    if not est.motor.K > 0:
        raise StageError(f"rigid-body stage: identified K = {est.motor.K:.4g} <= 0 mm/(s^2 V)")
    # one direction: the data give f_c + offset*sign(v) only, so a known offset splits it exactly
    one_direction = min(reg.n_positive_v, reg.n_negative_v) < settings.min_samples_per_direction
    est.known_offset = _known_offset(known) if not reg.with_offset and one_direction else None
    if est.known_offset is not None:
        _split_known_offset(reg, est, known)
    elif not reg.with_offset and ("offset" in known.fixed or "offset" in known.priors):
        reg.notes.append("the known offset is not applied: the rigid runs move both ways but f_c and offset are "
                         "too collinear to separate, so the offset is held at 0 and f_c absorbs it")


def _split_known_offset(reg: _Regression, est: _Estimate, known: KnownParameters) -> None:
    """One-direction runs: the known offset (V) taken out of f_c (f_c = the data's f_c - offset sign(v)),
    the one-direction message reworded and the known parameters' record updated."""
    n_pos, n_neg = reg.n_positive_v, reg.n_negative_v
    direction = "negative" if n_neg > n_pos else "positive"
    sign_v = -1 if n_neg > n_pos else 1
    offset_value, offset_std, how = est.known_offset
    est.motor = est.motor.with_offset_moved(offset_value, sign_v)
    applied = (f"runs move in one direction only ({n_pos} samples at v > 0, {n_neg} at v < 0): f_c and "
               f"offset are collinear; the known offset {offset_value:.4g} V ({how}) is taken out of f_c "
               f"(f_c = the data's f_c - offset*sign(v), v {direction})")
    reg.messages[:] = [applied if m.startswith("runs move in one direction only") else m for m in reg.messages]
    known_info = est.known_info
    est.known_info = {**known_info, how: {**known_info.get(how, {}), "offset": (
        offset_value if how == "fixed" else known.priors["offset"].to_dict())},
        "ignored": [n for n in known_info.get("ignored", []) if n != "offset"],
        "offset_applied": "one-direction runs: taken out of f_c"}
    if how == "fixed":
        est.fixed_names = est.fixed_names + ("offset",)


def _quality_notes(reg: _Regression, motor: MotorParams, settings: RigidSettings) -> None:
    """Warnings on weak excitation (condition number) and on a negative c_v or f_c."""
    cond = reg.condition_number
    if cond > settings.warn_condition_number:
        reg.notes.append(f"weak excitation: condition number {cond:.3g} > {settings.warn_condition_number:g}; "
                         "c_v and f_c are sensitive to model error (use runs over a wider speed range)")
    if motor.c_v < 0:
        reg.notes.append(f"identified c_v = {motor.c_v:.4g} V s/mm < 0: viscous friction poorly excited")
    if motor.f_c < 0:
        reg.notes.append(f"identified f_c = {motor.f_c:.4g} V < 0: Coulomb friction poorly excited")


def _motor_uncertainty(reg: _Regression, est: _Estimate,
                       settings: RigidSettings) -> tuple[dict[str, float], dict[str, float]]:
    """(standard deviations, values) of K mm/(s^2 V), c_v V s/mm, f_c V, offset V; a poorly
    determined parameter (std above ``warn_relative_std`` of its value) is noted."""
    cov_motor = _motor_covariance(est.theta, est.cov)
    motor_names = _estimated_names(est.theta)
    std = np.sqrt(np.maximum(np.diag(cov_motor), 0.0))
    uncertainty = {n: float(s) for n, s in zip(motor_names, std)}
    if est.known_offset is not None:  # f_c = (f_c + offset sign v) - offset sign v: both errors
        uncertainty["offset"] = est.known_offset[1]
        uncertainty["f_c"] = float(math.hypot(uncertainty["f_c"], est.known_offset[1]))
    uncertainty.update({n: 0.0 for n in est.fixed_names if n in uncertainty})
    values = _motor_dict(est.motor)
    for name in motor_names:
        if values[name] != 0 and uncertainty[name] > settings.warn_relative_std * abs(values[name]):
            reg.notes.append(f"{name} is poorly determined: standard deviation {uncertainty[name]:.3g} is "
                             f"{100 * uncertainty[name] / abs(values[name]):.3g} % of its value")
    return uncertainty, values


def _estimated_names(theta: np.ndarray) -> list[str]:
    """The motor parameters the regression estimated: K, c_v, f_c (and offset when in theta)."""
    return ["K", "c_v", "f_c", "offset"][: theta.size]


def _fit_quality(reg: _Regression, est: _Estimate) -> _FitQuality:
    """Residuals of the final regression, overall and per run."""
    phi, y = reg.phi, reg.y
    resid = y - phi @ est.theta
    rel_err = float(100.0 * np.linalg.norm(resid) / np.linalg.norm(y))
    # The EMPS benchmark's figure of merit: the model error on the force (here: u') side.
    u_col = phi[:, 0]
    u_pred = u_col - resid / est.motor.K
    rel_err_force = float(100.0 * np.linalg.norm(u_col - u_pred) / np.linalg.norm(u_col))
    per_run = []
    start = 0
    for p in reg.preps:
        n = p.cols.a.size
        r = resid[start:start + n]
        per_run.append({
            "file": p.run.file, "loop": "closed" if p.closed_loop else "open",
            "sample_time_s": p.sample_time_s, "cutoff_hz": p.cutoff_hz, "decimation_factor": p.factor,
            "decimated_rate_hz": 1.0 / (p.sample_time_s * p.factor), "edge_samples_decimated": p.edge,
            "peak_speed_mm_s": p.peak_speed_mm_s, "speed_threshold_mm_s": p.threshold_mm_s,
            "n_samples_used": n,
            "relative_error_percent": float(100.0 * np.linalg.norm(r) / np.linalg.norm(y[start:start + n])),
        })
        start += n
    return _FitQuality(resid, rel_err, rel_err_force, per_run)


def _diagnostics(reg: _Regression, est: _Estimate, fit: _FitQuality, uncertainty: Mapping[str, float],
                 ripple: RippleParams | None, settings: RigidSettings) -> dict[str, Any]:
    """The JSON-ready diagnostics of the stage (params.json), the figure's block aside."""
    theta, motor, values = est.theta, est.motor, _motor_dict(est.motor)
    sample_times = sorted({round(p.sample_time_s, 12) for p in reg.preps})
    diagnostics: dict[str, Any] = {
        "estimator": est.estimator,
        "regression": "a = K*u' - K*c_v*v - K*f_c*sign(v) - K*offset (y: filtered acceleration, mm/s^2; "
                      "u' = u - f_r(x, u) when a ripple model is given)",
        "errors_in_variables": EIV_NOTE + (" IDIM-IV: instruments from the simulated model."
                                           if est.estimator == "iv" else ""),
        "offset_identifiable": bool(reg.with_offset),
        "ripple_compensated": ripple is not None and bool(ripple.harmonics),
        "sign_regressor": settings.sign_regressor,
        "messages": reg.messages,
        "warnings": reg.notes,
        "theta_names": list(_THETA_NAMES[: theta.size]),
        "theta": [float(v) for v in theta],
        "condition_number": reg.condition_number,
        "condition_number_raw": float(np.linalg.cond(reg.phi)),
        "relative_error_percent": fit.relative_error_percent,
        "relative_error_force_percent": fit.relative_error_force_percent,
        "residual_rms_mm_s2": float(np.sqrt(np.mean(fit.residual ** 2))),
        "n_samples_used": int(reg.y.size),
        "n_samples_positive_v": reg.n_positive_v,
        "n_samples_negative_v": reg.n_negative_v,
        "uncertainty_relative_percent": {n: float(100.0 * uncertainty[n] / abs(values[n])) if values[n] != 0
                                         else None for n in _estimated_names(theta)},
        "runs": fit.runs,
        "discrete_time": [discrete_time_form(motor, T) for T in sample_times],
        "ls": _motor_dict(est.motor_ls),
        "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
    }
    if est.iv_info:
        diagnostics["iv"] = est.iv_info
    if est.known_info:
        diagnostics["known"] = est.known_info
    if not reg.with_offset:
        diagnostics["offset_note"] = reg.messages[0] if reg.messages else "offset fixed to 0"
    return diagnostics


def _known_offset(known: KnownParameters) -> tuple[float, float, str] | None:
    """(value V, standard deviation V, "fixed" | "priors") of a known offset, or None."""
    if "offset" in known.fixed:
        return float(known.fixed["offset"]), 0.0, "fixed"
    if "offset" in known.priors:
        prior = known.priors["offset"]
        return float(prior.mean), float(prior.std), "priors"
    return None


#: The motor parameters in theta order (theta = K * [1, c_v, f_c, offset]).
_THETA_MOTOR_NAMES = ("K", "c_v", "f_c", "offset")


def _constrained(phi: np.ndarray, y: np.ndarray, z: np.ndarray, theta_hat: np.ndarray, known: Any,
                 with_offset: bool) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The regression with known motor parameters (identify/known.py): (theta, cov, diagnostics).

    Fixed values are linear constraints on theta = [K, K c_v, K f_c, K offset]: theta_0 = K,
    theta_j = p_j theta_0, so theta = T beta + t0 over the free beta. A prior N(m, std^2) on K
    is the row theta_0 = m weighted by s/std; on p_j (j >= 1) the row theta_j - m theta_0 = 0
    weighted by s/(std K_hat) (linearised at the unconstrained K_hat); s^2 is the residual
    variance of the unconstrained fit. Instruments z (z = phi for least squares) enter as
    two-stage least squares, P_z phi and P_z y, which for as many instruments as parameters
    is the IV estimate itself. The offset is not in the regression of a one-direction
    campaign: `fit_rigid` applies a known one to f_c afterwards.
    """
    p = phi.shape[1]
    names = _THETA_MOTOR_NAMES[:p]
    fixed = {n: float(v) for n, v in known.fixed.items() if n in names}
    priors = {n: pr for n, pr in known.priors.items() if n in names and n not in fixed}
    resid0 = y - phi @ theta_hat
    n_rows = y.size
    s = math.sqrt(float(resid0 @ resid0) / max(n_rows - p, 1))
    # theta = T beta + t0
    columns: list[np.ndarray] = []
    t0 = np.zeros(p)
    if "K" in fixed:
        t0[0] = fixed["K"]
        for j in range(1, p):
            if names[j] in fixed:
                t0[j] = fixed[names[j]] * fixed["K"]
            else:
                col = np.zeros(p)
                col[j] = 1.0
                columns.append(col)
    else:
        col0 = np.zeros(p)
        col0[0] = 1.0
        for j in range(1, p):
            if names[j] in fixed:
                col0[j] = fixed[names[j]]
        columns.append(col0)
        for j in range(1, p):
            if names[j] not in fixed:
                col = np.zeros(p)
                col[j] = 1.0
                columns.append(col)
    T = np.column_stack(columns) if columns else np.zeros((p, 0))
    if z is phi:
        phi_t, y_t = phi, y
    else:
        zz = np.linalg.pinv(z.T @ z)
        phi_t = z @ (zz @ (z.T @ phi))
        y_t = z @ (zz @ (z.T @ y))
    rows_a = [phi_t @ T]
    rows_b = [y_t - phi_t @ t0]
    k_hat = float(theta_hat[0])
    for name, prior in priors.items():
        j = names.index(name)
        e = np.zeros(p)
        if j == 0:
            e[0] = s / prior.std
            target = s * prior.mean / prior.std
        else:
            e[j] = 1.0
            e[0] = -prior.mean
            e *= s / (prior.std * k_hat)
            target = 0.0
        rows_a.append((e @ T)[None, :])
        rows_b.append(np.array([target - e @ t0]))
    a = np.vstack(rows_a)
    b = np.concatenate(rows_b)
    if T.shape[1]:
        beta, *_ = np.linalg.lstsq(a, b, rcond=None)
        theta = T @ beta + t0
        resid = y - phi @ theta
        # with a prior the data's variance is the unconstrained fit's (the prior rows' scale)
        s2 = s * s if priors else float(resid @ resid) / max(n_rows - T.shape[1], 1)
        cov = T @ (s2 * np.linalg.pinv(a.T @ a)) @ T.T
    else:
        theta, cov = t0.copy(), np.zeros((p, p))
    info = {"fixed": {n: v for n, v in fixed.items()}, "priors": {n: pr.to_dict() for n, pr in priors.items()},
            "ignored": sorted(n for n in list(known.fixed) + list(known.priors)
                              if n in _THETA_MOTOR_NAMES and n not in names),
            "unconstrained": _motor_dict(_theta_to_motor(theta_hat)), "source": known.source}
    return theta, cov, info


def _refine_iv(preps, phi, y, theta_ls, with_offset, ripple, settings):
    """IDIM-IV iterations from the LS estimate; returns (theta, cov, info) or (None, None, info)."""
    theta = theta_ls
    info: dict[str, Any] = {"iterations": 0, "converged": False}
    cov = None
    for it in range(1, settings.iv_max_iterations + 1):
        motor = _theta_to_motor(theta)
        if not motor.K > 0:
            info["message"] = f"iteration {it}: K = {motor.K:.4g} <= 0"
            return None, None, info
        inst = _instruments(preps, motor, ripple, settings)
        if inst is None:
            info["message"] = f"iteration {it}: the simulated model diverged"
            return None, None, info
        z, _ = _design(inst, with_offset)
        try:
            theta_new, cov = _iv(phi, y, z)
        except np.linalg.LinAlgError:
            info["message"] = f"iteration {it}: singular instrument matrix"
            return None, None, info
        change = float(np.max(np.abs(theta_new - theta) / np.maximum(np.abs(theta), 1e-12)))
        theta = theta_new
        info["iterations"] = it
        info["last_relative_change"] = change
        if change < settings.iv_tolerance:
            info["converged"] = True
            break
    if not info["converged"]:
        info["message"] = (f"not converged after {settings.iv_max_iterations} iterations "
                           f"(last relative change {info['last_relative_change']:.3g})")
    info.update({f"{k}": v for k, v in _motor_dict(_theta_to_motor(theta)).items()})
    return theta, cov, info


def _figure(preps: Sequence[_Prepared], phi: np.ndarray, theta: np.ndarray, motor: MotorParams,
            ripple: RippleParams | None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Artifacts of dissertation Fig. 23 for one run (the first open-loop run, else the first).

    Velocity: the identified model simulated on the measured u (open loop) or in the run's
    feedback loop (closed loop, when its controller and reference are known) against the
    filtered encoder velocity. Always: measured vs predicted acceleration of the regression.
    """
    open_runs = [i for i, p in enumerate(preps) if not p.closed_loop]
    idx = open_runs[0] if open_runs else 0
    prep = preps[idx]
    start = sum(p.cols.a.size for p in preps[:idx])
    n = prep.cols.a.size
    a_pred = phi[start:start + n] @ theta
    art: dict[str, np.ndarray] = {
        names.RIGID_T_REGRESSION: prep.t.copy(),
        names.RIGID_A_MEASURED: prep.cols.a.copy(),
        names.RIGID_A_PREDICTED: a_pred,
        names.RIGID_A_ERROR: prep.cols.a - a_pred,
        names.RIGID_T: prep.run.t.copy(),
        names.RIGID_V_MEASURED: prep.v_full.copy(),
    }
    figure: dict[str, Any] = {"run": prep.run.file,
                              "acceleration": "regression: measured vs predicted filtered acceleration "
                                              "(rigid/t_regression_s, rigid/a_*_mm_s2)"}
    if prep.can_simulate:
        _, v_sim, _ = _simulate(prep, motor, ripple)
        if np.all(np.isfinite(v_sim)):
            art[names.RIGID_V_SIMULATED] = v_sim
            art[names.RIGID_V_ERROR] = prep.v_full - v_sim
            figure["velocity"] = ("open-loop simulation of the identified model on the measured u"
                                  if not prep.closed_loop else
                                  "closed-loop simulation of the identified model with the run's controller and "
                                  "reference")
            figure["velocity_relative_error_percent"] = float(
                100.0 * np.linalg.norm(prep.v_full - v_sim) / np.linalg.norm(prep.v_full))
        else:
            figure["velocity"] = "none: the simulated model diverged"
    else:
        figure["velocity"] = ("none: closed-loop run without a reference or a supported controller; "
                              "see the acceleration artifacts")
    return art, figure
