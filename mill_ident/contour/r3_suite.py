"""The R^3 suite (dissertation ch. 4.6, figures 45-51): frames x controllers x estimates on the 3-D dog-bone.

`r3_specs()` lists the 8 runs: frame (trihedron / optimized) x controller (task-frame /
task-frame+ismc) x estimate (linear / substitute), on ``dogbone3d`` (`r3`) at 20 mm/s
(ch. 4.6.1). `run_r3_cases(specs, axes, ...)` builds the reference and both frame series once,
simulates every spec on a thread pool (the numba loop releases the GIL) and returns
`R3CaseResult`s in spec order with the exact 3-D contour error (`error.contour_error_exact`,
unsigned) and its indices (3.4.1: |eps|max, |mean eps|, eps std, um), the largest frame cost of
eq. 96 and the saturated samples. Every run sees the same process noise (common random numbers
from ``SeedSequence(seed, spawn_key=(crc32(path-feed),))``).

`r3_checks` measures issue 13's targets: the optimised frame's cost <= 1e-3 where the trihedron's
is >= 1; no saturated sample with the optimised frame and some with the trihedron (task-frame,
linear: ch. 4.6.2's experiment); and the full controller (optimized, task-frame+ismc,
substitute) cutting the max contour error of the plain one (optimized, task-frame, linear)
at least 3 x (ch. 4.6.3).

`r3_document` / `write_r3_outputs` write contour.json (schema ``mill-ident/contour/1`` with the
R^3 case keys ``frame``, ``estimate``, ``frame_cost_max``; axes X, Y, Z), contour.h5 (the
datasets of `names.CONTOUR_DATASETS` that apply plus `names.CONTOUR_R3_DATASETS`: theta, frame
cost per sample, the estimate) and the figures like figures 45-51 (`R3_FIGURES`).
`run_r3_suite(out_dir)` does all of it; `mill-ident contour --suite r3 --out DIR` calls it.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from .. import __version__
from ..atomic import atomic_path
from ..errors import ContourError
from ..model.params import Params
from ..schema import names
from .error import contour_error_exact
from .feed import sample_reference
from .frames import FRAME_KINDS, KAPPA_MIN_1_MM, MovingFrames, moving_frames
from .metrics import ContourMetrics, contour_metrics
from .r3 import FEED_R3_MM_S, normal_size, path_3d
from .r3_control import CONTROLLERS_R3, ESTIMATES, ISMCGains, R3ControlSettings, TaskFrameGains
from .r3_simulate import AXES_R3, R3Rig, R3Run, simulate_r3, twin_axes_r3
from .suite import Check, RunNames, _cpus, map_cases, text_table

#: Suite name of the CLI.
SUITE_R3 = "r3"
#: The dissertation's numbers, ch. 4.6: max contour error (um) of the plain optimised task-frame
#: controller ("about 5 um") and of the full controller ("less than 1 um": an upper bound).
DISSERTATION_R3 = {("optimized", "task-frame", "linear"): {"max": 5.0, "mean": None, "std": None},
                   ("optimized", "task-frame+ismc", "substitute"): {"max": 1.0, "mean": None, "std": None}}
#: Frame cost maxima of ch. 4.6.2 (figure 47): trihedron 6.5, optimised < 4e-4.
DISSERTATION_FRAME_COST = {"trihedron": 6.5, "optimized": 4e-4}
#: Targets of issue 13.
OPTIMIZED_COST_LIMIT = 1e-3
TRIHEDRON_COST_FLOOR = 1.0
ERROR_RATIO_FLOOR = 3.0


@dataclass(frozen=True)
class R3CaseSpec(RunNames):
    """One R^3 run: frame, controller, estimate on ``path`` (built-in name or x,y,z CSV) at ``feed_mm_s``.
    ``group`` (runs sharing a reference and the noise) is ``<path>-<feed>mm_s``, ``id``
    ``<path>-<feed>mm_s-<frame>-<controller>-<estimate>``."""

    frame: str
    controller: str
    estimate: str
    path: str = "dogbone3d"
    feed_mm_s: float = FEED_R3_MM_S

    def _is_builtin(self) -> bool:
        return not self.path.lower().endswith(".csv")

    def _group_parts(self) -> tuple[str, ...]:
        return (self.path_name, f"{self.feed_mm_s:g}mm_s")

    def _run_parts(self) -> tuple[str, ...]:
        return (self.frame, self.controller, self.estimate)

    def check(self) -> None:
        """ContourError for an unknown frame, controller or estimate, or a feed that is not > 0."""
        if self.frame not in FRAME_KINDS:
            raise ContourError(f"unknown frame {self.frame!r}; expected one of {', '.join(FRAME_KINDS)}")
        if self.controller not in CONTROLLERS_R3:
            raise ContourError(f"unknown R^3 controller {self.controller!r}; expected one of "
                               f"{', '.join(CONTROLLERS_R3)}")
        if self.estimate not in ESTIMATES:
            raise ContourError(f"unknown estimate {self.estimate!r}; expected one of {', '.join(ESTIMATES)}")
        if not (np.isfinite(self.feed_mm_s) and self.feed_mm_s > 0):
            raise ContourError(f"feed must be a finite number > 0 mm/s, got {self.feed_mm_s!r}")


def r3_specs(path: str = "dogbone3d", feed_mm_s: float = FEED_R3_MM_S) -> list[R3CaseSpec]:
    """The 8 runs of the suite: every frame x controller x estimate."""
    return [R3CaseSpec(f, c, e, path, feed_mm_s) for f in FRAME_KINDS for c in CONTROLLERS_R3 for e in ESTIMATES]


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


def _stream(seed: int, group: str) -> np.random.Generator:
    key = zlib.crc32(f"r3-{group}".encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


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
        run = simulate_r3(axes, ref, frames[spec.frame], control=control, rig=rig, rng=_stream(seed, spec.group))
        err = contour_error_exact(path, run.x_mm, hint_param=ref.path_param, signed=False)
        return R3CaseResult(spec=spec, run=run, frames=frames[spec.frame], contour_error_mm=err,
                            estimate_error_mm=normal_size(run.estimate_mm), metrics=contour_metrics(err),
                            path_length_mm=float(path.length_mm), reference=ref)

    return map_cases(one, specs, workers)


#: One target of issue 13's "done when", measured (the dissertation suite's `suite.Check`).
R3Check = Check


def r3_checks(results: list[R3CaseResult]) -> list[R3Check]:
    """Issue 13's targets on the runs present (module docstring)."""
    by = {(r.spec.group, r.spec.frame, r.spec.controller, r.spec.estimate): r for r in results}
    out = []
    for group in dict.fromkeys(r.spec.group for r in results):
        tri = by.get((group, "trihedron", "task-frame", "linear"))
        opt = by.get((group, "optimized", "task-frame", "linear"))
        full = by.get((group, "optimized", "task-frame+ismc", "substitute"))
        if opt is not None:
            out.append(R3Check.at_most(f"{group}: optimized frame cost max", opt.frame_cost_max,
                                       OPTIMIZED_COST_LIMIT, f"{opt.frame_cost_max:.2e} (<= {OPTIMIZED_COST_LIMIT:g})"))
        if tri is not None:
            out.append(R3Check.at_least(f"{group}: trihedron frame cost max", tri.frame_cost_max,
                                        TRIHEDRON_COST_FLOOR,
                                        f"{tri.frame_cost_max:.2f} (>= {TRIHEDRON_COST_FLOOR:g})"))
        if tri is not None and opt is not None:
            ok = opt.run.saturated_samples == 0 and tri.run.saturated_samples > 0
            out.append(R3Check(f"{group}: saturated samples optimized / trihedron (task-frame, linear)",
                               float(opt.run.saturated_samples), 0.0, ok,
                               f"{opt.run.saturated_samples} / {tri.run.saturated_samples} (0 / > 0)"))
        if opt is not None and full is not None:
            ratio = opt.metrics.max_um / full.metrics.max_um if full.metrics.max_um > 0 else float("inf")
            text = f"{opt.metrics.max_um:.3f} / {full.metrics.max_um:.3f} um = {ratio:.1f} (>= 3)"
            out.append(R3Check.at_least(f"{group}: plain / full controller |eps|max", ratio, ERROR_RATIO_FLOOR,
                                        text))
    return out


