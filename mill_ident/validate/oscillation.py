"""Closed-loop oscillation test (dissertation 2.6.1, eq. 39-42).

With the ripple and friction cancelled by feedforward the axis is the double integrator
K/s² (eq. 39); under P control u = kp (r - x) (eq. 41) the loop is K kp / (s² + K kp)
(eq. 42), so a step of r starts an undamped oscillation at sqrt(K kp) rad/s. Model errors
show as growth or decay of its envelope.

The rig closes the loop in discrete time: x is read at t_k and u[k] = kp (r[k] - x[k]) is
held over [t_k, t_k + T). That sampled loop is not undamped: with the double integrator
discretised by zero-order hold its poles are the eigenvalues of

    [[1 - K kp T²/2, T], [-K kp T, 1]],    |z|² = 1 + K kp T²/2 > 1,

so its envelope grows by itself, by about π ω T / 2 per cycle (2 % per cycle at ω = 13 rad/s,
T = 1 ms). Measured and replayed envelopes are compared with that sampled ideal loop,
never with a constant envelope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import StageError
from .metrics import compare, finite_or_none

#: Schmitt-trigger width for counting zero crossings, as a fraction of the step size.
HYSTERESIS_FRACTION = 0.02


@dataclass(frozen=True)
class SampledLoopPoles:
    """The discrete closed-loop poles of the ideal sampled P loop and what they imply."""

    poles: tuple[complex, complex]
    frequency_hz: float  # angle(z) / (2 pi T)
    growth_per_cycle: float  # |z|^(samples per cycle) - 1: 0 is a constant envelope


def sampled_loop_poles(motor_constant: float, kp: float, sample_time: float) -> SampledLoopPoles:
    """Poles of the double integrator K/s² under zero-order hold and the sampled P law (eq. 42).

    ``motor_constant`` K in mm/(s² V), ``kp`` in V/mm, ``sample_time`` T in s.
    """
    _check_loop(motor_constant, kp, sample_time)
    closed = _closed_loop_matrix(motor_constant, kp, sample_time)
    eig = np.linalg.eigvals(closed)
    pole = eig[np.argmax(eig.imag)]
    angle = float(np.angle(pole))
    radius = float(abs(pole))
    if angle <= 0:  # real poles: K kp T² too large for an oscillation
        return SampledLoopPoles((complex(eig[0]), complex(eig[1])), math.nan, math.nan)
    samples_per_cycle = 2 * math.pi / angle
    return SampledLoopPoles((complex(pole), complex(np.conj(pole))), angle / (2 * math.pi * sample_time),
                            radius ** samples_per_cycle - 1.0)


def ideal_p_loop(motor_constant: float, kp: float, sample_time: float, reference: np.ndarray, *,
                 x0: float, v0: float = 0.0) -> np.ndarray:
    """Position (mm) of the ideal compensated axis K/s² under the sampled P law, computed exactly.

    The double integrator is discretised by zero-order hold (exact for held u); row k is x at
    t_k and u[k] = kp (r[k] - x[k]), the kernels' sample convention. No saturation.
    """
    _check_loop(motor_constant, kp, sample_time)
    r = np.asarray(reference, dtype=float)
    closed = _closed_loop_matrix(motor_constant, kp, sample_time)
    gain = np.array([motor_constant * sample_time ** 2 / 2, motor_constant * sample_time]) * kp
    a00, a01, a10, a11 = closed[0, 0], closed[0, 1], closed[1, 0], closed[1, 1]
    g0, g1 = gain
    x = np.empty(r.size)
    xk, vk = float(x0), float(v0)
    for k in range(r.size):
        x[k] = xk
        rk = r[k]
        xk, vk = a00 * xk + a01 * vk + g0 * rk, a10 * xk + a11 * vk + g1 * rk
    return x


def _closed_loop_matrix(motor_constant: float, kp: float, sample_time: float) -> np.ndarray:
    a = motor_constant * kp
    T = sample_time
    return np.array([[1.0 - a * T * T / 2, T], [-a * T, 1.0]])


def _check_loop(motor_constant: float, kp: float, sample_time: float) -> None:
    if not motor_constant > 0:
        raise StageError(f"the motor constant K must be > 0 mm/(s^2 V), got {motor_constant}")
    if not kp > 0:
        raise StageError(f"the P gain kp must be > 0 V/mm for the oscillation test, got {kp}")
    if not sample_time > 0:
        raise StageError(f"sample_time must be > 0 s, got {sample_time}")


@dataclass(frozen=True)
class StepWindow:
    """Where the step of r ends and what level it settles to."""

    start: int  # first sample after the step
    level_mm: float  # r after the step
    size_mm: float  # x at the start minus that level: the initial deviation


def step_window(r: np.ndarray, x: np.ndarray) -> StepWindow:
    """The part of a step run after the last change of r (or the whole run when r is constant)."""
    r = np.asarray(r, dtype=float)
    level = float(r[-1])
    scale = max(1.0, float(np.max(np.abs(r))))
    moving = np.flatnonzero(np.abs(r - level) > 1e-9 * scale)
    start = int(moving[-1]) + 1 if moving.size else 0
    if start >= r.size - 2:
        raise StageError("the reference changes until the end of the run: no step response to analyse")
    return StepWindow(start=start, level_mm=level, size_mm=float(x[start] - level))


@dataclass(frozen=True)
class OscillationEstimate:
    """Frequency and envelope of a decaying, constant or growing oscillation."""

    frequency_hz: float  # nan when fewer than 3 zero crossings
    growth_per_cycle: float  # envelope ratio per cycle - 1 over the first cycles (0: constant)
    growth_per_cycle_all: float  # the same over every complete half cycle of the record
    n_half_cycles: int  # complete half cycles found
    amplitudes_mm: np.ndarray  # half peak-to-peak of successive extrema
    died_out: bool  # fewer than 3 extrema: growth from the start and end amplitudes

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (validate.json); non-finite numbers become null."""
        return {"frequency_hz": finite_or_none(self.frequency_hz),
                "envelope_growth_per_cycle": finite_or_none(self.growth_per_cycle),
                "envelope_growth_per_cycle_all": finite_or_none(self.growth_per_cycle_all),
                "n_half_cycles": self.n_half_cycles, "died_out": self.died_out}

