"""Contour error: exact shortest distance to the path and its estimates (dissertation ch. 1.3).

Notation (eq. 4): D is the reference (commanded) point, Q the actual position, E = D - Q the
tracking error (eq. 53: x_e = R - x). t is the unit tangent of the path (eq. 60) and
n = b x t = (-t_y, t_x) its left normal (eq. 61, b = +z).

**Sign.** For 2-D paths every estimator here returns the *signed* contour error in the sense of
eq. 63: the component of (point on path - Q) along the path's left normal n. It is positive when
the actual position lies to the right of the direction of travel. On the clockwise circle of
eq. 85 that is inside the circle, matching eq. 84 (eps = R - |Q - c|). 3-D paths get the unsigned
distance. Take ``abs`` for |eps|.

* `contour_error_exact` -- the shortest distance from Q to the spline (eq. 9): the real roots of
  d/du |P(u) - Q|^2, a degree-9 polynomial on each candidate segment (eq. 9's tenth-order
  polynomial is |P(u) - Q|^2 itself), plus the segment ends. Candidate segments: the segment of the
  nearest of 16 samples per segment (KD-tree) and its neighbours, plus those around ``hint_param``
  when given -- O(N log m) for N points. The compiled kernel is `_contour_kernels`; its slow,
  obviously-correct twin is `contour_error_exact_reference` (numpy.polynomial roots on every
  segment).
* `contour_error_tangent` -- distance from Q to the tangent line at D (eq. 5-6, eq. 63):
  eps = n . E = -sin(chi) E^X + cos(chi) E^Y with sin(chi) = V^Y / V_R, cos(chi) = V^X / V_R.
  Eq. 6 prints sin(chi) = -V^Y / V_R; with that sign eq. 5 is not the distance to the tangent line
  unless V^Y = 0 (it projects E on the normal of the mirrored direction). The sign used here is
  the one that makes eq. 5 agree with eq. 61-63 (n = b x t).
* `contour_error_circular` -- eq. 7 with the local curvature kappa at D in place of 1/R_a:
  eps = n . E + kappa |E|^2 / 2. For a counter-clockwise circle (kappa = 1/R_a) this is eq. 7
  term by term; kappa < 0 (turning right) flips the sign of the curvature term. On a circle it
  equals (R^2 - |Q - c|^2) / (2R) (up to the sign convention) -- exact to first order; its error is
  -eps^2 / (2R).
* `contour_error_osculating` -- the exact distance from Q to the osculating circle at D
  (the "circular approximation" of ch. 4): (2 n . E + kappa |E|^2) / (1 + |n + kappa E|).
  Exact on a circle, tends to the tangent estimate as kappa -> 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as npoly

from mill_ident.contour.path import Circle, QuinticPath, polyval_derivative
from mill_ident.errors import ContourError

#: Grid sub-intervals per segment for root isolation in the kernel.
ROOT_GRID = 16


@dataclass(frozen=True, eq=False)
class ClosestPoints:
    """Closest points of a path to a set of points.

    Attributes:
        distance_mm: (N,) shortest distance |Q - C|, mm.
        signed_mm: (N,) signed contour error n(C) . (C - Q) sign times the distance, mm (2-D);
            equal to distance_mm for 3-D paths.
        param: (N,) global path parameter of the closest point C, mm (chord parameter of a
            `QuinticPath` in [0, S], arc length of a `Circle` in [0, 2 pi R)).
        segment: (N,) segment index of C (-1 for a `Circle`).
        point_mm: (N, d) the closest points C, mm.
    """

    distance_mm: np.ndarray
    signed_mm: np.ndarray
    param: np.ndarray
    segment: np.ndarray
    point_mm: np.ndarray


def _as_points(path, points_mm, name: str = "points_mm") -> np.ndarray:
    pts = np.asarray(points_mm, dtype=float)
    d = path.n_axes
    if pts.ndim == 1 and pts.shape == (d,):
        pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[1] != d:
        raise ContourError(f"{name}: expected an (N, {d}) array in mm for a {d}-axis path, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        i = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise ContourError(f"{name}: row {i} is not finite: {pts[i].tolist()}")
    return pts


def _left_normal(tangent: np.ndarray) -> np.ndarray:
    return np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)


def _candidates(path: QuinticPath, pts: np.ndarray, hint_param, window_segments: int) -> np.ndarray:
    m = path.n_segments
    _, nearest = path.kdtree.query(pts)
    seeds = [path.dense_samples[1][nearest]]
    if hint_param is not None:
        hint = np.asarray(hint_param, dtype=float)
        if hint.shape != (len(pts),) or not np.isfinite(hint).all():
            raise ContourError(f"hint_param: expected {len(pts)} finite path parameters (mm), got shape {hint.shape}")
        seeds.append(path.locate(hint)[0])
    offsets = np.arange(-window_segments, window_segments + 1)
    cand = np.concatenate([s[:, None] + offsets[None, :] for s in seeds], axis=1)
    if path.closed:
        cand = np.mod(cand, m)
    else:
        cand = np.where((cand < 0) | (cand >= m), -1, cand)
    # drop duplicates within a row (sorted, repeated -> -1)
    cand = np.sort(cand, axis=1)
    dup = np.zeros_like(cand, dtype=bool)
    dup[:, 1:] = cand[:, 1:] == cand[:, :-1]
    cand[dup] = -1
    return np.ascontiguousarray(cand, dtype=np.int64)


def closest_points(path, points_mm, *, hint_param=None, window_segments: int = 1) -> ClosestPoints:
    """Closest points of ``path`` to ``points_mm`` ((N, d) mm) -- the exact contour error (eq. 9).

    Args:
        path: `QuinticPath` or `Circle`.
        points_mm: (N, d) actual positions Q, mm.
        hint_param: optional (N,) path parameters near each point (e.g. `Reference.path_param`):
            the segments around it are searched in addition to those around the nearest sample.
        window_segments: neighbours on each side of a seed segment that are searched too.
    """
    if not isinstance(path, (Circle, QuinticPath)):
        raise ContourError(f"path: expected a QuinticPath or Circle, got {type(path).__name__}")
    pts = _as_points(path, points_mm)
    if isinstance(path, Circle):
        c = np.asarray(path.center_mm, dtype=float)
        rel = pts - c
        rho = np.linalg.norm(rel, axis=1)
        ang = np.arctan2(rel[:, 1], rel[:, 0])
        ang = np.where(rho > 0, ang, path.start_angle_rad)
        param = np.mod(path.direction * (ang - path.start_angle_rad) * path.radius_mm, path.length_mm)
        point = path.position(param)
        signed = path.direction * (rho - path.radius_mm)
        return ClosestPoints(distance_mm=np.abs(signed), signed_mm=signed, param=param,
                             segment=np.full(len(pts), -1), point_mm=point)
    from mill_ident.contour._contour_kernels import closest_on_candidates
    cand = _candidates(path, pts, hint_param, int(window_segments))
    d2, seg, u = closest_on_candidates(np.ascontiguousarray(path.coefficients), np.ascontiguousarray(path.chord_mm),
                                       np.ascontiguousarray(pts), cand, ROOT_GRID)
    return _finish(path, pts, np.sqrt(d2), seg, u)


def _finish(path: QuinticPath, pts, dist, seg, u) -> ClosestPoints:
    coef = path.coefficients[seg]
    point = polyval_derivative(coef, u, 0)
    if path.n_axes == 2:
        normal = _left_normal(polyval_derivative(coef, u, 1))
        side = np.sum(normal * (point - pts), axis=1)
        signed = np.where(side < 0, -dist, dist)
    else:
        signed = dist
    return ClosestPoints(distance_mm=dist, signed_mm=signed, param=path.breaks_mm[seg] + u, segment=seg,
                         point_mm=point)


def contour_error_exact(path, points_mm, *, hint_param=None, signed: bool = True) -> np.ndarray:
    """Exact contour error, mm: shortest distance from each point to the path (eq. 9).

    Signed for 2-D paths when ``signed`` (n(C) . (C - Q) > 0: the point lies right of the
    direction of travel; see the module docstring), unsigned otherwise and for 3-D paths.
    ``hint_param`` as in `closest_points`. On a `Circle` it is analytic (eq. 84).
    """
    cp = closest_points(path, points_mm, hint_param=hint_param)
    return cp.signed_mm if signed else cp.distance_mm


def segment_closest_point(coefficients, u_lo: float, u_hi: float, point_mm) -> tuple[float, float]:
    """Shortest distance (mm) from ``point_mm`` to one polynomial segment on [u_lo, u_hi], and its u.

    ``coefficients`` (k, d) in ascending powers of u (eq. 8 prints them descending). The stationary
    points are the real roots of d/du |P(u) - Q|^2 (eq. 9) by `numpy.polynomial.polynomial.polyroots`;
    the interval ends are candidates too. The reference the compiled kernel is tested against.
    """
    c = np.asarray(coefficients, dtype=float)
    q = np.asarray(point_mm, dtype=float)
    g = np.zeros(1)
    for ax in range(c.shape[1]):
        diff = c[:, ax].copy()
        diff[0] -= q[ax]
        g = npoly.polyadd(g, npoly.polymul(diff, npoly.polyder(c[:, ax])))
    roots = npoly.polyroots(npoly.polytrim(g, 0.0)) if np.any(g[1:]) else np.zeros(0)
    scale = max(abs(u_lo), abs(u_hi), 1.0)
    real = roots[np.abs(roots.imag) <= 1e-9 * scale].real
    cands = np.concatenate([real[(real >= u_lo) & (real <= u_hi)], [u_lo, u_hi]])
    pos = np.stack([npoly.polyval(cands, c[:, ax]) for ax in range(c.shape[1])], axis=1)
    dist = np.linalg.norm(pos - q, axis=1)
    k = int(np.argmin(dist))
    return float(dist[k]), float(cands[k])


def contour_error_exact_reference(path: QuinticPath, points_mm, *, signed: bool = True) -> np.ndarray:
    """Slow twin of `contour_error_exact`: `segment_closest_point` on every segment (O(N m))."""
    pts = _as_points(path, points_mm)
    dist = np.empty(len(pts))
    seg = np.empty(len(pts), dtype=int)
    u = np.empty(len(pts))
    for i, q in enumerate(pts):
        best = (np.inf, 0.0, 0)
        for j in range(path.n_segments):
            dj, uj = segment_closest_point(path.coefficients[j], 0.0, path.chord_mm[j], q)
            if dj < best[0]:
                best = (dj, uj, j)
        dist[i], u[i], seg[i] = best
    cp = _finish(path, pts, dist, seg, u)
    return cp.signed_mm if signed else cp.distance_mm


def _prepare(reference_mm, actual_mm, tangent):
    d_pts = np.asarray(reference_mm, dtype=float)
    q_pts = np.asarray(actual_mm, dtype=float)
    t = np.asarray(tangent, dtype=float)
    if d_pts.shape != q_pts.shape or d_pts.shape != t.shape or d_pts.ndim != 2 or d_pts.shape[1] not in (2, 3):
        raise ContourError("reference_mm, actual_mm and tangent: expected equal (N, 2) or (N, 3) arrays, got "
                           f"{d_pts.shape}, {q_pts.shape}, {t.shape}")
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    if np.any(norm == 0) or not np.isfinite(norm).all():
        i = int(np.flatnonzero((norm[:, 0] == 0) | ~np.isfinite(norm[:, 0]))[0])
        raise ContourError(f"tangent: row {i} is zero or not finite (use Reference.tangent, defined at rest)")
    return d_pts - q_pts, t / norm


def contour_error_tangent(reference_mm, actual_mm, tangent) -> np.ndarray:
    """Tangent-line estimate of the contour error, mm (eq. 5-6, eq. 63).

    Args:
        reference_mm: (N, d) reference points D, mm.
        actual_mm: (N, d) actual positions Q, mm.
        tangent: (N, d) tangent direction at D, any length > 0 (the reference velocity of eq. 6,
            or `Reference.tangent` (eq. 60), which is defined at rest too).

    Returns:
        2-D: eps_n = n . (D - Q) (signed, eq. 63). 3-D: distance from Q to the tangent line (unsigned).
    """
    e, t = _prepare(reference_mm, actual_mm, tangent)
    if e.shape[1] == 2:
        return np.sum(_left_normal(t) * e, axis=1)
    return np.linalg.norm(e - t * np.sum(e * t, axis=1, keepdims=True), axis=1)


def _check_curvature(curvature_1_mm, n: int, d: int) -> np.ndarray:
    if d != 2:
        raise ContourError("the circular contour-error estimates are for 2-axis paths")
    k = np.broadcast_to(np.asarray(curvature_1_mm, dtype=float), (n,))
    if not np.isfinite(k).all():
        raise ContourError("curvature_1_mm: expected finite curvatures, 1/mm")
    return k


def contour_error_circular(reference_mm, actual_mm, tangent, curvature_1_mm) -> np.ndarray:
    """Circular estimate of the contour error, mm (eq. 7 with the local curvature), 2-D.

    eps = n . E + kappa |E|^2 / 2, E = D - Q, kappa the signed curvature at D (1/mm, positive
    turning left, `Reference.curvature_1_mm`). For a counter-clockwise circle of radius R_a this is
    eq. 7: -E^X (sin chi - E^X / (2 R_a)) + E^Y (cos chi + E^Y / (2 R_a)).
    """
    e, t = _prepare(reference_mm, actual_mm, tangent)
    k = _check_curvature(curvature_1_mm, len(e), e.shape[1])
    return np.sum(_left_normal(t) * e, axis=1) + 0.5 * k * np.sum(e * e, axis=1)


def contour_error_osculating(reference_mm, actual_mm, tangent, curvature_1_mm) -> np.ndarray:
    """Distance from Q to the osculating circle at D (signed like the others), mm, 2-D.

    (2 n . E + kappa |E|^2) / (1 + |n + kappa E|): exact on a circle; kappa = 0 gives the tangent
    estimate.
    """
    e, t = _prepare(reference_mm, actual_mm, tangent)
    k = _check_curvature(curvature_1_mm, len(e), e.shape[1])
    n = _left_normal(t)
    num = 2.0 * np.sum(n * e, axis=1) + k * np.sum(e * e, axis=1)
    return num / (1.0 + np.linalg.norm(n + k[:, None] * e, axis=1))


def task_frame(tangent) -> np.ndarray:
    """(N, 2, 2) rotations T(k) = [t n]^-1 = [t n]^T from machine XY to the task frame tn (eq. 60-62)."""
    t = np.asarray(tangent, dtype=float)
    if t.ndim != 2 or t.shape[1] != 2:
        raise ContourError(f"tangent: expected an (N, 2) array, got shape {t.shape}")
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise ContourError("tangent: zero vector (use Reference.tangent, defined at rest)")
    t = t / norm
    return np.stack([t, _left_normal(t)], axis=1)


def tracking_error_task_frame(tangent, error_mm) -> np.ndarray:
    """(N, 2) task-frame errors (eps_t, eps_n) = T(k) E (eq. 63); eps_n is the tangent estimate."""
    return np.einsum("kij,kj->ki", task_frame(tangent), np.asarray(error_mm, dtype=float))
