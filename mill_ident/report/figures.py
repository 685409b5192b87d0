"""Which chapter-2 figures a report shows, from which artifacts, with which captions.

`SPECS` lists the figures in dissertation order, with the figures beyond the dissertation
(the presliding run, the distribution of the bristle parameters) after the dynamic stage's.
`build_figures` reads each figure's arrays from fit.h5 / validate.h5 under the names of
`mill_ident.schema.names`, its numbers from the documents (the stages wrote them all), draws
it with `mill_ident.report.plots`, and returns the drawn figures together with the ones left
out because their stage was skipped. An artifact missing for a stage that ran is a
`StageError` naming the file and the dataset. The figures beyond the dissertation are
optional: drawn when their artifacts are there (a presliding run was fitted, bootstrap
replicates were kept), otherwise simply absent.

Every unit a label or caption names is the campaign's (`FitDocument.units`, through
`CampaignUnits.label`): mm, µm, mm/s and V on a linear axis in V, deg, mdeg, deg/s and N·m on a
rotary axis in N m. The plot functions get the units object as their ``units`` keyword.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..errors import ParamsError, StageError
from ..model.registry import parameter
from ..schema import names
from ..schema.results import DynamicRunShown
from ..schema.validation import ValidatedRun
from .adequacy import (FRF_COHERENCE, FRF_MAGNITUDE_STD_REL, FRF_MEASURED_IM, FRF_MEASURED_RE, FRF_MODEL_IM,
                       FRF_MODEL_RE, FRF_F_HZ, FRF_PHASE_STD_RAD, RESID_ACORR, RESID_LAGS, RESID_XCORR, MeasuredFrf,
                       ResidualCorrelation, measured_frf, missing_text, residual_correlation)
from .load import ReportData
from .plots import (MAX_RESIDUAL_ROWS, PreslidingBurst, ReplicateDistribution, RippleRun, plot_bode,
                    plot_convergence, plot_dynamic_response, plot_residual_correlations,
                    plot_presliding_bursts, plot_replicate_distributions, plot_rigid_acceleration,
                    plot_rigid_velocity, plot_ripple_amplitude, plot_ripple_control, plot_ripple_model,
                    plot_ripple_spectrum, plot_static_map, plot_step_response, plot_tracking_control,
                    plot_tracking_error)

#: Most ripple runs drawn as panels of one figure (more are thinned evenly).
MAX_RIPPLE_PANELS = 6
#: Most bursts of a presliding run drawn as rows of its figure (more are thinned evenly).
MAX_BURST_ROWS = 8
#: The parameters whose replicate distribution the report draws (registry section, name).
DISTRIBUTION_PARAMETERS = (("friction", "sigma0"), ("friction", "sigma1"))
#: Label of a figure that has no counterpart in the dissertation.
NEW_FIGURE_LABEL = "new figure"


@dataclass(frozen=True)
class _Placed:
    """A figure's place in the report: key, dissertation figure numbers and section, title."""

    key: str
    numbers: tuple[int, ...]  # dissertation figure numbers it reproduces
    section: str  # dissertation section, e.g. "2.3"
    title: str

    @property
    def label(self) -> str:
        """``Fig. 23``, ``Figs. 13–15``; `NEW_FIGURE_LABEL` for a figure beyond the dissertation."""
        return dissertation_label(self.numbers) if self.numbers else NEW_FIGURE_LABEL

    @property
    def reference(self) -> str:
        """Where the figure stands: ``Fig. 23 of the dissertation``, or that it is beyond it."""
        return f"{self.label} of the dissertation" if self.numbers else "beyond the dissertation"


@dataclass(frozen=True)
class ReportFigure(_Placed):
    """A drawn figure with its place in the report and its caption."""

    caption: str
    figure: Figure


@dataclass(frozen=True)
class LeftOut(_Placed):
    """A figure not drawn, and why (its stage was skipped, or the run is absent)."""

    reason: str


def dissertation_label(numbers: Sequence[int]) -> str:
    """``Fig. 16``; ``Figs. 13–15`` for a run of three or more; ``Figs. 26 and 28``."""
    nums = list(numbers)
    if len(nums) == 1:
        return f"Fig. {nums[0]}"
    if nums == list(range(nums[0], nums[-1] + 1)) and len(nums) > 2:
        return f"Figs. {nums[0]}–{nums[-1]}"
    return "Figs. " + ", ".join(str(n) for n in nums[:-1]) + f" and {nums[-1]}"


@dataclass(frozen=True)
class FigureSpec:
    """A figure of the report: key, dissertation figure numbers and section, title, the stage it needs."""

    key: str
    numbers: tuple[int, ...]
    section: str
    title: str
    stage: str  # an identification stage, or the validated run kind "step" / "tracking"
    optional: bool = False  # drawn only when its artifacts exist; never listed as left out


SECTIONS = {
    "2.3": "Force ripple",
    "2.4": "Rigid-body dynamics",
    "2.5": "LuGre friction",
    "2.6": "Closed-loop validation",
}
#: The section of the adequacy figures (issue 22): after the chapter-2 sections, not one of the dissertation.
ADEQUACY_SECTION = "adequacy"

