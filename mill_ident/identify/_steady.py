"""Steady-state windows of constant-speed runs, and averages over whole ripple periods.

Shared by the stages that read constant-speed runs (static friction map, eq. 32; the
force-ripple spectrum). A constant-speed run under closed loop starts with a transient
(the axis accelerating, the integrator winding up) and may end with a stop, or stop in
between (a joint that hit its limit, a log cropped late); the steady part is where the
smoothed encoder velocity stays close to its plateau. Every threshold is physical, in the
campaign's units: seconds (skip, smoothing, shortest window), a speed band (a fraction of
the plateau speed and a floor in x-unit/s) -- nothing counts samples, so a 3 s run logged
at 15 ms is as usable as one logged at 1 ms. The plateau is the median of the smoothed
velocity after the skip; when the run is stopped for much of its length that median is
not the plateau, and the finder falls back to the median over the moving samples (those
faster than the band's floor), or the commanded speed when one is given. On that window:

- the speed is the least-squares slope of x over t (`fit_speed`), which uses every
  encoder count and is not biased by quantisation;
- a mean of a signal that carries the force ripple (eq. 16-17) is taken over a whole
  number of ripple periods of travel (`whole_period_slice`), so a ripple that was not
  (or not perfectly) compensated averages out instead of biasing the mean.

All functions are pure: arrays in (t s, x mm), numbers and a `SteadyWindow` out.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import StageError
from ._settings import CheckedSettings, setting


@dataclass(frozen=True)
class SteadySettings(CheckedSettings):
    """How to find the steady window of a constant-speed run.

    skip_s: start transient always skipped, s (at most half the run).
    smoothing_s: length of the moving average applied to the finite-difference velocity, s.
    tolerance_fraction, tolerance_mm_s: a sample is steady while its smoothed velocity is
        within ``max(tolerance_fraction * |median|, tolerance_mm_s)`` of the median velocity.
    min_window_s: shortest acceptable steady window, s.
    """

    skip_s: float = setting(0.5, "float", minimum=0.0)
    smoothing_s: float = setting(0.05, "float", minimum=0.0, strict_minimum=True)
    tolerance_fraction: float = setting(0.1, "float", minimum=0.0)
    tolerance_mm_s: float = setting(0.05, "float", minimum=0.0)
    min_window_s: float = setting(0.5, "float", minimum=0.0, strict_minimum=True)


@dataclass(frozen=True)
class SteadyWindow:
    """Samples ``start:stop`` of a run (stop exclusive) at steady speed.

    t_start_s, t_stop_s: time of the first and last sample in the window, s.
    median_velocity_mm_s: median of the smoothed velocity over the candidate part (after skip).
    tolerance_mm_s: the band used around it. speed_mm_s: least-squares slope of x over t in
    the window. velocity_std_mm_s: spread of the smoothed velocity in the window.
    """

    start: int
    stop: int
    t_start_s: float
    t_stop_s: float
    median_velocity_mm_s: float
    tolerance_mm_s: float
    speed_mm_s: float
    velocity_std_mm_s: float

    @property
    def n_samples(self) -> int:
        """Samples in the window."""
        return self.stop - self.start

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample of the window, s."""
        return self.t_stop_s - self.t_start_s

    def to_dict(self) -> dict:
        """JSON-ready form, with n_samples and duration_s."""
        out = asdict(self)
        out["n_samples"] = self.n_samples
        out["duration_s"] = self.duration_s
        return {k: (float(v) if isinstance(v, float) else v) for k, v in out.items()}


def smoothed_velocity(t: np.ndarray, x: np.ndarray, smoothing_s: float) -> np.ndarray:
    """Velocity (mm/s) at every sample: centred moving-average of the finite difference.

    The window is ``smoothing_s`` long (at least 3 samples); near the ends it shrinks to the
    samples available (so the ends are noisier, which only makes the window finder stricter).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    n = t.size
    if n < 3:
        raise StageError("a constant-speed run needs at least 3 samples")
    dt = float(np.median(np.diff(t)))
    half = max(1, int(round(0.5 * smoothing_s / dt)))
    # moving least-squares slope would be smoother; the difference of the window's end
    # points over its duration is the same moving average of the finite differences
    idx = np.arange(n)
    lo = np.clip(idx - half, 0, n - 1)
    hi = np.clip(idx + half, 0, n - 1)
    return (x[hi] - x[lo]) / (t[hi] - t[lo])


def fit_speed(t: np.ndarray, x: np.ndarray) -> float:
    """Least-squares slope of x (mm) over t (s): the mean speed of a window, mm/s."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    tc = t - t.mean()
    denom = float(np.dot(tc, tc))
    if denom <= 0:
        raise StageError("cannot fit a speed on a window of one instant")
    return float(np.dot(tc, x - x.mean()) / denom)


