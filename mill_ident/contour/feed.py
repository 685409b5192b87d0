"""Feedrate scheduling along a path and the sampled reference (dissertation ch. 1.1.1-1.1.2).

The axes follow the path at a constant feed (speed along the path, mm/s) between a jerk-limited
start and stop (the "jerk limited feedrate profile" of ch. 1.1.1, figure 1): the arc length
sigma(t) travelled is a seven-phase S-curve -- jerk +J, 0, -J up to the feed, cruise, -J, 0, +J
down to rest -- with |acceleration| <= A and |jerk| <= J along the path. When the path is too short
to reach the feed, the peak speed is lowered so that the start and the stop meet.

The schedule is in **arc length** (not the chord parameter of the spline): each sample's arc
length is converted to the spline parameter by Newton iteration on the quadrature arc length
(`QuinticPath.arc_to_param`, 1e-12 mm), so the speed along the path equals the schedule's speed
to far better than 0.1 %. Velocity and acceleration per axis come analytically from the spline
derivatives: v = T sigma', a = T sigma'' + (dT/dsigma) sigma'^2, with T the unit tangent.

The limits A and J bound the motion *along* the path; the centripetal acceleration sigma'^2 kappa
of a curved path comes on top (it is reported in `Reference.acceleration_mm_s2`). The text gives
no values for A and J; the defaults below (500 mm/s^2, 10 000 mm/s^3) reach 30 mm/s in 0.11 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mill_ident.errors import ContourError

#: Default limit of the acceleration along the path, mm/s^2 (not given by the dissertation).
MAX_ACCELERATION_DEFAULT_MM_S2 = 500.0
#: Default limit of the jerk along the path, mm/s^3 (not given by the dissertation).
MAX_JERK_DEFAULT_MM_S3 = 10_000.0
#: Default time at rest before the start and after the stop, s.
DWELL_DEFAULT_S = 0.05


@dataclass(frozen=True, eq=False)
class Reference:
    """A sampled reference trajectory at the control rate.

    Attributes:
        t_s: (n,) sample times, s (0, T, 2T, ...; negative during a lead-in, see `circle_reference`).
        position_mm: (n, d) reference position per axis, mm.
        velocity_mm_s: (n, d) reference velocity per axis, mm/s.
        acceleration_mm_s2: (n, d) reference acceleration per axis (tangential + centripetal), mm/s^2.
        path_param: (n,) path parameter of each sample, mm: the global chord parameter s of a
            `QuinticPath` (unwrapped over laps), the arc length for the analytic `Circle`.
            Use it as ``hint_param`` of `contour_error_exact`.
        feed_mm_s: commanded feed (cruise speed along the path), mm/s.
        sample_time_s: control sample time T, s.
        arc_mm: (n,) arc length travelled, mm.
        speed_mm_s: (n,) speed along the path, mm/s (= |velocity|).
        tangent: (n, d) unit tangent of the path at each sample (defined at rest too).
        curvature_1_mm: (n,) curvature at each sample, 1/mm (signed for 2-D: positive turning left).
        path: the `QuinticPath` or `Circle` the reference follows.
    """

    t_s: np.ndarray
    position_mm: np.ndarray
    velocity_mm_s: np.ndarray
    acceleration_mm_s2: np.ndarray
    path_param: np.ndarray
    feed_mm_s: float
    sample_time_s: float
    arc_mm: np.ndarray | None = None
    speed_mm_s: np.ndarray | None = None
    tangent: np.ndarray | None = None
    curvature_1_mm: np.ndarray | None = None
    path: object | None = None

    @property
    def n_samples(self) -> int:
        """Number of samples n."""
        return len(self.t_s)


@dataclass(frozen=True)
class SCurve:
    """A rest-to-rest jerk-limited (seven-phase) arc-length profile.

    Attributes:
        distance_mm: arc length travelled, mm.
        peak_speed_mm_s: cruise speed reached (the feed, or less on a short path), mm/s.
        peak_acceleration_mm_s2: largest |acceleration| reached, mm/s^2.
        jerk_mm_s3: jerk of the ramp phases, mm/s^3.
        durations_s: (7,) durations of the phases (+J, 0, -J, cruise, -J, 0, +J), s.
        jerks_mm_s3: (7,) jerk in each phase, mm/s^3.
    """

    distance_mm: float
    peak_speed_mm_s: float
    peak_acceleration_mm_s2: float
    jerk_mm_s3: float
    durations_s: np.ndarray
    jerks_mm_s3: np.ndarray

    @property
    def duration_s(self) -> float:
        """Total duration of the motion, s."""
        return float(self.durations_s.sum())

    def evaluate(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Arc length (mm), speed (mm/s), acceleration (mm/s^2) and jerk (mm/s^3) at times ``t_s``
        (clamped to [0, duration]; exact piecewise-cubic integration of the jerk)."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        edges = np.concatenate([[0.0], np.cumsum(self.durations_s)])
        s0 = np.zeros(8)
        v0 = np.zeros(8)
        a0 = np.zeros(8)
        for k in range(7):
            dt, j = self.durations_s[k], self.jerks_mm_s3[k]
            a0[k + 1] = a0[k] + j * dt
            v0[k + 1] = v0[k] + a0[k] * dt + j * dt ** 2 / 2
            s0[k + 1] = s0[k] + v0[k] * dt + a0[k] * dt ** 2 / 2 + j * dt ** 3 / 6
        k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, 6)
        tau = t - edges[k]
        j = self.jerks_mm_s3[k]
        acc = a0[k] + j * tau
        speed = v0[k] + a0[k] * tau + j * tau ** 2 / 2
        arc = s0[k] + v0[k] * tau + a0[k] * tau ** 2 / 2 + j * tau ** 3 / 6
        # the closed form ends within rounding of (distance, 0, 0): pin it there
        scale = self.distance_mm / s0[7] if s0[7] > 0 else 1.0
        arc = np.clip(arc * scale, 0.0, self.distance_mm)
        speed = np.maximum(speed, 0.0)
        at_end = t >= self.duration_s
        speed = np.where(at_end, 0.0, speed)
        acc = np.where(at_end, 0.0, acc)
        jerk = np.where(at_end, 0.0, j)
        return arc, speed, acc, jerk


def _ramp(speed: float, a_max: float, j_max: float) -> tuple[float, float, float]:
    """(t_jerk, t_const_acc, peak_acc) of a jerk-limited ramp from rest to ``speed``."""
    if speed * j_max >= a_max ** 2:
        tj = a_max / j_max
        return tj, speed / a_max - tj, a_max
    tj = np.sqrt(speed / j_max)
    return tj, 0.0, j_max * tj


def scurve(distance_mm: float, feed_mm_s: float, *, max_acceleration_mm_s2: float = MAX_ACCELERATION_DEFAULT_MM_S2,
           max_jerk_mm_s3: float = MAX_JERK_DEFAULT_MM_S3) -> SCurve:
    """Rest-to-rest jerk-limited profile over ``distance_mm`` at cruise speed ``feed_mm_s``.

    A ramp from rest to speed v takes t_r = 2 tj + ta and covers v t_r / 2 (symmetric S);
    the start and the stop together cover v t_r. If that exceeds the distance, v is lowered
    (bisection) until the ramps meet with no cruise.
    """
    _check_positive(distance_mm=distance_mm, feed_mm_s=feed_mm_s, max_acceleration_mm_s2=max_acceleration_mm_s2,
                    max_jerk_mm_s3=max_jerk_mm_s3)
    a, j = float(max_acceleration_mm_s2), float(max_jerk_mm_s3)

    def ramps_distance(v):
        tj, ta, _ = _ramp(v, a, j)
        return v * (2 * tj + ta)

    v = float(feed_mm_s)
    if ramps_distance(v) > distance_mm:
        lo, hi = 0.0, v
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ramps_distance(mid) <= distance_mm else (lo, mid)
        v = lo
    tj, ta, ap = _ramp(v, a, j)
    cruise = max(distance_mm - ramps_distance(v), 0.0) / v
    jp = ap / tj
    durations = np.array([tj, ta, tj, cruise, tj, ta, tj])
    jerks = np.array([jp, 0.0, -jp, 0.0, -jp, 0.0, jp])
    return SCurve(distance_mm=float(distance_mm), peak_speed_mm_s=v, peak_acceleration_mm_s2=ap,
                  jerk_mm_s3=jp, durations_s=durations, jerks_mm_s3=jerks)


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        try:
            ok = np.isfinite(float(value)) and float(value) > 0.0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ContourError(f"{name}: expected a finite number > 0, got {value!r}")


def path_kinematics(path, path_param, speed_mm_s, acceleration_mm_s2):
    """Per-axis velocity (mm/s) and acceleration (mm/s^2) of a point moving along ``path`` at
    parameter ``path_param`` with the given speed and acceleration along the path.

    v = T sigma', a = T sigma'' + kappa_vec sigma'^2, kappa_vec = (P'' - T (T . P'')) / |P'|^2
    (P' and P'' the derivatives w.r.t. the path parameter, T = P' / |P'|). Also returns T and the
    curvature (signed for 2-D).
    """
    d1 = path.derivative(path_param, 1)
    d2 = path.derivative(path_param, 2)
    norm = np.linalg.norm(d1, axis=-1, keepdims=True)
    tangent = d1 / norm
    kappa_vec = (d2 - tangent * np.sum(tangent * d2, axis=-1, keepdims=True)) / norm ** 2
    v = tangent * speed_mm_s[:, None]
    a = tangent * acceleration_mm_s2[:, None] + kappa_vec * (speed_mm_s ** 2)[:, None]
    return v, a, tangent, path.curvature(path_param)


def sample_reference(path, feed_mm_s: float, sample_time_s: float, *,
                     max_acceleration_mm_s2: float = MAX_ACCELERATION_DEFAULT_MM_S2,
                     max_jerk_mm_s3: float = MAX_JERK_DEFAULT_MM_S3, dwell_s: float = DWELL_DEFAULT_S,
                     laps: int = 1) -> Reference:
    """Sample a constant-feed traversal of ``path`` at the control rate.

    Args:
        path: a `QuinticPath` (or anything with ``length_mm``, ``arc_to_param``, ``derivative``,
            ``curvature``, e.g. `shapes.Circle`).
        feed_mm_s: cruise speed along the path, mm/s (> 0).
        sample_time_s: control sample time, s (> 0).
        max_acceleration_mm_s2: |acceleration along the path| limit of the start and stop, mm/s^2.
        max_jerk_mm_s3: |jerk along the path| limit, mm/s^3.
        dwell_s: time at rest at the start point before moving and at the end point after
            stopping, s (>= 0).
        laps: number of laps of a closed path (1 for an open one).

    Returns:
        `Reference` with t_s = 0, T, ..., the motion starting at t = dwell_s.

    Raises:
        ContourError: feed, sample time or limits not finite and > 0; dwell < 0; laps < 1 or
            laps > 1 on an open path.
    """
    _check_positive(feed_mm_s=feed_mm_s, sample_time_s=sample_time_s)
    if not (np.isfinite(dwell_s) and dwell_s >= 0):
        raise ContourError(f"dwell_s: expected a finite number >= 0, got {dwell_s!r}")
    if int(laps) != laps or laps < 1 or (laps > 1 and not getattr(path, "closed", False)):
        raise ContourError(f"laps: expected a whole number >= 1 (> 1 only on a closed path), got {laps!r}")
    distance = path.length_mm * int(laps)
    profile = scurve(distance, feed_mm_s, max_acceleration_mm_s2=max_acceleration_mm_s2,
                     max_jerk_mm_s3=max_jerk_mm_s3)
    total = profile.duration_s + 2 * dwell_s
    n = int(np.ceil(total / sample_time_s - 1e-9)) + 1
    t = np.arange(n) * float(sample_time_s)
    arc, speed, acc, _ = profile.evaluate(t - dwell_s)
    param = path.arc_to_param(arc)
    if getattr(path, "closed", False) and laps == 1:
        # the end point of a lap is the start point: keep s = S there (not 0) for monotone hints
        param = np.where(arc >= distance, path.param_length_mm, param)
    position = path.position(param)
    v, a, tangent, curvature = path_kinematics(path, param, speed, acc)
    return Reference(t_s=t, position_mm=position, velocity_mm_s=v, acceleration_mm_s2=a, path_param=param,
                     feed_mm_s=float(feed_mm_s), sample_time_s=float(sample_time_s), arc_mm=arc,
                     speed_mm_s=speed, tangent=tangent, curvature_1_mm=curvature, path=path)
