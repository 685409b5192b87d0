"""Contour error: exact (eq. 9), tangent (eq. 5-6, 63), circular (eq. 7) and osculating estimates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mill_ident.contour import error, feed, shapes
from mill_ident.contour.path import Circle, quintic_path
from mill_ident.errors import ContourError

# eq. 8, printed descending (A = u^5 ... F = u^0); our routines take ascending coefficients.
EQ8_X = [-0.0040146, -0.0027863, 0.00740748, 0.05596339, 0.87860363, 1.32000000]
EQ8_Y = [0.031059, -0.10998, 0.152731, 0.146529, -0.57768, -8.16000]
EQ8_U = (0.0268, 1.0370)
EQ8_D = np.array([1.938, -8.454])
EQ8_Q = np.array([1.831, -8.370])


def test_dissertation_example_eq8_to_11():
    """Eq. 8-11 recomputed from the printed, rounded coefficients.

    The text prints 0.0468 (eq. 10, exact) and 0.0517 (eq. 11, tangent line). From the printed
    coefficients and points the exact error is 0.047155 mm (closest point at u = 0.54370) and the
    tangent-line estimate 0.051155 mm: 0.36 um and 0.55 um from the printed values. D lies
    0.185 um off the printed curve (nearest at u = 0.67318); the tangent is taken there. The
    printed D and Q are rounded to 1 um, which alone can move the exact error by up to 0.7 um and the
    tangent estimate by up to 1.4 um.
    """
    coef = np.c_[EQ8_X[::-1], EQ8_Y[::-1]]
    exact, u_star = error.segment_closest_point(coef, *EQ8_U, EQ8_Q)
    assert exact == pytest.approx(0.047155, abs=1e-6)
    assert u_star == pytest.approx(0.54370, abs=1e-5)
    d_off, u_d = error.segment_closest_point(coef, *EQ8_U, EQ8_D)
    assert d_off == pytest.approx(1.853e-4, abs=1e-6)
    assert u_d == pytest.approx(0.67318, abs=1e-5)
    tangent = np.array([np.polyval(np.polyder(EQ8_X), u_d), np.polyval(np.polyder(EQ8_Y), u_d)])
    est = error.contour_error_tangent(EQ8_D[None], EQ8_Q[None], tangent[None])[0]
    assert abs(est) == pytest.approx(0.051155, abs=1e-6)
    assert est < 0          # Q lies left of the direction of increasing u
    # the printed values, for the record
    assert abs(exact - 0.0468) < 4e-4 and abs(abs(est) - 0.0517) < 6e-4
    # the compiled kernel on the same segment (u shifted to start at 0)
    shift = np.polynomial.polynomial.Polynomial(coef[:, 0])
    cx = shift(np.polynomial.polynomial.Polynomial([EQ8_U[0], 1.0])).coef
    cy = np.polynomial.polynomial.Polynomial(coef[:, 1])(np.polynomial.polynomial.Polynomial([EQ8_U[0], 1.0])).coef
    from mill_ident.contour._contour_kernels import closest_on_candidates
    d2, seg, u = closest_on_candidates(np.c_[cx, cy][None].copy(), np.array([EQ8_U[1] - EQ8_U[0]]),
                                       EQ8_Q[None].copy(), np.zeros((1, 1), dtype=np.int64), 16)
    assert np.sqrt(d2[0]) == pytest.approx(exact, rel=1e-12)
    assert u[0] + EQ8_U[0] == pytest.approx(u_star, abs=1e-10)


def _near_points(path, n, offset_mm, seed):
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, path.param_length_mm, n)
    off = rng.uniform(-offset_mm, offset_mm, n)
    t = path.tangent(s)
    normal = np.c_[-t[:, 1], t[:, 0]]
    return s, off, path.position(s) + off[:, None] * normal


@pytest.mark.parametrize("name", ["guitar", "dogbone", "circle"])
def test_exact_known_offsets_and_reference_twin(name):
    """Q = P(s) + off n(s) (n the left normal) is at signed error -off when |off| is well inside the
    radius of curvature; the kernel agrees with the numpy.polynomial twin to rounding."""
    p = shapes.builtin_path(name)
    max_off = 0.2 if name != "circle" else 0.05
    s, off, pts = _near_points(p, 4000, max_off, seed=1)
    cp = error.closest_points(p, pts)
    np.testing.assert_allclose(cp.signed_mm, -off, atol=1e-10)
    np.testing.assert_allclose(cp.distance_mm, np.abs(off), atol=1e-10)
    ds = np.abs(np.mod(cp.param - s + p.param_length_mm / 2, p.param_length_mm) - p.param_length_mm / 2)
    assert ds.max() < 1e-6
    sel = slice(0, 60)
    np.testing.assert_allclose(error.contour_error_exact_reference(p, pts[sel]), cp.signed_mm[sel], atol=1e-12)
    # a hint is optional: a good one, none, or a wrong one give the same answer
    np.testing.assert_array_equal(error.contour_error_exact(p, pts, hint_param=s), cp.signed_mm)
    bad_hint = np.mod(s + p.param_length_mm / 2, p.param_length_mm)
    np.testing.assert_allclose(error.contour_error_exact(p, pts, hint_param=bad_hint), cp.signed_mm, atol=1e-15)


def _brute_force(path, pts, n_per_segment=4000):
    u = np.linspace(0, 1, n_per_segment)
    s = (path.breaks_mm[:-1, None] + path.chord_mm[:, None] * u[None, :]).ravel()
    dense = path.position(s)
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(dense).query(pts)
    spacing = np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1))
    return dist, spacing


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(5, 24), closed=st.booleans(), scale=st.floats(0.5, 5.0))
def test_exact_against_dense_sampling(seed, n, closed, scale):
    """Random star-shaped paths, random points up to 1 mm off: never above the dense sampling's minimum,
    never below it by more than its sampling resolution allows."""
    rng = np.random.default_rng(seed)
    th = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * (2 * np.pi if closed else 1.5 * np.pi) / n
    r = 10 * scale * (1 + 0.2 * np.sin(2 * th + rng.uniform(0, 6)) + 0.1 * np.cos(3 * th + rng.uniform(0, 6)))
    p = quintic_path(np.c_[r * np.cos(th), r * np.sin(th)], closed=closed)
    s = rng.uniform(0, p.param_length_mm, 300)
    pts = p.position(s) + rng.normal(scale=0.5, size=(300, 2))
    exact = error.contour_error_exact(p, pts, signed=False)
    brute, h = _brute_force(p, pts)
    kappa = np.abs(p.curvature(np.linspace(0, p.param_length_mm, 20_000))).max()
    assert np.all(exact <= brute + 1e-12)
    # the nearest sample is at most h/2 along the path from the foot point, where the path has
    # bent away from Q by at most kappa (h/2)^2 / 2
    slack = np.sqrt(exact ** 2 + (h / 2) ** 2 * (1 + kappa * exact) * 1.1) - exact
    assert np.all(brute - exact <= slack + 1e-12)


def test_exact_3d_unsigned():
    th = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    p = quintic_path(np.c_[15 * np.cos(th), 10 * np.sin(th), 2 * np.sin(2 * th)], closed=True)
    rng = np.random.default_rng(4)
    pts = p.position(rng.uniform(0, p.param_length_mm, 500)) + rng.normal(scale=0.3, size=(500, 3))
    exact = error.contour_error_exact(p, pts)
    brute, h = _brute_force(p, pts)
    assert np.all(exact >= 0) and np.all(exact <= brute + 1e-12) and np.all(brute - exact <= h)
    np.testing.assert_allclose(error.contour_error_exact_reference(p, pts[:40]), exact[:40], atol=1e-12)


def test_exact_on_circles():
    """Analytic circle: signed error R - |Q - c| (eq. 84) on the clockwise circle of eq. 85; the spline
    circle gives | |Q - c| - R | to its 0.5 nm approximation."""
    rng = np.random.default_rng(2)
    pts = rng.uniform(-3, 3, (2000, 2)) + [0, -2]
    rho = np.linalg.norm(pts - [0, -2], axis=1)
    c = shapes.circle()
    np.testing.assert_allclose(error.contour_error_exact(c, pts), 2 - rho, atol=1e-14)
    ccw = Circle(center_mm=(0, -2), radius_mm=2, clockwise=False)
    np.testing.assert_allclose(error.contour_error_exact(ccw, pts), rho - 2, atol=1e-14)
    near = pts[np.abs(rho - 2) < 0.5]
    rho_near = np.linalg.norm(near - [0, -2], axis=1)
    spline = shapes.builtin_path("circle")
    np.testing.assert_allclose(error.contour_error_exact(spline, near, signed=False), np.abs(rho_near - 2), atol=1e-6)
    np.testing.assert_allclose(error.contour_error_exact(spline, near), 2 - rho_near, atol=1e-6)


def test_estimates_on_a_circle():
    """Tangent (eq. 5-6, 63): error O(|E|^2); circular (eq. 7): = (R^2 - rho^2)/(2R), error -eps^2/(2R);
    osculating circle: exact."""
    ref = shapes.circle_reference(1e-3, duration_s=1 / 3)
    rng = np.random.default_rng(3)
    direction = rng.normal(size=ref.position_mm.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    worst = {}
    for h in (1e-1, 1e-2, 1e-3):
        q = ref.position_mm - h * direction
        exact = error.contour_error_exact(ref.path, q)
        rho = np.linalg.norm(q - [0, -2], axis=1)
        tan = error.contour_error_tangent(ref.position_mm, q, ref.velocity_mm_s)
        circ = error.contour_error_circular(ref.position_mm, q, ref.tangent, ref.curvature_1_mm)
        osc = error.contour_error_osculating(ref.position_mm, q, ref.tangent, ref.curvature_1_mm)
        np.testing.assert_allclose(circ, (4 - rho ** 2) / 4, atol=1e-15)
        np.testing.assert_allclose(circ - exact, -exact ** 2 / 4, atol=1e-15)
        np.testing.assert_allclose(osc, exact, atol=1e-14)
        worst[h] = (np.abs(tan - exact).max(), np.abs(circ - exact).max())
    for big, small in ((1e-1, 1e-2), (1e-2, 1e-3)):
        assert worst[small][0] < 0.02 * worst[big][0]       # second order: 1/100 per decade
        assert worst[small][1] < 0.02 * worst[big][1]
    assert worst[1e-3][0] < 0.3e-6 and worst[1e-3][1] < 0.3e-6   # |E| = 1 um: both within 0.3 nm
    # the tangent error is (t . E)^2 / (2R) to leading order: it vanishes for normal errors only
    q = ref.position_mm - 0.01 * np.c_[-ref.tangent[:, 1], ref.tangent[:, 0]]
    tan = error.contour_error_tangent(ref.position_mm, q, ref.tangent)
    np.testing.assert_allclose(tan, error.contour_error_exact(ref.path, q), atol=1e-15)


def test_estimates_converge_on_a_spline():
    p = shapes.builtin_path("guitar")
    ref = feed.sample_reference(p, 20.0, 1e-3)
    rng = np.random.default_rng(5)
    k = rng.choice(np.arange(100, ref.n_samples - 100), 400, replace=False)
    d = ref.position_mm[k]
    direction = rng.normal(size=d.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    errs = {}
    for h in (0.1, 0.01, 0.001):
        q = d - h * direction
        exact = error.contour_error_exact(p, q, hint_param=ref.path_param[k])
        tan = error.contour_error_tangent(d, q, ref.tangent[k])
        circ = error.contour_error_circular(d, q, ref.tangent[k], ref.curvature_1_mm[k])
        osc = error.contour_error_osculating(d, q, ref.tangent[k], ref.curvature_1_mm[k])
        errs[h] = [np.abs(x - exact).max() for x in (tan, circ, osc)]
    for i, order in enumerate((2, 2, 3)):
        rate = np.log10(errs[0.01][i] / errs[0.001][i])
        assert rate > order - 0.3, (i, errs)
    assert errs[0.01][2] < 0.05 * errs[0.01][0]          # osculating is much better than tangent


def test_task_frame_eq62_63():
    ref = shapes.circle_reference(1e-3, duration_s=0.1)
    tf = error.task_frame(ref.velocity_mm_s)
    np.testing.assert_allclose(np.einsum("kij,klj->kil", tf, tf), np.broadcast_to(np.eye(2), tf.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(tf), 1.0, atol=1e-14)
    e = np.random.default_rng(0).normal(size=ref.position_mm.shape) * 1e-3
    eps = error.tracking_error_task_frame(ref.velocity_mm_s, e)
    np.testing.assert_allclose(eps[:, 1], error.contour_error_tangent(ref.position_mm, ref.position_mm - e,
                                                                       ref.velocity_mm_s), atol=1e-16)
    np.testing.assert_allclose(eps[:, 0], np.sum(e * ref.tangent, axis=1), atol=1e-16)
    # eq. 5 with the corrected eq. 6 (sin chi = V^Y / V_R, cos chi = V^X / V_R)
    v = ref.velocity_mm_s
    vr = np.linalg.norm(v, axis=1)
    eq5 = -(v[:, 1] / vr) * e[:, 0] + (v[:, 0] / vr) * e[:, 1]
    np.testing.assert_allclose(eps[:, 1], eq5, atol=1e-16)


def test_exact_large_batch():
    """10^5 points on the guitar: one vectorised call (timed in the report, not asserted here)."""
    p = shapes.builtin_path("guitar")
    s, off, pts = _near_points(p, 100_000, 0.05, seed=7)
    e = error.contour_error_exact(p, pts, hint_param=s)
    np.testing.assert_allclose(e, -off, atol=1e-10)


def test_bad_input():
    p = shapes.builtin_path("dogbone")
    with pytest.raises(ContourError, match=r"points_mm: expected an \(N, 2\) array"):
        error.contour_error_exact(p, np.zeros((5, 3)))
    with pytest.raises(ContourError, match="points_mm: row 1 is not finite"):
        error.contour_error_exact(p, [[0, 0], [np.nan, 0]])
    with pytest.raises(ContourError, match="hint_param: expected 2 finite"):
        error.contour_error_exact(p, [[0, 0], [1, 0]], hint_param=[0.0])
    with pytest.raises(ContourError, match="tangent: row 1 is zero"):
        error.contour_error_tangent([[0, 0], [1, 0]], [[0, 0], [1, 0]], [[1, 0], [0, 0]])
    with pytest.raises(ContourError, match="equal"):
        error.contour_error_tangent([[0, 0]], [[0, 0], [1, 0]], [[1, 0]])
    with pytest.raises(ContourError, match="2-axis"):
        error.contour_error_circular(np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3)), 0.1)
    with pytest.raises(ContourError, match="path: expected a QuinticPath or Circle"):
        error.contour_error_exact("guitar", [[0, 0]])
