"""Simulating planar contour cases (dissertation ch. 3): many `cases.CaseSpec` in parallel.

`run_cases(specs, x_axis, y_axis, ...)` builds each path's reference once, checks that the
drives can follow it (`simulate.check_feed`, before anything is simulated), simulates every
spec on a thread pool (the kernels release the GIL) and returns `CaseResult`s in spec order,
each with its exact contour error (`metrics`).

Seeds: the process noise of a run comes from ``SeedSequence(seed, spawn_key=(h,))`` with h a
stable hash of (path, feed, case): PID and DSMCC on the same path, feed and case see the same
noise (common random numbers), and no run's noise depends on which others ran or in what order.

Metrics window: the whole reference of a spline path (at rest on the contour at both ends, no
lead-in or lead-out, as 3.4.2); the circle of eq. 85 is reached by a jerk-limited lead-in at
negative times (`shapes.circle_reference(lead_in=True)`) and measured over its 1 s (three laps)
at t >= 0, where the step of case C acts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ContourError
from ..model.params import Params
from . import shapes
from .cases import DISSERTATION, CaseSpec, check_spec
from .dsmcc import tangent_angles
from .feed import sample_reference
from .metrics import ContourMetrics, contour_metrics, exact_contour_error_mm
from .pool import group_stream, map_cases
from .simulate import ContourRun, ContourSettings, check_feed, simulate_contour

#: Duration of the circle of eq. 85, s (three laps; the step of case C ends at 0.75 s).
CIRCLE_DURATION_S = 1.0


@dataclass(frozen=True, eq=False)
class CaseResult:
    """A run and its exact contour error (mm, signed; n samples) and 3.4.1 indices over the metrics window."""

    spec: CaseSpec
    run: ContourRun
    contour_error_mm: np.ndarray
    window: np.ndarray  # bool (n,): the samples the metrics cover
    metrics: ContourMetrics
    feed_mm_s: float
    path_length_mm: float
    reference: object

    @property
    def dissertation(self) -> dict | None:
        """The dissertation's numbers for this run (um), None when it has none."""
        return DISSERTATION.get((self.spec.path_name, round(self.feed_mm_s, 1), self.spec.case, self.spec.controller))


@dataclass(frozen=True, eq=False)
class _Prepared:
    path: object
    reference: object
    angles: np.ndarray
    window: np.ndarray


def _prepare(spec: CaseSpec, sample_time_s: float) -> _Prepared:
    if spec.path == "circle":
        feed = shapes.CIRCLE_FEED_MM_S if spec.feed_mm_s is None else spec.feed_mm_s
        ref = shapes.circle_reference(sample_time_s, feed_mm_s=feed, duration_s=CIRCLE_DURATION_S, lead_in=True)
        window = ref.t_s >= -1e-12
        path = ref.path
    else:
        path = shapes.builtin_path(spec.path) if spec.path in shapes.BUILTIN_PATHS else shapes.path_from_csv(spec.path)
        if getattr(path, "n_axes", 2) != 2:
            raise ContourError(f"{spec.path}: the contour lab runs planar (x_mm, y_mm) paths, got {path.n_axes} axes")
        ref = sample_reference(path, spec.feed_mm_s, sample_time_s)
        window = np.ones(ref.n_samples, dtype=bool)
    return _Prepared(path=path, reference=ref, angles=tangent_angles(ref.tangent), window=window)


def run_cases(specs, x_axis: Params, y_axis: Params, *, settings: ContourSettings = ContourSettings(),
              seed: int = 0, workers: int | None = None) -> list[CaseResult]:
    """Simulate every spec (checked and prepared first: a bad one raises before any simulation).

    workers: threads (default: the CPUs this process may use, at most the number of specs).
    """
    specs = list(specs)
    if not specs:
        raise ContourError("no contour case to run")
    for spec in specs:
        check_spec(spec)
    ids = [s.id for s in specs]
    if len(set(ids)) != len(ids):
        raise ContourError(f"a contour case is listed twice: {sorted(i for i in ids if ids.count(i) > 1)[0]}")
    dt = settings.rig.sample_time_s
    prepared: dict[tuple, _Prepared] = {}
    for spec in specs:
        key = (spec.path, spec.feed_mm_s)
        if key not in prepared:
            prepared[key] = _prepare(spec, dt)
            where = f"path {spec.path_name}"
            check_feed(x_axis, y_axis, prepared[key].reference, u_saturation_V=settings.rig.u_saturation_V, what=where)

    def one(spec: CaseSpec) -> CaseResult:
        prep = prepared[(spec.path, spec.feed_mm_s)]
        run = simulate_contour(x_axis, y_axis, prep.reference, prep.angles, controller=spec.controller,
                               case=spec.case, settings=settings, rng=group_stream(seed, spec.group))
        err = exact_contour_error_mm(prep.path, run.x_mm, prep.reference.path_param)
        return CaseResult(spec=spec, run=run, contour_error_mm=err, window=prep.window,
                          metrics=contour_metrics(err[prep.window]), feed_mm_s=float(prep.reference.feed_mm_s),
                          path_length_mm=float(prep.path.length_mm), reference=prep.reference)

    return map_cases(one, specs, workers)
