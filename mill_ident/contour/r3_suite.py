"""The R^3 suite end to end (dissertation ch. 4.6, figures 45-51): run, check, write.

`run_r3_suite(out_dir)` runs `r3_cases.r3_specs` (`r3_runs.run_r3_cases`), measures issue
13's targets (`checks.r3_checks`) and writes contour.json, contour.h5 and the figures
(`r3_outputs`); `mill-ident contour --suite r3 --out DIR` calls it and prints
`tables.format_r3_table` and the checks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from ..errors import ContourError
from ..model.params import Params
from .checks import Check, r3_checks
from .pool import default_workers
from .r3 import FEED_R3_MM_S
from .r3_cases import r3_specs
from .r3_control import ISMCGains, TaskFrameGains
from .r3_outputs import r3_document, write_r3_outputs
from .r3_runs import R3CaseResult, run_r3_cases
from .r3_simulate import AXES_R3, R3Rig, twin_axes_r3
from .tables import format_r3_table


@dataclass(frozen=True, eq=False)
class R3SuiteResult:
    """What `run_r3_suite` did: the runs, the checks, the files written and the wall time (s)."""

    results: list[R3CaseResult]
    checks: list[Check]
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
    n_workers = workers or default_workers(len(specs))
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
