"""Moving frames of contours in R^3: the trihedron F' (eq. 86) and the optimised frame F (eq. 97-101).

A frame is a 3x3 matrix whose **columns** are its unit vectors, F = [t n b] (eq. 92): t the unit
tangent, n and b two normals, expressed in the machine frame G. T = F^-1 = F^T maps a
machine-frame vector E to its frame components e = T E (eq. 88-89). Frames are stored per
sample as an (n, 3, 3) array.

* **Moving trihedron F' (eq. 86).** t' = r'/|r'|, n' the principal normal
  (r'' - (r''.t') t') / |...|, b' = t' x n' (r', r'' the path derivatives w.r.t. its parameter).
  **Straight stretches.** Where the curvature |r' x r''| / |r'|^3 is below `KAPPA_MIN_1_MM`
  (a radius of curvature above 10^9 mm) the principal normal is undefined. The rule used here:
  the previous sample's normal is carried over by **parallel transport** -- projected on the
  plane normal to the new tangent and renormalised (n_k = unit(n_{k-1} - (n_{k-1}.t_k) t_k));
  before the first sample with a defined normal, the first defined one is carried backwards the
  same way; on a path without any (a straight line), n_0 is the machine axis least aligned with
  t_0 made normal to it. Never NaN.
* **Optimised frame F (eq. 97-101).** F_1 = F'_1; each next frame is F'_k rotated about its
  (unchanged) tangent by theta_k, the minimiser of the frame cost against the previous optimised
  frame (eq. 98), g(theta) = |n_k(theta) - n_{k-1}|^2 + |b_k(theta) - b_{k-1}|^2
  = 4 + 2 k1 sin(theta) - 2 k2 cos(theta) (eq. 99) with k1 = b_{k-1}.n'_k - b'_k.n_{k-1} and
  k2 = b_{k-1}.b'_k + n'_k.n_{k-1}. dg/dtheta = 0 (eq. 100) gives tan(theta) = -k1/k2 (eq. 101);
  of its two roots in (-pi, pi] the second-derivative condition
  g'' = -2 k1 sin(theta) + 2 k2 cos(theta) > 0 keeps theta_k = atan2(-k1, k2), where
  g = 4 - 2 sqrt(k1^2 + k2^2). (k1 = k2 = 0 cannot happen for two frames sharing nearly the
  same tangent; theta = 0 then.)
  **Sense of the rotation.** With eq. 97's T_2 = [[1, 0, 0], [0, c, s], [0, -s, c]] applied as
  F_2 = F'_2 T_2, eq. 98 expands to 4 - 2 k1 sin - 2 k2 cos, not to eq. 99: the printed eq. 99-101
  belong to the rotation in the other sense, F_2 = F'_2 T_2^T, i.e. n(theta) = cos(theta) n' +
  sin(theta) b', b(theta) = -sin(theta) n' + cos(theta) b'. That reading is used here, so theta_k
  is eq. 101's angle literally (the optimised frames are the same under either reading; only the
  sign of theta in figure 46 depends on it).
* **Frame cost (eq. 96)** per sample: g_k = |n_{k+1} - n_k|^2 + |b_{k+1} - b_k|^2 (0 for the last
  sample). A flip of the normals by pi between two samples costs 8; the dissertation's trihedron
  peaks at 6.5 (a rotation of 2.5 rad in one sample).

Each F_k is F'_k times one rotation (not a product of all previous ones), so the optimised frames
are orthonormal to rounding (1e-15) however long the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mill_ident.errors import ContourError

#: Below this curvature, 1/mm, the principal normal counts as undefined (straight stretch).
KAPPA_MIN_1_MM = 1e-9
#: Frame kinds.
FRAME_KINDS = ("trihedron", "optimized")


@dataclass(frozen=True, eq=False)
class MovingFrames:
    """Frames along a sampled path.

    Attributes:
        kind: "trihedron" (eq. 86) or "optimized" (eq. 97-101).
        frames: (n, 3, 3) frames, columns t, n, b in machine coordinates (unit vectors).
        theta_rad: (n,) rotation of each frame about its tangent against the trihedron, rad
            (eq. 101; all zero for the trihedron).
        cost: (n,) frame cost of eq. 96 between sample k and k + 1 (0 for the last sample), -.
        straight: (n,) True where the principal normal was undefined (curvature below
            `KAPPA_MIN_1_MM`) and was carried by parallel transport.
    """

    kind: str
    frames: np.ndarray
    theta_rad: np.ndarray
    cost: np.ndarray
    straight: np.ndarray

    @property
    def tangent(self) -> np.ndarray:
        """(n, 3) unit tangents t."""
        return self.frames[:, :, 0]

    @property
    def normal(self) -> np.ndarray:
        """(n, 3) first normals n."""
        return self.frames[:, :, 1]

    @property
    def binormal(self) -> np.ndarray:
        """(n, 3) second normals b."""
        return self.frames[:, :, 2]

    @property
    def cost_max(self) -> float:
        """Largest frame cost of eq. 96 over the samples, -."""
        return float(np.max(self.cost)) if self.cost.size else 0.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _check_derivatives(d1, d2) -> tuple[np.ndarray, np.ndarray]:
    d1 = np.asarray(d1, dtype=float)
    d2 = np.asarray(d2, dtype=float)
    if d1.ndim != 2 or d1.shape[1] != 3 or d2.shape != d1.shape or len(d1) < 1:
        raise ContourError(f"frames need (n, 3) first and second path derivatives, got {d1.shape} and {d2.shape}")
    if not (np.isfinite(d1).all() and np.isfinite(d2).all()):
        raise ContourError("frames: the path derivatives are not finite")
    speed = np.linalg.norm(d1, axis=1)
    if np.any(speed <= 0):
        i = int(np.flatnonzero(speed <= 0)[0])
        raise ContourError(f"frames: sample {i}: zero first derivative, the tangent is undefined")
    return d1, d2


def _transport(n_prev: np.ndarray, t: np.ndarray) -> np.ndarray:
    """n_prev carried to the plane normal to unit t (parallel transport over one sample)."""
    v = n_prev - np.dot(n_prev, t) * t
    norm = np.linalg.norm(v)
    if norm < 1e-6:  # the tangent turned onto the old normal (not on a sampled smooth path)
        return _any_normal(t)
    return v / norm


def _any_normal(t: np.ndarray) -> np.ndarray:
    """The machine axis least aligned with unit t, made normal to it."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(t)))] = 1.0
    return _unit(e - np.dot(e, t) * t)


