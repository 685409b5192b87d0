"""Figures of the R^3 suite, like dissertation figures 45-51: pure functions of arrays returning Figures."""

from __future__ import annotations

from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from .r3_simulate import AXES_R3

_FRAME_COLORS = {"trihedron": "tab:red", "optimized": "tab:blue"}


def plot_reference_axes(t_s, reference_mm, *, title: str = "") -> Figure:
    """Figure 45: the reference of each axis (mm) against time."""
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(t_s, reference_mm[:, i], color="black", lw=1.0)
        ax.set_ylabel(f"{AXES_R3[i]} (mm)")
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(title or "reference per axis")
    return fig


def plot_theta(t_s, theta_rad, *, title: str = "") -> Figure:
    """Figure 46: the optimising rotation angle theta_k (rad) of eq. 101."""
    fig = Figure(figsize=(7.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t_s, theta_rad, color="tab:blue", lw=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (rad)")
    ax.set_title(title or "optimising rotation angle (eq. 101)")
    return fig


def plot_frame_cost(t_s, costs: Mapping[str, np.ndarray], *, title: str = "") -> Figure:
    """Figure 47: the frame cost of eq. 96 per sample, trihedron and optimised (log scale)."""
    fig = Figure(figsize=(7.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for kind, g in costs.items():
        ax.semilogy(t_s, np.maximum(g, 1e-16), color=_FRAME_COLORS.get(kind), lw=0.8, label=kind)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("frame cost g (eq. 96)")
    ax.legend()
    ax.set_title(title or "frame cost before and after the optimisation")
    return fig


def plot_control_r3(t_s, u_V, saturated, *, u_saturation_V: float, title: str = "") -> Figure:
    """Figures 48-49: the control signal of each axis (V) with the saturated samples marked."""
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    sat = np.asarray(saturated, dtype=bool)
    for i, ax in enumerate(axs):
        ax.plot(t_s, u_V[:, i], color="tab:gray", lw=0.6)
        hit = sat & (np.abs(u_V[:, i]) >= u_saturation_V)
        ax.plot(t_s[hit], u_V[hit, i], "rx", ms=5, label="saturated" if hit.any() else None)
        ax.axhline(u_saturation_V, color="red", lw=0.5, ls="--")
        ax.axhline(-u_saturation_V, color="red", lw=0.5, ls="--")
        ax.set_ylabel(f"u {AXES_R3[i]} (V)")
        if hit.any():
            ax.legend(loc="upper right")
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(title)
    return fig


def plot_contour_error_r3(runs: Mapping[str, tuple[np.ndarray, np.ndarray]], *, title: str = "") -> Figure:
    """Figures 50-51: exact contour error (um) against time per labelled run (t_s, error_um)."""
    fig = Figure(figsize=(7.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for label, (t, e) in runs.items():
        ax.plot(t, e, lw=0.7, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("contour error (um)")
    ax.legend(fontsize=7)
    ax.set_title(title)
    return fig
