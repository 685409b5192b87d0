"""Moving frames in R^3 (dissertation eq. 86, 96-101): `mill_ident.contour.frames`."""

from __future__ import annotations

import numpy as np
import pytest

from mill_ident.contour import frames as fr
from mill_ident.contour import r3
from mill_ident.contour.feed import sample_reference
from mill_ident.contour.path import quintic_path
from mill_ident.errors import ContourError


def _random_frame(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 2] *= -1
    return q


def _neighbour(frame, rng, tangent_turn=0.05) -> np.ndarray:
    """A trihedron whose tangent is near ``frame``'s, rotated about it by a random angle."""
    t = frame[:, 0] + tangent_turn * rng.normal(size=3)
    t /= np.linalg.norm(t)
    n = rng.normal(size=3)
    n -= n @ t * t
    n /= np.linalg.norm(n)
    return np.stack([t, n, np.cross(t, n)], axis=1)


@pytest.fixture(scope="module")
def dogbone_reference():
    path = r3.dogbone_3d()
    return path, sample_reference(path, r3.FEED_R3_MM_S, 5e-4)


def test_eq101_angle_is_the_brute_force_minimiser_of_eq99():
    rng = np.random.default_rng(7)
    grid = np.linspace(-np.pi, np.pi, 400_001)
    for _ in range(50):
        prev = _random_frame(rng)
        cand = _neighbour(prev, rng, tangent_turn=rng.uniform(0, 0.3))
        k1, k2 = fr.angle_coefficients(prev, cand)
        theta = fr.optimal_angle(k1, k2)
        g = fr.eq99_cost(grid, k1, k2)
        brute = grid[np.argmin(g)]
        gap = np.angle(np.exp(1j * (theta - brute)))
        assert abs(gap) < 2e-5
        assert fr.eq99_cost(theta, k1, k2) <= g.min() + 1e-12
        # the second-derivative condition: g'' > 0 at the chosen root; the other root of eq. 101 is the maximum
        assert -2 * k1 * np.sin(theta) + 2 * k2 * np.cos(theta) > 0
        other = theta + np.pi
        assert fr.eq99_cost(other, k1, k2) == pytest.approx(g.max(), abs=1e-9)


def test_eq99_is_eq98_written_out_in_the_rotation_sense_used():
    rng = np.random.default_rng(3)
    for _ in range(20):
        prev = _random_frame(rng)
        cand = _neighbour(prev, rng)
        k1, k2 = fr.angle_coefficients(prev, cand)
        for theta in rng.uniform(-np.pi, np.pi, 5):
            assert fr.eq98_cost(prev, cand, theta) == pytest.approx(float(fr.eq99_cost(theta, k1, k2)), abs=1e-12)
        # g at the optimum: 4 - 2 sqrt(k1^2 + k2^2)
        best = fr.eq98_cost(prev, cand, fr.optimal_angle(k1, k2))
        assert best == pytest.approx(4 - 2 * np.hypot(k1, k2), abs=1e-12)


def test_eq97_as_printed_expands_with_the_other_sign_of_k1():
    """F'_2 T_2 with eq. 97's T_2: eq. 98 = 4 - 2 k1 sin - 2 k2 cos (docs/contour.md, 'Sense of the rotation')."""
    rng = np.random.default_rng(5)
    prev = _random_frame(rng)
    cand = _neighbour(prev, rng)
    k1, k2 = fr.angle_coefficients(prev, cand)
    theta = 0.7
    c, s = np.cos(theta), np.sin(theta)
    printed = cand @ np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
    g = np.sum((printed[:, 1] - prev[:, 1]) ** 2) + np.sum((printed[:, 2] - prev[:, 2]) ** 2)
    assert g == pytest.approx(4 - 2 * k1 * s - 2 * k2 * c, abs=1e-12)
    assert abs(k1) > 1e-3 and g != pytest.approx(float(fr.eq99_cost(theta, k1, k2)), abs=1e-6)


@pytest.mark.parametrize("kind", fr.FRAME_KINDS)
def test_frames_orthonormal_and_right_handed(dogbone_reference, kind):
    path, ref = dogbone_reference
    mf = fr.moving_frames(path, ref.path_param, kind)
    assert mf.frames.shape == (ref.n_samples, 3, 3)
    assert np.isfinite(mf.frames).all()
    assert fr.orthonormality_error(mf.frames) < 1e-12
    # the tangent is the path's, whatever the frame
    np.testing.assert_allclose(mf.tangent, path.tangent(ref.path_param), atol=1e-12)


def test_dogbone_3d_trihedron_flips_and_optimized_frame_is_smooth(dogbone_reference):
    path, ref = dogbone_reference
    tri = fr.moving_frames(path, ref.path_param, "trihedron")
    opt = fr.moving_frames(path, ref.path_param, "optimized")
    assert tri.cost_max >= 1.0  # dissertation fig. 47: 6.5
    assert opt.cost_max <= 1e-3  # dissertation: < 4e-4
    assert tri.cost_max == pytest.approx(7.01, abs=0.01)
    assert opt.cost_max < 1e-5
    # figure 46: the trihedron is rotated by as much as ~pi against the optimised frame
    assert np.max(np.abs(opt.theta_rad)) > 3.0
    np.testing.assert_allclose(fr.frame_cost(opt.frames), opt.cost)