def format_r3_table(results: list[R3CaseResult]) -> str:
    """The runs as a table (um), with the dissertation's numbers where it gives them."""
    head = (f"{'frame':<10} {'controller':<16} {'estimate':<10} | {'max':>6} {'mean':>6} {'std':>6} | "
            f"{'diss max':>8} | {'cost max':>9} | sat")

    def row(r: R3CaseResult) -> str:
        m = r.metrics
        d = (r.dissertation or {}).get("max")
        return (f"{r.spec.frame:<10} {r.spec.controller:<16} {r.spec.estimate:<10} | {m.max_um:>6.3f} "
                f"{m.mean_um:>6.3f} {m.std_um:>6.3f} | {('-' if d is None else f'{d:.1f}'):>8} | "
                f"{r.frame_cost_max:>9.2e} | {r.run.saturated_samples}")

    return text_table(head, [row(r) for r in results])


# --- figures (like figures 45-51) ---------------------------------------------------------------

_FRAME_COLORS = {"trihedron": "tab:red", "optimized": "tab:blue"}


def plot_reference_axes(t_s, reference_mm, *, title: str = "") -> Figure:
    """Figure 45: the reference of each axis (mm) against time."""
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(t_s, reference_mm[:, i], color="black", lw=1.0)
        ax.set_ylabel(f"{AXES_R3[i]} (mm)")
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(title or "reference per axis")
    return fig


