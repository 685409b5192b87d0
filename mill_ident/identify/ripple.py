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

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import Params, RippleParams
from ..schema import names
from . import _spectrum as spec
from ._settings import check_type
from .known import NO_KNOWN, KnownParameters
from .result import StageBase, StageProgress, StageRng, StageResult, stage_base
from .ripple_grid import Jog, hold_positions, prepare_jog, whole_period_mean
from .ripple_lsq import RippleModels, final_harmonics, fit_models, own_fit, signed_amplitudes
from .ripple_settings import RippleSettings
from .ripple_spectrum import SpectralSearch, spectral_search
from .warnings import stage_warnings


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
        """JSON-ready form (orders as string keys)."""
        out = asdict(self)
        for key in ("amplitude_V", "phase_rad", "signed_amplitude_V", "signed_amplitude_std_V"):
            out[key] = {str(k): float(v) for k, v in getattr(self, key).items()}
        out["window_s"] = [float(v) for v in self.window_s]
        return out


@dataclass(frozen=True, eq=False, kw_only=True)
class RippleResult(StageResult):
    """Result of `fit_ripple`.

    params: {"period": P mm, "harmonics": [{order, a V/V, b V, phase rad}, ...]}, the
    identified ripple (eq. 16-17, canonical signs); ``ripple`` the same as `RippleParams`.
    uncertainty: standard deviations of P and of each harmonic's a, b, phase, from the
    Jacobian of the final fit, same layout. orders: the harmonic orders. table: Table 1, one
    `RippleRunRow` per run. diagnostics: JSON-ready details (criterion, peaks, orders
    considered and rejected, residuals). artifacts: arrays for the figures.
    resampled_residual_rms_V: by run label, RMS of the control resampled at equal distances less
    the final model (V; the ripple model figure's residual).
    success: False when a least-squares fit stopped on its evaluation budget
    (``settings.max_nfev``) or the covariance is not finite; ``message`` says which.
    nit: nonlinear least-squares fits run; nfev: their residual evaluations.
    runs_used: the label of every jog fitted (``Run.label``, else its file), Table 1's order.
    warnings: the stage's own (`warnings.stage_warnings`): stage_failed when not a success.
    """

    ripple: RippleParams
    resampled_residual_rms_V: Mapping[str, float]
    orders: tuple[int, ...]
    table: tuple[RippleRunRow, ...]

    def apply(self, params: Params) -> Params:
        """``params`` with this ripple model."""
        return params.with_(ripple=self.ripple)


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
# the stage


def fit_ripple(runs: Sequence[Run], base: StageBase | Params = StageBase(), *,
               settings: RippleSettings = RippleSettings(), known: KnownParameters = NO_KNOWN,
               rng: StageRng = None, progress: StageProgress = None) -> RippleResult:
    """Identify the force ripple (eq. 16-17) from the ``ripple`` runs among ``runs``.

    The one stage signature (`result`): ``base`` (`StageBase` or `Params`), ``known``, ``rng``
    and ``progress`` are accepted and unused: the ripple is the first stage, no ripple parameter
    can be fixed or given a prior (`known.check_supported`), and its fits are deterministic.
    See the module docstring for the steps. Raises StageError when there are no ripple
    runs, when a run's steady window covers fewer than ``settings.min_periods`` periods
    (or shows significant content at a longer period), or when nothing significant is
    found. A model whose least-squares fits did not converge is returned with ``success``
    False and the reason in ``message``.
    """
    check_type("fit_ripple", "settings", settings, RippleSettings)
    stage_base(base, "ripple")
    ripple_runs = [r for r in runs if r.kind == "ripple"]
    if not ripple_runs:
        raise StageError("ripple stage: the campaign has no 'ripple' runs (constant-speed jogs)")
    jogs = [prepare_jog(run, i, settings) for i, run in enumerate(ripple_runs)]
    search = spectral_search(jogs, settings)
    models = fit_models(jogs, search, settings)
    return _result(jogs, search, models, settings)


