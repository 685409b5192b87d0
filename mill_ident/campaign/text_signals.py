"""Plain-text run files and one-file-per-signal runs (campaign-format.md "Text files and signals").

Two readers, both for logs as rigs write them:

* `read_text_table`: a whitespace-separated text run file (``.txt``, ``.dat``): an optional
  block of ``#`` comment lines, a header row of column names, then one row per sample.
  Tabs or runs of spaces separate the fields; ``.`` is the decimal point.
* `read_signal` / `load_signals`: a run given as ``signals = { x = "pos.t", u = "tau.t" }``,
  one two-column file (time s, value) per signal, whitespace- or comma-separated, with
  optional ``#`` comments and header lines before the numbers.

Alignment of separate signal files (`align_signals`): the x file's time column is the run's
time base. Every other signal must cover the same span: its first and last times may differ
from the x file's by at most one sample interval (the larger of the two files'); otherwise it
is an error naming the file. Its values are linearly interpolated onto the x file's times
(`numpy.interp`), which holds the end value over that last fraction of an interval. Time must
be strictly increasing in every file (an error names the file and the line).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from .checks import fail
from .raw_table import RawTable

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.IGNORECASE)


def _lines(path: Path, file: str) -> list[str]:
    try:
        return path.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError as exc:
        raise fail(f"not UTF-8 text, cannot read as text ({exc})", file=file) from None


def _split(line: str, comma: bool) -> list[str]:
    if comma:
        return [f.strip() for f in re.split(r"[,;]", line)]
    return line.split()


def _is_numeric_row(fields: list[str]) -> bool:
    return bool(fields) and all(_NUMBER.match(f) for f in fields)


def read_text_table(path: Path, file: str, wanted: Mapping[str, str], group: str | None) -> RawTable:
    """A whitespace-separated text run file: ``#`` comments, a header row of names, one row per sample."""
    lines = _lines(path, file)
    body = [(k + 1, line) for k, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise fail("no header row: expected a row of column names (t u x ...) and one row per sample", file=file)
    header_line, header = body[0][0], body[0][1].split()
    if _is_numeric_row(header):
        raise fail(f"line {header_line} is numbers: a text run file needs a header row of column names "
                   "(t u x ...) first", file=file, where=f"line {header_line}", row=header_line)
    rows = body[1:]
    if not rows:
        raise fail("no data rows: the file holds a header only", file=file)
    values = np.empty((len(rows), len(header)), dtype=np.float64)
    for i, (number, line) in enumerate(rows):
        fields = line.split()
        if len(fields) != len(header):
            raise fail(f"{len(fields)} fields, but the header (line {header_line}) has {len(header)}", file=file,
                       where=f"line {number}", row=number)
        try:
            values[i] = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _NUMBER.match(f))
            col = header[fields.index(bad)]
            raise fail(f"expected a number, got {bad!r}", file=file, where=f"line {number}", column=f"'{col}'",
                       row=number) from None
    columns = {name: np.ascontiguousarray(values[:, header.index(name)]) for name in wanted if name in header}
    numbers = [n for n, _ in rows]
    return RawTable(format="text", columns=columns, found=tuple(header),
                    row_label=lambda i: f"line {numbers[i]}", row_number=lambda i: numbers[i])


@dataclass(frozen=True)
class Signal:
    """One two-column signal file: times t (s), values (the signal's unit), line numbers of the samples."""

    file: str
    t: np.ndarray
    values: np.ndarray
    lines: np.ndarray  # 1-based line number of each sample

    @property
    def sample_time(self) -> float:
        """Median sample interval, s."""
        return float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.0


def read_signal(path: Path, file: str) -> Signal:
    """A two-column file (time s, value): ``#`` comments and header lines before the numbers skipped.

    Fields are separated by whitespace, or by ``,``/``;`` when the first data line has one.
    Errors name the file and the line: not two numbers on a line, time not strictly increasing,
    fewer than two samples.
    """
    if not path.exists():
        raise fail("signal file not found in the campaign folder", file=file)
    lines = _lines(path, file)
    comma = None
    times, values, numbers = [], [], []
    started = False
    for k, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if comma is None:
            comma = "," in text or ";" in text
        fields = _split(text, comma)
        if not started and not _is_numeric_row(fields):
            comma = None  # a header line: decide the separator on the first numeric line
            continue
        started = True
        if len(fields) != 2 or not _is_numeric_row(fields):
            raise fail(f"expected two numbers (time in s, value), got {text[:60]!r}", file=file, where=f"line {k}",
                       row=k)
        times.append(float(fields[0]))
        values.append(float(fields[1]))
        numbers.append(k)
    if len(times) < 2:
        raise fail(f"{len(times)} sample(s): a signal file needs rows of (time in s, value)", file=file)
    t = np.asarray(times)
    v = np.asarray(values)
    lines_arr = np.asarray(numbers)
    if not np.all(np.isfinite(t)):
        i = int(np.argmin(np.isfinite(t)))
        raise fail("time is not a finite number", file=file, where=f"line {lines_arr[i]}", row=int(lines_arr[i]))
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise fail(f"time must be strictly increasing: t = {t[i]:.6g} s after {t[i - 1]:.6g} s (the time column "
                   f"is not monotonic)", file=file, where=f"line {lines_arr[i]}", row=int(lines_arr[i]))
    return Signal(file, t, v, lines_arr)


def align_signals(signals: Mapping[str, Signal], base: str = "x") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Every signal on the time base of ``signals[base]`` (module docstring): (t s, name -> values).

    A signal whose first or last time differs from the base's by more than one sample interval
    (the larger of the two files') is an error naming its file and both spans.
    """
    ref = signals[base]
    t = ref.t
    out = {base: ref.values}
    for name, sig in signals.items():
        if name == base:
            continue
        tolerance = max(ref.sample_time, sig.sample_time) * (1.0 + 1e-9)
        if abs(sig.t[0] - t[0]) > tolerance or abs(sig.t[-1] - t[-1]) > tolerance:
            raise fail(f"signal {name} covers t = {sig.t[0]:.6g} .. {sig.t[-1]:.6g} s, but the {base} signal "
                       f"({ref.file}) covers {t[0]:.6g} .. {t[-1]:.6g} s: the files of one run must cover the "
                       f"same time span (to one sample interval, {tolerance * 1e3:.4g} ms)", file=sig.file)
        out[name] = np.interp(t, sig.t, sig.values)
    return t, out