def test_planar_convex_curve_optimized_equals_trihedron():
    # an ellipse in a tilted plane: no inflection, zero torsion
    s = 2 * np.pi * np.arange(40) / 40
    local = np.c_[6 * np.cos(s), 3 * np.sin(s), np.zeros_like(s)]
    rot, _ = np.linalg.qr(np.array([[1.0, 0.2, 0.5], [0.1, 1.0, -0.3], [0.4, 0.2, 1.0]]))
    path = quintic_path(local @ rot.T, closed=True)
    ref = sample_reference(path, 20.0, 5e-4)
    tri = fr.moving_frames(path, ref.path_param, "trihedron")
    opt = fr.moving_frames(path, ref.path_param, "optimized")
    np.testing.assert_allclose(opt.frames, tri.frames, atol=1e-12)
    assert np.max(np.abs(opt.theta_rad)) < 1e-12
    # the binormal is the plane's normal
    normal = rot[:, 2]
    assert np.max(np.abs(np.abs(tri.binormal @ normal) - 1)) < 1e-12


def test_planar_curve_with_inflections_optimized_is_trihedron_up_to_the_flip():
    path = quintic_path(np.c_[r3.dogbone_3d_knots()[:, :2], np.zeros(48)], closed=True)
    ref = sample_reference(path, 20.0, 5e-4)
    tri = fr.moving_frames(path, ref.path_param, "trihedron")
    opt = fr.moving_frames(path, ref.path_param, "optimized")
    assert tri.cost_max > 7.9  # the principal normal flips by pi at each inflection
    assert opt.cost_max < 1e-4
    sign = np.sum(opt.normal * tri.normal, axis=1)
    assert np.max(np.abs(np.abs(sign) - 1)) < 1e-12  # n = +-n', b = +-b'
    assert np.max(np.abs(np.abs(opt.binormal[:, 2]) - 1)) < 1e-12
    assert np.all(np.sign(opt.binormal[:, 2]) == np.sign(opt.binormal[0, 2]))  # never flips


def test_straight_stretch_parallel_transport_no_nan():
    # a curve, a straight stretch of 6 collinear knots (exactly straight segments), a curve
    knots = np.array([[-3.0, 2.0, 1.0], [-2.0, 0.5, 0.5], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0],
                      [2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [4.0, 0.0, 0.0], [5.0, 0.4, -0.6], [6.0, 1.5, -1.0]])
    path = quintic_path(knots, closed=False)
    ref = sample_reference(path, 10.0, 5e-4)
    for kind in fr.FRAME_KINDS:
        mf = fr.moving_frames(path, ref.path_param, kind)
        assert np.isfinite(mf.frames).all() and np.isfinite(mf.cost).all()
        assert fr.orthonormality_error(mf.frames) < 1e-12
        assert mf.straight.any() and not mf.straight.all()
        k = np.flatnonzero(mf.straight[1:] & mf.straight[:-1]) + 1
        # transported: on the straight line the tangent is constant, so the normal does not move
        np.testing.assert_allclose(mf.normal[k], mf.normal[k - 1], atol=1e-12)
    # a straight line throughout: any normal of the tangent, never NaN
    line = quintic_path(np.c_[np.arange(6.0), 2 * np.arange(6.0), -np.arange(6.0)], closed=False)
    ref = sample_reference(line, 10.0, 5e-4)
    mf = fr.moving_frames(line, ref.path_param, "optimized")
    assert mf.straight.all() and np.isfinite(mf.frames).all() and mf.cost_max == pytest.approx(0.0, abs=1e-24)
    assert fr.orthonormality_error(mf.frames) < 1e-12


def test_trihedron_from_zero_second_derivative():
    d1 = np.tile([1.0, 1.0, 0.0], (5, 1))
    frames, straight = fr.trihedron_from_derivatives(d1, np.zeros((5, 3)))
    assert straight.all() and np.isfinite(frames).all()
    assert fr.orthonormality_error(frames) < 1e-12


def test_bad_frame_inputs():
    with pytest.raises(ContourError, match="unknown frame"):
        fr.moving_frames(r3.dogbone_3d(), np.zeros(3), "frenet")
    with pytest.raises(ContourError, match="3 axes"):
        fr.moving_frames(quintic_path(np.c_[np.arange(5.0), np.arange(5.0) ** 2], closed=False), np.zeros(3))
    with pytest.raises(ContourError, match="zero first derivative"):
        fr.trihedron_from_derivatives(np.zeros((2, 3)), np.zeros((2, 3)))


@pytest.mark.parametrize("rows, match", [
    ("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,1,1\n", "at least 4"),
    ("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,0,0\n1,1,1\n0,1,2\n", "row 4: knot repeats"),
])
def test_r3_path_knot_errors(tmp_path, rows, match):
    f = tmp_path / "knots.csv"
    f.write_text(rows)
    with pytest.raises(ContourError, match=match):
        r3.path_3d(str(f))
    with pytest.raises(ContourError, match="at least 4|repeats"):
        quintic_path(np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 1], [0, 0, 2.0]]), closed=False)
