"""The figures of dissertation chapter 2, redrawn from a result folder's artifacts.

Each ``plot_*`` function is pure: arrays (units in the argument names) in, a new
`matplotlib.figure.Figure` out, drawn with the Agg canvas and never through pyplot, so no
global figure state is created or leaked. `build_figures` reads the artifacts each figure
needs (by the names in `DATASETS`) and returns the drawn figures together with the ones
left out because their stage was skipped. An artifact missing for a stage that ran is a
`StageError` naming the file and the dataset.
"""

from __future__ import annotations

import base64
import io
import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import StageError
from ..model.params import RippleParams
from .load import ArtifactSource, ReportData, ValidationRun

# ---------------------------------------------------------------------------------------
# Figure -> dataset names. fit.h5 names are the stages' artifact names ("{i}": ripple run
# index 0, 1, ...); validate.h5 names are relative to the run's group. Adjust here when a
# stage renames an artifact.
# ---------------------------------------------------------------------------------------
DATASETS: dict[str, dict[str, str]] = {
    # 2.3 force ripple (identify/ripple.py)
    "ripple_run": {
        "x": "ripple/{i}/x_mm",                   # equal-distance grid of the steady window
        "u": "ripple/{i}/u_V",                    # control resampled on that grid
        "model": "ripple/{i}/model_V",            # identified ripple model on that grid
        "frequency": "ripple/{i}/spectrum_frequency_per_mm",
        "amplitude": "ripple/{i}/spectrum_amplitude_V",
    },
    "ripple_summary": {
        "nominal": "ripple/nominal_u_V",          # one per run
        "amplitude": "ripple/amplitude_V",        # runs x orders
        "orders": "ripple/orders",
        "amplitude_std": "ripple/amplitude_std_V",  # optional
    },
    # 2.4 rigid body (identify/rigid.py)
    "rigid_velocity": {
        "t": "rigid/t_s",
        "measured": "rigid/v_measured_mm_s",
        "simulated": "rigid/v_simulated_mm_s",
        "error": "rigid/v_error_mm_s",
    },
    "rigid_acceleration": {                       # when no velocity simulation was possible
        "t": "rigid/t_regression_s",
        "measured": "rigid/a_measured_mm_s2",
        "predicted": "rigid/a_predicted_mm_s2",
    },
    # 2.5 LuGre friction (identify/static.py, identify/dynamic.py)
    "static": {
        "speed": "static/speed_mm_s",
        "friction": "static/friction_V",
        "curve_speed": "static/curve_speed_mm_s",
        "curve_friction": "static/curve_friction_V",
        "history": "static/pso_history",
    },
    "dynamic": {
        "t": "dynamic/t_s",
        "u": "dynamic/u_V",
        "measured": "dynamic/x_measured_mm",
        "simulated": "dynamic/x_simulated_mm",
        "history": "dynamic/pso_history",
    },
    # 2.6 validation (validate/outputs.py), per run group of validate.h5
    "validate_run": {
        "t": "t_s",
        "x_measured": "x_measured_mm",
        "x_replayed": "x_replayed_mm",
        "x_ideal": "x_ideal_mm",                  # step runs under P control only
        "u_measured": "u_measured_V",
        "u_replayed": "u_replayed_V",
        "r": "r_mm",
        "u_comp_measured": "u_comp_measured_V",   # optional: feedforward part, for Fig. 31's feedback signal
        "u_comp_replayed": "u_comp_replayed_V",
    },
}

#: Most ripple runs drawn as panels of one figure (more are thinned evenly).
MAX_RIPPLE_PANELS = 6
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


def _thin(indices: Sequence[int], most: int) -> list[int]:
    """At most ``most`` of ``indices``, evenly spread, first and last kept."""
    idx = list(indices)
    if len(idx) <= most:
        return idx
    picks = np.unique(np.round(np.linspace(0, len(idx) - 1, most)).astype(int))
    return [idx[p] for p in picks]


