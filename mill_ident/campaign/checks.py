"""Checks on a run's arrays: hard problems raise `CampaignError`, soft ones return warnings.

Every error names the file, where in it (``line 18`` for CSV, counting the header as
line 1 as a spreadsheet does; ``sample 17 (1-based)`` for the other formats) or the
column, and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from ..errors import CampaignError
from ..units import (CLOSED_LOOP_KINDS, DAC_BITS, FRF_BAND_EDGE_TOLERANCE, FRF_DEFAULT_SEGMENT_S,
                     FRF_LINE_FLOOR_COUNTS, FRF_LINE_REL_FLOOR, FRF_MAX_SATURATED_SAMPLES, FRF_MIN_BAND_RATIO,
                     FRF_MIN_LINES, FRF_MIN_PERIODS, INSPECT_SPEED_WINDOW_S, MIN_DURATION_S_BY_KIND, MOVING_KINDS, OPEN_LOOP_KINDS,
                     SAMPLE_TIME_SUSPICIOUS_S, SAMPLING_BURST_FACTOR, SAMPLING_GAP_FACTOR,
                     SAMPLING_JITTER_WARN, TRAVEL_SUSPICIOUS_MM, U_MILLIVOLT_SUSPICIOUS_V,
                     U_SATURATION_V, U_SATURATION_WARN_FRACTION, U_SATURATION_WARN_V)
from .model import Excitation

#: Maps a 0-based sample index to where a user finds it, e.g. ``"line 18"``.
RowLabel = Callable[[int], str]

#: Largest magnitude a native column may take after scaling (t s, u V, x mm, r mm, u_comp V):
#: far beyond any feed axis (3 years, 100 kV, 10 km), well inside float64, so that no
#: difference, square or speed of them overflows (issue 15: x near 1e307).
NATIVE_MAGNITUDE_LIMITS = {"t": 1e8, "u": 1e5, "x": 1e7, "r": 1e7, "u_comp": 1e5}
#: Smallest median sample interval, s (1 GHz): below it t is not a time in seconds.
MIN_SAMPLE_TIME_S = 1e-9
#: A scale factor must lie in [1/MAX_SCALE_FACTOR, MAX_SCALE_FACTOR] in magnitude.
MAX_SCALE_FACTOR = 1e9
#: Largest magnitude of a controller gain (kp V/mm or 1/s, ki V/(mm s), kd and kv V s/mm).
MAX_CONTROLLER_GAIN = 1e7


def sample_label(index: int) -> str:
    """Row label of the non-text formats: 1-based sample number."""
    return f"sample {index + 1} (1-based)"


def fail(message: str, *, file: str, where: str | None = None, column: str | None = None,
         row: int | None = None) -> CampaignError:
    """A `CampaignError` reading ``file, where, column 'c': message``.

    ``where`` is the row as the user sees it (``line 18``); ``row`` the same number for
    programs (``exc.row``).
    """
    message = " ".join(message.split())  # one line on the terminal, whatever a library said
    parts = [file]
    if where:
        parts.append(where)
    if column:
        parts.append(f"column {column}")
    exc = CampaignError(", ".join(parts) + ": " + message)
    exc.file, exc.row, exc.column = file, row, column
    return exc


def check_magnitudes(values: Mapping[str, np.ndarray], *, file: str, row_label: RowLabel,
                     row_number: Callable[[int], int], displays: Mapping[str, str] | None = None) -> None:
    """Every native column within `NATIVE_MAGNITUDE_LIMITS` (after scaling); error at the first sample beyond."""
    shown = displays or {}
    for native, vector in values.items():
        limit = NATIVE_MAGNITUDE_LIMITS.get(native)
        if limit is None or vector.size == 0:
            continue
        beyond = np.flatnonzero(~(np.abs(vector) <= limit))
        if beyond.size:
            i = int(beyond[0])
            unit = {"t": "s", "u": "V", "u_comp": "V"}.get(native, "mm")
            raise fail(f"{native} = {_fmt(float(vector[i]))} {unit} is beyond the physically sensible "
                       f"+-{limit:g} {unit} (after scale; mill_ident.campaign.checks.NATIVE_MAGNITUDE_LIMITS): "
                       "wrong units or a corrupt file?", file=file, where=row_label(i),
                       column=shown.get(native, f"'{native}'"), row=row_number(i))


def scale_problem(native: str, factor: float) -> str | None:
    """Why a ``scale`` factor is refused (not finite, zero, or beyond `MAX_SCALE_FACTOR`), or None."""
    if not (isinstance(factor, (int, float)) and not isinstance(factor, bool)) or not np.isfinite(factor) \
            or factor == 0:
        return f"scale.{native} must be a finite non-zero number, got {factor!r}"
    if not (1.0 / MAX_SCALE_FACTOR <= abs(factor) <= MAX_SCALE_FACTOR):
        return (f"scale.{native} = {factor!r} is outside the sensible range {1.0 / MAX_SCALE_FACTOR:g} to "
                f"{MAX_SCALE_FACTOR:g} in magnitude (non-zero)")
    return None


def controller_gain_problem(ctype: str, name: str, gain: float) -> str | None:
    """Why a controller gain is refused, or None: kp must be > 0, the others >= 0, all below
    `MAX_CONTROLLER_GAIN` (a negative kp makes a positive feedback loop; issue 15)."""
    if name == "kp" and not gain > 0:
        return f"gain kp must be > 0 (negative feedback), got {gain!r}"
    if gain < 0:
        return f"gain {name} must be >= 0, got {gain!r}"
    if gain > MAX_CONTROLLER_GAIN:
        return f"gain {name} = {gain:g} is beyond the sensible {MAX_CONTROLLER_GAIN:g}"
    return None


def column_display(native: str, in_file: str) -> str:
    """``'x'`` or, for a mapped column, ``'qm' (x)``."""
    return f"'{in_file}'" if native == in_file else f"'{in_file}' ({native})"


def _fmt(value: float, digits: int = 6) -> str:
    return f"{value:.{digits}g}"


def check_time(t: np.ndarray, *, file: str, row_label: RowLabel, row_number: Callable[[int], int],
               column: str = "'t'") -> list[str]:
    """t strictly increasing and regularly sampled (errors); jitter and units (warnings).

    A sample interval outside [SAMPLING_BURST_FACTOR, SAMPLING_GAP_FACTOR] times the
    median is an error (a gap or a burst of samples); beyond SAMPLING_JITTER_WARN of the
    median it is a warning.
    """
    warnings: list[str] = []
    if t.size < 2:
        return warnings
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "repeats" if dt[i - 1] == 0.0 else f"steps back by {_fmt(-dt[i - 1])} s from"
        raise fail(f"time must be strictly increasing: t = {_fmt(t[i])} s {what} the previous "
                   f"sample's {_fmt(t[i - 1])} s", file=file, where=row_label(i), column=column,
                   row=row_number(i))
    median = float(np.median(dt))
    if median < MIN_SAMPLE_TIME_S:
        raise fail(f"median sample interval {_fmt(median)} s is below {MIN_SAMPLE_TIME_S:g} s: is t in seconds? "
                   "(check scale.t)", file=file, column=column)
    ratio = dt / median
    gross = np.flatnonzero((ratio > SAMPLING_GAP_FACTOR) | (ratio < SAMPLING_BURST_FACTOR))
    if gross.size:
        i = int(gross[0]) + 1
        kind = "gap" if ratio[i - 1] > 1 else "short interval"
        raise fail(f"irregular sampling: a {kind} of {_fmt(dt[i - 1] * 1e3, 4)} ms before this sample, "
                   f"the median interval is {_fmt(median * 1e3, 4)} ms (allowed "
                   f"{SAMPLING_BURST_FACTOR}x to {SAMPLING_GAP_FACTOR}x the median)",
                   file=file, where=row_label(i), column=column, row=row_number(i))
    jitter = float(np.max(np.abs(ratio - 1.0)))
    if jitter > SAMPLING_JITTER_WARN:
        i = int(np.argmax(np.abs(ratio - 1.0))) + 1
        warnings.append(f"sampling jitter up to {jitter * 100:.2g}% of the {_fmt(median * 1e3, 4)} ms "
                        f"median interval (worst at {row_label(i)})")
    if median > SAMPLE_TIME_SUSPICIOUS_S:
        warnings.append(f"median sample interval {_fmt(median)} s: is t in ms? "
                        "(scale = {t = 0.001} converts)")
    return warnings


def check_length(n_samples: int, kind: str, *, file: str, t: np.ndarray | None = None) -> None:
    """A run must last at least MIN_DURATION_S_BY_KIND[kind] seconds for its stage.

    The length is the span its samples cover: (n - 1) T + T with T the median interval (a
    single sample covers nothing). ``t`` (s) gives the times; without it T = 1 ms.
    """
    need = MIN_DURATION_S_BY_KIND[kind]
    if t is not None and t.size > 1:
        step = float(np.median(np.diff(t)))
        covered = float(t[-1] - t[0]) + step
    else:
        step = 1e-3
        covered = step * n_samples if n_samples > 1 else 0.0
    if covered < need * (1.0 - 1e-9):
        raise fail(f"{n_samples} samples over {_fmt(covered, 4)} s (at {_fmt(step * 1e3, 4)} ms); a '{kind}' run "
                   f"needs at least {need:g} s (units.MIN_DURATION_S_BY_KIND)", file=file)


def check_compensation_from(t: np.ndarray, compensation_from: float | None, *, file: str) -> None:
    """``compensation_from`` (s) must fall within the run's time span."""
    if compensation_from is None:
        return
    if not (t[0] <= compensation_from <= t[-1]):
        raise fail(f"compensation_from = {_fmt(compensation_from)} s is outside the run "
                   f"(t from {_fmt(t[0])} s to {_fmt(t[-1])} s)", file=file)