SPECS: tuple[FigureSpec, ...] = (
    FigureSpec("ripple_control", (13, 14, 15), "2.3", "Control signal of the constant-speed jogs and its mean",
               "ripple"),
    FigureSpec("ripple_spectrum", (16,), "2.3", "Spatial spectrum of the control signal", "ripple"),
    FigureSpec("ripple_amplitude", (17,), "2.3", "Harmonic amplitude vs nominal control", "ripple"),
    FigureSpec("ripple_model", (18,), "2.3", "Measured vs modelled force ripple", "ripple"),
    FigureSpec("rigid", (23,), "2.4", "Rigid body: measured vs simulated velocity", "rigid"),
    FigureSpec("static_convergence", (24,), "2.5", "PSO convergence, static parameters", "static"),
    FigureSpec("static_map", (25,), "2.5", "Static speed-friction map and identified model", "static"),
    FigureSpec("dynamic_convergence", (27,), "2.5", "PSO convergence, dynamic parameters", "dynamic"),
    FigureSpec("dynamic_response", (26, 28), "2.5", "Stick-slip run: measured vs simulated response", "dynamic"),
    FigureSpec("presliding", (), "2.5", "Presliding run per burst: measured vs simulated, and the hysteresis loop",
               "dynamic", optional=True),
    FigureSpec("bristle_distribution", (), "2.5", "Distribution of sigma0 and sigma1 over the bootstrap replicates",
               "dynamic", optional=True),
    FigureSpec("step", (29,), "2.6", "Closed-loop step response", "step"),
    FigureSpec("tracking_error", (30,), "2.6", "Tracking error, compensation off and on", "tracking"),
    FigureSpec("tracking_control", (31,), "2.6", "Control signal, compensation off and on", "tracking"),
    FigureSpec("residual_correlation", (), ADEQUACY_SECTION, "Residual correlations per run, with their bounds",
               "adequacy", optional=True),
    FigureSpec("bode", (), ADEQUACY_SECTION, "Measured frequency response with coherence, beside the model's",
               "adequacy", optional=True),
)

#: Title of the rigid-body figure when the run could not be simulated (the regression is drawn).
RIGID_ACCELERATION_TITLE = "Rigid body: measured vs predicted acceleration (closed-loop run)"

_Drawn = tuple[str, Figure, str]  # key, figure, caption


def _thin(indices: Sequence[int], most: int) -> list[int]:
    """At most ``most`` of ``indices``, evenly spread, first and last kept."""
    idx = list(indices)
    if len(idx) <= most:
        return idx
    picks = np.unique(np.round(np.linspace(0, len(idx) - 1, most)).astype(int))
    return [idx[p] for p in picks]


def _fmt(value: Any, spec: str = ".3g") -> str:
    return format(float(value), spec) if isinstance(value, (int, float)) and not isinstance(value, bool) else "n/a"


# --- 2.3-2.5: fit.h5 ------------------------------------------------------------------------
def _fit_get(data: ReportData, stage: str):
    def get(name: str) -> np.ndarray:
        return data.fit_artifacts.get(name, needed_by=f"stage '{stage}', which ran")
    return get


def _ripple_figures(data: ReportData) -> list[_Drawn]:
    get = _fit_get(data, "ripple")
    units = data.fit.units
    ripple = data.fit.params.ripple
    nominal = get(names.RIPPLE_NOMINAL_U).ravel()
    orders = [int(h.order) for h in ripple.harmonics]
    table = _shown(data, "ripple").runs
    if len(table) != nominal.size:
        raise StageError(f"{data.fit.source}: 'results.ripple.runs' lists {len(table)} runs, "
                         f"{data.fit_artifacts.file} '{names.RIPPLE_NOMINAL_U}' {nominal.size}")
    runs = []
    for i, row in enumerate(table):
        label = row.label
        runs.append(RippleRun(
            label=label, x_mm=get(names.ripple_run(names.RIPPLE_RUN_X, i)),
            u_V=get(names.ripple_run(names.RIPPLE_RUN_U, i)), nominal_u_V=float(nominal[i]),
            ripple_measured_V=get(names.ripple_run(names.RIPPLE_RUN_RIPPLE_MEASURED, i)),
            ripple_model_V=get(names.ripple_run(names.RIPPLE_RUN_RIPPLE_MODEL, i)),
            residual_rms_V=_or_nan(row.resampled_residual_rms_V),
            frequency_per_mm=get(names.ripple_run(names.RIPPLE_RUN_SPECTRUM_FREQUENCY, i)),
            amplitude_V=get(names.ripple_run(names.RIPPLE_RUN_SPECTRUM_AMPLITUDE, i))))
    if not runs:
        raise StageError(f"{data.fit_artifacts.file}: '{names.RIPPLE_NOMINAL_U}' is empty although stage "
                         f"'ripple' ran")
    by_load = sorted(range(len(runs)), key=lambda i: runs[i].nominal_u_V)
    shown = [runs[i] for i in _thin(by_load, MAX_RIPPLE_PANELS)]
    shown_note = (f"all {len(runs)} runs" if len(shown) == len(runs)
                  else f"{len(shown)} of {len(runs)} runs, spread over the applied loads")
    lines = [f"{h.a:.4g} u {'+' if h.b >= 0 else '-'} {abs(h.b):.4g}" for h in ripple.harmonics]
    amplitude = plot_ripple_amplitude(nominal, get(names.RIPPLE_AMPLITUDE), get(names.RIPPLE_AMPLITUDE_STD), orders,
                                      get(names.RIPPLE_AMPLITUDE_CURVE_U), get(names.RIPPLE_AMPLITUDE_CURVE), lines,
                                      units=units)
    orders_text = ", ".join(str(o) for o in orders)
    return [
        ("ripple_control", plot_ripple_control(shown, units=units),
         f"Control signal of the PI-controlled constant-speed jogs, resampled at equal distances, and its mean "
         f"over whole periods (the nominal control u_nom); {shown_note}, ordered by u_nom. The variation about "
         f"the mean is the force ripple."),
        ("ripple_spectrum", plot_ripple_spectrum(runs, orders, ripple.period, units=units),
         f"Amplitude spectrum of the control signal over spatial frequency, one line per run. Dotted lines mark "
         f"the harmonic orders kept in the model (n = {orders_text}) at n/P, P = {ripple.period:.3f} "
         f"{units.label('mm')}."),
        ("ripple_amplitude", amplitude,
         "Signed amplitude of each harmonic per run (at the common phase of the model, error bars one standard "
         "deviation) against the run's nominal control, with the identified linear amplitude function "
         "g_n(u) = a_n u + b_n (eq. 17). A flat line is a current-independent harmonic."),
        ("ripple_model", plot_ripple_model(shown, units=units),
         f"Measured ripple (control less the run's offset and linear trend) and the identified model f_r(x, u) "
         f"(eq. 16-17) over position; {shown_note}."),
    ]


