"""Quintic-spline contours through knots, parameterised by chord length (dissertation ch. 1.1.2, eq. 1-3).

A path through knots P_0 ... P_{n-1} (mm, 2 or 3 axes) is made of quintic segments, one per pair
of consecutive knots (and one more from P_{n-1} back to P_0 when the path is closed):

* **Chord-length parameter.** Segment i runs over its local parameter u in [0, l_i], where
  l_i = |P_{i+1} - P_i| is the chord length (eq. 3). The global parameter `s_mm` of a point is the
  chord length summed up to its segment plus its local u; it runs over [0, S] with S the total
  chord length (`param_length_mm`). It is close to, but not equal to, the arc length
  (`length_mm`, by Gauss-Legendre quadrature); `arc_length` and `arc_to_param` convert.
* **Knot derivatives (eq. 1).** The first and second derivatives at P_i come from the cubic
  x(u) = a u^3 + b u^2 + c u + d (per axis) through the four knots P_{i-2}, P_{i-1}, P_i, P_{i+1},
  with u the chord length measured from P_i: t_i = c, n_i = 2 b. On an open path the first two and
  the last knot use the nearest four knots instead (P_0..P_3, P_{n-4}..P_{n-1}); on a closed path
  the indices wrap.
* **Segments (eq. 2-3).** Each segment is the quintic with the knots' positions, first and second
  derivatives at its two ends (a quintic Hermite interpolant). Neighbouring segments share those
  values, so the path interpolates every knot and is C2 (also across the closing knot of a closed
  path).

Coefficients are stored in **ascending** powers of the local u: ``coefficients[i, k, :]`` is the
u^k coefficient (mm / mm^k) of segment i. (Eq. 2 and 8 print them descending, A = u^5 ... F = u^0.)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np

from mill_ident.errors import ContourError

#: Gauss-Legendre nodes per sub-interval for arc lengths (the integrand |P'(u)| is smooth, near 1).
GAUSS_NODES = 16
#: Equal sub-intervals per segment for the composite arc-length quadrature.
ARC_SUBINTERVALS = 8
#: Two consecutive knots closer than this, mm, count as repeated.
MIN_CHORD_MM = 1e-9

_GL_X, _GL_W = np.polynomial.legendre.leggauss(GAUSS_NODES)


def _knot_label(index: int) -> str:
    return f"knot {index}"


def check_knots(knots_mm, *, closed: bool, label: Callable[[int], str] = _knot_label) -> np.ndarray:
    """Check a knot array and return it as float64 (n, d), d = 2 or 3.

    Raises `ContourError` for a wrong shape, fewer than 4 knots, non-finite values or a knot
    that repeats the previous one (on a closed path also the last against the first, unless the
    last knot exactly repeats the first: that closing duplicate is dropped). ``label(i)`` names
    knot i in messages (e.g. ``"knots.csv: row 7"``).
    """
    try:
        knots = np.array(knots_mm, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ContourError(f"knots: expected an (n, 2) or (n, 3) array of numbers in mm ({exc})") from None
    if knots.ndim != 2 or knots.shape[1] not in (2, 3):
        raise ContourError(f"knots: expected an (n, 2) or (n, 3) array in mm, got shape {knots.shape}")
    bad = ~np.isfinite(knots).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ContourError(f"{label(i)}: non-finite coordinate {tuple(knots[i].tolist())} mm")
    if closed and len(knots) > 1 and np.array_equal(knots[0], knots[-1]):
        knots = knots[:-1]
    if len(knots) < 4:
        raise ContourError(f"a quintic path needs at least 4 distinct knots, got {len(knots)} "
                           "(the cubic fits of eq. 1 take four)")
    chord = np.linalg.norm(np.diff(knots, axis=0), axis=1)
    rep = np.flatnonzero(chord <= MIN_CHORD_MM)
    if rep.size:
        i = int(rep[0]) + 1
        raise ContourError(f"{label(i)}: knot repeats the previous one {tuple(knots[i].tolist())} mm "
                           "(consecutive knots must differ)")
    if closed and np.linalg.norm(knots[0] - knots[-1]) <= MIN_CHORD_MM:
        raise ContourError(f"{label(len(knots) - 1)}: knot repeats the first one on a closed path")
    return knots


def _knot_derivatives(knots: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives (w.r.t. chord length) at each knot from eq. 1's cubic fits."""
    n, d = knots.shape
    first = np.empty((n, d))
    second = np.empty((n, d))
    for i in range(n):
        if closed:
            idx = np.arange(i - 2, i + 2) % n
        else:
            start = min(max(i - 2, 0), n - 4)
            idx = np.arange(start, start + 4)
        pts = knots[idx]
        steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        u = np.concatenate([[0.0], np.cumsum(steps)])
        # chord length measured from P_i (position of i within the stencil)
        pos = 2 if closed else i - idx[0]
        u = u - u[pos]
        vander = np.vander(u, 4, increasing=True)       # columns 1, u, u^2, u^3
        coef = np.linalg.solve(vander, pts)             # (4, d) ascending
        first[i] = coef[1]
        second[i] = 2.0 * coef[2]
    return first, second