@dataclass
class _RunTables:
    """Step 6 over every jog: Table 1, the residuals and the per-run artifacts (filled run by run).

    amplitude_V, amplitude_std_V: (runs, orders) signed amplitudes against the shared phases
    (Fig. 17) and their standard deviations. residual_rms_V, resampled_residual_rms_V: by
    run label, V. windows: by run label, the steady window and the periods it covers.
    """

    amplitude_V: np.ndarray
    amplitude_std_V: np.ndarray
    rows: list[RippleRunRow] = field(default_factory=list)
    residual_rms_V: dict[str, float] = field(default_factory=dict)
    resampled_residual_rms_V: dict[str, float] = field(default_factory=dict)
    windows: dict[str, dict[str, Any]] = field(default_factory=dict)
    artifacts: dict[str, np.ndarray] = field(default_factory=dict)


def _result(jogs: Sequence[Jog], search: SpectralSearch, models: RippleModels,
            settings: RippleSettings) -> RippleResult:
    """Step 6 and the report: canonical parameters, Table 1, residuals, artifacts, diagnostics."""
    final, orders = models.final, models.orders
    harmonics, harmonic_std = final_harmonics(final, orders, models.x_ref)
    params = RippleParams(period=final.period, harmonics=tuple(harmonics))
    freq = search.frequency
    shown = freq <= min(freq[-1], (settings.max_order + 2) / params.period)
    tables = _RunTables(np.zeros((len(jogs), len(orders))), np.zeros((len(jogs), len(orders))))
    for j in jogs:
        _report_run(j, search, models, params, shown, settings, tables)
    artifacts = tables.artifacts
    artifacts.update(_amplitude_artifacts(jogs, params, orders, tables))
    diagnostics = _diagnostics(jogs, search, models, settings)
    diagnostics.update({
        "period_mm": float(params.period),
        "residual_rms_V": tables.residual_rms_V,
        "resampled_residual_rms_V": tables.resampled_residual_rms_V,
        "windows": tables.windows,
        "runs": [row.to_dict() for row in tables.rows],
    })
    diagnostics["uncertainty_method"] = ("standard deviations from the Jacobian of the final weighted "
                                         "least-squares fit, scaled by the residual variance and a lag-1 "
                                         "autocorrelation factor")
    uncertainty = {"period": float(math.sqrt(max(final.cov[0, 0], 0.0))), "harmonics": harmonic_std}
    problems, message = _outcome(models, params, tables.residual_rms_V)
    values = {"period": float(params.period),
              "harmonics": [{"order": int(h.order), "a": float(h.a), "b": float(h.b), "phase": float(h.phase)}
                            for h in params.harmonics]}
    return RippleResult(stage="ripple", success=not problems, message=message, nit=int(models.n_fits),
                        resampled_residual_rms_V=dict(tables.resampled_residual_rms_V),
                        nfev=int(models.nfev), params=values, uncertainty=uncertainty, diagnostics=diagnostics,
                        artifacts=artifacts, ripple=params, orders=tuple(int(n) for n in orders),
                        table=tuple(tables.rows), runs_used=tuple(j.label for j in jogs),
                        warnings=stage_warnings("ripple", success=not problems, message=message))