def encoder_count(x: np.ndarray, encoder_resolution: float | None) -> float | None:
    """One encoder count, mm: the campaign's ``encoder_resolution``, else the smallest nonzero step of x.

    Steps below 1e-12 of max |x| count as zero (a float's rounding, not a count). None
    when x never changes.
    """
    if encoder_resolution is not None:
        return float(encoder_resolution)
    steps = np.abs(np.diff(x))
    floor = 1e-12 * float(np.max(np.abs(x))) if x.size else 0.0
    moving = steps[steps > floor]
    return float(np.min(moving)) if moving.size else None


def check_kind(kind: str, *, x: np.ndarray, r: np.ndarray | None, encoder_resolution: float | None, file: str,
               displays: Mapping[str, str] | None = None) -> None:
    """What a run of ``kind`` must show beyond its columns and length (so far: `check_presliding`).

    ``displays``: how the error names each native column (``'qm' (x)`` for a mapped one).
    """
    if kind == "presliding" and r is not None:
        shown = displays or {}
        check_presliding(x, r, encoder_resolution=encoder_resolution, file=file,
                         x_column=shown.get("x", "'x'"), r_column=shown.get("r", "'r'"))


def check_presliding(x: np.ndarray, r: np.ndarray, *, encoder_resolution: float | None, file: str,
                     x_column: str = "'x'", r_column: str = "'r'") -> None:
    """A presliding run's bursts must take r and x beyond the encoder's last count (model.md,
    "the presliding experiment").

    The amplitude of a signal is its largest distance from its median: the hold point x0,
    where the run spends its holds and about which the bursts swing. Each of r and x
    must exceed one count (`encoder_count`): a run whose reference, or whose measured
    position, stays within one count of x0 shows nothing of the bristles.
    """
    count = encoder_count(x, encoder_resolution)
    source = ("encoder_resolution in campaign.toml" if encoder_resolution is not None
              else "the smallest step of x, as campaign.toml has no encoder_resolution")
    if count is None:
        raise fail("x never changes: a presliding run's bursts must move the axis beyond one encoder count",
                   file=file)
    for name, symbol, signal, column in (("reference", "r", r, r_column), ("position", "x", x, x_column)):
        hold = float(np.median(signal))
        amplitude = float(np.max(np.abs(signal - hold)))
        if amplitude <= count * (1.0 + 1e-9):
            raise fail(f"the {name} {symbol} never leaves the encoder's last count: max |{symbol} - x0| = "
                       f"{_fmt(amplitude, 4)} mm about its hold point x0 = {_fmt(hold, 8)} mm, one count = "
                       f"{_fmt(count, 4)} mm ({source}); a presliding run's bursts must exceed one count",
                       file=file, column=column)