def _quintic_hermite(p0, d0, s0, p1, d1, s1, h):
    """Ascending coefficients (m, 6, d) of quintics on [0, h] with given end values (eq. 3)."""
    h = h[:, None]
    a = p1 - p0 - d0 * h - 0.5 * s0 * h ** 2
    b = d1 - d0 - s0 * h
    c = s1 - s0
    c3 = (20.0 * a - 8.0 * b * h + c * h ** 2) / (2.0 * h ** 3)
    c4 = (-30.0 * a + 14.0 * b * h - 2.0 * c * h ** 2) / (2.0 * h ** 4)
    c5 = (12.0 * a - 6.0 * b * h + c * h ** 2) / (2.0 * h ** 5)
    return np.stack([p0, d0, 0.5 * s0, c3, c4, c5], axis=1)


def polyval_derivative(coefficients: np.ndarray, u: np.ndarray, order: int = 0) -> np.ndarray:
    """Evaluate the ``order``-th derivative of ascending polynomials.

    ``coefficients`` (..., k, d) ascending, ``u`` broadcastable to the leading shape; returns (..., d).
    """
    c = np.asarray(coefficients, dtype=float)
    k = c.shape[-2]
    if order:
        powers = np.arange(k)
        factor = np.ones(k)
        for r in range(order):
            factor = factor * (powers - r)
        c = (c * factor[:, None])[..., order:, :]
    u = np.asarray(u, dtype=float)[..., None]
    out = c[..., -1, :] * np.ones_like(u)
    for j in range(c.shape[-2] - 2, -1, -1):
        out = out * u + c[..., j, :]
    return out


