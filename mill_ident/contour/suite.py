"""Contour experiments: one case, many cases in parallel, and the dissertation suite (Tables 5-6, figs. 38-40).

A `CaseSpec` names a run: path (built-in name or a CSV file), feed (mm/s), case, controller.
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

import os
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ContourError
from ..model.params import Params
from . import shapes
from .dsmcc import tangent_angles
from .feed import sample_reference
from .metrics import ContourMetrics, contour_metrics, exact_contour_error_mm
from .simulate import CASES, CONTROLLERS, ContourRun, ContourSettings, check_feed, simulate_contour

#: Duration of the circle of eq. 85, s (three laps; the step of case C ends at 0.75 s).
CIRCLE_DURATION_S = 1.0
#: The dissertation's numbers (um): (path, feed, case, controller) -> {max, mean, std}; None where not given.
DISSERTATION = {
    ("guitar", 20.0, "nominal", "pid"): {"max": 7.64, "mean": 1.95, "std": 1.44},
    ("guitar", 20.0, "nominal", "dsmcc"): {"max": 1.60, "mean": 0.33, "std": 0.25},
    ("guitar", 30.0, "nominal", "pid"): {"max": 14.93, "mean": 2.58, "std": 2.70},
    ("guitar", 30.0, "nominal", "dsmcc"): {"max": 3.44, "mean": 0.44, "std": 0.41},
    ("dogbone", 20.0, "nominal", "pid"): {"max": 7.35, "mean": 1.10, "std": 0.95},
    ("dogbone", 20.0, "nominal", "dsmcc"): {"max": 1.46, "mean": 0.36, "std": 0.26},
    ("dogbone", 30.0, "nominal", "pid"): {"max": 16.66, "mean": 1.94, "std": 2.00},
    ("dogbone", 30.0, "nominal", "dsmcc"): {"max": 2.35, "mean": 0.33, "std": 0.40},
    ("circle", 37.7, "nominal", "pid"): {"max": 7.95, "mean": None, "std": 0.57},
    ("circle", 37.7, "nominal", "dsmcc"): {"max": 1.11, "mean": None, "std": None},
    ("circle", 37.7, "payload", "pid"): {"max": 8.7, "mean": 7.78, "std": None},
    ("circle", 37.7, "step", "pid"): {"max": None, "mean": None, "std": 3.38},
}
#: Where each dissertation number is printed.
DISSERTATION_SOURCE = {"guitar": "Table 5", "dogbone": "Table 6", "circle": "3.4.4, figs. 38-40"}
SUITES = ("dissertation",)


class RunNames:
    """Names of a run in outputs, shared by `CaseSpec` and `r3_suite.R3CaseSpec`: ``path_name``,
    ``group`` and ``id`` joined with "-" from the parts the subclass gives (`_is_builtin`,
    `_group_parts`, `_run_parts`); the subclass has a ``path`` field (built-in name or CSV file)."""

    path: str

    @property
    def path_name(self) -> str:
        """The path's name in outputs: the built-in name or the CSV file's stem."""
        return self.path if self._is_builtin() else Path(self.path).stem

    @property
    def group(self) -> str:
        """Runs that share a reference and the noise (the subclass's docstring)."""
        return "-".join(self._group_parts())

    @property
    def id(self) -> str:
        """Unique name of the run: ``<group>-<run parts>`` (the subclass's docstring)."""
        return "-".join((self.group, *self._run_parts()))

    def _is_builtin(self) -> bool:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _group_parts(self) -> tuple[str, ...]:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _run_parts(self) -> tuple[str, ...]:  # pragma: no cover - every subclass defines it
        raise NotImplementedError


@dataclass(frozen=True)
class CaseSpec(RunNames):
    """One run: ``path`` a built-in name (`shapes.BUILTIN_PATHS`) or a CSV knot file, feed mm/s
    (the circle of eq. 85 runs at its own 37.7 mm/s when feed is None), case, controller.
    ``group`` (runs that share a reference and the noise) is ``<path>-<feed>-<case>``, ``id``
    ``<path>-<feed>-<case>-<controller>``."""

    path: str
    feed_mm_s: float | None
    case: str
    controller: str

    def _is_builtin(self) -> bool:
        return self.path in shapes.BUILTIN_PATHS

    def _group_parts(self) -> tuple[str, ...]:
        return (self.path_name, _feed_label(self.feed_mm_s), self.case)

    def _run_parts(self) -> tuple[str, ...]:
        return (self.controller,)


def _feed_label(feed: float | None) -> str:
    return "eq85" if feed is None else f"{feed:g}mm_s"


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


def check_spec(spec: CaseSpec) -> None:
    """ContourError for an unknown path name, case or controller, or a feed <= 0 (before any work)."""
    if spec.case not in CASES:
        raise ContourError(f"unknown case {spec.case!r}; expected one of {', '.join(CASES)}")
    if spec.controller not in CONTROLLERS:
        raise ContourError(f"unknown controller {spec.controller!r}; expected one of {', '.join(CONTROLLERS)}")
    is_file = spec.path.lower().endswith(".csv")
    if spec.path not in shapes.BUILTIN_PATHS and not is_file:
        raise ContourError(f"unknown path {spec.path!r}; expected one of {', '.join(shapes.BUILTIN_PATHS)} or a "
                           f"CSV knot file (x_mm,y_mm)")
    if is_file and not Path(spec.path).is_file():
        raise ContourError(f"{spec.path}: knot file not found")
    if spec.feed_mm_s is not None and not (np.isfinite(spec.feed_mm_s) and spec.feed_mm_s > 0):
        raise ContourError(f"feed must be a finite number > 0 mm/s, got {spec.feed_mm_s!r}")
    if spec.feed_mm_s is None and spec.path != "circle":
        raise ContourError(f"path {spec.path!r} needs a feed (mm/s)")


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


def _stream(seed: int, spec: CaseSpec) -> np.random.Generator:
    key = zlib.crc32(spec.group.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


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
                               case=spec.case, settings=settings, rng=_stream(seed, spec))
        err = exact_contour_error_mm(prep.path, run.x_mm, prep.reference.path_param)
        return CaseResult(spec=spec, run=run, contour_error_mm=err, window=prep.window,
                          metrics=contour_metrics(err[prep.window]), feed_mm_s=float(prep.reference.feed_mm_s),
                          path_length_mm=float(prep.path.length_mm), reference=prep.reference)

    return map_cases(one, specs, workers)


def map_cases(one, specs: list, workers: int | None) -> list:
    """``[one(s) for s in specs]`` in spec order, on a pool of ``workers`` threads (default: the CPUs
    available, at most one per spec; the kernels release the GIL); also `r3_suite.run_r3_cases`."""
    n_workers = workers or min(len(specs), _cpus())
    if n_workers <= 1:
        return [one(s) for s in specs]
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        return list(pool.map(one, specs))


def _cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def suite_specs(name: str) -> list[CaseSpec]:
    """The runs of a suite. "dissertation": Tables 5-6 (guitar, dog-bone at 20 and 30 mm/s) and
    figures 38-40 (the circle of eq. 85: nominal, 4 kg payload, step), each under PID and DSMCC."""
    if name not in SUITES:
        raise ContourError(f"unknown suite {name!r}; expected one of {', '.join(SUITES)}")
    specs = []
    for path in ("guitar", "dogbone"):
        for feed in (20.0, 30.0):
            specs += [CaseSpec(path, feed, "nominal", c) for c in CONTROLLERS]
    for case in CASES:
        specs += [CaseSpec("circle", None, case, c) for c in CONTROLLERS]
    return specs


@dataclass(frozen=True)
class Check:
    """One target of a suite's "done when", measured (issue 12: `suite_checks`; issue 13: `r3_suite.r3_checks`)."""

    name: str
    value: float
    limit: float
    passed: bool
    text: str

    @classmethod
    def at_most(cls, name: str, value: float, limit: float, text: str) -> "Check":
        """The target value <= limit (value and limit in the unit ``name`` and ``text`` give)."""
        return cls(name, value, limit, value <= limit, text)

    @classmethod
    def at_least(cls, name: str, value: float, limit: float, text: str) -> "Check":
        """The target value >= limit (value and limit in the unit ``name`` and ``text`` give)."""
        return cls(name, value, limit, value >= limit, text)


def suite_checks(results: list[CaseResult]) -> list[Check]:
    """The targets: DSMCC |eps|max <= PID's / 3 on guitar and dog-bone at 20 and 30 mm/s and on the
    nominal circle; on the circle DSMCC's |eps|max changes <= 30 % under the payload, and under the
    step DSMCC's std <= 1.5 x nominal while PID's grows >= 3 x. Only the targets whose runs are present."""
    by = {(r.spec.path_name, r.feed_mm_s, r.spec.case, r.spec.controller): r.metrics for r in results}
    out = []
    for (path, feed, case, ctrl), m in by.items():
        if ctrl != "dsmcc" or case != "nominal":
            continue
        pid = by.get((path, feed, case, "pid"))
        if pid is None:
            continue
        ratio = m.max_um / pid.max_um
        out.append(Check.at_most(f"{path} {feed:.3g} mm/s: DSMCC/PID |eps|max", ratio, 1 / 3,
                                 f"{m.max_um:.2f} / {pid.max_um:.2f} um = {ratio:.2f} (<= 0.33)"))
    circle = {k[2:]: v for k, v in by.items() if k[0] == "circle"}
    nom_d, pay_d, step_d = circle.get(("nominal", "dsmcc")), circle.get(("payload", "dsmcc")), circle.get(("step", "dsmcc"))
    nom_p, step_p = circle.get(("nominal", "pid")), circle.get(("step", "pid"))
    if nom_d and pay_d:
        change = abs(pay_d.max_um - nom_d.max_um) / nom_d.max_um
        out.append(Check.at_most("circle payload: DSMCC |eps|max change", change, 0.30,
                                 f"{nom_d.max_um:.2f} -> {pay_d.max_um:.2f} um: {100 * change:.1f} % (<= 30 %)"))
    if nom_d and step_d:
        ratio = step_d.std_um / nom_d.std_um
        out.append(Check.at_most("circle step: DSMCC std step/nominal", ratio, 1.5,
                                 f"{nom_d.std_um:.3f} -> {step_d.std_um:.3f} um: x{ratio:.2f} (<= 1.5)"))
    if nom_p and step_p:
        ratio = step_p.std_um / nom_p.std_um
        out.append(Check.at_least("circle step: PID std step/nominal", ratio, 3.0,
                                  f"{nom_p.std_um:.3f} -> {step_p.std_um:.3f} um: x{ratio:.2f} (>= 3)"))
    return out


def format_table(results: list[CaseResult]) -> str:
    """The results beside the dissertation's numbers (um; '-' where the text gives none)."""
    head = (f"{'path':<8} {'feed':>6} {'case':<8} {'ctrl':<6} | {'max':>6} {'mean':>6} {'std':>6} | "
            f"{'diss max':>8} {'mean':>6} {'std':>6} | sat")

    def f(x):
        return "-" if x is None else f"{x:.2f}"

    def row(r: CaseResult) -> str:
        d = r.dissertation or {}
        m = r.metrics
        return (f"{r.spec.path_name:<8} {r.feed_mm_s:>6.2f} {r.spec.case:<8} {r.spec.controller:<6} | "
                f"{m.max_um:>6.2f} {m.mean_um:>6.2f} {m.std_um:>6.2f} | {f(d.get('max')):>8} "
                f"{f(d.get('mean')):>6} {f(d.get('std')):>6} | {r.run.saturated_samples}")

    return text_table(head, [row(r) for r in results])


def text_table(head: str, rows: list[str]) -> str:
    """A plain-text table: the header line, a rule of dashes as wide, then the rows (also `r3_suite`)."""
    return "\n".join([head, "-" * len(head), *rows])