def soft_warnings(*, kind: str, t: np.ndarray, u: np.ndarray, x: np.ndarray, r: np.ndarray | None,
                  speed: float | None, has_controller: bool, u_limit: float | None = None,
                  u_unit: str = "V", x_unit: str = "mm") -> list[str]:
    """Soft problems of one run (canonical units): saturation, suspicious units, odd columns.

    u_limit: the campaign's or run's drive limit in ``u_unit`` (None: U_SATURATION_V, 10 V);
    |u| at or above U_SATURATION_WARN_FRACTION of it counts as saturated. x_unit: the
    canonical x unit ("mm", or "deg" on a rotary axis) the travel and speed messages name.
    """
    out: list[str] = []
    n = u.size
    limit = U_SATURATION_V if u_limit is None else float(u_limit)
    warn_at = U_SATURATION_WARN_V if u_limit is None else U_SATURATION_WARN_FRACTION * limit
    saturated = int(np.count_nonzero(np.abs(u) >= warn_at))
    if saturated:
        out.append(f"u saturated (|u| >= {_fmt(warn_at, 6)} {u_unit}) on {saturated} of {n} samples "
                   f"({100.0 * saturated / n:.1f}%)")
    u_peak = float(np.max(np.abs(u)))
    if u_peak > limit * (1.0 + 1e-9):
        hint = (": is u in mV? (scale = {u = 0.001} converts)" if u_peak > U_MILLIVOLT_SUSPICIOUS_V
                and u_unit == "V" else "")
        out.append(f"u reaches {_fmt(u_peak, 4)} {u_unit}, beyond the ±{limit:g} {u_unit} drive range{hint}")
    if x_unit == "mm":
        travel = float(np.max(x) - np.min(x))
        duration = float(t[-1] - t[0])
        expected = abs(speed) * duration if speed is not None else None
        if travel < TRAVEL_SUSPICIOUS_MM and (
                kind in MOVING_KINDS or (expected is not None and expected > 100.0 * max(travel, 1e-12))):
            out.append(f"x travels only {_fmt(travel, 3)} mm: is x in metres? (scale = {{x = 1000.0}} converts)")
    return out + _soft_motion_warnings(kind=kind, t=t, x=x, r=r, speed=speed, has_controller=has_controller,
                                       x_unit=x_unit)


