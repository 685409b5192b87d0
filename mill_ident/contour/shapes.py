"""Built-in contours and user paths from CSV (dissertation ch. 3.4, figures 32, 35 and eq. 85).

* ``"guitar"`` -- a single-cutaway guitar body outline, 40 mm x 62 mm, 56 knots, closed,
  clockwise, starting at the bottom (0, -1) mm. Arc length 166.6 mm, smallest radius of
  curvature 1.5 mm (the cutaway), about 3 mm between knots. Designed for this package like the
  outline of figure 32 (the dissertation gives no coordinates): the zero level set of a smooth
  union of a lower bout (disk R 20 mm at (0, 19)) and an upper bout (R 14.5 mm at (0, 46.5)),
  minus a smooth cutaway disk (R 8 mm at (14, 56)), resampled at equal arc length and rounded to
  1 um (`data/guitar.csv`).
* ``"dogbone"`` -- two rounded ends (R 9 mm at (+-22, 0)) joined by a waisted bar (half-width
  4 mm) with smooth fillets, 62 mm x 18 mm, 48 knots, closed, clockwise, starting at the middle
  of the lower edge (0, -4) mm. Arc length 149.6 mm, smallest radius of curvature 4.5 mm
  (`data/dogbone.csv`), like figure 35.
* ``"circle"`` -- the circle of eq. 85 as a quintic spline through 96 knots (R = 2 mm, center
  (0, -2) mm, clockwise from the origin); its radius deviates from 2 mm by < 0.001 um, its curvature
  from 1/2 mm^-1 by < 0.2 % (the cubic fits of eq. 1 are second-order accurate). For the
  experiment of eq. 85 itself use `circle_reference`, which is analytic (`path.Circle`): eq. 85
  prints y(t) = 2 sin(6 pi t) - 2, which is not a circle; the second sine must be a cosine:
  x(t) = 2 sin(6 pi t), y(t) = 2 cos(6 pi t) - 2, feed R omega = 12 pi = 37.699 mm/s (the text
  rounds to 37.69).

The knot files are plain CSV with a header ``x_mm,y_mm`` (``,z_mm`` for 3 axes), the format
`path_from_csv` reads.
"""

from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path

import numpy as np

from mill_ident.contour.feed import (MAX_ACCELERATION_DEFAULT_MM_S2, MAX_JERK_DEFAULT_MM_S3, Reference,
                                     _check_positive, scurve)
from mill_ident.contour.path import Circle, QuinticPath, quintic_path
from mill_ident.errors import ContourError

#: Built-in path names.
BUILTIN_PATHS = ("circle", "guitar", "dogbone")
#: Eq. 85: radius, mm; angular speed, rad/s; feed, mm/s.
CIRCLE_RADIUS_MM = 2.0
CIRCLE_OMEGA_RAD_S = 6.0 * np.pi
CIRCLE_FEED_MM_S = CIRCLE_RADIUS_MM * CIRCLE_OMEGA_RAD_S
#: Knots of the built-in spline circle.
CIRCLE_KNOTS = 96


def circle(radius_mm: float = CIRCLE_RADIUS_MM) -> Circle:
    """The analytic circle of eq. 85 (center (0, -R), clockwise from the origin)."""
    return Circle(center_mm=(0.0, -float(radius_mm)), radius_mm=float(radius_mm), start_angle_rad=float(np.pi / 2),
                  clockwise=True)


def builtin_path(name: str) -> QuinticPath:
    """The built-in quintic path ``name``: "circle", "guitar" or "dogbone" (see the module docstring).

    Raises:
        ContourError: unknown name (the message lists the known ones).
    """
    key = str(name).strip().lower().replace("-", "").replace("_", "")
    if key == "circle":
        th = 2 * np.pi * np.arange(CIRCLE_KNOTS) / CIRCLE_KNOTS
        knots = np.c_[CIRCLE_RADIUS_MM * np.sin(th), CIRCLE_RADIUS_MM * np.cos(th) - CIRCLE_RADIUS_MM]
        return quintic_path(knots, closed=True)
    if key in ("guitar", "dogbone"):
        ref = resources.files("mill_ident.contour") / "data" / f"{key}.csv"
        with resources.as_file(ref) as file:
            return path_from_csv(file, closed=True)
    raise ContourError(f"unknown built-in path {name!r}: expected one of {', '.join(BUILTIN_PATHS)} "
                       "(or a CSV file of knots)")