def trihedron_from_derivatives(first, second, *, kappa_min_1_mm: float = KAPPA_MIN_1_MM
                               ) -> tuple[np.ndarray, np.ndarray]:
    """Moving trihedra (eq. 86) from (n, 3) first and second path derivatives (any parameter).

    Returns (frames (n, 3, 3) with columns t', n', b'; straight (n,) bool). Straight stretches
    (curvature < ``kappa_min_1_mm``) follow the parallel-transport rule of the module docstring.
    """
    d1, d2 = _check_derivatives(first, second)
    t = _unit(d1)
    speed = np.linalg.norm(d1, axis=1)
    kappa = np.linalg.norm(np.cross(d1, d2), axis=1) / speed ** 3
    straight = kappa < kappa_min_1_mm
    perp = d2 - t * np.sum(d2 * t, axis=1, keepdims=True)
    n = np.empty_like(t)
    ok = ~straight
    n[ok] = _unit(perp[ok])
    if straight.any():
        defined = np.flatnonzero(ok)
        if defined.size == 0:
            n[0] = _any_normal(t[0])
            first_defined = 0
        else:
            first_defined = int(defined[0])
        for k in range(first_defined - 1, -1, -1):  # backwards before the first defined normal
            n[k] = _transport(n[k + 1], t[k])
        for k in range(first_defined + 1, len(t)):
            if straight[k]:
                n[k] = _transport(n[k - 1], t[k])
    b = np.cross(t, n)
    return np.stack([t, n, b], axis=2), straight


def trihedron(path, path_param, *, kappa_min_1_mm: float = KAPPA_MIN_1_MM) -> tuple[np.ndarray, np.ndarray]:
    """Moving trihedra (eq. 86) of a 3-axis ``path`` (`QuinticPath`) at parameters ``path_param`` (mm).

    Returns (frames (n, 3, 3), straight (n,) bool); see `trihedron_from_derivatives`.
    """
    if getattr(path, "n_axes", None) != 3:
        raise ContourError("frames in R^3 need a path of 3 axes (x_mm, y_mm, z_mm), got "
                           f"{getattr(path, 'n_axes', '?')}")
    s = np.asarray(path_param, dtype=float)
    return trihedron_from_derivatives(path.derivative(s, 1), path.derivative(s, 2), kappa_min_1_mm=kappa_min_1_mm)


