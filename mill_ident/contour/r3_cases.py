"""The cases of the R^3 suite (dissertation ch. 4.6): frame x controller x estimate on a 3-D path.

`r3_specs()` lists the 8 runs: frame (trihedron / optimized) x controller (task-frame /
task-frame+ismc) x estimate (linear / substitute), on ``dogbone3d`` (`r3`) at 20 mm/s
(ch. 4.6.1). `DISSERTATION_R3` holds the dissertation's numbers of two of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ContourError
from .cases import RunNames
from .frames import FRAME_KINDS
from .r3 import FEED_R3_MM_S
from .r3_control import CONTROLLERS_R3, ESTIMATES

#: Suite name of the CLI.
SUITE_R3 = "r3"
#: The dissertation's numbers, ch. 4.6: max contour error (um) of the plain optimised task-frame
#: controller ("about 5 um") and of the full controller ("less than 1 um": an upper bound).
DISSERTATION_R3 = {("optimized", "task-frame", "linear"): {"max": 5.0, "mean": None, "std": None},
                   ("optimized", "task-frame+ismc", "substitute"): {"max": 1.0, "mean": None, "std": None}}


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