@dataclass(frozen=True, eq=False)
class QuinticPath:
    """A C2 quintic spline through knots, parameterised by chord length (eq. 1-3).

    Attributes:
        knots_mm: (n, d) knots, mm (d = 2 or 3). A closed path does not repeat P_0 at the end.
        closed: True when a segment joins the last knot back to the first.
        coefficients: (m, 6, d) ascending coefficients of each segment in its local parameter
            u in [0, chord_mm[i]] (u^k coefficient in mm^(1-k)); m = n (closed) or n - 1 (open).
        chord_mm: (m,) chord lengths l_i between consecutive knots, mm.
        breaks_mm: (m + 1,) global chord parameter at the segment starts (breaks_mm[-1] = S), mm.
        knot_first_derivative: (n, d) tangent vectors t_i from the cubic fits (eq. 1), mm/mm.
        knot_second_derivative: (n, d) second derivatives n_i from the cubic fits, 1/mm.
    """

    knots_mm: np.ndarray
    closed: bool
    coefficients: np.ndarray
    chord_mm: np.ndarray
    breaks_mm: np.ndarray
    knot_first_derivative: np.ndarray
    knot_second_derivative: np.ndarray

    # -- sizes --------------------------------------------------------------------------------
    @property
    def knots(self) -> np.ndarray:
        """Alias of `knots_mm` (mm)."""
        return self.knots_mm

    @property
    def n_axes(self) -> int:
        """Number of axes d (2 or 3)."""
        return self.knots_mm.shape[1]

    @property
    def n_segments(self) -> int:
        """Number of quintic segments m."""
        return self.coefficients.shape[0]

    @property
    def param_length_mm(self) -> float:
        """Total chord length S: the range of the global parameter, mm."""
        return float(self.breaks_mm[-1])

    @cached_property
    def _sub_arc_mm(self) -> np.ndarray:
        """(m, K + 1) cumulative arc length within each segment at its K equal sub-intervals, mm
        (composite Gauss-Legendre, 16 nodes per sub-interval)."""
        k = ARC_SUBINTERVALS
        h = self.chord_mm[:, None, None] / k
        u = h * (np.arange(k)[None, :, None] + 0.5 * (_GL_X[None, None, :] + 1.0))
        speed = np.linalg.norm(polyval_derivative(self.coefficients[:, None, None], u, 1), axis=-1)
        pieces = 0.5 * h[..., 0] * (speed @ _GL_W)
        return np.concatenate([np.zeros((self.n_segments, 1)), np.cumsum(pieces, axis=1)], axis=1)

    @property
    def segment_arc_mm(self) -> np.ndarray:
        """(m,) true arc length of each segment, mm (composite Gauss-Legendre, 8 x 16 nodes)."""
        return self._sub_arc_mm[:, -1]

    @cached_property
    def arc_breaks_mm(self) -> np.ndarray:
        """(m + 1,) arc length at the segment starts, mm."""
        return np.concatenate([[0.0], np.cumsum(self.segment_arc_mm)])

    @property
    def length_mm(self) -> float:
        """True arc length of the whole path (one lap of a closed path), mm."""
        return float(self.arc_breaks_mm[-1])

    # -- evaluation ---------------------------------------------------------------------------
    def locate(self, s_mm) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and local parameter u (mm) of global chord parameters ``s_mm``.

        A closed path wraps s modulo S; an open path clamps s to [0, S].
        """
        s = np.asarray(s_mm, dtype=float)
        total = self.param_length_mm
        s = np.mod(s, total) if self.closed else np.clip(s, 0.0, total)
        seg = np.searchsorted(self.breaks_mm, s, side="right") - 1
        seg = np.clip(seg, 0, self.n_segments - 1)
        return seg, s - self.breaks_mm[seg]

    def derivative(self, s_mm, order: int = 1) -> np.ndarray:
        """``order``-th derivative of the position w.r.t. the chord-length parameter, mm^(1-order).

        ``s_mm`` any shape; returns shape + (d,). Order 0 is the position.
        """
        if not 0 <= int(order) <= 5:
            raise ContourError(f"derivative order must be 0..5, got {order}")
        seg, u = self.locate(s_mm)
        return polyval_derivative(self.coefficients[seg], u, int(order))

    def position(self, s_mm) -> np.ndarray:
        """Position (mm) at global chord parameters ``s_mm``; returns shape + (d,)."""
        return self.derivative(s_mm, 0)

    def tangent(self, s_mm) -> np.ndarray:
        """Unit tangent (direction of increasing s) at ``s_mm``."""
        d1 = self.derivative(s_mm, 1)
        return d1 / np.linalg.norm(d1, axis=-1, keepdims=True)

    def curvature(self, s_mm) -> np.ndarray:
        """Curvature, 1/mm: signed for 2-D paths (positive turning left, i.e. counter-clockwise),
        the magnitude |r' x r''| / |r'|^3 for 3-D paths."""
        d1 = self.derivative(s_mm, 1)
        d2 = self.derivative(s_mm, 2)
        speed = np.linalg.norm(d1, axis=-1)
        if self.n_axes == 2:
            cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        else:
            cross = np.linalg.norm(np.cross(d1, d2), axis=-1)
        return cross / speed ** 3

    # -- arc length ---------------------------------------------------------------------------
    def arc_length(self, s_mm) -> np.ndarray:
        """Arc length (mm) from s = 0 to ``s_mm`` (unwrapped: laps of a closed path add up)."""
        s = np.asarray(s_mm, dtype=float)
        laps = np.floor(s / self.param_length_mm) if self.closed else np.zeros_like(s)
        seg, u = self.locate(s)
        k = ARC_SUBINTERVALS
        h = self.chord_mm[seg] / k
        sub = np.clip(np.floor(u / h), 0, k - 1).astype(int)
        u0 = sub * h
        nodes = u0[..., None] + 0.5 * (u - u0)[..., None] * (_GL_X + 1.0)
        speed = np.linalg.norm(polyval_derivative(self.coefficients[seg][..., None, :, :], nodes, 1), axis=-1)
        partial = 0.5 * (u - u0) * (speed @ _GL_W)
        return laps * self.length_mm + self.arc_breaks_mm[seg] + self._sub_arc_mm[seg, sub] + partial

    def arc_to_param(self, arc_mm, *, tol_mm: float = 1e-12, max_iter: int = 8) -> np.ndarray:
        """Global chord parameter s (mm) at arc lengths ``arc_mm`` (Newton on `arc_length`).

        Closed paths: arc lengths beyond one lap give unwrapped s (lap * S + ...). Open paths clamp
        to [0, length_mm]. Accurate to ``tol_mm`` in arc length.
        """
        arc = np.asarray(arc_mm, dtype=float)
        total = self.length_mm
        if self.closed:
            laps = np.floor(arc / total)
            rem = arc - laps * total
        else:
            laps = np.zeros_like(arc)
            rem = np.clip(arc, 0.0, total)
        # initial guess: linear within the segment
        seg = np.clip(np.searchsorted(self.arc_breaks_mm, rem, side="right") - 1, 0, self.n_segments - 1)
        frac = (rem - self.arc_breaks_mm[seg]) / self.segment_arc_mm[seg]
        s = self.breaks_mm[seg] + frac * self.chord_mm[seg]
        for _ in range(max_iter):
            err = self.arc_length(s) - rem
            speed = np.linalg.norm(self.derivative(s, 1), axis=-1)
            s = np.clip(s - err / speed, 0.0, self.param_length_mm)
            if np.all(np.abs(err) <= tol_mm):
                break
        return laps * self.param_length_mm + s

    @cached_property
    def dense_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(points (m*16, d) mm, segment index (m*16,)): 16 samples per segment, for searches."""
        k = 16
        frac = (np.arange(k) + 0.5) / k
        u = self.chord_mm[:, None] * frac[None, :]
        pts = polyval_derivative(self.coefficients[:, None], u, 0).reshape(-1, self.n_axes)
        seg = np.repeat(np.arange(self.n_segments), k)
        return pts, seg

    @cached_property
    def kdtree(self):
        """scipy cKDTree over `dense_samples` (built on first use)."""
        from scipy.spatial import cKDTree
        return cKDTree(self.dense_samples[0])


