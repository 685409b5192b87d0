"""Figures of the contour lab, like dissertation figures 32-40: pure functions of arrays returning Figures.

- `plot_contour_path` (figs. 32, 35): the reference path and, per controller, the axes' true
  path with its contour error magnified along the path normal.
- `plot_contour_error` (figs. 33-34, 36-40): exact contour error (um) against time per controller.
- `plot_control` (the control signals): u of X and Y (V) against time per controller.

Each takes ``runs``: controller name -> mapping of the contour.h5 datasets
(`schema.names.CONTOUR_*`: t_s, reference_mm, x_mm, u_V, contour_error_um).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from ..schema import names

#: Line colours per controller.
COLORS = {"pid": "tab:red", "dsmcc": "tab:blue"}
LABELS = {"pid": "PID", "dsmcc": "DSMCC"}


def _label(ctrl: str) -> str:
    return LABELS.get(ctrl, ctrl)


def _finish(ax, *, xlabel: str, ylabel: str, title: str) -> None:
    """Axis labels (units in them), the legend and the title (when not empty) of a one-axes figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)


def plot_contour_path(runs: Mapping[str, Mapping[str, np.ndarray]], *, title: str = "",
                      magnify: float | None = None) -> Figure:
    """The reference (black) and each controller's path with its contour error times ``magnify``.

    The magnification defaults to a tenth of the path's size over the largest |error|.
    """
    fig = Figure(figsize=(6.0, 5.0), layout="constrained")
    ax = fig.add_subplot()
    first = next(iter(runs.values()))
    ref = np.asarray(first[names.CONTOUR_REFERENCE])
    size = float(np.ptp(ref, axis=0).max()) or 1.0
    emax = max(float(np.max(np.abs(r[names.CONTOUR_ERROR]))) for r in runs.values()) * 1e-3  # mm
    scale = magnify if magnify is not None else (0.1 * size / emax if emax > 0 else 1.0)
    ax.plot(ref[:, 0], ref[:, 1], color="black", lw=1.0, label="reference")
    tangent = np.gradient(ref, axis=0)
    norm = np.hypot(tangent[:, 0], tangent[:, 1])
    ok = norm > 0
    normal = np.zeros_like(ref)
    normal[ok] = np.c_[tangent[ok, 1], -tangent[ok, 0]] / norm[ok, None]  # right of the direction of travel
    for ctrl, r in runs.items():
        e = np.asarray(r[names.CONTOUR_ERROR]) * 1e-3
        shown = ref + normal * (e * scale)[:, None]
        ax.plot(shown[ok, 0], shown[ok, 1], color=COLORS.get(ctrl), lw=0.8, label=f"{_label(ctrl)} (error x{scale:.0f})")
    ax.set_aspect("equal", adjustable="datalim")
    _finish(ax, xlabel="x (mm)", ylabel="y (mm)", title=title)
    return fig


def plot_contour_error(runs: Mapping[str, Mapping[str, np.ndarray]], *, title: str = "") -> Figure:
    """Exact contour error (um) against time, one line per controller."""
    fig = Figure(figsize=(7.0, 3.2), layout="constrained")
    ax = fig.add_subplot()
    for ctrl, r in runs.items():
        ax.plot(r[names.CONTOUR_T], r[names.CONTOUR_ERROR], color=COLORS.get(ctrl), lw=0.8, label=_label(ctrl))
    ax.axhline(0.0, color="grey", lw=0.5)
    _finish(ax, xlabel="t (s)", ylabel="contour error (um)", title=title)
    return fig


def plot_control(runs: Mapping[str, Mapping[str, np.ndarray]], *, title: str = "") -> Figure:
    """The commands of X (top) and Y (bottom), V, against time, one line per controller."""
    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for i, name in enumerate(("X", "Y")):
        for ctrl, r in runs.items():
            axes[i].plot(r[names.CONTOUR_T], np.asarray(r[names.CONTOUR_U])[:, i], color=COLORS.get(ctrl), lw=0.6,
                         label=_label(ctrl))
        axes[i].set_ylabel(f"u {name} (V)")
    axes[0].legend(loc="best", fontsize=8)
    axes[1].set_xlabel("t (s)")
    if title:
        axes[0].set_title(title)
    return fig


#: Figure kinds: file suffix -> (function, caption template).
FIGURES = {
    "path": (plot_contour_path, "Path and contour (error magnified), like figs. 32 and 35"),
    "error": (plot_contour_error, "Exact contour error against time, like figs. 33-34 and 36-40"),
    "control": (plot_control, "Control signals of X and Y"),
}
