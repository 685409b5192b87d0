"""Ripple stage, steps 1-2: a jog's steady window resampled onto an equal-distance x grid.

u is averaged in bins of ``resample_step_mm`` along x, each command u[k] placed where it acts
(the middle of x_k -> x_k+1, as it is held over the sample) and each bin at the mean x of its
samples. The grid feeds the spectra (`ripple_spectrum`) and the least-squares fits
(`ripple_lsq`) of `fit_ripple`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..campaign.model import Run
from ..errors import StageError
from ..limits import MAX_GRID_POINTS, check_count
from ._steady import SteadyWindow, find_steady_window
from .ripple_settings import RippleSettings


@dataclass
class Jog:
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
        """Spectral resolution 1/L of the resampled window, cycles/mm."""
        return 1.0 / self.length_mm


def prepare_jog(run: Run, index: int, settings: RippleSettings) -> Jog:
    """Steps 1-2 for one ripple run: its steady window (skipping the start transient and a
    final stop) resampled on a grid of ``settings.resample_step_mm`` mm.

    Raises StageError (naming the run) when the data are not usable: bad shapes, non-finite
    samples, x not monotone in the window, or too little travel.
    """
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
    xw, uw = hold_positions(x, window.start, window.stop), u[sl]
    step = settings.resample_step_mm
    direction = 1.0 if window.speed_mm_s > 0 else -1.0
    backtrack = np.maximum.accumulate(direction * xw) - direction * xw
    if backtrack.max() > step:
        raise StageError(f"{label}: x is not monotone in the steady window ({window.t_start_s:.3g}-"
                         f"{window.t_stop_s:.3g} s): it moves back by {backtrack.max():.3g} mm, more "
                         f"than the resampling step {step} mm")
    x_lo, x_hi = float(xw.min()), float(xw.max())
    check_count((x_hi - x_lo) / step, MAX_GRID_POINTS, what=f"{run.file or label}: resampling {x_hi - x_lo:.4g} mm of travel "
                f"in bins of resample_step_mm = {step:g} mm", hint="use a larger [ripple] resample_step_mm")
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
    return Jog(index=index, run=run, label=label, window=window, x=x_grid, u=u_grid, count=count,
                x_mid=float(0.5 * (centres[0] + centres[-1])), length_mm=length)


def hold_positions(x: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Where each command u[k] of ``start:stop`` acts: the middle of the travel x_k -> x_k+1, mm.

    u[k] is held over [t_k, t_k + T) (campaign sample convention) while the axis moves from
    x_k to x_k+1, so it balances the ripple averaged over that stretch; placing it at x_k
    would shift every phase by 2 pi n v T / (2 P).
    """
    nxt = x[start + 1:stop + 1]
    if nxt.size < stop - start:  # the window ends at the last sample: extrapolate one step
        nxt = np.append(nxt, 2.0 * x[stop - 1] - x[stop - 2])
    return 0.5 * (x[start:stop] + nxt)


def whole_period_mean(jog: Jog, period_mm: float) -> tuple[float, int]:
    """Mean of the resampled u over the largest whole number of periods, centred in the window."""
    n_periods = int(math.floor(jog.length_mm / period_mm))
    if n_periods < 1:
        return float(np.mean(jog.u)), 0
    half = 0.5 * n_periods * period_mm
    inside = np.abs(jog.x - jog.x_mid) < half
    return float(np.mean(jog.u[inside])), n_periods