def _report_run(j: Jog, search: SpectralSearch, models: RippleModels, params: RippleParams, shown: np.ndarray,
                settings: RippleSettings, tables: _RunTables) -> None:
    """One jog's row of Table 1, its residual RMS (raw and resampled, V) and its artifacts, into ``tables``.

    Sets the jog's nominal control (eq. 17's u_nominal, the mean over whole periods of the final P).
    """
    final, orders = models.final, models.orders
    j.nominal_V, n_periods = whole_period_mean(j, params.period)
    own_period, own_amp, own_phase = own_fit(j, orders, params.period)
    tables.amplitude_V[j.index], tables.amplitude_std_V[j.index], _, _ = signed_amplitudes(j, params)
    offset, slope = final.offset[j.index], final.slope[j.index]
    x_raw = hold_positions(np.asarray(j.run.x, dtype=float), j.window.start, j.window.stop)
    u_raw = np.asarray(j.run.u, dtype=float)[j.window.start:j.window.stop]
    raw_model = offset + slope * (x_raw - j.x_mid) + params.force(x_raw, u_raw)
    grid_trend, grid_ripple = offset + slope * (j.x - j.x_mid), params.force(j.x, j.u)
    grid_model = grid_trend + grid_ripple
    tables.residual_rms_V[j.label] = float(np.sqrt(np.mean((u_raw - raw_model) ** 2)))
    tables.resampled_residual_rms_V[j.label] = float(np.sqrt(np.mean((j.u - grid_model)[j.count > 0] ** 2)))
    tables.windows[j.label] = {**j.window.to_dict(), "length_mm": j.length_mm,
                               "periods_covered": j.length_mm / params.period,
                               "whole_periods_averaged": n_periods}
    tables.rows.append(RippleRunRow(
        label=j.label, load=j.run.load, nominal_control_V=float(j.nominal_V), period_mm=own_period,
        amplitude_V=own_amp, phase_rad=own_phase,
        signed_amplitude_V={int(n): float(v) for n, v in zip(orders, tables.amplitude_V[j.index])},
        signed_amplitude_std_V={int(n): float(v) for n, v in zip(orders, tables.amplitude_std_V[j.index])},
        residual_rms_V=tables.residual_rms_V[j.label], speed_mm_s=float(j.window.speed_mm_s),
        window_s=(float(j.window.t_start_s), float(j.window.t_stop_s)),
        periods_covered=float(j.length_mm / params.period)))
    stride = max(1, int(math.ceil(j.run.t.size / settings.max_raw_points)))
    tables.artifacts.update({names.ripple_run(name, j.index): value for name, value in (
        (names.RIPPLE_RUN_X, j.x.copy()),
        (names.RIPPLE_RUN_U, j.u.copy()),
        (names.RIPPLE_RUN_MODEL, grid_model),
        (names.RIPPLE_RUN_RIPPLE_MEASURED, j.u - grid_trend),
        (names.RIPPLE_RUN_RIPPLE_MODEL, grid_ripple),
        (names.RIPPLE_RUN_T, np.asarray(j.run.t, dtype=float)[::stride].copy()),
        (names.RIPPLE_RUN_U_RAW, np.asarray(j.run.u, dtype=float)[::stride].copy()),
        (names.RIPPLE_RUN_SPECTRUM_FREQUENCY, search.frequency[shown].copy()),
        (names.RIPPLE_RUN_SPECTRUM_AMPLITUDE, search.spectra[j.index][shown].copy()),
    )})


def _amplitude_artifacts(jogs: Sequence[Jog], params: RippleParams, orders: Sequence[int],
                         tables: _RunTables) -> dict[str, np.ndarray]:
    """Fig. 17's arrays: the runs' nominal controls (V), signed amplitudes (V) and the lines
    g_n(u) = a_n u + b_n (eq. 17) over the nominal controls and zero."""
    nominal = np.array([j.nominal_V for j in jogs])
    out = {names.RIPPLE_NOMINAL_U: nominal, names.RIPPLE_AMPLITUDE: tables.amplitude_V,
           names.RIPPLE_AMPLITUDE_STD: tables.amplitude_std_V,
           names.RIPPLE_ORDERS: np.array(orders, dtype=float)}
    curve_u = np.linspace(min(0.0, float(nominal.min())), max(0.0, float(nominal.max())), 50)
    by_order = {h.order: h for h in params.harmonics}
    out[names.RIPPLE_AMPLITUDE_CURVE_U] = curve_u
    out[names.RIPPLE_AMPLITUDE_CURVE] = np.column_stack(
        [by_order[int(n)].a * curve_u + by_order[int(n)].b for n in orders])
    return out


def _outcome(models: RippleModels, params: RippleParams, residual_rms_V: Mapping[str, float]) -> tuple[list[str], str]:
    """(what kept the fit from converging, one line each; the result's message)."""
    problems = list(models.not_converged)
    if not np.all(np.isfinite(models.final.cov)):
        problems.append("the covariance of the final fit is not finite")
    message = (f"period {params.period:.5g} mm, orders {list(models.orders)}, residual RMS at most "
               f"{max(residual_rms_V.values()):.3g} V")
    if problems:
        message = "not converged: " + "; ".join(problems) + f" ({message})"
    return problems, message


def _diagnostics(jogs: Sequence[Jog], search: SpectralSearch, models: RippleModels, settings: RippleSettings) -> dict:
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



def _peak_dict(p: spec.SpectralPeak, order: int, labels: Mapping[int, str]) -> dict[str, Any]:
    return {"frequency_per_mm": p.frequency_per_mm, "amplitude_V": p.amplitude_V,
            "noise_floor_V": p.noise_floor_V, "ratio": p.ratio, "order": order,
            "source": "mean spectrum" if p.source < 0 else labels.get(p.source, str(p.source))}

