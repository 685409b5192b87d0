"""The plots of dissertation chapter 2 as pure functions: arrays in, a new matplotlib Figure out.

Units are in the argument names, in model.md's units (mm, V; the campaign's canonical units
on another rig: deg and N·m on a rotary axis, the same numbers). Every label that names a unit
goes through the ``units`` keyword (`mill_ident.units.CampaignUnits.label`, default mm and V),
so a rotary campaign's figures say deg, deg/s, N·m. Every number drawn is one given; nothing is
computed from the data here beyond scaling to the axis unit (mm to µm by 1e3, which on a rotary
axis is deg to mdeg, the unit `CampaignUnits.label` gives for µm). Figures use the Agg canvas and
never pyplot, so no global figure state is created or leaked. Which arrays go in is decided by
`mill_ident.report.figures`.
"""

from __future__ import annotations

import base64
import io
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..units import DEFAULT_UNITS, CampaignUnits

#: PNG resolution of the HTML figures, dots per inch (figures are 9 in wide).
PNG_DPI = 110
FIGURE_WIDTH_IN = 9.0

MEASURED = "#1f3b73"
MODEL = "#e07b24"
IDEAL = "#6b6b6b"
REFERENCE = "#9aa5b1"
ERROR = "#b3261e"
ORDER_COLOURS = ("#1f3b73", "#e07b24", "#2e8540", "#8e44ad", "#b3261e", "#00838f")