#: Cycles after the step over which the envelope growth is judged (see `estimate_oscillation`).
ENVELOPE_CYCLES = 5.0


def _log_growth(amplitudes: np.ndarray) -> float:
    """exp(2 * slope) - 1 of ln(amplitude) against half-cycle index: growth per cycle."""
    index = np.arange(amplitudes.size, dtype=float)
    slope = float(np.polyfit(index, np.log(amplitudes), 1)[0])
    return math.exp(2.0 * slope) - 1.0


def estimate_oscillation(t: np.ndarray, deviation: np.ndarray, *, hysteresis: float,
                         expected_frequency_hz: float | None = None,
                         cycles: float = ENVELOPE_CYCLES) -> OscillationEstimate:
    """Frequency and envelope growth per cycle of ``deviation`` (mm, x minus the settled r).

    Zero crossings are counted with a Schmitt trigger of half-width ``hysteresis`` (mm) and
    interpolated linearly; frequency = (crossings - 1) / (2 * time from first to last). Each
    half cycle's extremum gives an amplitude as half the peak-to-peak with its neighbour (a
    constant offset of the centre cancels); growth per cycle = exp(2 * slope) - 1 of a
    straight-line fit of ln(amplitude) against the half-cycle index, over the first
    ``cycles`` cycles (``growth_per_cycle``) and over the whole record (``growth_per_cycle_all``).

    The first cycles are what is judged: a replay driven by the *logged* feedforward is a
    forced oscillator once it has drifted from the measured motion, and its later envelope
    says more about that forcing than about the model. An oscillation that dies within 3
    extrema takes its growth from the start and end amplitudes over the cycles that
    ``expected_frequency_hz`` would have run (nan without it).
    """
    t = np.asarray(t, dtype=float)
    d = np.asarray(deviation, dtype=float)
    if t.shape != d.shape or t.size < 3:
        raise StageError("estimate_oscillation needs t and deviation of one shape, at least 3 samples")
    if not hysteresis > 0:
        raise StageError(f"hysteresis must be > 0 mm, got {hysteresis}")
    if not cycles >= 1:
        raise StageError(f"cycles must be >= 1, got {cycles}")
    crossing_times, crossing_index = _zero_crossings(t, d, hysteresis)
    bounds = [0, *crossing_index.tolist()]
    extrema = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):  # the segment after the last crossing is incomplete
        segment = d[lo:hi + 1]
        extrema.append(float(segment[np.argmax(np.abs(segment))]))
    if crossing_times.size >= 3:
        frequency = (crossing_times.size - 1) / (2.0 * (crossing_times[-1] - crossing_times[0]))
    else:
        frequency = math.nan
    extrema_arr = np.abs(np.array(extrema))
    if extrema_arr.size >= 3:
        amplitudes = 0.5 * (extrema_arr[1:] + extrema_arr[:-1])
        window = amplitudes[:max(2, int(round(2 * cycles)))]
        return OscillationEstimate(frequency, _log_growth(window), _log_growth(amplitudes), len(extrema),
                                   amplitudes, False)
    # Died out (or never started): compare the end with the start.
    start_amplitude = abs(float(d[0]))
    tail = d[-max(3, d.size // 4):]
    end_amplitude = max(0.5 * float(np.max(tail) - np.min(tail)), 1e-12)
    amplitudes = np.array([start_amplitude, end_amplitude])
    growth = math.nan
    if expected_frequency_hz is not None and expected_frequency_hz > 0 and start_amplitude > 0:
        run_cycles = expected_frequency_hz * float(t[-1] - t[0])
        if run_cycles > 0:
            growth = (end_amplitude / start_amplitude) ** (1.0 / run_cycles) - 1.0
    return OscillationEstimate(frequency, growth, growth, len(extrema), amplitudes, True)


def _zero_crossings(t: np.ndarray, d: np.ndarray, hysteresis: float) -> tuple[np.ndarray, np.ndarray]:
    """Interpolated times (s) and sample indices of the zero crossings of d that swing past ±hysteresis."""
    state = np.where(d > hysteresis, 1, np.where(d < -hysteresis, -1, 0))
    armed = np.flatnonzero(state)
    if armed.size < 2:
        return np.zeros(0), np.zeros(0, dtype=int)
    states = state[armed]
    changes = np.flatnonzero(states[1:] != states[:-1])
    times, index = [], []
    for c in changes:
        lo, hi = int(armed[c]), int(armed[c + 1])
        seg = d[lo:hi + 1]
        flips = np.flatnonzero(np.sign(seg[:-1]) != np.sign(seg[1:]))
        k = lo + int(flips[-1]) if flips.size else lo
        d0, d1 = d[k], d[k + 1]
        frac = d0 / (d0 - d1) if d0 != d1 else 0.0
        times.append(t[k] + frac * (t[k + 1] - t[k]))
        index.append(k + 1)
    return np.array(times), np.array(index, dtype=int)


@dataclass(frozen=True)
class StepMetrics:
    """Oscillation test of one step run: measured and replayed against the sampled ideal loop."""

    kp: float  # V/mm, the run's P gain
    motor_constant: float  # mm/(s² V), K of the parameters under test
    step_time_s: float
    step_size_mm: float
    ideal_poles: SampledLoopPoles | None  # None when the controller is not P
    ideal: OscillationEstimate | None
    measured: OscillationEstimate
    replayed: OscillationEstimate
    fit_measured_vs_ideal_percent: float | None
    envelope_tolerance_per_cycle: float
    frequency_tolerance_percent: float
    envelope_cycles: float

    @property
    def reference_growth(self) -> float:
        """The growth per cycle departures are counted from: the ideal loop's, estimated like the others."""
        return self.ideal.growth_per_cycle if self.ideal is not None else math.nan

    def frequency_error_percent(self, which: str) -> float:
        """100 (f_which / f_ideal - 1) for which in measured, replayed; nan without an ideal loop."""
        f = getattr(self, which).frequency_hz
        if self.ideal is None or not math.isfinite(self.ideal.frequency_hz):
            return math.nan
        return 100.0 * (f / self.ideal.frequency_hz - 1.0)

    def envelope_departure(self, which: str) -> float:
        """Growth per cycle of ``which`` minus the ideal loop's."""
        return getattr(self, which).growth_per_cycle - self.reference_growth

    def envelope_ok_for(self, which: str) -> bool | None:
        """|growth - ideal growth| <= tolerance; None without an ideal loop (controller not P)."""
        if self.ideal is None:
            return None
        dep = self.envelope_departure(which)
        return bool(math.isfinite(dep) and abs(dep) <= self.envelope_tolerance_per_cycle)

    def frequency_ok_for(self, which: str) -> bool | None:
        """|frequency error| <= tolerance; None without an ideal loop."""
        if self.ideal is None:
            return None
        err = self.frequency_error_percent(which)
        return bool(math.isfinite(err) and abs(err) <= self.frequency_tolerance_percent)

    @property
    def envelope_ok(self) -> bool | None:
        """Measured and replayed envelopes both grow per cycle within tolerance of the ideal loop."""
        if self.ideal is None:
            return None
        return bool(self.envelope_ok_for("measured") and self.envelope_ok_for("replayed"))

    @property
    def frequency_ok(self) -> bool | None:
        """Measured and replayed frequencies both within tolerance of the ideal loop's."""
        if self.ideal is None:
            return None
        return bool(self.frequency_ok_for("measured") and self.frequency_ok_for("replayed"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (validate.json's ``step`` block), with the replayed-vs-measured frequency error in %."""
        replayed_vs_measured = math.nan
        if math.isfinite(self.measured.frequency_hz) and self.measured.frequency_hz > 0:
            replayed_vs_measured = 100.0 * (self.replayed.frequency_hz / self.measured.frequency_hz - 1.0)
        out: dict[str, Any] = {
            "kp_V_per_mm": self.kp, "motor_constant_mm_per_s2_V": self.motor_constant,
            "step_time_s": self.step_time_s, "step_size_mm": self.step_size_mm,
            "ideal_loop": None,
            "measured": self.measured.to_dict(), "replayed": self.replayed.to_dict(),
            "frequency_error_measured_percent": finite_or_none(self.frequency_error_percent("measured")),
            "frequency_error_replayed_percent": finite_or_none(self.frequency_error_percent("replayed")),
            "frequency_error_replayed_vs_measured_percent": finite_or_none(replayed_vs_measured),
            "envelope_departure_measured_per_cycle": finite_or_none(self.envelope_departure("measured")),
            "envelope_departure_replayed_per_cycle": finite_or_none(self.envelope_departure("replayed")),
            "envelope_departure_replayed_vs_measured_per_cycle": finite_or_none(
                self.replayed.growth_per_cycle - self.measured.growth_per_cycle),
            "envelope_ok_measured": self.envelope_ok_for("measured"),
            "envelope_ok_replayed": self.envelope_ok_for("replayed"),
            "envelope_ok": self.envelope_ok,
            "frequency_ok": self.frequency_ok,
            "envelope_tolerance_per_cycle": self.envelope_tolerance_per_cycle,
            "frequency_tolerance_percent": self.frequency_tolerance_percent,
            "envelope_cycles": self.envelope_cycles,
            "fit_measured_vs_ideal_percent": finite_or_none(self.fit_measured_vs_ideal_percent),
        }
        if self.ideal_poles is not None and self.ideal is not None:
            out["ideal_loop"] = {
                "poles": [[p.real, p.imag] for p in self.ideal_poles.poles],
                "frequency_hz": finite_or_none(self.ideal_poles.frequency_hz),
                "continuous_frequency_hz": math.sqrt(self.motor_constant * self.kp) / (2 * math.pi),
                "envelope_growth_per_cycle_from_poles": finite_or_none(self.ideal_poles.growth_per_cycle),
                "estimate": self.ideal.to_dict(),
            }
        return out


def analyse_step(t: np.ndarray, r: np.ndarray, x_measured: np.ndarray, x_replayed: np.ndarray, *,
                 controller_type: str, kp: float, motor_constant: float, sample_time: float,
                 v0: float = 0.0, envelope_tolerance_per_cycle: float,
                 frequency_tolerance_percent: float, envelope_cycles: float = ENVELOPE_CYCLES,
                 hysteresis_fraction: float = HYSTERESIS_FRACTION) -> tuple[StepMetrics, np.ndarray | None]:
    """The oscillation test of a step run (2.6.1); also returns the ideal loop's x (mm) or None.

    The ideal loop (`ideal_p_loop`, from the measured x[0] and ``v0`` under the run's whole r)
    exists for a P controller only. Frequencies and envelopes are estimated alike
    (`estimate_oscillation`) after the last change of r, on x minus the settled r.
    """
    window = step_window(r, x_measured)
    if abs(window.size_mm) <= 0:
        raise StageError("x starts at the settled reference: the step run has no step to respond to")
    hysteresis = max(hysteresis_fraction * abs(window.size_mm), 1e-9)
    tw = t[window.start:]
    poles = ideal_estimate = x_ideal = None
    fit_ideal = None
    if controller_type == "p":
        poles = sampled_loop_poles(motor_constant, kp, sample_time)
        x_ideal = ideal_p_loop(motor_constant, kp, sample_time, r, x0=float(x_measured[0]), v0=v0)
        ideal_estimate = estimate_oscillation(tw, x_ideal[window.start:] - window.level_mm,
                                              hysteresis=hysteresis, expected_frequency_hz=poles.frequency_hz,
                                              cycles=envelope_cycles)
        fit_ideal = compare(x_measured, x_ideal).fit_percent
    expected = poles.frequency_hz if poles is not None else None
    measured = estimate_oscillation(tw, x_measured[window.start:] - window.level_mm, hysteresis=hysteresis,
                                    expected_frequency_hz=expected, cycles=envelope_cycles)
    replayed = estimate_oscillation(tw, x_replayed[window.start:] - window.level_mm, hysteresis=hysteresis,
                                    expected_frequency_hz=expected if expected is not None
                                    else measured.frequency_hz, cycles=envelope_cycles)
    metrics = StepMetrics(kp=float(kp), motor_constant=float(motor_constant), step_time_s=float(t[window.start]),
                          step_size_mm=window.size_mm, ideal_poles=poles, ideal=ideal_estimate,
                          measured=measured, replayed=replayed, fit_measured_vs_ideal_percent=fit_ideal,
                          envelope_tolerance_per_cycle=float(envelope_tolerance_per_cycle),
                          frequency_tolerance_percent=float(frequency_tolerance_percent),
                          envelope_cycles=float(envelope_cycles))
    return metrics, x_ideal