def _rigid_figure(data: ReportData) -> _Drawn:
    get = _fit_get(data, "rigid")
    units = data.fit.units
    k_text = f" Identified K = {data.fit.params.motor.K:.2f} {units.label('mm/(s² V)')}."
    shown = _shown(data, "rigid")
    if data.fit_artifacts.has(names.RIGID_V_SIMULATED):
        rel = shown.velocity_relative_error_percent
        if rel is None:
            raise ParamsError(f"{data.fit.source}: 'results.rigid.velocity_relative_error_percent' is null, but "
                              f"{data.fit_artifacts.file} holds '{names.RIGID_V_SIMULATED}'")
        return ("rigid", plot_rigid_velocity(get(names.RIGID_T), get(names.RIGID_V_MEASURED),
                                             get(names.RIGID_V_SIMULATED), get(names.RIGID_V_ERROR),
                                             units=units),
                f"(a) Measured velocity of the rigid-body run and the identified model simulated on the same "
                f"input; (b) their difference (relative error {rel:.2f} %).{k_text}")
    return ("rigid", plot_rigid_acceleration(get(names.RIGID_T_REGRESSION), get(names.RIGID_A_MEASURED),
                                             get(names.RIGID_A_PREDICTED), get(names.RIGID_A_ERROR),
                                             units=units),
            "(a) Filtered measured acceleration of the rigid-body run and the inverse dynamic model's prediction "
            "dv/dt = K (u - c_v v - f_c sign(v) - offset); (b) their difference. (No velocity simulation: "
            f"{shown.velocity_simulation}.){k_text}")


def _static_figures(data: ReportData) -> list[_Drawn]:
    get = _fit_get(data, "static")
    history, speed = get(names.STATIC_PSO_HISTORY), get(names.STATIC_SPEED)
    units = data.fit.units
    return [
        ("static_convergence", plot_convergence(history, f"cost g_static ({units.label('V²')})"),
         f"Best value of the static cost g_static (eq. 32, with the asymmetry term of eq. 37) per particle-swarm "
         f"iteration, {history.size} iterations."),
        ("static_map", plot_static_map(speed, get(names.STATIC_FRICTION), get(names.STATIC_CURVE_SPEED),
                                       get(names.STATIC_CURVE_FRICTION), units=units),
         f"Static speed-friction map: mean control of {speed.size} constant-speed runs (both directions) and the "
         f"identified steady-state friction F_ss(v) = sign(v) g(v) + a2 v - a3 s(v) (eq. 37)."),
    ]


def _shown(data: ReportData, stage: str) -> Any:
    """``results.<stage>`` of the fit (`schema.results.FitResults`); ParamsError when the stage did not run."""
    section = getattr(data.fit.results, stage)
    if section is None:
        raise ParamsError(f"{data.fit.source}: 'results.{stage}' is missing: stage '{stage}' did not run")
    return section


def _or_nan(value: float | None) -> float:
    """A number of ``results`` (None where the stage found it not finite) as a float, NaN for None."""
    return float("nan") if value is None else float(value)


def _stage_runs(data: ReportData, kind: str) -> tuple[DynamicRunShown, ...]:
    """The dynamic stage's runs (``results.dynamic.runs``) of one kind ("dynamic", "presliding");
    none when the stage did not run."""
    dynamic = data.fit.results.dynamic
    return dynamic.runs_of(kind) if dynamic is not None else ()


