"""Contours in R^3 (dissertation ch. 4): the 3-D dog-bone, user x,y,z paths, and the contour-error
estimates in a moving frame -- the linear task-frame estimate (eq. 103) and the substitute
error |PQ| (ch. 4.3).

**The 3-D dog-bone (ch. 4.6.1, figures 45-46).** "Slightly modified from a plane dog bone
contour by altering the z coordinate of each control point": the 48 knots of the planar
``dogbone`` (`shapes`) with z_i = A sin(2 pi i / 48), A = `DOGBONE_3D_Z_AMPLITUDE_MM` = 0.5 mm,
rounded to 1 um. Where the planar outline is nearly straight (the bar) or inflects (the
fillets), its in-plane curvature passes through zero while the small z bending does not: the
principal normal swings between the plane and the z direction within a few hundredths of a mm,
i.e. the torsion is large, and the moving trihedron turns by up to pi within one or two control
samples (frame cost of eq. 96 up to 7.0 at 20 mm/s and 0.5 ms, 32 samples above 1, the first at
0.0895 s); the optimised frame's cost stays below 5e-6 (`frames`).

**Estimates** (frame F = [t n b], columns, machine coordinates; D the reference point, Q the
actual position, E = D - Q, eq. 87):

* `linear_estimate` (eq. 103): e = F^T E = (e_t, e_n, e_b). The plane through Q normal to t
  meets the tangent line at N = D - e_t t; QN = e_n n + e_b b is the linear (task-frame)
  normal error, |QN| = sqrt(e_n^2 + e_b^2) its size.
* `substitute_estimate` (ch. 4.3, eq. 104-108): P is where the path crosses that plane. Its time
  parameter solves r_t(t) = t . (R(t) - D) = -e_t (eq. 105, the plane is e_t behind D along t;
  the text prints +e_t with its sign of e_t); with the first-order Taylor expansion (eq. 106) and
  the frame held still (eq. 107), r_t(t) = (t . R'(t_D)) (t - t_D) = V (t - t_D), V the commanded
  feedrate at D, so t_hat = t_D - e_t / V. P_hat = R(t_hat) is the reference trajectory at
  t_hat (cubic Hermite through the neighbouring reference samples' positions and velocities);
  eps = (e_t, n . (P_hat - Q), b . (P_hat - Q)) (eq. 108, PQ taken from Q to P so that eps = e
  when P = N) and |PQ| = sqrt(eps_n^2 + eps_b^2). Where V < `V_MIN_MM_S` (at rest) P_hat = D,
  i.e. eps = e. Only the local frame, the commanded feedrate and the reference itself are used:
  no curvature and no torsion.

The numba loop of `r3_simulate` computes the same estimates inline at every sample; these numpy
functions are its slow twins (the tests compare them).
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from mill_ident.contour import shapes
from mill_ident.contour.path import QuinticPath, quintic_path
from mill_ident.errors import ContourError

#: z amplitude of the 3-D dog-bone's knots, mm.
DOGBONE_3D_Z_AMPLITUDE_MM = 0.5
#: Below this commanded feedrate, mm/s, the substitute estimate falls back to the linear one.
V_MIN_MM_S = 1e-3
#: Built-in R^3 paths.
BUILTIN_PATHS_3D = ("dogbone3d",)
#: The feed of ch. 4.6.1, mm/s.
FEED_R3_MM_S = 20.0


def dogbone_3d_knots(z_amplitude_mm: float = DOGBONE_3D_Z_AMPLITUDE_MM) -> np.ndarray:
    """(48, 3) knots of the 3-D dog-bone, mm: the planar dog-bone's x, y and z_i = A sin(2 pi i / n)."""
    ref = resources.files("mill_ident.contour") / "data" / "dogbone.csv"
    with resources.as_file(ref) as file:
        planar = shapes.path_from_csv(file, closed=True).knots_mm
    n = len(planar)
    z = np.round(float(z_amplitude_mm) * np.sin(2 * np.pi * np.arange(n) / n), 3)
    return np.c_[planar, z]


def dogbone_3d(z_amplitude_mm: float = DOGBONE_3D_Z_AMPLITUDE_MM) -> QuinticPath:
    """The 3-D dog-bone of ch. 4.6.1 (module docstring): closed, clockwise seen from +z, 149.6 mm."""
    return quintic_path(dogbone_3d_knots(z_amplitude_mm), closed=True)