def _soft_motion_warnings(*, kind: str, t: np.ndarray, x: np.ndarray, r: np.ndarray | None, speed: float | None,
                          has_controller: bool, x_unit: str) -> list[str]:
    """The reference, controller and speed warnings of `soft_warnings`, units named as the campaign
    declares them (x_unit "mm", or "deg" on a rotary axis, which gets no "is x in metres?" guess)."""
    out: list[str] = []
    travel = float(np.max(x) - np.min(x))
    duration = float(t[-1] - t[0])
    if r is not None:
        r_range = float(np.max(r) - np.min(r))
        if travel > 0 and r_range > 0 and not (0.01 < r_range / travel < 100.0):
            out.append(f"r spans {_fmt(r_range, 3)} {x_unit} but x {_fmt(travel, 3)} {x_unit}: are r and x in the "
                       f"same units?")
        if kind in OPEN_LOOP_KINDS:
            out.append(f"an r column on an open-loop '{kind}' run: kept, not used")
    if has_controller and kind in OPEN_LOOP_KINDS:
        out.append(f"a controller on an open-loop '{kind}' run: kept, not used")
    if speed is not None and speed != 0.0 and duration > 0 and kind not in CLOSED_LOOP_KINDS:
        mean_speed = float(x[-1] - x[0]) / duration
        ratio = mean_speed / speed
        if not (0.5 <= ratio <= 2.0):
            out.append(f"commanded speed {_fmt(speed, 4)} {x_unit}/s but x moves at {_fmt(mean_speed, 3)} {x_unit}/s "
                       "on average")
    return out


