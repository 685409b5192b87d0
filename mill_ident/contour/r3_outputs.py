"""What the R^3 suite writes: contour.json, contour.h5 and the figures (schema ``mill-ident/contour/1``).

contour.json has the R^3 case keys ``frame``, ``estimate``, ``frame_cost_max`` and axes X, Y, Z;
contour.h5 the datasets of `names.CONTOUR_DATASETS` that apply plus `names.CONTOUR_R3_DATASETS`
(theta, frame cost per sample, the estimate); the figures are those of `r3_figures`
(figures 45-51), one set per group (path, feed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from .. import __version__
from ..model.params import Params
from ..schema import names
from ..schema.contour import ContourCaseRecord, ContourDocument
from .frames import KAPPA_MIN_1_MM
from .outputs import save_png, write_run_outputs
from .r3_cases import SUITE_R3
from .r3_control import ISMCGains, TaskFrameGains
from .r3_figures import plot_contour_error_r3, plot_control_r3, plot_frame_cost, plot_reference_axes, plot_theta
from .r3_runs import R3CaseResult
from .r3_simulate import AXES_R3, R3Rig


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
        fig = plot_reference_axes(t, first.reference.position_mm, title=f"{group}: reference per axis (fig. 45)")
        written.append(save_png(fig, folder / f"r3-{group}-reference.png"))
        frames = {m.spec.frame: m.frames for m in members}
        if "optimized" in frames:
            theta = plot_theta(t, frames["optimized"].theta_rad, title=f"{group}: theta_k (fig. 46)")
            written.append(save_png(theta, folder / f"r3-{group}-theta.png"))
        cost = plot_frame_cost(t, {k: f.cost for k, f in frames.items()}, title=f"{group}: frame cost, eq. 96 (fig. 47)")
        written.append(save_png(cost, folder / f"r3-{group}-frame-cost.png"))
        for m in members:
            if m.spec.controller == "task-frame" and m.spec.estimate == "linear":
                fig = plot_control_r3(t, m.run.u_V, m.run.saturated, u_saturation_V=10.0,
                                      title=f"{m.spec.frame} frame, task-frame, linear: control "
                                            f"({m.run.saturated_samples} saturated samples; figs. 48-49)")
                written.append(save_png(fig, folder / f"r3-{group}-{m.spec.frame}-control.png"))
        pick = {f"{m.spec.frame}, {m.spec.controller}, {m.spec.estimate}": (t, m.contour_error_mm * 1e3)
                for m in members if m.spec.estimate == "linear" and m.spec.controller == "task-frame"}
        fig = plot_contour_error_r3(pick, title=f"{group}: trihedron vs optimized (fig. 50)")
        written.append(save_png(fig, folder / f"r3-{group}-frames-error.png"))
        pick = {f"{m.spec.frame}, {m.spec.controller}, {m.spec.estimate}": (t, m.contour_error_mm * 1e3)
                for m in members if m.spec.frame == "optimized"}
        fig = plot_contour_error_r3(pick, title=f"{group}: optimized frame, full controller (fig. 51)")
        written.append(save_png(fig, folder / f"r3-{group}-full-error.png"))
    return written


def r3_case_signals(result: R3CaseResult) -> dict[str, np.ndarray]:
    """The contour.h5 datasets of one run; (n, 3) columns X, Y, Z."""
    r = result.run
    return {names.CONTOUR_T: r.t_s, names.CONTOUR_REFERENCE: r.reference_mm, names.CONTOUR_X: r.x_mm,
            names.CONTOUR_X_MEASURED: r.x_meas_mm, names.CONTOUR_U: r.u_V,
            names.CONTOUR_ERROR: result.contour_error_mm * 1e3, names.CONTOUR_THETA: result.frames.theta_rad,
            names.CONTOUR_FRAME_COST: result.frames.cost, names.CONTOUR_ESTIMATE: r.estimate_mm}


def r3_case_record(result: R3CaseResult) -> ContourCaseRecord:
    """One entry of contour.json's ``cases`` (with the R^3 keys frame, estimate, frame_cost_max)."""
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
                runtime: Mapping[str, float]) -> ContourDocument:
    """The contour document of R^3 runs. axes: "X"/"Y"/"Z" -> (source, Params)."""
    return ContourDocument(
        cases=tuple(r3_case_record(r) for r in results),
        axes={a: {"source": src, "K_mm_s2_V": float(p.motor.K), "plant": p.to_dict()} for a, (src, p) in axes.items()},
        settings={"rig": rig.to_dict(), "task_frame": gains.to_dict(), "ismc": ismc.to_dict(),
                  "frames": {"kappa_min_1_mm": KAPPA_MIN_1_MM,
                             "straight_rule": "parallel transport"}},
        provenance={"tool": "mill-ident contour", "tool_version": __version__, "input_hashes": dict(input_hashes),
                    "seed": int(seed), "suite": SUITE_R3, "runtime": dict(runtime)})


def write_r3_outputs(out_dir: str | Path, results: list[R3CaseResult], document: ContourDocument, *, figures: bool = True
                     ) -> dict[str, Path]:
    """Figures (when asked), then contour.h5, then contour.json into ``out_dir``; their paths."""
    return write_run_outputs(out_dir, results, document, figures=write_r3_figures if figures else None,
                             signals=r3_case_signals)