def find_steady_window(t: np.ndarray, x: np.ndarray, settings: SteadySettings = SteadySettings(),
                       *, name: str = "run", commanded_speed: float | None = None) -> SteadyWindow:
    """The longest stretch after the start transient where the speed stays near its median.

    1. smoothed velocity (`smoothed_velocity`);
    2. its median over the samples after ``skip_s`` (the candidate part);
    3. the longest contiguous run of candidate samples within the tolerance band;
    4. that run shrunk by half a smoothing window at each end, where the moving average
       still sees samples outside it;
    5. if that median is inside its own band (the axis stood still for most of the run) or
       the window is shorter than ``min_window_s``: steps 3-4 again around the commanded
       speed ``commanded_speed`` (x-unit/s, optional), then around the median of the moving
       samples (|v| above ``tolerance_mm_s``); the first that gives a long enough window wins.

    Raises StageError (naming ``name``) when the window is shorter than ``min_window_s``
    or the axis does not move.
    """
    if not isinstance(settings, SteadySettings):
        raise StageError(f"{name}: settings must be a SteadySettings, got {type(settings).__name__}")
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.shape != x.shape or t.ndim != 1:
        raise StageError(f"{name}: t and x must be 1-D arrays of the same length")
    v = smoothed_velocity(t, x, settings.smoothing_s)
    n = t.size
    dt = float(np.median(np.diff(t)))
    skip = int(np.searchsorted(t, t[0] + min(settings.skip_s, 0.5 * (t[-1] - t[0]))))
    candidate = v[skip:]
    median = float(np.median(candidate))
    tolerance = max(settings.tolerance_fraction * abs(median), settings.tolerance_mm_s)
    half = max(1, int(round(0.5 * settings.smoothing_s / dt)))
    start, stop = _band_window(candidate, median, tolerance, skip, half)
    if (abs(median) <= tolerance or not _long_enough(t, start, stop, settings.min_window_s)):
        # a run stopped for much of its length, or cropped: the plateau of the moving samples
        moving = np.abs(candidate) > settings.tolerance_mm_s
        references = []
        if commanded_speed is not None and abs(commanded_speed) > settings.tolerance_mm_s:
            references.append(float(commanded_speed))
        if moving.any():
            references.append(float(np.median(candidate[moving])))
        for reference in references:
            tol = max(settings.tolerance_fraction * abs(reference), settings.tolerance_mm_s)
            s0, s1 = _band_window(candidate, reference, tol, skip, half)
            if _long_enough(t, s0, s1, settings.min_window_s):
                # the plateau of the window found, for the record
                median, tolerance, start, stop = reference, tol, s0, s1
                break
    if abs(median) <= tolerance:
        raise StageError(f"{name}: the axis does not move at a steady speed (median velocity "
                         f"{median:.3g} mm/s after the first {settings.skip_s} s, band "
                         f"{tolerance:.3g} mm/s)")
    if not _long_enough(t, start, stop, settings.min_window_s):
        # the band's run shrunk by half a smoothing window at each end can be empty, even past the end
        length = max(0.0, float(t[min(max(stop - 1, start), n - 1)] - t[min(start, n - 1)]))
        raise StageError(f"{name}: steady-speed window is only {length:.3g} s long, needs at least "
                         f"{settings.min_window_s} s (velocity within {tolerance:.3g} mm/s of its "
                         f"median {median:.3g} mm/s)")
    speed = fit_speed(t[start:stop], x[start:stop])
    return SteadyWindow(start=int(start), stop=int(stop), t_start_s=float(t[start]),
                        t_stop_s=float(t[stop - 1]), median_velocity_mm_s=median,
                        tolerance_mm_s=float(tolerance), speed_mm_s=speed,
                        velocity_std_mm_s=float(np.std(v[start:stop])))


def _band_window(candidate: np.ndarray, reference: float, tolerance: float, skip: int,
                 half: int) -> tuple[int, int]:
    """(start, stop) in run samples of the longest stretch of ``candidate`` within ``tolerance`` of
    ``reference``, shrunk by ``half`` samples (half a smoothing window) at each end."""
    start, stop = _longest_true_run(np.abs(candidate - reference) <= tolerance)
    return skip + start + half, skip + stop - half


def _long_enough(t: np.ndarray, start: int, stop: int, min_window_s: float) -> bool:
    """The window start:stop spans at least ``min_window_s`` (and 3 samples, to fit a slope)."""
    return stop - start >= 3 and (t[stop - 1] - t[start]) >= min_window_s


def _longest_true_run(mask: np.ndarray) -> tuple[int, int]:
    """(start, stop) of the longest run of True in ``mask`` (stop exclusive); (0, 0) if none."""
    if not mask.any():
        return 0, 0
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def whole_period_slice(x: np.ndarray, start: int, stop: int, period_mm: float | None) -> tuple[slice, int]:
    """The part of ``start:stop`` covering a whole number of spatial periods of travel.

    Returns (slice, number of whole periods). Travel is measured from x[start]; the slice
    keeps the samples while |x - x[start]| < n * period_mm with n the largest whole number
    of periods the window covers, so a mean over it weights every phase of the ripple
    equally (constant speed). With ``period_mm`` None or a window shorter than one period
    the whole window is returned with n = 0.
    """
    x = np.asarray(x, dtype=float)
    if period_mm is None or not period_mm > 0 or stop - start < 2:
        return slice(start, stop), 0
    travel = np.abs(x[start:stop] - x[start])
    n_periods = int(math.floor(float(travel.max()) / period_mm))
    if n_periods < 1:
        return slice(start, stop), 0
    limit = n_periods * period_mm
    # first sample at or past the limit ends the slice; travel is monotone at steady speed
    end = start + int(np.argmax(travel >= limit))
    return slice(start, end), n_periods


def mean_over_periods(values: np.ndarray, x: np.ndarray, window: SteadyWindow,
                      period_mm: float | None) -> tuple[float, int, slice]:
    """Mean of ``values`` over whole ripple periods of the window (else over the window).

    Returns (mean, number of whole periods used, the slice of samples averaged).
    """
    sl, n_periods = whole_period_slice(x, window.start, window.stop, period_mm)
    return float(np.mean(np.asarray(values, dtype=float)[sl])), n_periods, sl