#: Why the stick-slip figure is absent when the dynamic stage fitted presliding runs only.
NO_OPEN_LOOP_RUN = "the dynamic stage fitted no open-loop 'dynamic' run (presliding runs only)"


def _dynamic_figures(data: ReportData) -> tuple[list[tuple[_Drawn, str]], list[tuple[str, str]]]:
    """The convergence figure and one stick-slip figure per open-loop dynamic run (with its title
    suffix), and the figures left out (key, reason)."""
    get = _fit_get(data, "dynamic")
    units = data.fit.units
    history = get(names.DYNAMIC_PSO_HISTORY)
    joint = bool(_stage_runs(data, "presliding"))
    if joint:
        what = data.fit.provenance.optimiser.get("dynamic", {}).get("cost", "")
        polished = _shown(data, "dynamic").joint_cost
        convergence = (plot_convergence(history, "swarm cost, normalised (1)"),
                       f"Best value of the dynamic stage's swarm cost per particle-swarm iteration over sigma0, "
                       f"sigma1 and a3'" + (f" ({what})" if what else "") + f", {history.size} iterations"
                       + (f"; the least-squares polish of the joint cost ends at {polished:.4g}" if
                          polished is not None else "") + ".")
    else:
        convergence = (plot_convergence(history, f"cost g_dynamic ({units.label('mm²')})"),
                       f"Best value of the dynamic cost g_dynamic (eq. 33) per particle-swarm iteration over "
                       f"sigma0, sigma1 and a3', {history.size} iterations.")
    drawn: list[tuple[_Drawn, str]] = [(("dynamic_convergence",) + convergence, "")]
    open_loop = _stage_runs(data, "dynamic")
    if not data.fit_artifacts.has(names.DYNAMIC_T) and joint and not open_loop:
        return drawn, [("dynamic_response", NO_OPEN_LOOP_RUN)]
    rms_mm = _shown(data, "dynamic").rms_position_error_mm
    if rms_mm is None:
        raise ParamsError(f"{data.fit.source}: 'results.dynamic.runs' states no open-loop run's "
                          f"'rms_position_error_mm', but {data.fit_artifacts.file} holds '{names.DYNAMIC_T}'")
    rms_um = 1e3 * rms_mm
    first = open_loop[0].file if open_loop else ""
    drawn.append((("dynamic_response", plot_dynamic_response(get(names.DYNAMIC_T), get(names.DYNAMIC_U),
                                                             get(names.DYNAMIC_X_MEASURED),
                                                             get(names.DYNAMIC_X_SIMULATED), units=units),
                   (f"Run {first}: " if len(open_loop) > 1 else "")
                   + f"(a) Small, slow sinusoidal open-loop excitation that makes the axis stick and slip (Fig. 26); "
                     f"(b) measured position and the full model (eq. 38) simulated on the same input (Fig. 28); "
                     f"rms difference {rms_um:.2f} {units.label('µm')}."), first))
    for j, run in enumerate(open_loop[1:], start=1):
        def run_get(name: str, j: int = j, file: str = run.file) -> np.ndarray:
            return data.fit_artifacts.get(names.dynamic_run(name, j), needed_by=f"the dynamic run {file}")
        sse, n = run.sse_mm2, run.n_samples
        rms = (f"; rms difference {1e3 * (sse / n) ** 0.5:.2f} {units.label('µm')}" if sse is not None and n > 0
               else "")
        drawn.append((("dynamic_response", plot_dynamic_response(run_get(names.DYNAMIC_RUN_T),
                                                                 run_get(names.DYNAMIC_RUN_U),
                                                                 run_get(names.DYNAMIC_RUN_X_MEASURED),
                                                                 run_get(names.DYNAMIC_RUN_X_SIMULATED),
                                                                 units=units),
                       f"Run {run.file}: (a) the open-loop excitation; (b) measured position and the full model "
                       f"(eq. 38) simulated on the same input{rms}."), run.file))
    return drawn, []


# --- beyond the dissertation: presliding run, replicate distributions ---------------------------
_PRESLIDING_GROUP = re.compile(names.PRESLIDING_GROUP.replace("{index}", r"(\d+)") + "$")


def presliding_indices(data: ReportData) -> list[int]:
    """The presliding runs the dynamic stage wrote artifacts of (their positions among the
    campaign's presliding runs), in order; none when fit.h5 has no such group."""
    if not data.fit_artifacts.file.is_file():
        return []
    found = [_PRESLIDING_GROUP.match(g) for g in data.fit_artifacts.groups()]
    return sorted(int(m.group(1)) for m in found if m)


