"""Tracking test (dissertation 2.6.2): the tracking error before and after compensation starts.

A pole-placement (PD) controller tracks r = 5 sin(2 pi 0.4 t) mm with the feedforward off
for the first 25 s and on for the next 25 s; the tracking error e = r - x must fall sharply
once it is on. Both the measured and the replayed run are scored alike, and the replay is
judged by whether it predicts the same reduction factor rms(e before) / rms(e after).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import StageError
from .metrics import finite_or_none

#: Seconds after the start of the run and after the switch left out of both windows:
#: the loop's transients (the PD poles at -132 rad/s settle in tens of ms).
SETTLE_S = 0.25


@dataclass(frozen=True)
class ErrorStats:
    """RMS and max |e| of a tracking error (mm) before and after compensation starts."""

    rms_before_mm: float
    max_before_mm: float
    rms_after_mm: float
    max_after_mm: float

    @property
    def reduction_rms(self) -> float:
        """rms(e before) / rms(e after): how many times smaller the error became."""
        return self.rms_before_mm / self.rms_after_mm if self.rms_after_mm > 0 else math.inf

    @property
    def reduction_max(self) -> float:
        return self.max_before_mm / self.max_after_mm if self.max_after_mm > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (mm; reductions as ratios, null when not finite)."""
        return {"rms_before_mm": self.rms_before_mm, "max_before_mm": self.max_before_mm,
                "rms_after_mm": self.rms_after_mm, "max_after_mm": self.max_after_mm,
                "reduction_rms": finite_or_none(self.reduction_rms),
                "reduction_max": finite_or_none(self.reduction_max)}


@dataclass(frozen=True)
class TrackingMetrics:
    """Tracking test of one run: error statistics measured and replayed."""

    switch_time_s: float  # s, first sample with compensation on
    settle_s: float
    before_window_s: tuple[float, float]
    after_window_s: tuple[float, float]
    measured: ErrorStats
    replayed: ErrorStats

    @property
    def reduction_ratio(self) -> float:
        """Replayed over measured reduction factor (rms): 1 when the replay predicts it exactly."""
        return self.replayed.reduction_rms / self.measured.reduction_rms

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (validate.json's ``tracking`` block)."""
        return {"switch_time_s": self.switch_time_s, "settle_s": self.settle_s,
                "before_window_s": list(self.before_window_s), "after_window_s": list(self.after_window_s),
                "measured": self.measured.to_dict(), "replayed": self.replayed.to_dict(),
                "reduction_ratio_replayed_vs_measured": finite_or_none(self.reduction_ratio)}


def compensation_switch(t: np.ndarray, compensation: np.ndarray) -> int:
    """Index of the first sample with compensation on after a stretch with it off.

    Raises StageError unless compensation is off at the start and on at the end, switched once.
    """
    on = np.asarray(compensation, dtype=bool)
    if on.size == 0 or on[0] or not on[-1]:
        raise StageError("compensation is not off at the start and on at the end of the run "
                         "(give compensation_from)")
    changes = np.flatnonzero(on[1:] != on[:-1])
    if changes.size != 1:
        raise StageError(f"compensation switches {changes.size} times; the tracking test needs one switch")
    return int(changes[0]) + 1


def error_stats(t: np.ndarray, error_mm: np.ndarray, before: np.ndarray, after: np.ndarray) -> ErrorStats:
    """RMS and max |e| (mm) of ``error_mm`` on the samples of the ``before`` and ``after`` masks."""
    e_before = error_mm[before]
    e_after = error_mm[after]
    return ErrorStats(rms_before_mm=float(np.sqrt(np.mean(e_before ** 2))),
                      max_before_mm=float(np.max(np.abs(e_before))),
                      rms_after_mm=float(np.sqrt(np.mean(e_after ** 2))),
                      max_after_mm=float(np.max(np.abs(e_after))))


def analyse_tracking(t: np.ndarray, r: np.ndarray, x_measured: np.ndarray, x_replayed: np.ndarray,
                     compensation: np.ndarray, *, settle_s: float = SETTLE_S) -> TrackingMetrics:
    """Error RMS and max before and after the compensation switch, measured and replayed (2.6.2).

    Windows: [t0 + settle, t_switch) and [t_switch + settle, t_end]; ``settle_s`` s of loop
    transient are left out after the start and after the switch.
    """
    if settle_s < 0:
        raise StageError(f"settle_s must be >= 0 s, got {settle_s}")
    t = np.asarray(t, dtype=float)
    switch = compensation_switch(t, compensation)
    t_switch = float(t[switch])
    before = (t >= t[0] + settle_s) & (t < t_switch)
    after = t >= t_switch + settle_s
    if before.sum() < 2 or after.sum() < 2:
        raise StageError(f"too few samples before or after the switch at {t_switch:g} s once "
                         f"{settle_s:g} s of settling are left out")
    measured = error_stats(t, r - x_measured, before, after)
    replayed = error_stats(t, r - x_replayed, before, after)
    return TrackingMetrics(switch_time_s=t_switch, settle_s=float(settle_s),
                           before_window_s=(float(t[before][0]), float(t[before][-1])),
                           after_window_s=(float(t[after][0]), float(t[after][-1])),
                           measured=measured, replayed=replayed)
