"""What the tracking run allows at its one frequency (issue 22, secondary to the frf run).

The tracking run's reference r = x0 + A sin(2 pi f0 t) (dissertation 2.6.2: 5 mm at 0.4 Hz)
excites the loop at f0 only, so it gives the response x/u at f0 alone, by the same
closed-loop ratio estimate as the frf run (`frf.measure_frf`: G = S_rx / S_ru over whole
cycles, variance from the cycles' scatter). At 0.4 Hz the axis reverses twice a cycle, and u
is mostly friction (Coulomb's square wave has a fundamental 4/pi f_c, twice the inertia's
A (2 pi f0)^2 / K): the linear model of `frf_model` does not describe it. The model's own value
is the replay's: the same estimate on the replayed x and u (`replay.replay_run`, the
nonlinear model in the run's loop). So

    H = G_measured(f0) / G_replayed(f0),   var(H) = var_m / |G_r|^2 + |G_m|^2 var_r / |G_r|^4

The estimate is sharp (0.3 % before compensation, 0.02 % after, on the thesis-x twin), far
sharper than an identified model's own errors move the replay, so the test asks whether H
differs from 1 by more than a tolerance (`TOLERANCE`, 2 %): the statistic is
z = (|H - 1| - tol) / sqrt(var(H) / 2), |H - 1| taken as normal about its true value with the
standard error of the complex error's component along H - 1; when the true |H - 1| <= tol,
P(z > `frf_compare.Z_CRITICAL`) <= ALPHA / 2. Each span (before and after the compensation
switch) is one finding. One frequency cannot name a cause (a K error, friction, the loop all
move it); the message gives the gain and phase difference.

`validate` records the estimate (validate.json's tracking block, ``response_at_frequency``)
but does not put the finding into its verdict: at 0.4 Hz u is mostly friction, and the
friction parameters' own errors move H by more than the tolerance on a noisier axis (3-8 % on
11 of 20 fits of the thesis-x twin with 5x its noise and a slow drift, experiments/README.md
"Model adequacy"), which the test, comparing against the point estimate, cannot tell from a
model error. The frf run is the measurement; this is the check a user without one can read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..campaign.model import Run
from ..errors import StageError
from .adequacy import Finding, Quantity
from .frf import MeasuredFrf, measure_frf
from .frf_compare import Z_CRITICAL

if TYPE_CHECKING:
    from .replayed import Replay

#: |H - 1| (1) below which the tracking run's response counts as the replay's.
TOLERANCE = 0.02
#: s left out after the start and after the compensation switch (the loop's transients).
SETTLE_S = 0.25


@dataclass(frozen=True)
class PointComparison:
    """The measured and replayed response at one frequency over one span of a run."""

    run: str
    span: str  # "before compensation", "after compensation" or "whole run"
    frequency_hz: float  # Hz
    measured_mm_per_V: complex
    replayed_mm_per_V: complex
    ratio: complex  # 1, H
    ratio_variance: float  # 1, var(H)
    noise_dof: int  # nu
    reason: str | None = None

    @property
    def statistic(self) -> float:
        """z = (|H - 1| - TOLERANCE) / sqrt(var(H) / 2) (module docstring)."""
        std = math.sqrt(self.ratio_variance / 2)
        excess = abs(self.ratio - 1) - TOLERANCE
        return excess / std if std > 0 else math.copysign(math.inf, excess)

    def to_dict(self) -> dict:
        """The estimate as validate.json's tracking block lists it (``response_at_frequency``): H's
        gain (%) and phase (deg) difference with their standard error, or the reason there is none."""
        ok = self.reason is None
        std = math.sqrt(self.ratio_variance / 2) if ok else math.nan

        def num(x: float) -> float | None:
            return float(x) if ok and math.isfinite(x) else None

        return {"span": self.span, "frequency_hz": self.frequency_hz,
                "gain_difference_percent": num(100 * (abs(self.ratio) - 1)),
                "phase_difference_deg": num(math.degrees(np.angle(self.ratio))),
                "std_percent": num(100 * std), "reason": self.reason}

    def finding(self) -> Finding:
        """frf.tracking: does the run's response at its frequency match the replay's within `TOLERANCE`."""
        if self.reason is not None:
            return Finding("frf.tracking", self.run, math.nan, math.nan, None,
                           f"no response at the tracking frequency ({self.span}): {self.reason}")
        gain = 100 * (abs(self.ratio) - 1)
        phase = math.degrees(np.angle(self.ratio))
        std = math.sqrt(self.ratio_variance / 2)
        passed = self.statistic <= Z_CRITICAL
        head = f"at {self.frequency_hz:.3g} Hz ({self.span}) the response x/u"
        values = f"gain {gain:+.1f} ± {100 * std:.1f} %, phase {phase:+.1f} ± {math.degrees(std):.1f} deg"
        message = f"{head} matches the replay's within {100 * TOLERANCE:g} %: {values}" if passed else \
            f"{head} differs from the replay's by more than {100 * TOLERANCE:g} %: {values} (one frequency " \
            f"cannot say why: K, friction or the loop)"
        q = (Quantity("frequency", self.frequency_hz, "Hz"), Quantity("gain_difference", gain, "%"),
             Quantity("phase_difference", phase, "deg"), Quantity("tolerance", 100 * TOLERANCE, "%"))
        return Finding("frf.tracking", self.run, self.statistic, Z_CRITICAL, passed, message, q)


def tracking_frequency_hz(run: Run) -> float:
    """The frequency (Hz) of the largest line of r - mean(r), on the run's DFT grid."""
    if run.r is None:
        raise StageError(f"{run.file}: the tracking frequency needs the reference r")
    spectrum = np.abs(np.fft.rfft(run.r - np.mean(run.r)))
    spectrum[0] = 0.0
    return float(np.argmax(spectrum) / (run.n_samples * run.sample_time))