def _presliding_run(data: ReportData, index: int) -> DynamicRunShown:
    """The dynamic stage's ``index``-th presliding run (``results.dynamic.runs``: file, hold point,
    chi-squares); ParamsError naming the key when params.json lacks it."""
    runs = _stage_runs(data, "presliding")
    if index >= len(runs):
        raise ParamsError(f"{data.fit.source}: 'results.dynamic.runs' lists {len(runs)} presliding run(s), but "
                          f"{data.fit_artifacts.file} holds '{names.presliding_run(names.PRESLIDING_GROUP, index)}'")
    run = runs[index]
    if run.hold_point_mm is None:
        raise ParamsError(f"{data.fit.source}: 'results.dynamic.runs' entry of presliding run {index} has a null "
                          f"'hold_point_mm'")
    return run


def _presliding_label(data: ReportData, index: int) -> str:
    """The file of the ``index``-th presliding run the dynamic stage fitted."""
    return _presliding_run(data, index).file


def _bristle_text(data: ReportData) -> str:
    """σ0 and σ1 as the fit states them: value (in the campaign's units), interval, flag."""
    parts = []
    for p in data.fit.parameter_values():
        if p.spec.section == "friction" and p.spec.name in ("sigma0", "sigma1"):
            text = f"{p.spec.name} = {p.value:.4g} {data.fit.unit_of(p.spec)}"
            if p.interval is not None:
                text += f" ({100 * data.fit.interval_level:g} % interval {p.interval_text()})"
            if p.flag:
                text += " ⚠ poorly determined"
            parts.append(text)
    return "; ".join(parts)


def _presliding_figure(data: ReportData, index: int) -> _Drawn:
    run = _presliding_run(data, index)
    label = run.file

    def get(name: str) -> np.ndarray:
        return data.fit_artifacts.get(names.presliding_run(name, index),
                                      needed_by=f"the presliding figure of {label}").ravel()

    starts, lengths = get(names.PRESLIDING_BURST_START).astype(int), get(names.PRESLIDING_BURST_LENGTH).astype(int)
    amplitudes = get(names.PRESLIDING_BURST_AMPLITUDE)
    if not (starts.size == lengths.size == amplitudes.size) or starts.size == 0:
        raise StageError(f"{data.fit_artifacts.file}: the bursts of presliding run {index} are inconsistent: "
                         f"{starts.size} starts, {lengths.size} lengths, {amplitudes.size} amplitudes")
    series = {n: get(n) for n in (names.PRESLIDING_T, names.PRESLIDING_R, names.PRESLIDING_X_MEASURED,
                                  names.PRESLIDING_X_SIMULATED, names.PRESLIDING_U_MEASURED,
                                  names.PRESLIDING_U_SIMULATED, names.PRESLIDING_FRICTION_MEASURED,
                                  names.PRESLIDING_DEFLECTION_MODEL, names.PRESLIDING_FRICTION_MODEL)}
    n = series[names.PRESLIDING_T].size
    if any(v.size != n for v in series.values()) or np.any(starts < 0) or np.any(starts + lengths > n):
        raise StageError(f"{data.fit_artifacts.file}: the signals of presliding run {index} do not cover its "
                         f"bursts ({n} samples)")
    x0 = float(run.hold_point_mm)
    shown = _thin(range(starts.size), MAX_BURST_ROWS)
    bursts = []
    for j in shown:
        part = slice(int(starts[j]), int(starts[j] + lengths[j]))
        bursts.append(PreslidingBurst(
            amplitude_mm=float(amplitudes[j]), t_s=series[names.PRESLIDING_T][part],
            r_mm=series[names.PRESLIDING_R][part], x_measured_mm=series[names.PRESLIDING_X_MEASURED][part],
            x_simulated_mm=series[names.PRESLIDING_X_SIMULATED][part],
            u_measured_V=series[names.PRESLIDING_U_MEASURED][part],
            u_simulated_V=series[names.PRESLIDING_U_SIMULATED][part], x0_mm=x0,
            friction_measured_V=series[names.PRESLIDING_FRICTION_MEASURED][part],
            deflection_model_mm=series[names.PRESLIDING_DEFLECTION_MODEL][part],
            friction_model_V=series[names.PRESLIDING_FRICTION_MODEL][part],
            chi2=run.burst_chi2[j] if j < len(run.burst_chi2) else None))
    shown_note = (f"all {starts.size} bursts" if len(shown) == starts.size
                  else f"{len(shown)} of {starts.size} bursts, spread over the amplitudes")
    chi2 = (f" The row titles give each burst's share of the chi-square of the fit (per-burst harmonics of u and "
            f"r - x against the replays), {run.chi2:.4g} over {run.n_statistics} statistics."
            if run.chi2 is not None else "")
    caption = (f"Run {label}: the axis held at x0 = {x0:.4f} {data.fit.units.label('mm')} by its position "
               f"controller, the reference a series of sinusoidal bursts from inside the pre-sliding regime to "
               f"gross sliding (model.md, \"the presliding experiment\"); {shown_note}. (a) command u, measured "
               f"and simulated (the mean of the closed-loop replays at the estimate: logged controller on the "
               f"logged reference, encoder, DAC and process noise); (b) position about x0; (c) the hysteresis "
               f"loop: measured friction (command less the inertial part) against the measured deflection, and "
               f"the noise-free model's friction against its deflection.{chi2} {_bristle_text(data)}.")
    return ("presliding", plot_presliding_bursts(bursts, units=data.fit.units), caption)