def path_3d(name: str) -> QuinticPath:
    """A 3-axis path: the built-in "dogbone3d" or a CSV file of x_mm,y_mm,z_mm knots (`shapes.path_from_csv`).

    Raises ContourError for an unknown name, a file of 2 columns, fewer than 4 knots or a repeated
    knot (the message names the file and row).
    """
    key = str(name).strip()
    if key.lower().replace("-", "").replace("_", "") == "dogbone3d":
        return dogbone_3d()
    if not key.lower().endswith(".csv"):
        raise ContourError(f"unknown R^3 path {name!r}: expected {', '.join(BUILTIN_PATHS_3D)} or a CSV file of "
                           "x_mm,y_mm,z_mm knots")
    path = shapes.path_from_csv(key)
    if path.n_axes != 3:
        raise ContourError(f"{key}: the R^3 suite needs x_mm,y_mm,z_mm knots, the file has 2 columns")
    return path


def _frames_and_points(frames, reference_mm, actual_mm):
    f = np.asarray(frames, dtype=float)
    d = np.asarray(reference_mm, dtype=float)
    q = np.asarray(actual_mm, dtype=float)
    if f.ndim != 3 or f.shape[1:] != (3, 3) or d.shape != (len(f), 3) or q.shape != d.shape:
        raise ContourError(f"estimates need frames (n, 3, 3) and points (n, 3), got {f.shape}, {d.shape}, {q.shape}")
    return f, d, q


def linear_estimate(frames, reference_mm, actual_mm) -> np.ndarray:
    """Eq. 103: (n, 3) frame components (e_t, e_n, e_b) of E = D - Q, mm."""
    f, d, q = _frames_and_points(frames, reference_mm, actual_mm)
    return np.einsum("kji,kj->ki", f, d - q)


def hermite_reference(position_mm, velocity_mm_s, sample_time_s: float, time_index) -> np.ndarray:
    """The reference at fractional sample indices ``time_index`` (clamped to [0, n - 1]), mm:
    cubic Hermite through the neighbouring samples' positions and velocities."""
    p = np.asarray(position_mm, dtype=float)
    v = np.asarray(velocity_mm_s, dtype=float)
    n = len(p)
    tau = np.clip(np.asarray(time_index, dtype=float), 0.0, n - 1.0)
    j = np.minimum(np.floor(tau).astype(int), n - 2)
    s = (tau - j)[:, None]
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    return h00 * p[j] + h10 * sample_time_s * v[j] + h01 * p[j + 1] + h11 * sample_time_s * v[j + 1]


def arc_index(arc_mm, target_mm) -> np.ndarray:
    """Fractional sample index where the non-decreasing arc length ``arc_mm`` reaches ``target_mm``
    (linear within a sample; clamped to [0, n - 1]; on a plateau, its last sample)."""
    arc = np.asarray(arc_mm, dtype=float)
    t = np.asarray(target_mm, dtype=float)
    n = len(arc)
    lo = np.clip(np.searchsorted(arc, t, side="right") - 1, 0, n - 2)
    hi = lo + 1
    frac = np.where(arc[hi] > arc[lo], (t - arc[lo]) / np.where(arc[hi] > arc[lo], arc[hi] - arc[lo], 1.0), 0.0)
    tau = lo + frac
    return np.where(t <= arc[0], 0.0, np.where(t >= arc[-1], n - 1.0, tau))


def substitute_estimate(frames, reference, actual_mm) -> np.ndarray:
    """Ch. 4.3: (n, 3) substitute error (e_t, eps_n, eps_b), mm, of the actual positions (n, 3).

    ``reference`` a `feed.Reference` with (n, 3) position and velocity; sample k of ``actual_mm``
    belongs to reference sample k. See the module docstring.
    """
    f, d, q = _frames_and_points(frames, reference.position_mm, actual_mm)
    e = np.einsum("kji,kj->ki", f, d - q)
    speed = np.asarray(reference.speed_mm_s if reference.speed_mm_s is not None
                       else np.linalg.norm(reference.velocity_mm_s, axis=1), dtype=float)
    arc = np.asarray(reference.arc_mm, dtype=float)
    dt = float(reference.sample_time_s)
    moving = speed >= V_MIN_MM_S
    p_hat = hermite_reference(reference.position_mm, reference.velocity_mm_s, dt, arc_index(arc, arc - e[:, 0]))
    p_hat = np.where(moving[:, None], p_hat, d)
    rel = p_hat - q
    return np.c_[e[:, 0], np.sum(f[:, :, 1] * rel, axis=1), np.sum(f[:, :, 2] * rel, axis=1)]


def normal_size(estimate) -> np.ndarray:
    """|QN| (linear) or |PQ| (substitute) from (n, 3) estimates: sqrt(e_n^2 + e_b^2), mm."""
    e = np.asarray(estimate, dtype=float)
    return np.hypot(e[:, 1], e[:, 2])