def quintic_path(knots_mm, *, closed: bool, label: Callable[[int], str] = _knot_label) -> QuinticPath:
    """Quintic spline through ``knots_mm`` ((n, d) mm, d = 2 or 3), chord-length parameterised.

    Knot derivatives from eq. 1's cubic fits through four neighbouring knots, segments from
    eq. 2-3 (see the module docstring). ``closed`` adds the segment P_{n-1} -> P_0 (a last knot
    equal to the first is dropped). ``label(i)`` names knot i in error messages.

    Raises:
        ContourError: fewer than 4 knots, repeated consecutive knots, non-finite values, bad shape.
    """
    knots = check_knots(knots_mm, closed=closed, label=label)
    first, second = _knot_derivatives(knots, bool(closed))
    if closed:
        nxt = np.r_[np.arange(1, len(knots)), 0]
        start = np.arange(len(knots))
    else:
        start = np.arange(len(knots) - 1)
        nxt = start + 1
    chord = np.linalg.norm(knots[nxt] - knots[start], axis=1)
    coef = _quintic_hermite(knots[start], first[start], second[start],
                            knots[nxt], first[nxt], second[nxt], chord)
    breaks = np.concatenate([[0.0], np.cumsum(chord)])
    for arr in (knots, coef, chord, breaks, first, second):
        arr.setflags(write=False)
    return QuinticPath(knots_mm=knots, closed=bool(closed), coefficients=coef, chord_mm=chord,
                       breaks_mm=breaks, knot_first_derivative=first, knot_second_derivative=second)