# --- frf runs ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExcitedLines:
    """What `excited_lines` found in an frf run's excitation: the frequencies (Hz) whose line
    passed both floors, the band searched (Hz) and the segment (s) of the spectrum."""

    frequencies_hz: np.ndarray
    band_hz: tuple[float, float]
    segment_s: float

    @property
    def count(self) -> int:
        """How many frequencies are excited."""
        return int(self.frequencies_hz.size)

    @property
    def low_hz(self) -> float:
        """The lowest excited frequency, Hz (NaN when none)."""
        return float(self.frequencies_hz[0]) if self.count else float("nan")

    @property
    def high_hz(self) -> float:
        """The highest excited frequency, Hz (NaN when none)."""
        return float(self.frequencies_hz[-1]) if self.count else float("nan")


def frf_span(t: np.ndarray, excitation: Excitation | None, *, file: str) -> tuple[slice, int | None, float]:
    """The samples an frf run's analysis uses: from ``start_s`` (else the first sample) over the
    whole periods that fit (all samples to the end without a period). Returns (samples, whole
    periods or None without a period, span in s). Errors: start_s outside the run; not one period."""
    step = float(np.median(np.diff(t)))
    start = t[0] if excitation is None or excitation.start_s is None else excitation.start_s
    if not t[0] - 0.5 * step <= start < t[-1]:
        raise fail(f"excitation.start_s = {_fmt(start)} s lies outside the run (t from {_fmt(t[0])} s to "
                   f"{_fmt(t[-1])} s)", file=file)
    first = int(np.searchsorted(t, start - 0.5 * step))
    available = float(t[-1] - t[first]) + step
    period = excitation.period_s if excitation is not None else None
    if period is None:
        return slice(first, t.size), None, available
    periods = int(np.floor(available / period + 1e-9))
    if periods < 1:
        raise fail(f"too short for one excitation period: {_fmt(available, 4)} s from t = {_fmt(t[first])} s "
                   f"(excitation.start_s) to the end, excitation.period_s = {period:g} s; an frf run needs at "
                   f"least one whole period, {FRF_MIN_PERIODS} to average", file=file)
    n = int(round(periods * period / step))
    return slice(first, min(first + n, t.size)), periods, periods * period


def excited_lines(signal: np.ndarray, sample_time: float, band_hz: tuple[float, float], *, segment_s: float,
                  floor: Callable[[np.ndarray], np.ndarray]) -> ExcitedLines:
    """The excited frequencies of ``signal`` (one value per sample) within ``band_hz``.

    The spectrum: `scipy.signal.welch` over segments of ``segment_s`` (one excitation period:
    a multisine's lines fall on its bins), Blackman-Harris window (sidelobes below -92 dB, so
    that a strong line does not light up distant bins), the median over segments (a jog's start
    or one transient in one segment does not count), each segment's mean removed. The line
    amplitude of bin f is sqrt(2 P(f)); it is excited when at least units.FRF_LINE_REL_FLOOR of the
    band's largest and at least ``floor(f)`` (the same unit as the signal).
    """
    nperseg = max(8, min(int(round(segment_s / sample_time)), signal.size))
    from scipy import signal as sp_signal  # here, not at import: scipy.signal costs every CLI call ~1 s

    freqs, power = sp_signal.welch(signal, fs=1.0 / sample_time, window="blackmanharris", nperseg=nperseg,
                                   noverlap=nperseg // 2, detrend="constant", scaling="spectrum",
                                   average="median")
    inside = (freqs >= band_hz[0] * (1 - 1e-9)) & (freqs <= band_hz[1] * (1 + 1e-9))
    amplitude = np.sqrt(2.0 * power[inside])
    freqs = freqs[inside]
    if amplitude.size == 0 or not np.any(amplitude > 0):
        return ExcitedLines(np.empty(0), band_hz, nperseg * sample_time)
    keep = (amplitude >= FRF_LINE_REL_FLOOR * float(np.max(amplitude))) & (amplitude >= floor(freqs))
    return ExcitedLines(freqs[keep], band_hz, nperseg * sample_time)