def _distribution_figure(data: ReportData) -> _Drawn | None:
    """The replicates of sigma0 and sigma1, when fit.h5 keeps them (None: no figure)."""
    if not data.fit_artifacts.file.is_file():
        return None
    panels = []
    for section, name in DISTRIBUTION_PARAMETERS:
        dataset = names.interval_replicates(section, name)
        value = getattr(data.fit.params.friction, name, None) if data.fit.params.friction is not None else None
        if value is None or not data.fit_artifacts.has(dataset):
            continue
        panels.append(ReplicateDistribution(
            label=name, unit=data.fit.unit_of(parameter(section, name)),
            replicates=data.fit_artifacts.get(dataset).ravel(), estimate=float(value),
            interval=data.fit.interval(section, name), level=data.fit.interval_level,
            flag=data.fit.flag(section, name)))
    if not panels:
        return None
    counts = ", ".join(f"{p.label} {int(np.isfinite(p.replicates).sum())} of {p.replicates.size}" for p in panels)
    joint = " The last panel shows the replicates jointly." if len(panels) == 2 else ""
    method = data.fit.interval_method
    caption = (f"The bootstrap replicates (finite: {counts}) with the point estimate (solid line) and the stated "
               f"interval (band between dashed lines).{joint}" + (f" Method: {method}." if method else "")
               + f" {_bristle_text(data)}.")
    return ("bristle_distribution", plot_replicate_distributions(panels), caption)


def _optional_dynamic_figures(data: ReportData) -> list[tuple[_Drawn, str]]:
    """The figures beyond the dissertation the folder supports, with their title suffix."""
    out: list[tuple[_Drawn, str]] = []
    for index in presliding_indices(data):
        out.append((_presliding_figure(data, index), _presliding_label(data, index)))
    distribution = _distribution_figure(data)
    if distribution is not None:
        out.append((distribution, ""))
    return out


# --- 2.6: validate.h5 -------------------------------------------------------------------------
def _run_signals(data: ReportData, run: ValidatedRun):
    source = data.validation.signals(run)

    def get(name: str) -> np.ndarray:
        return source.get(name, needed_by=f"validated {run.kind} run '{run.file}'").ravel()

    def optional(name: str) -> np.ndarray | None:
        return get(name) if source.has(name) else None

    return get, optional


def _step_figure(data: ReportData, run: ValidatedRun) -> _Drawn:
    get, optional = _run_signals(data, run)
    ideal = optional(names.VALIDATE_X_IDEAL)
    units = data.fit.units
    fig = plot_step_response(get(names.VALIDATE_T), get(names.VALIDATE_X_MEASURED), get(names.VALIDATE_X_REPLAYED),
                             ideal, get(names.VALIDATE_R), units=units)
    text = f"Run {run.file}: step of the reference under P control"
    if run.step is None:
        text += (" with the identified ripple and friction as feedforward. No oscillation test: "
                 + "; ".join(run.notes) + ".")
    else:
        meas, rep = run.step["measured"], run.step["replayed"]
        text += (f" (kp = {run.step['kp_V_per_mm']:.4g} {units.label('V/mm')}) with the identified ripple and "
                 f"friction as feedforward. With perfect compensation the loop is K kp / (s² + K kp) (eq. 42): "
                 f"an undamped oscillation. Oscillation frequency measured {_fmt(meas['frequency_hz'], '.4g')} "
                 f"Hz, replayed {_fmt(rep['frequency_hz'], '.4g')} Hz; envelope growth per cycle measured "
                 f"{_fmt(meas['envelope_growth_per_cycle'], '+.2%')}, replayed "
                 f"{_fmt(rep['envelope_growth_per_cycle'], '+.2%')}.")
    if ideal is None:
        text += " No ideal loop: the controller is not P."
    return ("step", fig, text)


