"""Numba kernel of the exact contour error (private; the numpy twin is `error._closest_numpy`).

For each point q and each candidate segment P(u) (ascending quintic coefficients, u in [0, l]),
the stationary points of |P(u) - q|^2 are the real roots of the degree-9 polynomial
g(u) = (P(u) - q) . P'(u) (eq. 9). The kernel isolates the roots where g changes sign from - to +
(the minima of the distance) on a grid of `n_grid` sub-intervals and refines each by safeguarded
Newton/bisection to rounding; the segment ends are candidates too. A pair of roots inside one
sub-interval (a minimum and a maximum closer than l / n_grid) can only occur for points near the
evolute of the path -- about one radius of curvature away -- never for contour errors.
"""

from __future__ import annotations

import numpy as np

from mill_ident.model._jit import JIT, njit


@njit(**JIT)
def _g_coefficients(c, q, out):
    """out[0..9] = ascending coefficients of g(u) = (P(u) - q) . P'(u); c (6, d)."""
    for k in range(10):
        out[k] = 0.0
    d = c.shape[1]
    for ax in range(d):
        for i in range(6):
            ci = c[i, ax] - (q[ax] if i == 0 else 0.0)
            for j in range(1, 6):
                out[i + j - 1] += ci * j * c[j, ax]


@njit(**JIT)
def _horner(g, n, u):
    val = g[n - 1]
    for k in range(n - 2, -1, -1):
        val = val * u + g[k]
    return val


@njit(**JIT)
def _horner_d(g, n, u):
    val = (n - 1) * g[n - 1]
    for k in range(n - 2, 0, -1):
        val = val * u + k * g[k]
    return val


@njit(**JIT)
def _dist2(c, q, u):
    d = c.shape[1]
    s = 0.0
    for ax in range(d):
        v = c[5, ax]
        for k in range(4, -1, -1):
            v = v * u + c[k, ax]
        diff = v - q[ax]
        s += diff * diff
    return s


@njit(**JIT)
def closest_on_candidates(coefficients, lengths, points, candidates, n_grid):
    """Closest point over candidate segments.

    Args: coefficients (m, 6, d), lengths (m,), points (N, d), candidates (N, K) int64 segment
    indices (-1 = unused), n_grid sub-intervals per segment.
    Returns: squared distance (N,), segment (N,) int64, local parameter u (N,).
    """
    n_pts = points.shape[0]
    n_cand = candidates.shape[1]
    best_d2 = np.full(n_pts, np.inf)
    best_seg = np.full(n_pts, -1, dtype=np.int64)
    best_u = np.zeros(n_pts)
    g = np.zeros(10)
    for i in range(n_pts):
        q = points[i]
        for kc in range(n_cand):
            j = candidates[i, kc]
            if j < 0:
                continue
            c = coefficients[j]
            length = lengths[j]
            _g_coefficients(c, q, g)
            # segment ends
            for u_end in (0.0, length):
                d2 = _dist2(c, q, u_end)
                if d2 < best_d2[i]:
                    best_d2[i] = d2
                    best_seg[i] = j
                    best_u[i] = u_end
            u_a = 0.0
            g_a = _horner(g, 10, u_a)
            for k in range(1, n_grid + 1):
                u_b = length * k / n_grid
                g_b = _horner(g, 10, u_b)
                if g_a < 0.0 and g_b >= 0.0:
                    lo = u_a
                    hi = u_b
                    u = 0.5 * (lo + hi)
                    for _ in range(60):
                        gu = _horner(g, 10, u)
                        if gu < 0.0:
                            lo = u
                        else:
                            hi = u
                        dg = _horner_d(g, 10, u)
                        un = u - gu / dg if dg > 0.0 else 0.5 * (lo + hi)
                        if not (lo < un < hi):
                            un = 0.5 * (lo + hi)
                        if abs(un - u) <= 1e-15 * (1.0 + length) or hi - lo <= 1e-15 * (1.0 + length):
                            u = un
                            break
                        u = un
                    d2 = _dist2(c, q, u)
                    if d2 < best_d2[i]:
                        best_d2[i] = d2
                        best_seg[i] = j
                        best_u[i] = u
                u_a = u_b
                g_a = g_b
    return best_d2, best_seg, best_u
