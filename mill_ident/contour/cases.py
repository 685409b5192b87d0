"""The cases of the planar contour lab: a run's name and checks, and the dissertation suite's runs.

A `CaseSpec` names a run: path (built-in name or a CSV file), feed (mm/s), case, controller.
`suite_specs("dissertation")` lists Tables 5-6 and figures 38-40; `DISSERTATION` holds the
dissertation's numbers of each.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ContourError
from . import shapes
from .simulate import CASES, CONTROLLERS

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
SUITES = ("dissertation",)


class RunNames:
    """Names of a run in outputs, shared by `CaseSpec` and `r3_cases.R3CaseSpec`: ``path_name``,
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