def _tracking_figures(data: ReportData, run: ValidatedRun) -> list[_Drawn]:
    get, optional = _run_signals(data, run)
    t = get(names.VALIDATE_T)
    units = data.fit.units
    u_unit, um_unit = units.label("V"), units.label("µm")
    tracking, control = run.tracking, run.control
    switch = tracking["switch_time_s"] if tracking is not None else None
    switch_text = f"from t = {switch:g} s (dashed line)" if switch is not None else "part way (switch time unknown)"
    u_feedback = optional(names.VALIDATE_U_FEEDBACK_MEASURED)
    if u_feedback is not None:
        u_meas, u_rep, signal = u_feedback, get(names.VALIDATE_U_FEEDBACK_REPLAYED), "u - u_comp"
        control_text = "feedback part u - u_comp of the control signal (the pole-placement controller's output)"
    else:
        u_meas, u_rep, signal = get(names.VALIDATE_U_MEASURED), get(names.VALIDATE_U_REPLAYED), "u"
        control_text = "total control signal u (feedback plus feedforward)"
    control_stats = ""
    if control is not None:
        m, r = control["measured"], control["replayed"]
        control_stats = (f" RMS of {control['signal']}: measured {_fmt(m['rms_off_V'])} {u_unit} off, "
                         f"{_fmt(m['rms_on_V'])} {u_unit} on; replayed {_fmt(r['rms_off_V'])} {u_unit} off, "
                         f"{_fmt(r['rms_on_V'])} {u_unit} on.")
    stats = ""
    if tracking is not None:
        m, rp = tracking["measured"], tracking["replayed"]

        def um(v: Any) -> str:
            return f"{1e3 * v:.2f} {um_unit}" if isinstance(v, (int, float)) and not isinstance(v, bool) else "n/a"

        stats = (f" RMS error measured {um(m['rms_before_mm'])} off, {um(m['rms_after_mm'])} on "
                 f"(factor {_fmt(m['reduction_rms'])}); replayed {um(rp['rms_before_mm'])} off, "
                 f"{um(rp['rms_after_mm'])} on (factor {_fmt(rp['reduction_rms'])}).")
    return [
        ("tracking_error", plot_tracking_error(t, get(names.VALIDATE_E_MEASURED), get(names.VALIDATE_E_REPLAYED),
                                               switch, units=units),
         f"Run {run.file}: tracking error of the pole-placement controller on a sinusoidal reference, feedforward "
         f"compensation off, then on {switch_text}; measured and replayed on the identified model.{stats}"),
        ("tracking_control", plot_tracking_control(t, u_meas, u_rep, switch, signal=signal, units=units),
         f"Run {run.file}: {control_text} of the same run. Without compensation the controller supplies the "
         f"friction and ripple besides the inertial force; with compensation on {switch_text} the feedforward "
         f"takes friction and ripple over.{control_stats}"),
    ]


# --- model adequacy (issue 22): validate.h5 -------------------------------------------------------
@dataclass(frozen=True)
class AdequacyContent:
    """What the adequacy section can show from validate.h5: the runs' residual and frequency-response
    arrays, and a sentence for each part that is absent (which test did not run, what was left out)."""

    residuals: tuple[ResidualCorrelation, ...]
    frfs: tuple[MeasuredFrf, ...]
    notes: tuple[str, ...]


#: What each optional dataset of the frequency response leaves out of the Bode plot when absent.
_FRF_PARTS = ((FRF_MODEL_RE, "the model's response"), (FRF_MODEL_IM, "the model's response"),
              (FRF_COHERENCE, "the coherence"), (FRF_MAGNITUDE_STD_REL, "the magnitude's uncertainty band"),
              (FRF_PHASE_STD_RAD, "the phase's uncertainty band"))


def _residual_notes(residuals: Sequence[ResidualCorrelation], without: Sequence[str]) -> list[str]:
    if not residuals:
        return [f"Residual correlation plots: not drawn. No validated run's group in validate.h5 holds "
                f"'{RESID_LAGS}' with '{RESID_XCORR}' or '{RESID_ACORR}': the residual test did not run."]
    out = []
    if without:
        out.append(f"Residual correlation not drawn for {', '.join(without)}: no '{RESID_LAGS}' with "
                   f"'{RESID_XCORR}' or '{RESID_ACORR}' in its validate.h5 group.")
    for r in residuals:
        if r.missing:
            out.append(f"Residual correlation of {r.run}: validate.h5 has no {missing_text(r.missing)}; drawn "
                       f"without {'it' if len(r.missing) == 1 else 'them'}.")
    return out


def _frf_notes(data: ReportData, frfs: Sequence[MeasuredFrf]) -> list[str]:
    skipped = [s for s in data.validation.skipped if s.kind == "frf"] if data.validation is not None else []
    out = [f"frf run {s.file} was not validated: {s.reason}." for s in skipped]
    if not frfs:
        out.insert(0, f"Bode plot: not drawn. No validated run's group in validate.h5 holds a measured frequency "
                      f"response ('{FRF_F_HZ}', '{FRF_MEASURED_RE}', '{FRF_MEASURED_IM}'): the frequency-response "
                      f"test did not run.")
    for frf in frfs:
        left = list(dict.fromkeys(what for name, what in _FRF_PARTS if name in frf.missing))
        if left:
            out.append(f"Bode plot of {frf.run}: validate.h5 has no {missing_text(frf.missing)}; drawn without "
                       f"{', '.join(left)}.")
    return out


def adequacy_content(data: ReportData) -> AdequacyContent:
    """The arrays of the adequacy section and the sentences on what is absent (nothing without validate.json)."""
    if data.validation is None:
        return AdequacyContent((), (), ())
    residuals, frfs, without = [], [], []
    for run in data.validated_runs:
        source = data.validation.signals(run)
        found = residual_correlation(source, run.file)
        if found is not None:
            residuals.append(found)
        else:
            without.append(run.file)
        frf = measured_frf(source, run.file)
        if frf is not None:
            frfs.append(frf)
    notes = _residual_notes(residuals, without) + _frf_notes(data, frfs)
    return AdequacyContent(tuple(residuals), tuple(frfs), tuple(notes))