@dataclass(frozen=True, eq=False)
class Circle:
    """An analytic circle with the interface of `QuinticPath` (parameter = arc length, mm).

    position(s) = center + R (cos th, sin th), th = start_angle_rad + direction * s / R, with
    direction = -1 (clockwise) or +1 (counter-clockwise). The circle of eq. 85 is
    ``Circle(center_mm=(0, -2), radius_mm=2, start_angle_rad=pi/2, clockwise=True)``: it starts at
    the origin moving in +x, x = 2 sin(6 pi t), y = 2 cos(6 pi t) - 2 at s = 37.7 t.
    """

    center_mm: tuple[float, float]
    radius_mm: float
    start_angle_rad: float = float(np.pi / 2)
    clockwise: bool = True

    closed = True
    n_axes = 2

    def __post_init__(self) -> None:
        c = np.asarray(self.center_mm, dtype=float)
        if c.shape != (2,) or not np.isfinite(c).all():
            raise ContourError(f"circle center_mm: expected two finite numbers, got {self.center_mm!r}")
        if not (np.isfinite(self.radius_mm) and self.radius_mm > 0):
            raise ContourError(f"circle radius_mm: expected a finite number > 0, got {self.radius_mm!r}")

    @property
    def direction(self) -> float:
        """-1 clockwise, +1 counter-clockwise."""
        return -1.0 if self.clockwise else 1.0

    @property
    def length_mm(self) -> float:
        """Circumference 2 pi R, mm."""
        return float(2 * np.pi * self.radius_mm)

    @property
    def param_length_mm(self) -> float:
        """Parameter range of one lap (= circumference), mm."""
        return self.length_mm

    def angle(self, s_mm) -> np.ndarray:
        """Polar angle about the center at arc length ``s_mm``, rad."""
        return self.start_angle_rad + self.direction * np.asarray(s_mm, dtype=float) / self.radius_mm

    def derivative(self, s_mm, order: int = 1) -> np.ndarray:
        """``order``-th derivative w.r.t. arc length, mm^(1-order); order 0 is the position."""
        th = self.angle(s_mm) + order * np.pi / 2 * self.direction
        scale = self.radius_mm * (1.0 / self.radius_mm) ** order
        out = scale * np.stack([np.cos(th), np.sin(th)], axis=-1)
        if order == 0:
            out = out + np.asarray(self.center_mm, dtype=float)
        return out

    def position(self, s_mm) -> np.ndarray:
        """Position at arc length ``s_mm``, mm."""
        return self.derivative(s_mm, 0)

    def tangent(self, s_mm) -> np.ndarray:
        """Unit tangent at ``s_mm``."""
        return self.derivative(s_mm, 1)

    def curvature(self, s_mm) -> np.ndarray:
        """Signed curvature, 1/mm: -1/R clockwise, +1/R counter-clockwise."""
        return np.full(np.shape(s_mm), self.direction / self.radius_mm)

    def arc_length(self, s_mm) -> np.ndarray:
        """Arc length at parameter ``s_mm`` (the identity), mm."""
        return np.asarray(s_mm, dtype=float)

    def arc_to_param(self, arc_mm) -> np.ndarray:
        """Parameter at arc length ``arc_mm`` (the identity), mm."""
        return np.asarray(arc_mm, dtype=float)
