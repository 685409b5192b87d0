"""Checks on a run's arrays: hard problems raise `CampaignError`, soft ones return warnings.

Every error names the file, where in it (``line 18`` for CSV, counting the header as
line 1 as a spreadsheet does; ``sample 17 (1-based)`` for the other formats) or the
column, and what was expected.
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from ..errors import CampaignError
from ..units import (CLOSED_LOOP_KINDS, MIN_SAMPLES_BY_KIND, MOVING_KINDS, OPEN_LOOP_KINDS,
                     SAMPLE_TIME_SUSPICIOUS_S, SAMPLING_BURST_FACTOR, SAMPLING_GAP_FACTOR,
                     SAMPLING_JITTER_WARN, TRAVEL_SUSPICIOUS_MM, U_MILLIVOLT_SUSPICIOUS_V,
                     U_SATURATION_V, U_SATURATION_WARN_V)

#: Maps a 0-based sample index to where a user finds it, e.g. ``"line 18"``.
RowLabel = Callable[[int], str]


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


def check_length(n_samples: int, kind: str, *, file: str) -> None:
    """A run must hold at least MIN_SAMPLES_BY_KIND[kind] samples for its stage."""
    need = MIN_SAMPLES_BY_KIND[kind]
    if n_samples < need:
        raise fail(f"{n_samples} samples; a '{kind}' run needs at least {need} "
                   "(units.MIN_SAMPLES_BY_KIND)", file=file)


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
                  speed: float | None, has_controller: bool) -> list[str]:
    """Soft problems of one run (native units): saturation, suspicious units, odd columns."""
    out: list[str] = []
    n = u.size
    saturated = int(np.count_nonzero(np.abs(u) >= U_SATURATION_WARN_V))
    if saturated:
        out.append(f"u saturated (|u| >= {U_SATURATION_WARN_V} V) on {saturated} of {n} samples "
                   f"({100.0 * saturated / n:.1f}%)")
    u_peak = float(np.max(np.abs(u)))
    if u_peak > U_SATURATION_V * (1.0 + 1e-9):
        hint = (": is u in mV? (scale = {u = 0.001} converts)" if u_peak > U_MILLIVOLT_SUSPICIOUS_V
                else "")
        out.append(f"u reaches {_fmt(u_peak, 4)} V, beyond the ±{U_SATURATION_V:g} V drive range{hint}")
    travel = float(np.max(x) - np.min(x))
    duration = float(t[-1] - t[0])
    expected = abs(speed) * duration if speed is not None else None
    if travel < TRAVEL_SUSPICIOUS_MM and (
            kind in MOVING_KINDS or (expected is not None and expected > 100.0 * max(travel, 1e-12))):
        out.append(f"x travels only {_fmt(travel, 3)} mm: is x in metres? (scale = {{x = 1000.0}} converts)")
    if r is not None:
        r_range = float(np.max(r) - np.min(r))
        if travel > 0 and r_range > 0 and not (0.01 < r_range / travel < 100.0):
            out.append(f"r spans {_fmt(r_range, 3)} mm but x {_fmt(travel, 3)} mm: are r and x in the same units?")
        if kind in OPEN_LOOP_KINDS:
            out.append(f"an r column on an open-loop '{kind}' run: kept, not used")
    if has_controller and kind in OPEN_LOOP_KINDS:
        out.append(f"a controller on an open-loop '{kind}' run: kept, not used")
    if speed is not None and speed != 0.0 and duration > 0 and kind not in CLOSED_LOOP_KINDS:
        mean_speed = float(x[-1] - x[0]) / duration
        ratio = mean_speed / speed
        if not (0.5 <= ratio <= 2.0):
            out.append(f"commanded speed {_fmt(speed, 4)} mm/s but x moves at {_fmt(mean_speed, 3)} mm/s "
                       "on average")
    return out