def check_frf(*, t: np.ndarray, u: np.ndarray, x: np.ndarray, r: np.ndarray, excitation: Excitation | None,
              encoder_resolution: float | None, u_limit: float | None, file: str,
              x_unit: str = "mm", u_unit: str = "V") -> list[str]:
    """An frf run's excitation must be usable (campaign-format.md "frf runs"); returns warnings.

    Errors (the run cannot give a frequency response): f_max_hz at or above the Nyquist
    frequency; start_s outside the run; less than one whole period (`frf_span`); more than
    units.FRF_MAX_SATURATED_SAMPLES saturated samples in the analysed span; no broadband
    excitation: fewer than units.FRF_MIN_LINES excited frequencies (`excited_lines`) or spanning
    less than units.FRF_MIN_BAND_RATIO. The excitation is sought in the reference's acceleration
    (second difference of r over T^2: a jog at constant speed has none, a ramp only in its few
    segments) for ``added_to = "reference"``, in u for ``"command"``.
    Warnings (the analysis can still report undetermined): no excitation table; fewer than
    units.FRF_MIN_PERIODS periods; excited band narrower than the declared one (by more than
    units.FRF_BAND_EDGE_TOLERANCE); a period that is not a whole number of samples; the axis'
    speed changing sign in the analysed span (friction not kinetic).
    """
    warnings: list[str] = []
    step = float(np.median(np.diff(t)))
    nyquist = 0.5 / step
    if excitation is None:
        warnings.append("frf run without an 'excitation' table: its band, period and start are unknown; the "
                        "excitation is looked for over the whole run")
    elif excitation.f_max_hz >= nyquist:
        raise fail(f"excitation.f_max_hz = {excitation.f_max_hz:g} Hz is at or above the Nyquist frequency "
                   f"{nyquist:g} Hz of the {_fmt(step * 1e3, 4)} ms sampling", file=file)
    span, periods, span_s = frf_span(t, excitation, file=file)
    if excitation is not None and excitation.period_s is not None:
        per_period = excitation.period_s / step
        if abs(per_period - round(per_period)) > 1e-6 * per_period:
            warnings.append(f"excitation.period_s = {excitation.period_s:g} s is {per_period:.6g} samples, not a "
                            "whole number: the periods do not repeat sample for sample")
    segment_s = excitation.period_s if excitation is not None and excitation.period_s is not None else (
        FRF_DEFAULT_SEGMENT_S if excitation is None else max(FRF_DEFAULT_SEGMENT_S, 1.0 / excitation.f_min_hz))
    windows = periods if periods is not None else int(np.floor(span_s / segment_s + 1e-9))
    if windows < 1:
        raise fail(f"too short: {_fmt(span_s, 4)} s analysed, less than one window of 1/f_min_hz = "
                   f"{_fmt(segment_s, 4)} s", file=file)
    if windows < FRF_MIN_PERIODS:
        what = "whole excitation periods" if periods is not None else f"windows of {_fmt(segment_s, 4)} s"
        warnings.append(f"only {windows} {what} from the start of the analysis: fewer than {FRF_MIN_PERIODS} to "
                        "average; the frequency response's coherence is undetermined")
    limit = U_SATURATION_V if u_limit is None else float(u_limit)
    saturated = int(np.count_nonzero(np.abs(u[span]) >= U_SATURATION_WARN_FRACTION * limit))
    if saturated > FRF_MAX_SATURATED_SAMPLES:
        raise fail(f"u at the drive limit (|u| >= {_fmt(U_SATURATION_WARN_FRACTION * limit, 6)} of ±{limit:g} {u_unit}) "
                   f"on {saturated} samples of the analysed span (at most {FRF_MAX_SATURATED_SAMPLES}): the loop "
                   "was not linear; lower the excitation's amplitude", file=file)
    warnings += _check_excitation(t[span], u[span], x, r[span], excitation, encoder_resolution, step, segment_s,
                                  file=file, x_unit=x_unit, u_unit=u_unit, u_limit=limit)
    speed = np.diff(x[span]) / step
    window = max(1, int(round(INSPECT_SPEED_WINDOW_S / step)))
    if speed.size > window:
        speed = np.convolve(speed, np.full(window, 1.0 / window), mode="valid")
        if float(np.min(speed)) < 0.0 < float(np.max(speed)):
            warnings.append(f"the axis' speed changes sign in the analysed span ({_fmt(float(np.min(speed)), 3)} to "
                            f"{_fmt(float(np.max(speed)), 3)} {x_unit}/s): friction is not kinetic throughout, "
                            "its reversals enter the measured response (jog faster, or excite less)")
    return warnings


