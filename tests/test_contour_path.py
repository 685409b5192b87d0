"""Quintic paths (eq. 1-3), built-in shapes, CSV knots and feed scheduling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mill_ident.contour import feed, shapes
from mill_ident.contour.path import Circle, quintic_path
from mill_ident.errors import ContourError, MillIdentError


def _random_knots(seed: int, n: int, closed: bool, d: int = 2) -> np.ndarray:
    """A star-shaped closed curve (or an arc of one) with random harmonics, tens of mm."""
    rng = np.random.default_rng(seed)
    span = 2 * np.pi if closed else 1.5 * np.pi
    th = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * span / n     # uneven, but no near-duplicates
    r = 20 * (1 + 0.15 * np.sin(2 * th + rng.uniform(0, 6)) + 0.1 * np.cos(3 * th + rng.uniform(0, 6)))
    pts = np.c_[r * np.cos(th), r * np.sin(th)]
    if d == 3:
        pts = np.c_[pts, 3 * np.sin(th)]
    return pts


# --------------------------------------------------------------------------------------- spline
@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("d", [2, 3])
def test_spline_interpolates_knots_and_is_c2(closed, d):
    knots = _random_knots(3, 14, closed, d)
    p = quintic_path(knots, closed=closed)
    assert p.n_segments == (14 if closed else 13)
    # interpolates every knot exactly (to rounding)
    np.testing.assert_allclose(p.position(p.breaks_mm[:-1]), knots[: p.n_segments], atol=1e-12)
    np.testing.assert_allclose(p.position(p.breaks_mm[-1]), knots[0] if closed else knots[-1], atol=1e-12)
    # C2 at interior knots: segment i at u = l_i equals segment i+1 at u = 0, orders 0..2
    from mill_ident.contour.path import polyval_derivative
    left = np.arange(p.n_segments if closed else p.n_segments - 1)
    right = (left + 1) % p.n_segments
    for order in range(3):
        a = polyval_derivative(p.coefficients[left], p.chord_mm[left], order)
        b = polyval_derivative(p.coefficients[right], np.zeros(len(right)), order)
        np.testing.assert_allclose(a, b, atol=1e-11, err_msg=f"order {order}")
    # ... and the third derivative is not continuous (the check above can fail)
    a3 = polyval_derivative(p.coefficients[left], p.chord_mm[left], 3)
    b3 = polyval_derivative(p.coefficients[right], np.zeros(len(right)), 3)
    assert np.abs(a3 - b3).max() > 1e-6


def test_chord_length_parameterisation_and_knot_derivatives():
    knots = _random_knots(5, 10, True)
    p = quintic_path(knots, closed=True)
    chords = np.linalg.norm(np.roll(knots, -1, axis=0) - knots, axis=1)
    np.testing.assert_allclose(p.chord_mm, chords, rtol=1e-14)
    np.testing.assert_allclose(np.diff(p.breaks_mm), chords, rtol=1e-14)
    # eq. 1: the cubic through P_{i-2}, P_{i-1}, P_i, P_{i+1} in chord length from P_i
    for i in (0, 1, 4, 9):
        idx = np.arange(i - 2, i + 2) % 10
        u = np.r_[0, np.cumsum(np.linalg.norm(np.diff(knots[idx], axis=0), axis=1))]
        u -= u[2]
        for ax in range(2):
            c = np.polyfit(u, knots[idx, ax], 3)     # descending
            assert p.knot_first_derivative[i, ax] == pytest.approx(c[2], abs=1e-10)
            assert p.knot_second_derivative[i, ax] == pytest.approx(2 * c[1], abs=1e-10)
            assert p.derivative(p.breaks_mm[i], 1)[ax] == pytest.approx(c[2], abs=1e-10)
    # open path: the first knots use P_0..P_3
    q = quintic_path(knots, closed=False)
    u = np.r_[0, np.cumsum(np.linalg.norm(np.diff(knots[:4], axis=0), axis=1))]
    c = np.polyfit(u, knots[:4, 0], 3)
    assert q.knot_first_derivative[0, 0] == pytest.approx(c[2], abs=1e-10)


def test_arc_length_and_inversion():
    p = quintic_path(_random_knots(7, 16, True), closed=True)
    s = np.linspace(0, p.param_length_mm, 200_001)
    polyline = np.linalg.norm(np.diff(p.position(s), axis=0), axis=1).sum()
    assert p.length_mm == pytest.approx(polyline, rel=1e-9)
    assert p.length_mm > p.param_length_mm          # chords cut corners
    arcs = np.linspace(0, 2.5 * p.length_mm, 501)
    sp = p.arc_to_param(arcs)
    np.testing.assert_allclose(p.arc_length(sp), arcs, atol=1e-10)
    assert np.all(np.diff(sp) > 0)


def test_spline_circle_is_close_to_circle():
    p = shapes.builtin_path("circle")
    s = np.linspace(0, p.param_length_mm, 20_001)
    radius = np.linalg.norm(p.position(s) - [0, -2], axis=1)
    assert np.abs(radius - 2.0).max() < 1e-6                    # 0.001 um
    assert p.length_mm == pytest.approx(4 * np.pi, rel=1e-6)
    np.testing.assert_allclose(p.curvature(s), -0.5, rtol=2.5e-3)  # clockwise; eq. 1 fits: O(h^2)


@pytest.mark.parametrize("name, size_mm, min_radius_mm", [("guitar", (40.0, 62.0), 1.4), ("dogbone", (62.0, 18.2), 4.4)])
def test_builtin_shapes(name, size_mm, min_radius_mm):
    p = shapes.builtin_path(name)
    assert p.closed and p.n_axes == 2
    s = np.linspace(0, p.param_length_mm, 50_001)
    xy = p.position(s)
    np.testing.assert_allclose(np.ptp(xy, axis=0), size_mm, atol=0.1)
    kappa = p.curvature(s)
    assert 1 / np.abs(kappa).max() > min_radius_mm
    # clockwise: the turning adds up to -2 pi
    turning = np.sum(kappa[:-1] * np.diff(p.arc_length(s)))
    assert turning == pytest.approx(-2 * np.pi, abs=1e-3)
    # C2 across the closing knot
    for order in range(3):
        np.testing.assert_allclose(p.derivative(p.param_length_mm - 1e-9, order), p.derivative(0.0, order),
                                   atol=1e-6)
    # no two far-apart parts of the outline closer than 2 mm (not self-touching)
    from scipy.spatial import cKDTree
    pts = xy[::25]
    arc = p.arc_length(s[::25])
    pairs = np.array(sorted(cKDTree(pts).query_pairs(2.0)))
    gap = np.abs(arc[pairs[:, 0]] - arc[pairs[:, 1]])
    gap = np.minimum(gap, p.length_mm - gap)
    assert gap.max() < 2.0 * np.pi / 2


def test_builtin_unknown_name_lists_known():
    with pytest.raises(ContourError, match="unknown built-in path 'violin'.*circle, guitar, dogbone"):
        shapes.builtin_path("violin")
    assert shapes.builtin_path("dog-bone").n_segments == 48


# ---------------------------------------------------------------------------------- bad knots
@pytest.mark.parametrize("knots, closed, message", [
    ([[0, 0], [1, 0], [2, 1]], False, "at least 4 distinct knots"),
    ([[0, 0], [1, 0], [2, 1], [0, 0]], True, "at least 4 distinct knots, got 3"),
    ([[0, 0], [1, 0], [1, 0], [2, 1], [3, 3]], False, "knot 2: knot repeats the previous one"),
    ([[0, 0], [1, 0], [2, np.nan], [3, 3]], False, "knot 2: non-finite"),
    ([[0, 0, 0, 0]] * 5, False, "shape"),
    ([[0, 0], [1, 0], [2, 1], [3, 3], [1e-12, 0]], True, "repeats the first"),
])
def test_bad_knots(knots, closed, message):
    with pytest.raises(ContourError, match=message):
        quintic_path(knots, closed=closed)
    assert issubclass(ContourError, MillIdentError)


def test_csv_roundtrip_and_errors(tmp_path):
    good = tmp_path / "k.csv"
    knots = _random_knots(2, 8, True)
    good.write_text("x_mm, y_mm\n# a comment\n" + "\n".join(f"{x},{y}" for x, y in knots)
                    + f"\n{knots[0, 0]},{knots[0, 1]}\n")
    p = shapes.path_from_csv(good)
    assert p.closed and p.n_segments == 8
    np.testing.assert_allclose(p.knots, knots)
    open_file = tmp_path / "open.csv"
    open_file.write_text("x_mm,y_mm,z_mm\n0,0,0\n1,0,0.5\n2,1,1\n3,3,1\n")
    q = shapes.path_from_csv(open_file)
    assert not q.closed and q.n_axes == 3 and q.n_segments == 3

    cases = {
        "0,0\n1,0\n2,1\n3,3\n": "bad.csv: row 1: expected the header 'x_mm,y_mm'",
        "x_mm,y_mm\n0,0\n1,abc\n2,1\n3,3\n": r"bad.csv: row 3, column 'y_mm': expected a number in mm, got 'abc'",
        "x_mm,y_mm\n0,0\n1,0\n1,0\n2,1\n3,3\n": "bad.csv: row 4: knot repeats the previous one",
        "x_mm,y_mm\n0,0\n1,0\n2\n": "bad.csv: row 4: expected 2 values",
        "x_mm,y_mm\n0,0\n1,0\n2,inf\n3,1\n": "bad.csv: row 4, column 'y_mm': expected a finite number",
        "x_mm,y_mm\n0,0\n1,0\n2,2\n": "bad.csv: .*at least 4 distinct knots, got 3",
        "": "bad.csv: empty knot file",
    }
    bad = tmp_path / "bad.csv"
    for text, message in cases.items():
        bad.write_text(text)
        with pytest.raises(ContourError, match=message):
            shapes.path_from_csv(bad)
    with pytest.raises(ContourError, match="no such knot file"):
        shapes.path_from_csv(tmp_path / "missing.csv")


# --------------------------------------------------------------------------------------- feed
def test_scurve_limits_and_short_path():
    prof = feed.scurve(100.0, 30.0, max_acceleration_mm_s2=500.0, max_jerk_mm_s3=10_000.0)
    assert prof.peak_speed_mm_s == 30.0 and prof.peak_acceleration_mm_s2 == 500.0
    assert prof.duration_s == pytest.approx(100 / 30 + 30 / 500 + 500 / 10_000, rel=1e-12)
    arc, v, a, j = prof.evaluate(np.array([0.0, prof.duration_s]))
    np.testing.assert_allclose(arc, [0, 100.0]); np.testing.assert_allclose(v, 0); np.testing.assert_allclose(a, 0)
    short = feed.scurve(0.5, 30.0, max_acceleration_mm_s2=500.0, max_jerk_mm_s3=10_000.0)
    assert short.peak_speed_mm_s < 30.0 and short.durations_s[3] == pytest.approx(0.0, abs=1e-9)
    t = np.linspace(0, short.duration_s, 10001)
    arc, v, a, j = short.evaluate(t)
    assert arc[-1] == pytest.approx(0.5, rel=1e-9)
    assert np.all(np.abs(a) <= 500.0 * (1 + 1e-9)) and np.all(np.abs(j) <= 10_000.0 * (1 + 1e-9))


@pytest.mark.parametrize("name, feed_mm_s", [("guitar", 20.0), ("dogbone", 30.0), ("circle", 37.699)])
def test_sample_reference(name, feed_mm_s):
    p = shapes.builtin_path(name)
    ts = 1e-3
    amax, jmax = 500.0, 10_000.0
    ref = feed.sample_reference(p, feed_mm_s, ts, max_acceleration_mm_s2=amax, max_jerk_mm_s3=jmax, dwell_s=0.05)
    n_dwell = 50
    # starts and stops at rest, at the start knot, after a full lap
    np.testing.assert_allclose(ref.velocity_mm_s[: n_dwell + 1], 0, atol=1e-12)
    np.testing.assert_allclose(ref.velocity_mm_s[-n_dwell:], 0, atol=1e-12)
    np.testing.assert_allclose(ref.position_mm[0], p.knots[0], atol=1e-12)
    np.testing.assert_allclose(ref.position_mm[-1], p.knots[0], atol=1e-9)
    assert ref.arc_mm[-1] == pytest.approx(p.length_mm, rel=1e-12)
    # speed along the path from the positions alone (chords of one sample) = feed in the cruise
    step = np.linalg.norm(np.diff(ref.position_mm, axis=0), axis=1) / ts
    ramp = feed_mm_s / amax + amax / jmax
    cruise = (ref.t_s[1:] > 0.05 + ramp + ts) & (ref.t_s[1:] < ref.t_s[-1] - 0.05 - ramp - ts)
    assert cruise.sum() > 100
    assert np.abs(step[cruise] / feed_mm_s - 1).max() < 1e-4          # far inside 0.1 %
    np.testing.assert_allclose(np.linalg.norm(ref.velocity_mm_s, axis=1)[1:][cruise], feed_mm_s, rtol=1e-12)
    # analytic velocity / acceleration agree with differences of the positions
    v_num = (ref.position_mm[2:] - ref.position_mm[:-2]) / (2 * ts)
    np.testing.assert_allclose(ref.velocity_mm_s[1:-1], v_num, atol=2e-4 * feed_mm_s)
    a_num = (ref.position_mm[2:] - 2 * ref.position_mm[1:-1] + ref.position_mm[:-2]) / ts ** 2
    assert np.abs(ref.acceleration_mm_s2[1:-1] - a_num).max() < 0.01 * np.abs(a_num).max()
    # limits along the path
    a_path = np.diff(ref.speed_mm_s) / ts
    j_path = np.diff(ref.speed_mm_s, 2) / ts ** 2
    peak = min(amax, np.sqrt(feed_mm_s * jmax))              # below 25 mm/s the jerk limits first
    assert np.abs(a_path).max() <= amax * (1 + 1e-9) and np.abs(a_path).max() > 0.95 * peak
    assert np.abs(j_path).max() <= jmax * (1 + 1e-6)
    assert ref.speed_mm_s.max() == pytest.approx(feed_mm_s, rel=1e-12)
    # unit tangent defined at rest too, and the parameter is monotone
    np.testing.assert_allclose(np.linalg.norm(ref.tangent, axis=1), 1, rtol=1e-12)
    assert np.all(np.diff(ref.path_param) >= 0)


def test_sample_reference_bad_input():
    p = shapes.builtin_path("dogbone")
    for kwargs, message in [(dict(feed_mm_s=0.0), "feed_mm_s: expected a finite number > 0, got 0.0"),
                            (dict(feed_mm_s=-5.0), "feed_mm_s"), (dict(feed_mm_s=float("nan")), "feed_mm_s"),
                            (dict(feed_mm_s=20.0, sample_time_s=0.0), "sample_time_s"),
                            (dict(feed_mm_s=20.0, dwell_s=-1.0), "dwell_s"),
                            (dict(feed_mm_s=20.0, max_jerk_mm_s3=0.0), "max_jerk_mm_s3")]:
        args = dict(sample_time_s=1e-3) | kwargs
        with pytest.raises(ContourError, match=message):
            feed.sample_reference(p, **args)


def test_circle_reference_eq85():
    ref = shapes.circle_reference(1e-3, duration_s=1.0)
    t = ref.t_s
    assert len(t) == 1001 and t[0] == 0.0
    np.testing.assert_allclose(ref.position_mm[:, 0], 2 * np.sin(6 * np.pi * t), atol=1e-12)
    np.testing.assert_allclose(ref.position_mm[:, 1], 2 * np.cos(6 * np.pi * t) - 2, atol=1e-12)
    np.testing.assert_allclose(ref.velocity_mm_s[:, 0], 12 * np.pi * np.cos(6 * np.pi * t), atol=1e-10)
    np.testing.assert_allclose(ref.acceleration_mm_s2[:, 1], -2 * (6 * np.pi) ** 2 * np.cos(6 * np.pi * t),
                               atol=1e-8)
    assert ref.feed_mm_s == pytest.approx(37.699, abs=1e-3)
    # t1 = 0.083 s and t2 = 0.75 s: the path normal is (within 0.4 deg) the X axis
    for t_event in (0.083, 0.75):
        k = int(round(t_event / 1e-3))
        assert abs(ref.tangent[k, 0]) < np.sin(np.radians(0.4))
    lead = shapes.circle_reference(1e-3, duration_s=0.5, lead_in=True)
    assert lead.t_s[0] < 0 and lead.speed_mm_s[0] < 1.0
    k0 = np.flatnonzero(np.isclose(lead.t_s, 0.0))[0]
    np.testing.assert_allclose(lead.position_mm[k0:], ref.position_mm[:501], atol=1e-12)
    radius = np.linalg.norm(lead.position_mm - [0, -2], axis=1)
    np.testing.assert_allclose(radius, 2.0, atol=1e-12)
    assert np.abs(np.diff(lead.speed_mm_s) / 1e-3).max() <= 500.0 * (1 + 1e-9)


def test_circle_path_interface():
    c = shapes.circle()
    assert isinstance(c, Circle) and c.length_mm == pytest.approx(4 * np.pi)
    s = np.linspace(0, 10, 7)
    h = 1e-5
    np.testing.assert_allclose(c.derivative(s, 1), (c.position(s + h) - c.position(s - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(c.derivative(s, 2), (c.derivative(s + h, 1) - c.derivative(s - h, 1)) / (2 * h),
                               atol=1e-7)
    ref = feed.sample_reference(c, 20.0, 1e-3, dwell_s=0.0)
    assert ref.position_mm[-1] == pytest.approx([0, 0], abs=1e-9)
    with pytest.raises(ContourError, match="radius_mm"):
        Circle(center_mm=(0, 0), radius_mm=-1)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(4, 20), closed=st.booleans())
def test_random_paths_interpolate_and_c2(seed, n, closed):
    knots = _random_knots(seed, n, closed)
    p = quintic_path(knots, closed=closed)
    np.testing.assert_allclose(p.position(p.breaks_mm[: len(knots)] if closed else p.breaks_mm), knots, atol=1e-9)
    eps = 1e-7
    for order in range(3):
        a = p.derivative(p.breaks_mm[1:-1] - eps, order)
        b = p.derivative(p.breaks_mm[1:-1] + eps, order)
        scale = np.abs(p.derivative(p.breaks_mm[1:-1], 3)).max() + np.abs(p.derivative(p.breaks_mm[1:-1], order)).max()
        assert np.abs(a - b).max() <= 1e-5 * scale + 1e-9