def path_from_csv(file, *, closed: bool | None = None) -> QuinticPath:
    """Quintic path through the knots of a CSV file.

    The file has a header row with the columns ``x_mm,y_mm`` or ``x_mm,y_mm,z_mm`` (in that
    order; surrounding spaces are ignored) and one knot per row, mm. Blank lines and lines starting
    with ``#`` are skipped. ``closed=None`` (default): the path is closed when the last knot
    repeats the first (that repeat is dropped), open otherwise.

    Raises:
        ContourError: missing file, missing/unknown header, a non-number or non-finite value,
            a wrong number of columns, fewer than 4 knots, a knot repeating the previous one --
            the message names the file and the row (file line number, header = row 1).
    """
    path = Path(file)
    name = path.name
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ContourError(f"{file}: no such knot file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ContourError(f"{file}: cannot read the knot file ({exc})") from None
    rows = []
    lines = []
    header = None
    for line_no, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in row]
        if header is None:
            header = [c.lower() for c in cells]
            if header not in (["x_mm", "y_mm"], ["x_mm", "y_mm", "z_mm"]):
                raise ContourError(f"{name}: row {line_no}: expected the header 'x_mm,y_mm' or 'x_mm,y_mm,z_mm', "
                                   f"got {','.join(cells)!r}")
            continue
        if len(cells) != len(header):
            raise ContourError(f"{name}: row {line_no}: expected {len(header)} values ({','.join(header)}), "
                               f"got {len(cells)}")
        values = []
        for col, cell in zip(header, cells):
            try:
                v = float(cell)
            except ValueError:
                raise ContourError(f"{name}: row {line_no}, column '{col}': expected a number in mm, "
                                   f"got {cell!r}") from None
            if not np.isfinite(v):
                raise ContourError(f"{name}: row {line_no}, column '{col}': expected a finite number, got {cell!r}")
            values.append(v)
        rows.append(values)
        lines.append(line_no)
    if header is None:
        raise ContourError(f"{name}: empty knot file (expected the header 'x_mm,y_mm' and at least 4 knots)")
    knots = np.array(rows, dtype=float).reshape(-1, len(header))
    if closed is None:
        closed = len(knots) > 1 and np.array_equal(knots[0], knots[-1])
    try:
        return quintic_path(knots, closed=bool(closed), label=lambda i: f"{name}: row {lines[i]}")
    except ContourError as exc:
        msg = str(exc)
        raise ContourError(msg if msg.startswith(name) else f"{name}: {msg}") from None


def circle_reference(sample_time_s: float, *, radius_mm: float = CIRCLE_RADIUS_MM,
                     feed_mm_s: float = CIRCLE_FEED_MM_S, duration_s: float = 1.0, lead_in: bool = False,
                     max_acceleration_mm_s2: float = MAX_ACCELERATION_DEFAULT_MM_S2,
                     max_jerk_mm_s3: float = MAX_JERK_DEFAULT_MM_S3) -> Reference:
    """Analytic reference of eq. 85 (with its second sine read as a cosine), sampled at the control rate.

    x(t) = R sin(w t), y(t) = R cos(w t) - R, w = feed / R (defaults R = 2 mm, feed = 12 pi =
    37.699 mm/s, w = 6 pi rad/s: 3 revolutions per second), for t = 0, T, ... <= duration_s.
    As in the dissertation the circle starts at full feed at t = 0 (a velocity step from rest);
    t1 = 0.083 s and t2 = 0.75 s of the step-disturbance case then fall where the X axis is
    normal to the path. ``lead_in=True`` prepends a jerk-limited ramp from rest (the start of the
    S-curve of `feed.scurve`, same limits) at negative times, ending exactly at t = 0 at full
    feed on the same circle, so t >= 0 is unchanged.

    `Reference.path` is the analytic `path.Circle`; ``path_param`` is the arc length from the
    origin (mm, negative during the lead-in), usable as hint of `contour_error_exact`.
    """
    _check_positive(sample_time_s=sample_time_s, radius_mm=radius_mm, feed_mm_s=feed_mm_s, duration_s=duration_s)
    path = circle(radius_mm)
    ts = float(sample_time_s)
    n_main = int(np.floor(duration_s / ts + 1e-9)) + 1
    t = np.arange(n_main) * ts
    arc = feed_mm_s * t
    speed = np.full(n_main, float(feed_mm_s))
    acc = np.zeros(n_main)
    if lead_in:
        prof = scurve(1e12, feed_mm_s, max_acceleration_mm_s2=max_acceleration_mm_s2, max_jerk_mm_s3=max_jerk_mm_s3)
        t_ramp = float(prof.durations_s[:3].sum())
        n_lead = int(np.ceil(t_ramp / ts - 1e-9))
        t_lead = -np.arange(n_lead, 0, -1) * ts
        arc_l, speed_l, acc_l, _ = prof.evaluate(t_lead + t_ramp)
        ramp_arc = prof.evaluate(np.array([t_ramp]))[0][0]
        t = np.r_[t_lead, t]
        arc = np.r_[arc_l - ramp_arc, arc]
        speed = np.r_[speed_l, speed]
        acc = np.r_[acc_l, acc]
    pos = path.position(arc)
    tangent = path.derivative(arc, 1)
    normal_acc = path.derivative(arc, 2)
    vel = tangent * speed[:, None]
    accel = tangent * acc[:, None] + normal_acc * (speed ** 2)[:, None]
    return Reference(t_s=t, position_mm=pos, velocity_mm_s=vel, acceleration_mm_s2=accel, path_param=arc,
                     feed_mm_s=float(feed_mm_s), sample_time_s=ts, arc_mm=arc, speed_mm_s=speed, tangent=tangent,
                     curvature_1_mm=path.curvature(arc), path=path)