# --- small helpers ------------------------------------------------------------------------
def _figure(height_in: float) -> Figure:
    fig = Figure(figsize=(FIGURE_WIDTH_IN, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plain(text: Any) -> str:
    """``text`` safe for a matplotlib label: no mathtext (``$``), no legend-hiding leading ``_``."""
    s = str(text).replace("$", r"\$")
    return " " + s if s.startswith("_") else s


def _style(ax, xlabel: str, ylabel: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, color="#d0d5db", linewidth=0.6)
    ax.tick_params(labelsize=8.5)


def _panel_letter(ax, letter: str) -> None:
    ax.set_title(f"({letter})", loc="left", fontsize=10, fontweight="bold")


def figure_png(fig: Figure, dpi: int = PNG_DPI) -> bytes:
    """The figure as PNG bytes (Agg)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    return buf.getvalue()


def png_data_uri(png: bytes) -> str:
    """A ``data:image/png;base64,...`` URI of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


# --- 2.3 force ripple -----------------------------------------------------------------------
@dataclass(frozen=True)
class RippleRun:
    """The arrays of one ripple jog, as the ripple stage wrote them.

    x_mm: equal-distance grid; u_V: control on it; nominal_u_V: its whole-period mean;
    ripple_measured_V: control less the run's offset and trend; ripple_model_V: f_r(x, u)
    (eq. 16-17); residual_rms_V: RMS of their difference; the spatial spectrum of u.
    """

    label: str
    x_mm: np.ndarray
    u_V: np.ndarray
    nominal_u_V: float
    ripple_measured_V: np.ndarray
    ripple_model_V: np.ndarray
    residual_rms_V: float
    frequency_per_mm: np.ndarray
    amplitude_V: np.ndarray


def plot_ripple_control(runs: Sequence[RippleRun], *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Figs. 13-15: control signal of constant-speed jogs over position, with its mean (u_nominal).
    units: the campaign's units, for the labels."""
    fig = _figure(0.4 + 1.75 * len(runs))
    axes = fig.subplots(len(runs), 1, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs):
        ax.plot(run.x_mm, run.u_V, color=MEASURED, linewidth=0.7, label="control u")
        ax.axhline(run.nominal_u_V, color=MODEL, linewidth=1.4, linestyle="--",
                   label=f"mean u_nom {run.nominal_u_V:.4f} {units.label('V')}")
        ax.set_title(plain(run.label), loc="right", fontsize=9)
        _style(ax, units.label("position x (mm)"), units.label("u (V)"))
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    return fig


def plot_ripple_spectrum(runs: Sequence[RippleRun], orders: Sequence[int], period_mm: float, *,
                         units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 16: spatial amplitude spectrum of the control signal, chosen harmonic orders marked at n/P.
    units: the campaign's units, for the labels."""
    fig = _figure(4.2)
    ax = fig.subplots()
    for j, run in enumerate(runs):
        ax.plot(run.frequency_per_mm, run.amplitude_V, linewidth=0.9,
                color=ORDER_COLOURS[j % len(ORDER_COLOURS)], alpha=0.85,
                label=f"{plain(run.label)} (u_nom {run.nominal_u_V:+.2f} {units.label('V')})")
    for n in orders:
        f = n / period_mm
        ax.axvline(f, color=ERROR, linewidth=0.9, linestyle=":")
        ax.annotate(f"n = {int(n)}", (f, 1.0), xycoords=("data", "axes fraction"), xytext=(0, 3),
                    textcoords="offset points", fontsize=8.5, color=ERROR, ha="center", va="bottom")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    _style(ax, units.label("spatial frequency (cycles/mm)"), units.label("amplitude (V)"))
    ax.legend(loc="center right", fontsize=8, framealpha=0.9)
    return fig


def plot_ripple_amplitude(nominal_u_V: np.ndarray, amplitude_V: np.ndarray, amplitude_std_V: np.ndarray,
                          orders: Sequence[int], curve_u_V: np.ndarray, curve_V: np.ndarray,
                          curve_labels: Sequence[str], *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 17: signed amplitude of each harmonic per run (runs x orders, error bars one standard
    deviation) against the nominal control, with the identified line g_n(u) = a_n u + b_n (eq. 17)
    given as ``curve_V`` (points x orders) over ``curve_u_V``, labelled ``curve_labels``.
    units: the campaign's units, for the labels."""
    n_orders = len(orders)
    cols = min(n_orders, 3)
    rows = int(math.ceil(n_orders / cols))
    fig = _figure(0.6 + 2.9 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for j, (ax, order) in enumerate(zip(axes, orders)):
        colour = ORDER_COLOURS[j % len(ORDER_COLOURS)]
        ax.errorbar(nominal_u_V, amplitude_V[:, j], yerr=amplitude_std_V[:, j], fmt="o", color=colour,
                    markersize=5, capsize=2.5, label="per run")
        ax.plot(curve_u_V, curve_V[:, j], "-", color=IDEAL, linewidth=1.2, label=curve_labels[j])
        ax.axhline(0, color="#888", linewidth=0.6)
        ax.set_title(f"order n = {int(order)}", fontsize=10)
        _style(ax, units.label("nominal control u_nom (V)"), units.label("amplitude g_n (V)"))
        ax.legend(fontsize=7.5, loc="best", framealpha=0.85)
    for ax in axes[n_orders:]:
        ax.set_visible(False)
    return fig


def plot_ripple_model(runs: Sequence[RippleRun], *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 18: measured ripple (control less offset and trend) vs the identified model, over position
    (the residual in thousandths of the u unit, ``units.label('mV')``). units: the campaign's units, for the labels."""
    fig = _figure(0.4 + 1.75 * len(runs))
    axes = fig.subplots(len(runs), 1, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs):
        ax.plot(run.x_mm, run.ripple_measured_V, color=MEASURED, linewidth=0.7, label="measured ripple")
        ax.plot(run.x_mm, run.ripple_model_V, color=MODEL, linewidth=1.2,
                label=f"model (residual rms {run.residual_rms_V * 1e3:.2f} {units.label('mV')})")
        ax.set_title(plain(run.label), loc="right", fontsize=9)
        _style(ax, units.label("position x (mm)"), units.label("ripple (V)"))
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    return fig


# --- 2.4 rigid body ---------------------------------------------------------------------------
def _measured_model_error(t_s: np.ndarray, measured: np.ndarray, model: np.ndarray, error: np.ndarray, *,
                          measured_label: str, model_label: str, model_width: float, ylabel: str,
                          error_label: str) -> Figure:
    """Two panels over time: (a) a measured signal and its model, (b) their difference."""
    fig = _figure(5.6)
    ax_a, ax_b = fig.subplots(2, 1, sharex=True)
    ax_a.plot(t_s, measured, color=MEASURED, linewidth=0.9, label=measured_label)
    ax_a.plot(t_s, model, color=MODEL, linewidth=model_width, linestyle="--", label=model_label)
    _style(ax_a, "", ylabel)
    _panel_letter(ax_a, "a")
    ax_a.legend(fontsize=8, loc="best")
    ax_b.plot(t_s, error, color=ERROR, linewidth=0.8)
    _style(ax_b, "time t (s)", error_label)
    _panel_letter(ax_b, "b")
    return fig


def plot_rigid_velocity(t_s: np.ndarray, v_measured_mm_s: np.ndarray, v_simulated_mm_s: np.ndarray,
                        v_error_mm_s: np.ndarray, *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 23: (a) measured and simulated velocity, (b) their difference. units: the campaign's units."""
    return _measured_model_error(t_s, v_measured_mm_s, v_simulated_mm_s, v_error_mm_s,
                                 measured_label="measured", model_label="simulated (identified model)",
                                 model_width=1.1,
                                 ylabel=units.label("velocity v (mm/s)"), error_label=units.label("error (mm/s)"))


def plot_rigid_acceleration(t_s: np.ndarray, a_measured_mm_s2: np.ndarray, a_predicted_mm_s2: np.ndarray,
                            a_error_mm_s2: np.ndarray, *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 23 for closed-loop runs: (a) filtered vs predicted acceleration of the regression, (b) error.
    units: the campaign's units, for the labels."""
    return _measured_model_error(t_s, a_measured_mm_s2, a_predicted_mm_s2, a_error_mm_s2,
                                 measured_label="measured (filtered)", model_label="inverse model",
                                 model_width=1.0, ylabel=units.label("acceleration (mm/s²)"),
                                 error_label=units.label("error (mm/s²)"))


# --- 2.5 friction -------------------------------------------------------------------------------
def plot_convergence(history: np.ndarray, cost_label: str) -> Figure:
    """Figs. 24 and 27: best cost of the particle swarm per iteration (eq. 35-36)."""
    fig = _figure(3.6)
    ax = fig.subplots()
    cost = np.asarray(history, dtype=float).ravel()
    it = np.arange(1, cost.size + 1)
    ax.plot(it, cost, color=MEASURED, linewidth=1.4, marker="." if cost.size < 60 else None)
    if cost.size and np.all(cost[np.isfinite(cost)] > 0):
        ax.set_yscale("log")
    if cost.size:
        ax.annotate(f"final {cost[-1]:.4g}", (it[-1], cost[-1]), xytext=(-8, 10), textcoords="offset points",
                    ha="right", fontsize=8.5)
    _style(ax, "iteration", cost_label)
    return fig


def plot_static_map(speed_mm_s: np.ndarray, friction_V: np.ndarray, curve_speed_mm_s: np.ndarray,
                    curve_friction_V: np.ndarray, *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 25: steady-state friction (mean control) per constant speed and the fitted map (eq. 37).
    units: the campaign's units, for the labels."""
    fig = _figure(4.2)
    ax = fig.subplots()
    ax.plot(curve_speed_mm_s, curve_friction_V, color=MODEL, linewidth=1.4, label="identified F_ss(v), eq. 37")
    ax.plot(speed_mm_s, friction_V, "o", color=MEASURED, markersize=5, label="measured (mean control)")
    ax.axhline(0, color="#888", linewidth=0.6)
    ax.axvline(0, color="#888", linewidth=0.6)
    _style(ax, units.label("velocity v (mm/s)"), units.label("friction F (V)"))
    ax.legend(fontsize=8.5, loc="lower right")
    return fig


def plot_dynamic_response(t_s: np.ndarray, u_V: np.ndarray, x_measured_mm: np.ndarray,
                          x_simulated_mm: np.ndarray, *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Figs. 26 and 28: (a) the slow sinusoidal excitation, (b) measured vs simulated position.
    units: the campaign's units, for the labels."""
    fig = _figure(5.6)
    ax_a, ax_b = fig.subplots(2, 1, sharex=True, height_ratios=(1, 1.6))
    ax_a.plot(t_s, u_V, color=IDEAL, linewidth=0.9)
    _style(ax_a, "", units.label("control u (V)"))
    _panel_letter(ax_a, "a")
    ax_b.plot(t_s, x_measured_mm, color=MEASURED, linewidth=1.0, label="measured")
    ax_b.plot(t_s, x_simulated_mm, color=MODEL, linewidth=1.0, linestyle="--", label="simulated (LuGre model)")
    _style(ax_b, "time t (s)", units.label("position x (mm)"))
    _panel_letter(ax_b, "b")
    ax_b.legend(fontsize=8, loc="best")
    return fig


# --- 2.6 validation -------------------------------------------------------------------------------
def plot_step_response(t_s: np.ndarray, x_measured_mm: np.ndarray, x_replayed_mm: np.ndarray,
                       x_ideal_mm: np.ndarray | None, r_mm: np.ndarray, *,
                       units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 29: closed-loop step response under P control: measured, replayed model, ideal double integrator.
    units: the campaign's units, for the labels."""
    fig = _figure(4.4)
    ax = fig.subplots()
    ax.plot(t_s, r_mm, color=REFERENCE, linewidth=1.0, label="reference r")
    if x_ideal_mm is not None:
        ax.plot(t_s, x_ideal_mm, color=IDEAL, linewidth=1.0, linestyle=":", label="ideal (perfect compensation)")
    ax.plot(t_s, x_measured_mm, color=MEASURED, linewidth=0.9, label="measured")
    ax.plot(t_s, x_replayed_mm, color=MODEL, linewidth=0.9, linestyle="--", label="replayed (identified model)")
    _style(ax, "time t (s)", units.label("position x (mm)"))
    fig.legend(fontsize=8.5, loc="outside upper center", ncols=4, frameon=False)
    return fig


def _switch_marks(ax, switch_time_s: float | None, t_s: np.ndarray) -> None:
    if switch_time_s is None or not t_s.size:
        return
    ax.axvline(switch_time_s, color="#333", linewidth=1.0, linestyle="--")
    ax.axvspan(switch_time_s, float(t_s[-1]), color="#2e8540", alpha=0.06)
    where = ax.get_xaxis_transform()  # x in data, y in axes fraction
    ax.text(0.5 * (float(t_s[0]) + switch_time_s), 0.97, "compensation off", transform=where, ha="center",
            va="top", fontsize=9)
    ax.text(0.5 * (switch_time_s + float(t_s[-1])), 0.97, "compensation on", transform=where, ha="center",
            va="top", fontsize=9)


def plot_tracking_error(t_s: np.ndarray, e_measured_mm: np.ndarray, e_replayed_mm: np.ndarray,
                        switch_time_s: float | None, *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 30: tracking error r - x with feedforward compensation off, then on (from ``switch_time_s``),
    drawn in µm (mdeg on a rotary axis: the same factor 1e3). units: the campaign's units, for the labels."""
    fig = _figure(4.2)
    ax = fig.subplots()
    ax.plot(t_s, 1e3 * e_measured_mm, color=MEASURED, linewidth=0.6, label="measured")
    ax.plot(t_s, 1e3 * e_replayed_mm, color=MODEL, linewidth=0.6, alpha=0.85, label="replayed (identified model)")
    _switch_marks(ax, switch_time_s, t_s)
    _style(ax, "time t (s)", units.label("tracking error r - x (µm)"))
    fig.legend(fontsize=8.5, loc="outside upper center", ncols=2, frameon=False)
    return fig


def plot_tracking_control(t_s: np.ndarray, u_measured_V: np.ndarray, u_replayed_V: np.ndarray,
                          switch_time_s: float | None, *, signal: str = "u",
                          units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """Fig. 31: control signal of the tracking run (``signal`` names it, e.g. the feedback part
    ``u - u_comp``), compensation off, then on. units: the campaign's units, for the labels."""
    fig = _figure(4.2)
    ax = fig.subplots()
    ax.plot(t_s, u_measured_V, color=MEASURED, linewidth=0.6, label=f"measured {signal}")
    ax.plot(t_s, u_replayed_V, color=MODEL, linewidth=0.6, alpha=0.85, label=f"replayed {signal}")
    _switch_marks(ax, switch_time_s, t_s)
    _style(ax, "time t (s)", f"control {signal} ({units.label('V')})")
    fig.legend(fontsize=8.5, loc="outside upper center", ncols=2, frameon=False)
    return fig


# --- beyond the dissertation: the presliding run, the intervals -------------------------------------
@dataclass(frozen=True)
class PreslidingBurst:
    """One burst of a presliding run (model.md, "the presliding experiment"), as the dynamic stage wrote it.

    amplitude_mm: the burst's reference amplitude; t_s: time; r_mm: reference; x_*_mm: encoder
    reading measured and simulated (ensemble mean at the estimate), ``u_*_V`` the command
    measured and simulated; x0_mm: the hold point the bursts are about. The hysteresis loop:
    ``friction_measured_V`` (the command less the inertial part) against the measured
    deflection x - x0, and the model's friction ``friction_model_V`` against its deflection
    ``deflection_model_mm``. chi2: the burst's share of the fit's chi-square (None when not
    stated).
    """

    amplitude_mm: float
    t_s: np.ndarray
    r_mm: np.ndarray
    x_measured_mm: np.ndarray
    x_simulated_mm: np.ndarray
    u_measured_V: np.ndarray
    u_simulated_V: np.ndarray
    x0_mm: float
    friction_measured_V: np.ndarray
    deflection_model_mm: np.ndarray
    friction_model_V: np.ndarray
    chi2: float | None = None


def plot_presliding_bursts(bursts: Sequence[PreslidingBurst], *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """A presliding run, one row per burst: (a) command u measured vs simulated over time,
    (b) position about the hold point x - x0 (µm), reference, measured and simulated,
    (c) the hysteresis loop, friction against deflection (µm), measured vs model.
    units: the campaign's units, for the labels (µm is mdeg on a rotary axis: the same factor 1e3)."""
    fig = _figure(0.7 + 1.75 * len(bursts))
    axes = fig.subplots(len(bursts), 3, squeeze=False, width_ratios=(1.25, 1.25, 1))
    for k, (row, burst) in enumerate(zip(axes, bursts)):
        ax_u, ax_x, ax_h = row
        amplitude = f"{1e3 * burst.amplitude_mm:.3g} {units.label('µm')}"
        ax_u.plot(burst.t_s, burst.u_measured_V, color=MEASURED, linewidth=0.6, label="measured")
        ax_u.plot(burst.t_s, burst.u_simulated_V, color=MODEL, linewidth=0.9, linestyle="--",
                  label="simulated (ensemble mean)")
        _style(ax_u, "time t (s)" if k == len(bursts) - 1 else "", units.label("u (V)"))
        chi2 = f", χ² {burst.chi2:.3g}" if burst.chi2 is not None else ""
        ax_u.set_title(f"burst {k + 1}: {amplitude}{chi2}", loc="left", fontsize=9)
        ax_x.plot(burst.t_s, 1e3 * (burst.r_mm - burst.x0_mm), color=REFERENCE, linewidth=0.9, label="reference r")
        ax_x.plot(burst.t_s, 1e3 * (burst.x_measured_mm - burst.x0_mm), color=MEASURED, linewidth=0.6,
                  label="measured")
        ax_x.plot(burst.t_s, 1e3 * (burst.x_simulated_mm - burst.x0_mm), color=MODEL, linewidth=0.9, linestyle="--",
                  label="simulated")
        _style(ax_x, "time t (s)" if k == len(bursts) - 1 else "", units.label("x - x0 (µm)"))
        ax_h.plot(1e3 * (burst.x_measured_mm - burst.x0_mm), burst.friction_measured_V, color=MEASURED,
                  linewidth=1.4, alpha=0.75, label="measured")
        ax_h.plot(1e3 * burst.deflection_model_mm, burst.friction_model_V, color=MODEL, linewidth=0.9,
                  linestyle="--", label="model")
        _style(ax_h, units.label("deflection x - x0 (µm)") if k == len(bursts) - 1 else "",
               units.label("friction F (V)"))
        if k == 0:
            ax_u.legend(fontsize=7.5, loc="upper right", framealpha=0.85)
            ax_x.legend(fontsize=7.5, loc="upper right", framealpha=0.85)
            ax_h.legend(fontsize=7.5, loc="upper left", framealpha=0.85)
            for ax, letter in zip(row, "abc"):
                ax.set_title(f"({letter})", loc="right", fontsize=10, fontweight="bold")
    return fig


@dataclass(frozen=True)
class ReplicateDistribution:
    """The replicates of one parameter (bootstrap), its point estimate and interval as the fit states them.

    label: the parameter's name; unit: its unit as printed, already in the campaign's units
    (`FitDocument.unit_of`: ``N·m/deg`` for sigma0 on a rotary axis); interval: (low, high) at probability ``level``,
    None when none is stated; flag: why it is poorly determined, None when it is not.
    """

    label: str
    unit: str
    replicates: np.ndarray
    estimate: float
    interval: tuple[float, float] | None
    level: float | None
    flag: str | None = None


def plot_replicate_distributions(panels: Sequence[ReplicateDistribution]) -> Figure:
    """Histogram of each parameter's replicates with the point estimate and the interval marked;
    with two parameters of as many replicates, a third panel of one against the other."""
    pair = len(panels) == 2 and panels[0].replicates.size == panels[1].replicates.size
    fig = _figure(3.6)
    axes = fig.subplots(1, len(panels) + (1 if pair else 0), squeeze=False)[0]
    for ax, panel in zip(axes, panels):
        values = np.asarray(panel.replicates, dtype=float).ravel()
        values = values[np.isfinite(values)]
        ax.hist(values, bins=max(5, min(30, int(np.sqrt(values.size)) + 3)), color=MEASURED, alpha=0.75,
                edgecolor="white", zorder=2, label=f"{values.size} replicates")
        if panel.interval is not None:
            low, high = panel.interval
            ax.axvspan(low, high, color=MODEL, alpha=0.12,
                       label=f"{100 * panel.level:g} % interval" if panel.level is not None else "interval")
            for bound in (low, high):
                ax.axvline(bound, color=MODEL, linewidth=1.0, linestyle="--")
        ax.axvline(panel.estimate, color=ERROR, linewidth=1.6, label=f"estimate {panel.estimate:.5g}")
        title = f"{plain(panel.label)} ({panel.unit})"
        if panel.flag:
            title += "  ⚠ poorly determined"
        ax.set_title(title, fontsize=10, color=ERROR if panel.flag else "black")
        _style(ax, f"{plain(panel.label)} ({panel.unit})", "replicates (count)")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.legend(fontsize=7.5, loc="best", framealpha=0.85)
    if pair:
        ax = axes[-1]
        a, b = panels
        ax.plot(a.replicates, b.replicates, "o", color=MEASURED, markersize=3.5, alpha=0.7, label="replicate")
        ax.plot([a.estimate], [b.estimate], "*", color=ERROR, markersize=11, label="estimate")
        _style(ax, f"{plain(a.label)} ({a.unit})", f"{plain(b.label)} ({b.unit})")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.ticklabel_format(axis="x", useOffset=False)
        ax.set_title("replicates jointly", fontsize=10)
        ax.legend(fontsize=7.5, loc="best", framealpha=0.85)
    return fig


# --- model adequacy (issue 22) -------------------------------------------------------------------
#: Rows of residual panels drawn in one figure (more runs are thinned by the caller).
MAX_RESIDUAL_ROWS = 6
#: The uncertainty band of the measured frequency response: this many standard deviations.
FRF_BAND_STD = 2.0
#: The coherence the Bode plot marks (the band where the measurement is trusted, issue 22).
FRF_COHERENCE_MARK = 0.9


def _correlation_panel(ax, lags: np.ndarray, values: np.ndarray | None, bound: np.ndarray | None, what: str,
                       colour: str, *, skip_zero: bool = False) -> None:
    """One correlation against lag with its bound (±, dashed) and the values outside it marked (not at
    lag 0 with ``skip_zero``: an autocorrelation is 1 there); a note in the panel when it is absent."""
    if values is None:
        ax.text(0.5, 0.5, f"no {what} in validate.h5", transform=ax.transAxes, ha="center", va="center",
                fontsize=9, color=IDEAL)
    else:
        ax.vlines(lags, 0.0, values, color=colour, linewidth=0.8)
        ax.plot(lags, values, "o", color=colour, markersize=2.2, label=what)
        if bound is not None:
            outside = (np.abs(values) > bound) & ~((lags == 0) & skip_zero)
            ax.plot(lags, bound, color=ERROR, linewidth=0.9, linestyle="--", label="bound")
            ax.plot(lags, -bound, color=ERROR, linewidth=0.9, linestyle="--")
            if np.any(outside):
                ax.plot(lags[outside], values[outside], "o", color=ERROR, markersize=3.2, label="outside the bound")
        ax.axhline(0.0, color="#333", linewidth=0.6)
        ax.legend(fontsize=7.0, loc="upper right", framealpha=0.85)
    _style(ax, "lag (samples)", f"{what} (1)")


def plot_residual_correlations(runs: Sequence[Any]) -> Figure:
    """Per run (a row; `adequacy.ResidualCorrelation`: ``run``, ``lags`` in samples, ``xcorr``,
    ``xcorr_bound``, ``acorr``, ``acorr_bound``, each (1) and possibly None): (left) the residual's
    cross-correlation with the exogenous signal at lags both sides of zero, (right) its
    autocorrelation, each with its ± bound (dashed) and the values outside it marked."""
    fig = _figure(1.2 + 2.0 * len(runs))
    axes = fig.subplots(len(runs), 2, squeeze=False)
    for row, run in zip(axes, runs):
        lags = np.asarray(run.lags, dtype=float)
        _correlation_panel(row[0], lags, run.xcorr, run.xcorr_bound, "cross-correlation", MEASURED)
        acorr_lags = lags if getattr(run, "acorr_lags", None) is None else np.asarray(run.acorr_lags, dtype=float)
        _correlation_panel(row[1], acorr_lags, run.acorr, run.acorr_bound, "autocorrelation", MODEL, skip_zero=True)
        row[0].set_title(plain(run.run), loc="left", fontsize=9.5, fontweight="bold")
    return fig


def _phase_deg(g: np.ndarray) -> np.ndarray:
    """The unwrapped phase of ``g`` in degrees, shifted by whole turns to start in (-360, 0]."""
    phase = np.degrees(np.unwrap(np.angle(g)))
    return phase - 360.0 * np.ceil(phase[0] / 360.0) if phase.size else phase


def plot_bode(frf: Any, *, units: CampaignUnits = DEFAULT_UNITS) -> Figure:
    """A measured frequency response beside the model's (`adequacy.MeasuredFrf`: ``f_hz``, complex
    ``measured`` and ``model`` in mm/V, ``coherence``, ``magnitude_std_rel``, ``phase_std_rad``, the
    last four possibly None): (a) magnitude |G| (mm/V, log-log) with the ±`FRF_BAND_STD` std band,
    (b) phase (deg, unwrapped from (-360, 0]; the model's shifted by whole turns to start beside the measurement)
    with its band, (c) coherence (1) with `FRF_COHERENCE_MARK` marked."""
    f = np.asarray(frf.f_hz, dtype=float)
    measured = np.asarray(frf.measured)
    fig = _figure(7.2)
    ax_mag, ax_phase, ax_coh = fig.subplots(3, 1, sharex=True, height_ratios=(3, 2.2, 1.4))
    magnitude, phase = np.abs(measured), _phase_deg(measured)
    ax_mag.loglog(f, magnitude, color=MEASURED, linewidth=1.0, marker="o", markersize=2.0, label="measured")
    if frf.magnitude_std_rel is not None:
        spread = FRF_BAND_STD * np.asarray(frf.magnitude_std_rel, dtype=float)
        ax_mag.fill_between(f, magnitude * np.clip(1.0 - spread, 0.05, None), magnitude * (1.0 + spread),
                            color=MEASURED, alpha=0.15, linewidth=0, label=f"measured ± {FRF_BAND_STD:g} std")
    if frf.phase_std_rad is not None:
        spread = FRF_BAND_STD * np.degrees(np.asarray(frf.phase_std_rad, dtype=float))
        ax_phase.fill_between(f, phase - spread, phase + spread, color=MEASURED, alpha=0.15, linewidth=0)
    ax_phase.semilogx(f, phase, color=MEASURED, linewidth=1.0, marker="o", markersize=2.0)
    if frf.model is not None:
        model = np.asarray(frf.model)
        model_phase = _phase_deg(model)
        if f.size:
            model_phase = model_phase + 360.0 * np.round((phase[0] - model_phase[0]) / 360.0)
        ax_mag.loglog(f, np.abs(model), color=MODEL, linewidth=1.4, linestyle="--", label="identified model")
        ax_phase.semilogx(f, model_phase, color=MODEL, linewidth=1.4, linestyle="--")
    if frf.coherence is not None:
        ax_coh.semilogx(f, frf.coherence, color=MEASURED, linewidth=1.0)
        ax_coh.axhline(FRF_COHERENCE_MARK, color=IDEAL, linewidth=0.8, linestyle=":")
        ax_coh.set_ylim(0.0, 1.05)
    else:
        ax_coh.text(0.5, 0.5, "no coherence in validate.h5", transform=ax_coh.transAxes, ha="center",
                    va="center", fontsize=9, color=IDEAL)
    _style(ax_mag, "", units.label("|G| (mm/V)"))
    _style(ax_phase, "", "phase (deg)")
    _style(ax_coh, "frequency f (Hz)", "coherence (1)")
    for ax, letter in zip((ax_mag, ax_phase, ax_coh), "abc"):
        _panel_letter(ax, letter)
    ax_mag.set_title(plain(frf.run), loc="right", fontsize=9.5)
    fig.legend(fontsize=8.5, loc="outside upper center", ncols=3, frameon=False)
    return fig