def plot_theta(t_s, theta_rad, *, title: str = "") -> Figure:
    """Figure 46: the optimising rotation angle theta_k (rad) of eq. 101."""
    fig = Figure(figsize=(7.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t_s, theta_rad, color="tab:blue", lw=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (rad)")
    ax.set_title(title or "optimising rotation angle (eq. 101)")
    return fig


def plot_frame_cost(t_s, costs: Mapping[str, np.ndarray], *, title: str = "") -> Figure:
    """Figure 47: the frame cost of eq. 96 per sample, trihedron and optimised (log scale)."""
    fig = Figure(figsize=(7.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for kind, g in costs.items():
        ax.semilogy(t_s, np.maximum(g, 1e-16), color=_FRAME_COLORS.get(kind), lw=0.8, label=kind)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("frame cost g (eq. 96)")
    ax.legend()
    ax.set_title(title or "frame cost before and after the optimisation")
    return fig


def plot_control_r3(t_s, u_V, saturated, *, u_saturation_V: float, title: str = "") -> Figure:
    """Figures 48-49: the control signal of each axis (V) with the saturated samples marked."""
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    sat = np.asarray(saturated, dtype=bool)
    for i, ax in enumerate(axs):
        ax.plot(t_s, u_V[:, i], color="tab:gray", lw=0.6)
        hit = sat & (np.abs(u_V[:, i]) >= u_saturation_V)
        ax.plot(t_s[hit], u_V[hit, i], "rx", ms=5, label="saturated" if hit.any() else None)
        ax.axhline(u_saturation_V, color="red", lw=0.5, ls="--")
        ax.axhline(-u_saturation_V, color="red", lw=0.5, ls="--")
        ax.set_ylabel(f"u {AXES_R3[i]} (V)")
        if hit.any():
            ax.legend(loc="upper right")
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(title)
    return fig


def plot_contour_error_r3(runs: Mapping[str, tuple[np.ndarray, np.ndarray]], *, title: str = "") -> Figure:
    """Figures 50-51: exact contour error (um) against time per labelled run (t_s, error_um)."""
    fig = Figure(figsize=(7.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    for label, (t, e) in runs.items():
        ax.plot(t, e, lw=0.7, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("contour error (um)")
    ax.legend(fontsize=7)
    ax.set_title(title)
    return fig


def _save(fig: Figure, target: Path) -> Path:
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return target


def write_r3_figures(results: list[R3CaseResult], out_dir: str | Path) -> list[Path]:
    """The figures of each group (path, feed) under ``out_dir / names.CONTOUR_FIGURES_DIR``; their paths."""
    folder = Path(out_dir) / names.CONTOUR_FIGURES_DIR
    written = []
    groups: dict[str, list[R3CaseResult]] = {}
    for r in results:
        groups.setdefault(r.spec.group, []).append(r)
    for group, members in groups.items():
        first = members[0]
        t = first.reference.t_s
        written.append(_save(plot_reference_axes(t, first.reference.position_mm, title=f"{group}: reference per axis "
                                                 "(fig. 45)"), folder / f"r3-{group}-reference.png"))
        frames = {m.spec.frame: m.frames for m in members}
        if "optimized" in frames:
            written.append(_save(plot_theta(t, frames["optimized"].theta_rad, title=f"{group}: theta_k (fig. 46)"),
                                 folder / f"r3-{group}-theta.png"))
        written.append(_save(plot_frame_cost(t, {k: f.cost for k, f in frames.items()},
                                             title=f"{group}: frame cost, eq. 96 (fig. 47)"),
                             folder / f"r3-{group}-frame-cost.png"))
        for m in members:
            if m.spec.controller == "task-frame" and m.spec.estimate == "linear":
                fig = plot_control_r3(t, m.run.u_V, m.run.saturated, u_saturation_V=10.0,
                                      title=f"{m.spec.frame} frame, task-frame, linear: control "
                                            f"({m.run.saturated_samples} saturated samples; figs. 48-49)")
                written.append(_save(fig, folder / f"r3-{group}-{m.spec.frame}-control.png"))
        pick = {f"{m.spec.frame}, {m.spec.controller}, {m.spec.estimate}": (t, m.contour_error_mm * 1e3)
                for m in members if m.spec.estimate == "linear" and m.spec.controller == "task-frame"}
        written.append(_save(plot_contour_error_r3(pick, title=f"{group}: trihedron vs optimized (fig. 50)"),
                             folder / f"r3-{group}-frames-error.png"))
        pick = {f"{m.spec.frame}, {m.spec.controller}, {m.spec.estimate}": (t, m.contour_error_mm * 1e3)
                for m in members if m.spec.frame == "optimized"}
        written.append(_save(plot_contour_error_r3(pick, title=f"{group}: optimized frame, full controller (fig. 51)"),
                             folder / f"r3-{group}-full-error.png"))
    return written


# --- contour.json / contour.h5 ------------------------------------------------------------------

def r3_case_signals(result: R3CaseResult) -> dict[str, np.ndarray]:
    """The contour.h5 datasets of one run; (n, 3) columns X, Y, Z."""
    r = result.run
    return {names.CONTOUR_T: r.t_s, names.CONTOUR_REFERENCE: r.reference_mm, names.CONTOUR_X: r.x_mm,
            names.CONTOUR_X_MEASURED: r.x_meas_mm, names.CONTOUR_U: r.u_V,
            names.CONTOUR_ERROR: result.contour_error_mm * 1e3, names.CONTOUR_THETA: result.frames.theta_rad,
            names.CONTOUR_FRAME_COST: result.frames.cost, names.CONTOUR_ESTIMATE: r.estimate_mm}


def r3_case_record(result: R3CaseResult):
    """One entry of contour.json's ``cases`` (with the R^3 keys frame, estimate, frame_cost_max)."""
    from ..schema.contour import ContourCaseRecord

    r = result.run
    u_max = np.max(np.abs(r.u_V), axis=0)
    return ContourCaseRecord(
        id=result.spec.id, path=result.spec.path_name, feed_mm_s=float(result.spec.feed_mm_s), case="nominal",
        controller=result.spec.controller, contour_error_um=result.metrics.to_dict(),
        saturated_samples=r.saturated_samples, samples=result.metrics.samples,
        duration_s=float(len(r.t_s) * (r.t_s[1] - r.t_s[0])), path_length_mm=result.path_length_mm,
        u_max_V={a: float(u_max[i]) for i, a in enumerate(AXES_R3)}, dissertation=result.dissertation,
        frame=result.spec.frame, estimate=result.spec.estimate, frame_cost_max=float(result.frame_cost_max))


def r3_document(results: list[R3CaseResult], *, axes: Mapping[str, tuple[str, Params]], rig: R3Rig,
                gains: TaskFrameGains, ismc: ISMCGains, seed: int, input_hashes: Mapping[str, str],
                runtime: Mapping[str, float]):
    """The contour document of R^3 runs. axes: "X"/"Y"/"Z" -> (source, Params)."""
    from ..schema.contour import ContourDocument

    return ContourDocument(
        cases=tuple(r3_case_record(r) for r in results),
        axes={a: {"source": src, "K_mm_s2_V": float(p.motor.K), "plant": p.to_dict()} for a, (src, p) in axes.items()},
        settings={"rig": rig.to_dict(), "task_frame": gains.to_dict(), "ismc": ismc.to_dict(),
                  "frames": {"kappa_min_1_mm": KAPPA_MIN_1_MM,
                             "straight_rule": "parallel transport"}},
        provenance={"tool": "mill-ident contour", "tool_version": __version__, "input_hashes": dict(input_hashes),
                    "seed": int(seed), "suite": SUITE_R3, "runtime": dict(runtime)})


def write_r3_outputs(out_dir: str | Path, results: list[R3CaseResult], document, *, figures: bool = True
                     ) -> dict[str, Path]:
    """Figures (when asked), then contour.h5, then contour.json into ``out_dir``; their paths."""
    from .outputs import write_run_outputs

    return write_run_outputs(out_dir, results, document, figures=write_r3_figures if figures else None,
                             signals=r3_case_signals)


@dataclass(frozen=True, eq=False)
class R3SuiteResult:
    """What `run_r3_suite` did: the runs, the checks, the files written and the wall time (s)."""

    results: list[R3CaseResult]
    checks: list[R3Check]
    paths: dict[str, Path] = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def table(self) -> str:
        """`format_r3_table` of the runs."""
        return format_r3_table(self.results)


def run_r3_suite(out_dir: str | Path | None, *, seed: int = 0, workers: int | None = None, figures: bool = True,
                 path: str = "dogbone3d", feed_mm_s: float = FEED_R3_MM_S,
                 axes: Mapping[str, tuple[str, Params]] | None = None, input_hashes: Mapping[str, str] | None = None
                 ) -> R3SuiteResult:
    """The R^3 suite end to end (the CLI's ``--suite r3``): run `r3_specs`, check, write ``out_dir``
    (nothing is written when ``out_dir`` is None or when anything raises before the writing).

    axes: "X"/"Y"/"Z" -> (source, Params); default the twins.
    """
    start = time.perf_counter()
    if axes is None:
        axes = dict(zip(AXES_R3, (("twin", p) for p in twin_axes_r3())))
    missing = [a for a in AXES_R3 if a not in axes]
    if missing:
        raise ContourError(f"the R^3 suite needs the axes X, Y and Z, missing {', '.join(missing)}")
    rig, gains, ismc = R3Rig(), TaskFrameGains(), ISMCGains()
    specs = r3_specs(path, feed_mm_s)
    n_workers = workers or min(len(specs), _cpus())
    results = run_r3_cases(specs, tuple(axes[a][1] for a in AXES_R3), rig=rig, gains=gains, ismc=ismc, seed=seed,
                           workers=n_workers)
    checks = r3_checks(results)
    paths: dict[str, Path] = {}
    wall = time.perf_counter() - start
    if out_dir is not None:
        doc = r3_document(results, axes=axes, rig=rig, gains=gains, ismc=ismc, seed=seed,
                          input_hashes=dict(input_hashes or {}), runtime={"wall_time_s": wall, "workers": n_workers})
        paths = write_r3_outputs(out_dir, results, doc, figures=figures)
        wall = time.perf_counter() - start
    return R3SuiteResult(results=results, checks=checks, paths=paths, wall_time_s=wall)


def cli_r3(out_dir: str | Path, *, x_file=None, y_file=None, path: str | None = None, feed_mm_s: float | None = None,
           seed: int = 0, workers: int | None = None, figures: bool = True) -> R3SuiteResult:
    """``mill-ident contour --suite r3``: the suite on the twins (or --x/--y params.json for X and Y;
    Z is the preset), printed as a table with issue 13's checks. ``path``: a CSV of x,y,z knots, or
    anything else for the built-in ``dogbone3d`` (the CLI's --path defaults to a planar path).
    ``feed_mm_s`` None: 20 mm/s (ch. 4.6.1). Everything is checked before anything is written."""
    import click

    from ..atomic import sha256_file
    from . import axes as _axes

    if workers is not None and workers < 1:
        raise ContourError(f"--jobs must be >= 1, got {workers}")
    name = path if (path is not None and str(path).lower().endswith(".csv")) else "dogbone3d"
    hashes: dict[str, str] = {}
    if name != "dogbone3d":
        if not Path(name).is_file():
            raise ContourError(f"{name}: knot file not found")
        path_3d(name)  # the knots are checked before any simulation
        hashes[f"path:{Path(name).name}"] = sha256_file(name)
    x_twin, y_twin, z_twin = twin_axes_r3()
    axes: dict[str, tuple[str, Params]] = {}
    for axis, file, twin in (("X", x_file, x_twin), ("Y", y_file, y_twin)):
        if file is None:
            axes[axis] = ("twin", twin)
        else:
            if not Path(file).is_file():
                raise ContourError(f"--{axis.lower()}: {file}: file not found")
            axes[axis] = (Path(file).name, _axes.load_axis(file, axis))
            hashes[f"{axis.lower()}:{Path(file).name}"] = sha256_file(file)
    axes["Z"] = ("twin", z_twin)
    feed = FEED_R3_MM_S if feed_mm_s is None else float(feed_mm_s)
    result = run_r3_suite(out_dir, seed=seed, workers=workers, figures=figures, path=name, feed_mm_s=feed, axes=axes,
                          input_hashes=hashes)
    click.echo(result.table)
    click.echo("")
    for c in result.checks:
        click.echo(f"[{'ok' if c.passed else 'MISS'}] {c.name}: {c.text}")
    click.echo(f"\nwrote {out_dir} ({len(result.results)} runs, {result.wall_time_s:.1f} s)")
    return result