def _span(run: Run, x: np.ndarray, u: np.ndarray, start_s: float, stop_s: float, period_s: float) -> MeasuredFrf:
    keep = (run.t >= start_s) & (run.t < stop_s)
    piece = replace(run, t=run.t[keep], x=x[keep], u=u[keep], r=run.r[keep], excitation=None)
    return measure_frf(piece, period_s=period_s, transient_s=0.0)


def compare_tracking_point(run: Run, replay: Replay, *, frequency_hz: float | None = None,
                           settle_s: float = SETTLE_S) -> tuple[PointComparison, ...]:
    """The run's response at its tracking frequency against the replay's, per span (module docstring).

    frequency_hz: default `tracking_frequency_hz`; a cycle must be close to a whole number of
    samples. settle_s: s left out after the start and after ``run.compensation_from``.
    """
    f0 = tracking_frequency_hz(run) if frequency_hz is None else float(frequency_hz)
    if not f0 > 0:
        raise StageError(f"{run.file}: the tracking frequency must be > 0 Hz, got {f0}")
    period_s = round(1 / (f0 * run.sample_time)) * run.sample_time
    t0, t1 = float(run.t[0]), float(run.t[-1]) + run.sample_time
    switch = run.compensation_from
    spans = [("whole run", t0 + settle_s, t1)] if switch is None or not t0 < switch < t1 else \
        [("before compensation", t0 + settle_s, switch), ("after compensation", switch + settle_s, t1)]
    return tuple(_compare_span(run, replay, label, start, stop, period_s) for label, start, stop in spans)


def _compare_span(run: Run, replay: Replay, label: str, start: float, stop: float,
                  period_s: float) -> PointComparison:
    measured = _span(run, run.x, run.u, start, stop, period_s)
    replayed = _span(run, replay.x_replayed, replay.u_replayed, start, stop, period_s)
    f0 = 1 / period_s
    reason = measured.reason or replayed.reason
    if reason is None:
        line = int(np.argmin(np.abs(measured.f_hz - f0)))
        if not (measured.excited[line] and replayed.excited[line]):
            reason = f"r has no line at {f0:.3g} Hz"
    if reason is not None:
        return PointComparison(run.file, label, f0, complex("nan"), complex("nan"), complex("nan"), math.nan, 0,
                               reason)
    g_m, g_r = measured.response_mm_per_V[line], replayed.response_mm_per_V[line]
    var_m, var_r = measured.variance_mm2_per_V2[line], replayed.variance_mm2_per_V2[line]
    variance = float(var_m / abs(g_r) ** 2 + abs(g_m) ** 2 * var_r / abs(g_r) ** 4)
    return PointComparison(run.file, label, f0, complex(g_m), complex(g_r), complex(g_m / g_r), variance,
                           measured.noise_dof)