def _check_excitation(t: np.ndarray, u: np.ndarray, x: np.ndarray, r: np.ndarray, excitation: Excitation | None,
                      encoder_resolution: float | None, step: float, segment_s: float, *, file: str,
                      x_unit: str, u_unit: str, u_limit: float) -> list[str]:
    """The broadband test of `check_frf` on the analysed span; returns the band warning, if any."""
    nyquist = 0.5 / step
    band = ((excitation.f_min_hz, excitation.f_max_hz) if excitation is not None
            else (2.0 / segment_s, 0.8 * nyquist))
    on_command = excitation is not None and excitation.added_to == "command"
    if on_command:
        signal, where = u, "u (excitation.added_to = \"command\")"
        dac_step = 2.0 * u_limit / 2 ** DAC_BITS
        floor = (lambda f: np.full(f.shape, dac_step))
        floor_text = f"one 16-bit DAC step ({_fmt(dac_step, 3)} {u_unit})"
    else:
        count = encoder_count(x, encoder_resolution) or 0.0
        signal, where = np.diff(r, 2) / step ** 2, "the reference r (its acceleration)"
        # a sinusoid of amplitude a in r is one of a (2 sin(pi f T) / T)^2 in its second difference
        floor = (lambda f: FRF_LINE_FLOOR_COUNTS * count * (2.0 * np.sin(np.pi * f * step) / step) ** 2)
        floor_text = f"{FRF_LINE_FLOOR_COUNTS:g} encoder count ({_fmt(FRF_LINE_FLOOR_COUNTS * count, 3)} {x_unit})"
    lines = excited_lines(signal, step, band, segment_s=segment_s, floor=floor)
    band_text = f"{_fmt(band[0], 4)}-{_fmt(band[1], 4)} Hz"
    if lines.count < FRF_MIN_LINES or lines.high_hz < FRF_MIN_BAND_RATIO * lines.low_hz:
        found = (f"{lines.count} excited frequencies ({_fmt(lines.low_hz, 4)}-{_fmt(lines.high_hz, 4)} Hz)"
                 if lines.count else "no excited frequency")
        raise fail(f"no broadband excitation in {where} over {band_text}: {found}; an frf run needs at least "
                   f"{FRF_MIN_LINES} spanning a factor {FRF_MIN_BAND_RATIO:g} (a line counts when at least "
                   f"{FRF_LINE_REL_FLOOR:g} of the largest and {floor_text}; a jog or one sinusoid is not an "
                   "excitation)", file=file)
    if excitation is not None and (lines.low_hz > FRF_BAND_EDGE_TOLERANCE * excitation.f_min_hz
                                   or lines.high_hz * FRF_BAND_EDGE_TOLERANCE < excitation.f_max_hz):
        return [f"the excitation found in {where} spans {_fmt(lines.low_hz, 4)}-{_fmt(lines.high_hz, 4)} Hz, "
                f"narrower than the declared {band_text} (excitation.f_min_hz, f_max_hz): the response outside "
                "it is undetermined"]
    return []