def _adequacy_figures(data: ReportData) -> list[tuple[_Drawn, str]]:
    """The residual figure (one row per run, at most `MAX_RESIDUAL_ROWS`) and one Bode plot per run with
    a measured frequency response, each with its title suffix; none when validate.h5 has no such arrays."""
    content = adequacy_content(data)
    out: list[tuple[_Drawn, str]] = []
    if content.residuals:
        shown = [content.residuals[i] for i in _thin(range(len(content.residuals)), MAX_RESIDUAL_ROWS)]
        note = ("" if len(shown) == len(content.residuals)
                else f" {len(shown)} of {len(content.residuals)} runs shown, spread over the campaign.")
        caption = ("Per validated run: (left) the cross-correlation of the residual (what the replay leaves "
                   "over) with the exogenous signal (the logged command in open loop, the reference in closed "
                   "loop) at lags both sides of zero, (right) the residual's autocorrelation, each with its "
                   "bound (dashed); values outside the bound are marked. A cross-correlation outside its bound "
                   "at positive lags is input the model does not pass on; the findings give each test's "
                   "statistic and threshold." + note)
        out.append((("residual_correlation", plot_residual_correlations(shown), caption), ""))
    for frf in content.frfs:
        coherent = ""
        if frf.coherence is not None and frf.coherence.size:
            good = frf.f_hz[frf.coherence >= 0.9]
            coherent = (f" Coherence is at least 0.9 from {good.min():.3g} Hz to {good.max():.3g} Hz." if good.size
                        else " Coherence stays below 0.9 at every frequency.")
        caption = (f"Run {frf.run}: the plant's frequency response G = x/u estimated from the run (measured; the "
                   f"band is ± 2 standard deviations of the estimate) beside the identified model's (zero-order "
                   f"hold and sample delay included), and the estimate's coherence.{coherent} Where the two differ "
                   f"beyond the band, the findings name what the difference looks like: a phase falling linearly "
                   f"with frequency is a delay, a peak or notch a resonance, an offset in magnitude a gain (K) error.")
        out.append((("bode", plot_bode(frf, units=data.fit.units), caption), frf.run))
    return out


def _skip_reason(data: ReportData, stage: str) -> str | None:
    """None when the figures of ``stage`` can be drawn; else why not (params.json 'stages' / validate.json)."""
    if stage == "adequacy":
        return None if data.validation is not None else f"no {names.VALIDATE_FILE} in the folder"
    if stage in ("step", "tracking"):
        if data.validation is None:
            return f"no {names.VALIDATE_FILE} in the folder: the validation was not run"
        if data.runs_of(stage):
            return None
        for row in data.validation.skipped:
            if row.kind == stage:
                return f"{stage} run {row.file} was not validated: {row.reason}"
        return f"{names.VALIDATE_FILE} has no {stage} run"
    status = data.stage(stage)
    if status.ran:
        return None
    return f"stage '{stage}' was {status.status}: {status.reason}"


def build_figures(data: ReportData) -> tuple[list[ReportFigure], list[LeftOut]]:
    """Draw every chapter-2 figure the result folder supports, in dissertation order.

    Returns (figures, left_out). Raises `StageError` when a stage ran but an artifact of it
    is missing (file and dataset named); nothing has been written at that point.
    """
    drawn: dict[str, list[tuple[Figure, str, str]]] = {}
    left: list[LeftOut] = []

    def add(items: list[_Drawn], suffix: str = "") -> None:
        for key, fig, caption in items:
            drawn.setdefault(key, []).append((fig, caption, suffix))

    def build_dynamic() -> None:
        figures, missing = _dynamic_figures(data)
        for drawn_item, suffix in figures + _optional_dynamic_figures(data):
            add([drawn_item], suffix)
        spec_of = {s.key: s for s in SPECS}
        left.extend(LeftOut(key, spec_of[key].numbers, spec_of[key].section, spec_of[key].title, reason)
                    for key, reason in missing)

    builders: list[tuple[str, Callable[[], None]]] = [
        ("ripple", lambda: add(_ripple_figures(data))),
        ("rigid", lambda: add([_rigid_figure(data)])),
        ("static", lambda: add(_static_figures(data))),
        ("dynamic", lambda: build_dynamic()),
        ("step", lambda: [add([_step_figure(data, r)], r.file) for r in data.runs_of("step")]),
        ("tracking", lambda: [add(_tracking_figures(data, r), r.file) for r in data.runs_of("tracking")]),
        ("adequacy", lambda: [add([drawn], suffix) for drawn, suffix in _adequacy_figures(data)]),
    ]
    for stage, build in builders:
        reason = _skip_reason(data, stage)
        if reason is None:
            build()
        else:
            left.extend(LeftOut(s.key, s.numbers, s.section, s.title, reason) for s in SPECS
                        if s.stage == stage and not s.optional)
    figures: list[ReportFigure] = []
    for spec in SPECS:
        for fig, caption, suffix in drawn.get(spec.key, []):
            title = spec.title + (f" ({suffix})" if suffix and len(drawn[spec.key]) > 1 else "")
            if spec.key == "rigid" and not data.fit_artifacts.has(names.RIGID_V_SIMULATED):
                title = RIGID_ACCELERATION_TITLE
            figures.append(ReportFigure(spec.key, spec.numbers, spec.section, title, caption, fig))
    return figures, left
