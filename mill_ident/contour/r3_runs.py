"""Simulating R^3 cases (dissertation ch. 4.6): many `r3_cases.R3CaseSpec` in parallel.

`run_r3_cases(specs, axes, ...)` builds the reference and both frame series once, simulates
every spec on a thread pool (the numba loop releases the GIL) and returns `R3CaseResult`s in
spec order with the exact 3-D contour error (`error.contour_error_exact`, unsigned) and its
indices (3.4.1: |eps|max, |mean eps|, eps std, um), the largest frame cost of eq. 96 and the
saturated samples. Every run sees the same process noise (common random numbers from
``SeedSequence(seed, spawn_key=(crc32("r3-" + path-feed),))``, `pool.group_stream`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ContourError
from ..model.params import Params
from .error import contour_error_exact
from .feed import sample_reference
from .frames import FRAME_KINDS, MovingFrames, moving_frames
from .metrics import ContourMetrics, contour_metrics
from .pool import group_stream, map_cases
from .r3 import normal_size, path_3d
from .r3_cases import DISSERTATION_R3, R3CaseSpec
from .r3_control import ISMCGains, R3ControlSettings, TaskFrameGains
from .r3_simulate import R3Rig, R3Run, simulate_r3, twin_axes_r3


@dataclass(frozen=True, eq=False)
class R3CaseResult:
    """A run with its exact contour error (mm, unsigned), estimate size |PQ| or |QN| (mm) and indices."""

    spec: R3CaseSpec
    run: R3Run
    frames: MovingFrames
    contour_error_mm: np.ndarray
    estimate_error_mm: np.ndarray
    metrics: ContourMetrics
    path_length_mm: float
    reference: object

    @property
    def frame_cost_max(self) -> float:
        """Largest frame cost of eq. 96 over the run, -."""
        return self.frames.cost_max

    @property
    def dissertation(self) -> dict | None:
        """The dissertation's numbers for this run (um), None when it has none."""
        if self.spec.path_name != "dogbone3d":
            return None
        return DISSERTATION_R3.get((self.spec.frame, self.spec.controller, self.spec.estimate))


def run_r3_cases(specs, axes: tuple[Params, Params, Params] | None = None, *, rig: R3Rig = R3Rig(),
                 gains: TaskFrameGains = TaskFrameGains(), ismc: ISMCGains = ISMCGains(), seed: int = 0,
                 workers: int | None = None) -> list[R3CaseResult]:
    """Simulate every spec (all checked, paths read and references sampled first: a bad one raises
    before any simulation). axes: (X, Y, Z) `Params`, default the twins (`r3_simulate.twin_axes_r3`).
    workers: threads (default: the CPUs available, at most the number of specs)."""
    specs = list(specs)
    if not specs:
        raise ContourError("no R^3 case to run")
    for spec in specs:
        spec.check()
    ids = [s.id for s in specs]
    if len(set(ids)) != len(ids):
        raise ContourError(f"an R^3 case is listed twice: {sorted(i for i in ids if ids.count(i) > 1)[0]}")
    axes = twin_axes_r3() if axes is None else tuple(axes)
    prepared: dict[tuple, tuple] = {}
    for spec in specs:
        key = (spec.path, spec.feed_mm_s)
        if key not in prepared:
            path = path_3d(spec.path)
            ref = sample_reference(path, spec.feed_mm_s, rig.sample_time_s)
            frames = {kind: moving_frames(path, ref.path_param, kind) for kind in FRAME_KINDS}
            prepared[key] = (path, ref, frames)

    def one(spec: R3CaseSpec) -> R3CaseResult:
        path, ref, frames = prepared[(spec.path, spec.feed_mm_s)]
        control = R3ControlSettings(controller=spec.controller, estimate=spec.estimate, gains=gains, ismc=ismc)
        run = simulate_r3(axes, ref, frames[spec.frame], control=control, rig=rig, rng=group_stream(seed, f"r3-{spec.group}"))
        err = contour_error_exact(path, run.x_mm, hint_param=ref.path_param, signed=False)
        return R3CaseResult(spec=spec, run=run, frames=frames[spec.frame], contour_error_mm=err,
                            estimate_error_mm=normal_size(run.estimate_mm), metrics=contour_metrics(err),
                            path_length_mm=float(path.length_mm), reference=ref)

    return map_cases(one, specs, workers)