def figure_png(fig: Figure, dpi: int = PNG_DPI) -> bytes:
    """The figure as PNG bytes (Agg)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    return buf.getvalue()


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


# --- 2.3 force ripple -----------------------------------------------------------------------
@dataclass(frozen=True)
class RippleRun:
    """Arrays of one ripple jog: grid x (mm), resampled control u (V), model (V), spectrum."""

    label: str
    x_mm: np.ndarray
    u_V: np.ndarray
    model_V: np.ndarray
    frequency_per_mm: np.ndarray
    amplitude_V: np.ndarray
    nominal_u_V: float


def plot_ripple_control(runs: Sequence[RippleRun]) -> Figure:
    """Figs. 13-15: control signal of constant-speed jogs over position, with its mean (u_nominal)."""
    fig = _figure(0.4 + 1.75 * len(runs))
    axes = fig.subplots(len(runs), 1, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs):
        mean = float(np.mean(run.u_V))
        ax.plot(run.x_mm, run.u_V, color=MEASURED, linewidth=0.7, label="control u")
        ax.axhline(mean, color=MODEL, linewidth=1.4, linestyle="--", label=f"mean {mean:.4f} V")
        ax.set_title(plain(run.label), loc="right", fontsize=9)
        _style(ax, "position x (mm)", "u (V)")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    return fig


def plot_ripple_spectrum(runs: Sequence[RippleRun], orders: Sequence[int], period_mm: float | None) -> Figure:
    """Fig. 16: spatial amplitude spectrum of the control signal, chosen harmonic orders marked."""
    fig = _figure(4.2)
    ax = fig.subplots()
    peak = 0.0
    fmax = 0.0
    for j, run in enumerate(runs):
        ax.plot(run.frequency_per_mm, run.amplitude_V, linewidth=0.9,
                color=ORDER_COLOURS[j % len(ORDER_COLOURS)], alpha=0.85,
                label=f"{plain(run.label)} (u_nom {run.nominal_u_V:+.2f} V)")
        peak = max(peak, float(np.nanmax(run.amplitude_V)) if run.amplitude_V.size else 0.0)
        fmax = max(fmax, float(np.nanmax(run.frequency_per_mm)) if run.frequency_per_mm.size else 0.0)
    if period_mm and period_mm > 0 and len(orders):
        top = (max(orders) + 2) / period_mm
        for n in orders:
            f = n / period_mm
            ax.axvline(f, color=ERROR, linewidth=0.9, linestyle=":")
            ax.annotate(f"n = {int(n)}", (f, 1.0), xycoords=("data", "axes fraction"), xytext=(0, 3),
                        textcoords="offset points", fontsize=8.5, color=ERROR, ha="center", va="bottom")
        ax.set_xlim(0, min(fmax, top) if fmax > 0 else top)
    ax.set_ylim(0, peak * 1.1 if peak > 0 else 1)
    _style(ax, "spatial frequency (cycles/mm)", "amplitude (V)")
    ax.legend(loc="center right", fontsize=8, framealpha=0.9)
    return fig


def plot_ripple_amplitude(nominal_u_V: np.ndarray, amplitude_V: np.ndarray, orders: Sequence[int],
                          ripple: RippleParams | None, amplitude_std_V: np.ndarray | None = None) -> Figure:
    """Fig. 17: signed amplitude of each harmonic vs nominal control (runs x orders), with the
    fitted line g_n = a_n u + b_n (eq. 17) and, when given, one-standard-deviation error bars."""
    n_orders = len(orders)
    cols = min(n_orders, 3)
    rows = int(math.ceil(n_orders / cols))
    fig = _figure(0.6 + 2.9 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    fitted = {h.order: h for h in ripple.harmonics} if ripple is not None else {}
    u = np.asarray(nominal_u_V, dtype=float).ravel()
    amp = np.atleast_2d(np.asarray(amplitude_V, dtype=float))
    std = None if amplitude_std_V is None else np.atleast_2d(np.asarray(amplitude_std_V, dtype=float))
    if amp.shape[0] != u.size and amp.shape[1] == u.size:
        amp = amp.T
        std = std.T if std is not None else None
    if std is not None and std.shape != amp.shape:
        std = None
    u_line = np.linspace(min(0.0, float(u.min())), max(0.0, float(u.max())), 50) if u.size else np.zeros(2)
    for j, (ax, order) in enumerate(zip(axes, orders)):
        colour = ORDER_COLOURS[j % len(ORDER_COLOURS)]
        ax.errorbar(u, amp[:, j], yerr=None if std is None else std[:, j], fmt="o", color=colour, markersize=5,
                    capsize=2.5, label="per run")
        h = fitted.get(int(order))
        if h is not None:
            ax.plot(u_line, h.a * u_line + h.b, "-", color=IDEAL, linewidth=1.2,
                    label=f"{h.a:.4g} u {'+' if h.b >= 0 else '-'} {abs(h.b):.4g}")
        ax.axhline(0, color="#888", linewidth=0.6)
        ax.set_title(f"order n = {int(order)}", fontsize=10)
        _style(ax, "nominal control u_nom (V)", "amplitude g_n (V)")
        ax.legend(fontsize=7.5, loc="best", framealpha=0.85)
    for ax in axes[n_orders:]:
        ax.set_visible(False)
    return fig


def plot_ripple_model(runs: Sequence[RippleRun]) -> Figure:
    """Fig. 18: measured ripple (control minus its mean) vs the identified model, over position."""
    fig = _figure(0.4 + 1.75 * len(runs))
    axes = fig.subplots(len(runs), 1, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs):
        measured = run.u_V - np.mean(run.u_V)
        model = run.model_V - np.mean(run.model_V)
        rms = float(np.sqrt(np.mean((measured - model) ** 2)))
        ax.plot(run.x_mm, measured, color=MEASURED, linewidth=0.7, label="measured u - mean")
        ax.plot(run.x_mm, model, color=MODEL, linewidth=1.2, label=f"model (residual rms {rms * 1e3:.2f} mV)")
        ax.set_title(plain(run.label), loc="right", fontsize=9)
        _style(ax, "position x (mm)", "ripple (V)")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    return fig


# --- 2.4 rigid body ---------------------------------------------------------------------------
def plot_rigid_velocity(t_s: np.ndarray, v_measured_mm_s: np.ndarray, v_simulated_mm_s: np.ndarray,
                        v_error_mm_s: np.ndarray) -> Figure:
    """Fig. 23: (a) measured and simulated velocity, (b) their difference."""
    fig = _figure(5.6)
    ax_a, ax_b = fig.subplots(2, 1, sharex=True)
    ax_a.plot(t_s, v_measured_mm_s, color=MEASURED, linewidth=0.9, label="measured")
    ax_a.plot(t_s, v_simulated_mm_s, color=MODEL, linewidth=1.1, linestyle="--", label="simulated (identified model)")
    _style(ax_a, "", "velocity v (mm/s)")
    _panel_letter(ax_a, "a")
    ax_a.legend(fontsize=8, loc="best")
    ax_b.plot(t_s, v_error_mm_s, color=ERROR, linewidth=0.8)
    _style(ax_b, "time t (s)", "error (mm/s)")
    _panel_letter(ax_b, "b")
    return fig


def plot_rigid_acceleration(t_s: np.ndarray, a_measured_mm_s2: np.ndarray, a_predicted_mm_s2: np.ndarray) -> Figure:
    """Fig. 23 for closed-loop runs: (a) filtered vs predicted acceleration of the regression, (b) error."""
    fig = _figure(5.6)
    ax_a, ax_b = fig.subplots(2, 1, sharex=True)
    ax_a.plot(t_s, a_measured_mm_s2, color=MEASURED, linewidth=0.9, label="measured (filtered)")
    ax_a.plot(t_s, a_predicted_mm_s2, color=MODEL, linewidth=1.0, linestyle="--", label="inverse model")
    _style(ax_a, "", "acceleration (mm/s²)")
    _panel_letter(ax_a, "a")
    ax_a.legend(fontsize=8, loc="best")
    ax_b.plot(t_s, a_measured_mm_s2 - a_predicted_mm_s2, color=ERROR, linewidth=0.8)
    _style(ax_b, "time t (s)", "error (mm/s²)")
    _panel_letter(ax_b, "b")
    return fig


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
                    curve_friction_V: np.ndarray) -> Figure:
    """Fig. 25: steady-state friction (mean control) per constant speed and the fitted map (eq. 37)."""
    fig = _figure(4.2)
    ax = fig.subplots()
    ax.plot(curve_speed_mm_s, curve_friction_V, color=MODEL, linewidth=1.4, label="identified F_ss(v), eq. 37")
    ax.plot(speed_mm_s, friction_V, "o", color=MEASURED, markersize=5, label="measured (mean control)")
    ax.axhline(0, color="#888", linewidth=0.6)
    ax.axvline(0, color="#888", linewidth=0.6)
    _style(ax, "velocity v (mm/s)", "friction F (V)")
    ax.legend(fontsize=8.5, loc="lower right")
    return fig


def plot_dynamic_response(t_s: np.ndarray, u_V: np.ndarray, x_measured_mm: np.ndarray,
                          x_simulated_mm: np.ndarray) -> Figure:
    """Figs. 26 and 28: (a) the slow sinusoidal excitation, (b) measured vs simulated position."""
    fig = _figure(5.6)
    ax_a, ax_b = fig.subplots(2, 1, sharex=True, height_ratios=(1, 1.6))
    ax_a.plot(t_s, u_V, color=IDEAL, linewidth=0.9)
    _style(ax_a, "", "control u (V)")
    _panel_letter(ax_a, "a")
    ax_b.plot(t_s, x_measured_mm, color=MEASURED, linewidth=1.0, label="measured")
    ax_b.plot(t_s, x_simulated_mm, color=MODEL, linewidth=1.0, linestyle="--", label="simulated (LuGre model)")
    _style(ax_b, "time t (s)", "position x (mm)")
    _panel_letter(ax_b, "b")
    ax_b.legend(fontsize=8, loc="best")
    return fig


# --- 2.6 validation -------------------------------------------------------------------------------
def plot_step_response(t_s: np.ndarray, x_measured_mm: np.ndarray, x_replayed_mm: np.ndarray,
                       x_ideal_mm: np.ndarray | None, r_mm: np.ndarray | None) -> Figure:
    """Fig. 29: closed-loop step response under P control: measured, replayed model, ideal double integrator."""
    fig = _figure(4.4)
    ax = fig.subplots()
    if r_mm is not None:
        ax.plot(t_s, r_mm, color=REFERENCE, linewidth=1.0, label="reference r")
    if x_ideal_mm is not None:
        ax.plot(t_s, x_ideal_mm, color=IDEAL, linewidth=1.0, linestyle=":", label="ideal (perfect compensation)")
    ax.plot(t_s, x_measured_mm, color=MEASURED, linewidth=0.9, label="measured")
    ax.plot(t_s, x_replayed_mm, color=MODEL, linewidth=0.9, linestyle="--", label="replayed (identified model)")
    _style(ax, "time t (s)", "position x (mm)")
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
                        switch_time_s: float | None) -> Figure:
    """Fig. 30: tracking error r - x with feedforward compensation off, then on (from ``switch_time_s``)."""
    fig = _figure(4.2)
    ax = fig.subplots()
    ax.plot(t_s, 1e3 * e_measured_mm, color=MEASURED, linewidth=0.6, label="measured")
    ax.plot(t_s, 1e3 * e_replayed_mm, color=MODEL, linewidth=0.6, alpha=0.85, label="replayed (identified model)")
    _switch_marks(ax, switch_time_s, t_s)
    _style(ax, "time t (s)", "tracking error r - x (µm)")
    fig.legend(fontsize=8.5, loc="outside upper center", ncols=2, frameon=False)
    return fig


def plot_tracking_control(t_s: np.ndarray, u_measured_V: np.ndarray, u_replayed_V: np.ndarray,
                          switch_time_s: float | None, *, signal: str = "u") -> Figure:
    """Fig. 31: control signal of the tracking run (``signal`` names it, e.g. the feedback part
    ``u - u_comp``), compensation off, then on."""
    fig = _figure(4.2)
    ax = fig.subplots()
    ax.plot(t_s, u_measured_V, color=MEASURED, linewidth=0.6, label=f"measured {signal}")
    ax.plot(t_s, u_replayed_V, color=MODEL, linewidth=0.6, alpha=0.85, label=f"replayed {signal}")
    _switch_marks(ax, switch_time_s, t_s)
    _style(ax, "time t (s)", f"control {signal} (V)")
    fig.legend(fontsize=8.5, loc="outside upper center", ncols=2, frameon=False)
    return fig


# --- what the report shows ------------------------------------------------------------------------
@dataclass(frozen=True)
class ReportFigure:
    """A drawn figure with its place in the report."""

    key: str
    numbers: tuple[int, ...]  # dissertation figure numbers it reproduces
    section: str  # dissertation section, e.g. "2.3"
    title: str
    caption: str
    figure: Figure

    @property
    def label(self) -> str:
        return dissertation_label(self.numbers)


@dataclass(frozen=True)
class LeftOut:
    """A figure not drawn, and why (its stage was skipped, or the run is absent)."""

    key: str
    numbers: tuple[int, ...]
    section: str
    title: str
    reason: str

    @property
    def label(self) -> str:
        return dissertation_label(self.numbers)


def dissertation_label(numbers: Sequence[int]) -> str:
    nums = list(numbers)
    if len(nums) == 1:
        return f"Fig. {nums[0]}"
    if nums == list(range(nums[0], nums[-1] + 1)) and len(nums) > 2:
        return f"Figs. {nums[0]}–{nums[-1]}"
    return "Figs. " + ", ".join(str(n) for n in nums[:-1]) + f" and {nums[-1]}"


@dataclass(frozen=True)
class _Spec:
    key: str
    numbers: tuple[int, ...]
    section: str
    title: str
    stage: str


SECTIONS = {
    "2.3": "Force ripple",
    "2.4": "Rigid-body dynamics",
    "2.5": "LuGre friction",
    "2.6": "Closed-loop validation",
}

SPECS: tuple[_Spec, ...] = (
    _Spec("ripple_control", (13, 14, 15), "2.3", "Control signal of the constant-speed jogs and its mean", "ripple"),
    _Spec("ripple_spectrum", (16,), "2.3", "Spatial spectrum of the control signal", "ripple"),
    _Spec("ripple_amplitude", (17,), "2.3", "Harmonic amplitude vs nominal control", "ripple"),
    _Spec("ripple_model", (18,), "2.3", "Measured vs modelled force ripple", "ripple"),
    _Spec("rigid", (23,), "2.4", "Rigid body: measured vs simulated velocity", "rigid"),
    _Spec("static_convergence", (24,), "2.5", "PSO convergence, static parameters", "static"),
    _Spec("static_map", (25,), "2.5", "Static speed-friction map and identified model", "static"),
    _Spec("dynamic_convergence", (27,), "2.5", "PSO convergence, dynamic parameters", "dynamic"),
    _Spec("dynamic_response", (26, 28), "2.5", "Stick-slip run: measured vs simulated response", "dynamic"),
    _Spec("step", (29,), "2.6", "Closed-loop step response", "step"),
    _Spec("tracking_error", (30,), "2.6", "Tracking error, compensation off and on", "tracking"),
    _Spec("tracking_control", (31,), "2.6", "Control signal, compensation off and on", "tracking"),
)


class _Fit:
    """fit.h5 access for one figure: dataset names from `DATASETS`, errors naming the stage."""

    def __init__(self, source: ArtifactSource, group: str, stage: str) -> None:
        self.source, self.names, self.stage = source, DATASETS[group], stage

    def name(self, key: str, **fmt: Any) -> str:
        return self.names[key].format(**fmt)

    def has(self, key: str, **fmt: Any) -> bool:
        return self.source.has(self.name(key, **fmt))

    def get(self, key: str, **fmt: Any) -> np.ndarray:
        return self.source.get(self.name(key, **fmt), needed_by=f"stage '{self.stage}', which ran")


def _ripple_runs(data: ReportData) -> tuple[list[RippleRun], np.ndarray, np.ndarray, list[int]]:
    summary = _Fit(data.fit, "ripple_summary", "ripple")
    nominal = summary.get("nominal").ravel()
    amplitude = summary.get("amplitude")
    orders = [int(round(o)) for o in summary.get("orders").ravel()]
    diag_runs = (data.diagnostics.get("ripple") or {}).get("runs") if isinstance(data.diagnostics.get("ripple"),
                                                                                  dict) else None
    labels = [str(r.get("file", "")) for r in data.campaign_summary if r.get("kind") == "ripple"]
    if isinstance(diag_runs, list) and len(diag_runs) == nominal.size and all(
            isinstance(r, dict) and r.get("label") for r in diag_runs):
        labels = [str(r["label"]) for r in diag_runs]
    if len(labels) != nominal.size:
        labels = [f"ripple run {i + 1}" for i in range(nominal.size)]
    per_run = _Fit(data.fit, "ripple_run", "ripple")
    runs = []
    for i in range(nominal.size):
        runs.append(RippleRun(
            label=labels[i], x_mm=per_run.get("x", i=i).ravel(), u_V=per_run.get("u", i=i).ravel(),
            model_V=per_run.get("model", i=i).ravel(), frequency_per_mm=per_run.get("frequency", i=i).ravel(),
            amplitude_V=per_run.get("amplitude", i=i).ravel(), nominal_u_V=float(nominal[i])))
    return runs, nominal, amplitude, orders


def _ripple_amplitude_std(data: ReportData) -> np.ndarray | None:
    summary = _Fit(data.fit, "ripple_summary", "ripple")
    return summary.get("amplitude_std") if summary.has("amplitude_std") else None


def _shown_note(shown: int, total: int) -> str:
    return f"all {total} runs" if shown == total else f"{shown} of {total} runs, spread over the applied loads"


def _ripple_figures(data: ReportData) -> list[tuple[str, Figure, str]]:
    runs, nominal, amplitude, orders = _ripple_runs(data)
    if not runs:
        raise StageError(f"{data.fit.file}: 'ripple/nominal_u_V' is empty although stage 'ripple' ran")
    by_load = sorted(range(len(runs)), key=lambda i: runs[i].nominal_u_V)
    shown = [runs[i] for i in _thin(by_load, MAX_RIPPLE_PANELS)]
    ripple = data.params.ripple
    period = ripple.period if ripple is not None else None
    period_text = f"P = {period:.3f} mm" if period else "P unknown"
    orders_text = ", ".join(str(o) for o in orders)
    return [
        ("ripple_control", plot_ripple_control(shown),
         f"Control signal of the PI-controlled constant-speed jogs, resampled at equal distances, and its mean "
         f"(the nominal control u_nom); {_shown_note(len(shown), len(runs))}, ordered by u_nom. The variation "
         f"about the mean is the force ripple."),
        ("ripple_spectrum", plot_ripple_spectrum(runs, orders, period),
         f"Amplitude spectrum of the control signal over spatial frequency, one line per run. Dotted lines mark "
         f"the harmonic orders kept in the model (n = {orders_text}) at n/P, {period_text}."),
        ("ripple_amplitude", plot_ripple_amplitude(nominal, amplitude, orders, ripple, _ripple_amplitude_std(data)),
         "Signed amplitude of each harmonic per run (at the common phase of the model, error bars one standard "
         "deviation where known) against the run's nominal control, with the identified linear amplitude function "
         "g_n(u) = a_n u + b_n (eq. 17). A flat line is a current-independent harmonic."),
        ("ripple_model", plot_ripple_model(shown),
         f"Measured ripple (control minus its mean) and the identified model f_r(x, u) (eq. 16-17) over "
         f"position; {_shown_note(len(shown), len(runs))}."),
    ]


def _rigid_figure(data: ReportData) -> tuple[str, Figure, str]:
    vel = _Fit(data.fit, "rigid_velocity", "rigid")
    motor = data.params.motor
    k_text = f" Identified K = {motor.K:.2f} mm/(s² V)." if motor is not None else ""
    if vel.has("simulated"):
        t = vel.get("t").ravel()
        measured, simulated = vel.get("measured").ravel(), vel.get("simulated").ravel()
        error = vel.get("error").ravel() if vel.has("error") else measured - simulated
        rel = 100.0 * np.linalg.norm(error) / max(np.linalg.norm(measured), 1e-300)
        return ("rigid", plot_rigid_velocity(t, measured, simulated, error),
                f"(a) Measured velocity of the rigid-body run and the identified model simulated on the same "
                f"input; (b) their difference (relative error {rel:.2f} %).{k_text}")
    acc = _Fit(data.fit, "rigid_acceleration", "rigid")
    if not acc.has("measured"):
        # neither form present: name the primary dataset
        vel.get("simulated")
    return ("rigid", plot_rigid_acceleration(acc.get("t").ravel(), acc.get("measured").ravel(),
                                             acc.get("predicted").ravel()),
            "(a) Filtered measured acceleration of the rigid-body run and the inverse dynamic model's prediction "
            "dv/dt = K (u - c_v v - f_c sign(v) - offset); (b) their difference. (No velocity simulation: the "
            f"run could not be replayed.){k_text}")


def _static_figures(data: ReportData) -> list[tuple[str, Figure, str]]:
    st = _Fit(data.fit, "static", "static")
    history = st.get("history")
    speed, friction = st.get("speed").ravel(), st.get("friction").ravel()
    fig_map = plot_static_map(speed, friction, st.get("curve_speed").ravel(), st.get("curve_friction").ravel())
    return [
        ("static_convergence", plot_convergence(history, "cost g_static (V²)"),
         f"Best value of the static cost g_static (eq. 32, with the asymmetry term of eq. 37) per particle-swarm "
         f"iteration, {history.size} iterations."),
        ("static_map", fig_map,
         f"Static speed-friction map: mean control of {speed.size} constant-speed runs (both directions) and the "
         f"identified steady-state friction F_ss(v) = sign(v) g(v) + a2 v - a3 s(v) (eq. 37)."),
    ]


def _dynamic_figures(data: ReportData) -> list[tuple[str, Figure, str]]:
    dy = _Fit(data.fit, "dynamic", "dynamic")
    history = dy.get("history")
    t, u = dy.get("t").ravel(), dy.get("u").ravel()
    measured, simulated = dy.get("measured").ravel(), dy.get("simulated").ravel()
    rms_um = 1e3 * float(np.sqrt(np.mean((measured - simulated) ** 2)))
    return [
        ("dynamic_convergence", plot_convergence(history, "cost g_dynamic (mm²)"),
         f"Best value of the dynamic cost g_dynamic (eq. 33) per particle-swarm iteration over sigma0, sigma1 "
         f"and a3', {history.size} iterations."),
        ("dynamic_response", plot_dynamic_response(t, u, measured, simulated),
         f"(a) Small, slow sinusoidal open-loop excitation that makes the axis stick and slip (Fig. 26); "
         f"(b) measured position and the full model (eq. 38) simulated on the same input (Fig. 28); "
         f"rms difference {rms_um:.2f} µm."),
    ]


def _switch_time(run: ValidationRun, source: ArtifactSource) -> float | None:
    tracking = run.metrics.get("tracking")
    if isinstance(tracking, dict) and isinstance(tracking.get("switch_time_s"), (int, float)):
        return float(tracking["switch_time_s"])
    for key in ("switch_time_s", "compensation_from_s", "compensation_from"):
        value = run.metrics.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        value = source.attr(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    return None


class _Run:
    """validate.h5 access for one run group."""

    def __init__(self, data: ReportData, run: ValidationRun) -> None:
        self.source = data.validation_source(run)
        self.names = DATASETS["validate_run"]
        self.run = run

    def has(self, key: str) -> bool:
        return self.source.has(self.names[key])

    def get(self, key: str) -> np.ndarray:
        return self.source.get(self.names[key], needed_by=f"validated {self.run.kind} run '{self.run.file}'").ravel()

    def optional(self, key: str) -> np.ndarray | None:
        return self.get(key) if self.has(key) else None


def _fmt(value: Any, spec: str = ".3g") -> str:
    return format(float(value), spec) if isinstance(value, (int, float)) and not isinstance(value, bool) else "n/a"


def _step_figure(data: ReportData, run: ValidationRun) -> tuple[str, Figure, str]:
    sig = _Run(data, run)
    t = sig.get("t")
    ideal = sig.optional("x_ideal")
    fig = plot_step_response(t, sig.get("x_measured"), sig.get("x_replayed"), ideal, sig.optional("r"))
    step = run.metrics.get("step") if isinstance(run.metrics.get("step"), dict) else {}
    meas = step.get("measured") or {}
    rep = step.get("replayed") or {}
    kp = step.get("kp_V_per_mm")
    text = (f"Run {run.file}: step of the reference under P control"
            f"{f' (kp = {kp:.4g} V/mm)' if isinstance(kp, (int, float)) else ''} with the identified ripple and "
            f"friction as feedforward. With perfect compensation the loop is K kp / (s² + K kp) (eq. 42): an "
            f"undamped oscillation. Oscillation frequency measured {_fmt(meas.get('frequency_hz'), '.4g')} Hz, "
            f"replayed {_fmt(rep.get('frequency_hz'), '.4g')} Hz; envelope growth per cycle measured "
            f"{_fmt(meas.get('envelope_growth_per_cycle'), '+.2%') if 'envelope_growth_per_cycle' in meas else 'n/a'}, "
            f"replayed {_fmt(rep.get('envelope_growth_per_cycle'), '+.2%') if 'envelope_growth_per_cycle' in rep else 'n/a'}.")
    if ideal is None:
        text += " No ideal loop: the controller is not P."
    return ("step", fig, text)


def _tracking_figures(data: ReportData, run: ValidationRun) -> list[tuple[str, Figure, str]]:
    sig = _Run(data, run)
    t, r = sig.get("t"), sig.get("r")
    switch = _switch_time(run, sig.source)
    e_meas, e_rep = r - sig.get("x_measured"), r - sig.get("x_replayed")
    tracking = run.metrics.get("tracking") if isinstance(run.metrics.get("tracking"), dict) else {}
    m = tracking.get("measured") or {}
    rp = tracking.get("replayed") or {}

    def um(v: Any) -> str:
        return f"{1e3 * v:.2f} µm" if isinstance(v, (int, float)) and not isinstance(v, bool) else "n/a"

    u_meas, u_rep = sig.get("u_measured"), sig.get("u_replayed")
    if sig.has("u_comp_measured") and sig.has("u_comp_replayed"):
        u_meas, u_rep = u_meas - sig.get("u_comp_measured"), u_rep - sig.get("u_comp_replayed")
        signal = "u - u_comp"
        control_text = "feedback part u - u_comp of the control signal (the pole-placement controller's output)"
    else:
        signal = "u"
        control_text = "total control signal u (feedback plus feedforward)"
    control_figure = plot_tracking_control(t, u_meas, u_rep, switch, signal=signal)
    control_stats = ""
    if switch is not None and np.any(t < switch) and np.any(t >= switch):
        def rms(x: np.ndarray) -> float:
            return float(np.sqrt(np.mean(x ** 2)))
        off, on = t < switch, t >= switch
        control_stats = (f" RMS of {signal}: measured {rms(u_meas[off]):.3g} V off, {rms(u_meas[on]):.3g} V on; "
                         f"replayed {rms(u_rep[off]):.3g} V off, {rms(u_rep[on]):.3g} V on.")
    switch_text = f"from t = {switch:g} s (dashed line)" if switch is not None else "part way (switch time unknown)"
    stats = (f" RMS error measured {um(m.get('rms_before_mm'))} off, {um(m.get('rms_after_mm'))} on "
             f"(factor {_fmt(m.get('reduction_rms'), '.3g')}); replayed {um(rp.get('rms_before_mm'))} off, "
             f"{um(rp.get('rms_after_mm'))} on (factor {_fmt(rp.get('reduction_rms'), '.3g')}).") if m else ""
    return [
        ("tracking_error", plot_tracking_error(t, e_meas, e_rep, switch),
         f"Run {run.file}: tracking error of the pole-placement controller on a sinusoidal reference, feedforward "
         f"compensation off, then on {switch_text}; measured and replayed on the identified model.{stats}"),
        ("tracking_control", control_figure,
         f"Run {run.file}: {control_text} of the same run. Without compensation the controller supplies the "
         f"friction and ripple besides the inertial force; with compensation on {switch_text} the feedforward "
         f"takes friction and ripple over.{control_stats}"),
    ]


def _skip_reason(data: ReportData, stage: str) -> str | None:
    """None when the stage ran; else why not (from params.json 'stages' / validate.json)."""
    if stage in ("step", "tracking"):
        if data.validation is None:
            return "no validate.json in the folder: the validation was not run"
        if data.runs_of(stage):
            return None
        for row in data.validation.get("skipped", []) or []:
            if isinstance(row, dict) and row.get("kind") == stage:
                return f"{stage} run {row.get('file', '?')} was not validated: {row.get('reason', 'no reason given')}"
        return f"validate.json has no {stage} run"
    status = data.stage(stage)
    if status.ran:
        return None
    return f"stage '{stage}' was {status.status}: {status.reason or 'no reason given'}"


def build_figures(data: ReportData) -> tuple[list[ReportFigure], list[LeftOut]]:
    """Draw every chapter-2 figure the result folder supports, in dissertation order.

    Returns (figures, left_out). Raises `StageError` when a stage ran but an artifact of it
    is missing (file and dataset named); nothing has been written at that point.
    """
    drawn: dict[str, list[tuple[Figure, str, str]]] = {}
    left: list[LeftOut] = []

    def add(items: list[tuple[str, Figure, str]], suffix: str = "") -> None:
        for key, fig, caption in items:
            drawn.setdefault(key, []).append((fig, caption, suffix))

    builders: list[tuple[str, Callable[[], None]]] = [
        ("ripple", lambda: add(_ripple_figures(data))),
        ("rigid", lambda: add([_rigid_figure(data)])),
        ("static", lambda: add(_static_figures(data))),
        ("dynamic", lambda: add(_dynamic_figures(data))),
        ("step", lambda: [add([_step_figure(data, r)], r.file) for r in data.runs_of("step")]),
        ("tracking", lambda: [add(_tracking_figures(data, r), r.file) for r in data.runs_of("tracking")]),
    ]
    for stage, build in builders:
        reason = _skip_reason(data, stage)
        if reason is None:
            build()
        else:
            for spec in SPECS:
                if spec.stage == stage:
                    left.append(LeftOut(spec.key, spec.numbers, spec.section, spec.title, reason))
    figures: list[ReportFigure] = []
    for spec in SPECS:
        for fig, caption, suffix in drawn.get(spec.key, []):
            title = spec.title + (f" ({suffix})" if suffix and len(drawn[spec.key]) > 1 else "")
            if spec.key == "rigid" and fig.axes and "acceleration" in fig.axes[0].get_ylabel():
                title = "Rigid body: measured vs predicted acceleration (closed-loop run)"
            figures.append(ReportFigure(spec.key, spec.numbers, spec.section, title, caption, fig))
    return figures, left
