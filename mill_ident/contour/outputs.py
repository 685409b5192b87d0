"""What a contour run writes: contour.json, contour.h5 and the figures (schema `mill-ident/contour/1`).

`contour_document` turns `suite.CaseResult`s into the typed `schema.contour.ContourDocument`;
`write_outputs` writes the figures (``contour-figures/<path>-<feed>-<case>-<kind>.png``), then
contour.h5, then contour.json, each atomically (`mill_ident.atomic`): contour.json present
means the result is complete.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
from matplotlib.figure import Figure

from .. import __version__
from ..atomic import atomic_path
from ..model.params import Params
from ..schema import names
from ..schema.contour import ContourCaseRecord, ContourDocument, write_contour
from .figures import FIGURES
from .simulate import ContourSettings
from .suite import CaseResult


def case_signals(result: CaseResult) -> dict[str, np.ndarray]:
    """The contour.h5 datasets of one run (`names.CONTOUR_DATASETS`)."""
    r = result.run
    return {names.CONTOUR_T: r.t_s, names.CONTOUR_REFERENCE: r.reference_mm, names.CONTOUR_X: r.x_mm,
            names.CONTOUR_X_MEASURED: r.x_meas_mm, names.CONTOUR_U: r.u_V, names.CONTOUR_U_FF: r.u_ff_V,
            names.CONTOUR_S: r.s_mm_s, names.CONTOUR_ERROR: result.contour_error_mm * 1e3}


def case_record(result: CaseResult) -> ContourCaseRecord:
    """One entry of contour.json's ``cases``."""
    r = result.run
    u_max = np.max(np.abs(r.u_V[result.window]), axis=0)
    return ContourCaseRecord(
        id=result.spec.id, path=result.spec.path_name, feed_mm_s=float(result.feed_mm_s), case=result.spec.case,
        controller=result.spec.controller, contour_error_um=result.metrics.to_dict(),
        saturated_samples=r.saturated_samples, samples=result.metrics.samples,
        duration_s=float(np.count_nonzero(result.window) * (r.t_s[1] - r.t_s[0])),
        path_length_mm=result.path_length_mm, u_max_V={"X": float(u_max[0]), "Y": float(u_max[1])},
        dissertation=result.dissertation)


def contour_document(results: list[CaseResult], *, axes: Mapping[str, tuple[str, Params]],
                     settings: ContourSettings, seed: int, suite: str | None,
                     input_hashes: Mapping[str, str], runtime: Mapping[str, float]) -> ContourDocument:
    """The document of a set of runs. axes: "X"/"Y" -> (source: file name or "twin", the axis's Params)."""
    return ContourDocument(
        cases=tuple(case_record(r) for r in results),
        axes={a: {"source": src, "K_mm_s2_V": float(p.motor.K), "plant": p.to_dict()} for a, (src, p) in axes.items()},
        settings=settings.to_dict(),
        provenance={"tool": "mill-ident contour", "tool_version": __version__, "input_hashes": dict(input_hashes),
                    "seed": int(seed), "suite": suite, "runtime": dict(runtime)})


def save_png(fig: Figure, target: Path) -> Path:
    """Write ``fig`` to ``target`` as a 110 dpi PNG, atomically (`mill_ident.atomic`); ``target``."""
    with atomic_path(target) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return target


def groups(results: list[CaseResult]) -> "OrderedDict[str, list[CaseResult]]":
    """Runs that share path, feed and case (one figure set each), in run order."""
    out: OrderedDict[str, list[CaseResult]] = OrderedDict()
    for r in results:
        out.setdefault(r.spec.group, []).append(r)
    return out


def write_figures(results: list[CaseResult], out_dir: Path) -> list[Path]:
    """One PNG per figure kind and group under ``out_dir / names.CONTOUR_FIGURES_DIR``; their paths."""
    folder = Path(out_dir) / names.CONTOUR_FIGURES_DIR
    written = []
    for group, members in groups(results).items():
        runs = {m.spec.controller: case_signals(m) for m in members}
        first = members[0]
        title = f"{first.spec.path_name}, {first.feed_mm_s:.2f} mm/s, {first.spec.case}"
        for kind, (draw, _) in FIGURES.items():
            written.append(save_png(draw(runs, title=title), folder / f"{group}-{kind}.png"))
    return written


def write_outputs(out_dir: str | Path, results: list[CaseResult], document: ContourDocument, *,
                  figures: bool = True) -> dict[str, Path]:
    """Figures (when asked), then contour.h5, then contour.json into ``out_dir``; their paths."""
    return write_run_outputs(out_dir, results, document, figures=write_figures if figures else None,
                             signals=case_signals)


def write_run_outputs(out_dir: str | Path, results: list, document: ContourDocument, *,
                      figures: Callable[[list, Path], list[Path]] | None,
                      signals: Callable[[object], Mapping[str, np.ndarray]]) -> dict[str, Path]:
    """``figures(results, out)`` (when given), then contour.h5 (``signals(result)`` under each
    ``result.spec.id``), then contour.json into ``out_dir``; the files' paths by name.
    The writer of both suites (`write_outputs`, `r3_outputs.write_r3_outputs`)."""
    out = Path(out_dir)
    paths: dict[str, Path] = {}
    if figures is not None:
        for p in figures(results, out):
            paths[p.name] = p
    paths.update(write_contour(document, out, {r.spec.id: signals(r) for r in results}))
    return paths