def angle_coefficients(previous: np.ndarray, candidate: np.ndarray) -> tuple[float, float]:
    """(k1, k2) of eq. 99 between the previous optimised frame and the next trihedron (3x3 each).

    k1 = b_{k-1}.n'_k - b'_k.n_{k-1}, k2 = b_{k-1}.b'_k + n'_k.n_{k-1}.
    """
    n0, b0 = previous[:, 1], previous[:, 2]
    n1, b1 = candidate[:, 1], candidate[:, 2]
    return float(b0 @ n1 - b1 @ n0), float(b0 @ b1 + n1 @ n0)


def eq99_cost(theta_rad, k1: float, k2: float):
    """The frame cost of eq. 99, g(theta) = 4 + 2 k1 sin(theta) - 2 k2 cos(theta), -."""
    th = np.asarray(theta_rad, dtype=float)
    return 4.0 + 2.0 * k1 * np.sin(th) - 2.0 * k2 * np.cos(th)


def optimal_angle(k1: float, k2: float) -> float:
    """Eq. 101's theta = atan(-k1 / k2) on the branch where g'' > 0 (the minimum): atan2(-k1, k2), rad."""
    return float(np.arctan2(-k1, k2))


def rotate_about_tangent(frame: np.ndarray, theta_rad: float) -> np.ndarray:
    """``frame`` (3x3, columns t n b) rotated about t by theta (the sense of eq. 99, module docstring):
    n = cos n' + sin b', b = -sin n' + cos b'."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    t, n, b = frame[:, 0], frame[:, 1], frame[:, 2]
    return np.stack([t, c * n + s * b, -s * n + c * b], axis=1)


def eq98_cost(previous: np.ndarray, candidate: np.ndarray, theta_rad: float) -> float:
    """Eq. 98 written out: |n_k(theta) - n_{k-1}|^2 + |b_k(theta) - b_{k-1}|^2 for trihedron ``candidate``."""
    f = rotate_about_tangent(candidate, theta_rad)
    return float(np.sum((f[:, 1] - previous[:, 1]) ** 2) + np.sum((f[:, 2] - previous[:, 2]) ** 2))


def frame_cost(frames: np.ndarray) -> np.ndarray:
    """Eq. 96 per sample: g_k = |n_{k+1} - n_k|^2 + |b_{k+1} - b_k|^2 for k < n - 1, and 0 for the last."""
    f = np.asarray(frames, dtype=float)
    g = np.zeros(len(f))
    if len(f) > 1:
        dn = f[1:, :, 1] - f[:-1, :, 1]
        db = f[1:, :, 2] - f[:-1, :, 2]
        g[:-1] = np.sum(dn * dn, axis=1) + np.sum(db * db, axis=1)
    return g


def optimize_frames(trihedra: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The optimised frames of eq. 97-101 from the trihedra (n, 3, 3): (frames, theta_rad (n,)).

    F_1 = F'_1; F_k = F'_k rotated about t_k by theta_k = `optimal_angle` of (k1, k2) against F_{k-1}.
    """
    tri = np.asarray(trihedra, dtype=float)
    out = np.empty_like(tri)
    theta = np.zeros(len(tri))
    if len(tri) == 0:
        return out, theta
    out[0] = tri[0]
    for k in range(1, len(tri)):
        k1, k2 = angle_coefficients(out[k - 1], tri[k])
        theta[k] = optimal_angle(k1, k2) if (k1 or k2) else 0.0
        out[k] = rotate_about_tangent(tri[k], theta[k])
    return out, theta


def moving_frames(path, path_param, kind: str = "optimized", *, kappa_min_1_mm: float = KAPPA_MIN_1_MM
                  ) -> MovingFrames:
    """The frames of ``kind`` ("trihedron" or "optimized") along ``path`` at ``path_param`` (mm).

    ``path_param`` is e.g. `feed.Reference.path_param` (one frame per control sample).
    """
    if kind not in FRAME_KINDS:
        raise ContourError(f"unknown frame {kind!r}; expected one of {', '.join(FRAME_KINDS)}")
    tri, straight = trihedron(path, path_param, kappa_min_1_mm=kappa_min_1_mm)
    if kind == "trihedron":
        frames, theta = tri, np.zeros(len(tri))
    else:
        frames, theta = optimize_frames(tri)
    return MovingFrames(kind=kind, frames=frames, theta_rad=theta, cost=frame_cost(frames), straight=straight)


def orthonormality_error(frames: np.ndarray) -> float:
    """max |F_k^T F_k - I| over the samples, and |det F_k - 1| (right-handed), -."""
    f = np.asarray(frames, dtype=float)
    gram = np.einsum("kji,kjl->kil", f, f) - np.eye(3)
    return float(max(np.max(np.abs(gram)), np.max(np.abs(np.linalg.det(f) - 1.0))))
