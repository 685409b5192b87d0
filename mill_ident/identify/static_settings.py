"""Settings of the static friction stage (`fit_static`), apart from the stage so that building
them imports neither numba nor scipy; the static map forms and criteria they may name.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..units import VB_DEFAULT_MM_S
from ._settings import CheckedSettings, setting
from ._steady import SteadySettings
from .pso import SwarmSettings

#: The static map forms (`static` module docstring, "Static map forms").
MAP_FORMS = ("model", "asymmetric", "generalized")
#: What ``[static] map`` may say: a form, or "auto" (the information criterion picks).
MAP_CHOICES = MAP_FORMS + ("auto",)
#: Information criteria ``[static] criterion`` may name (`static` module docstring).
CRITERIA = ("bic", "aic")


@dataclass(frozen=True)
class StaticSettings(CheckedSettings):
    """Settings of the static stage.

    steady: how the steady window of each run is found (`SteadySettings`).
    swarm: the particle swarm (`SwarmSettings`, eq. 34-36; 20 particles and 200 iterations
        in the dissertation).
    polish: refine the swarm's optimum with bounded least squares (trust-region reflective).
    period_mm: spatial period over which to average when no ripple model is given (mm);
        with a ripple model its period is used.
    offset_V: constant disturbance (V, rigid stage) subtracted from every map point.
    vb_mm_s: width of the asymmetry ramp s(v), mm/s (chosen, not fitted).
    min_runs: fewest usable static runs (with both signs of speed) the fit accepts.
    curve_points: points of the fitted curve in the artifacts.
    map: form of the static map, one of `MAP_CHOICES` ("model": model.md's, the default;
        "auto": the information criterion picks among `MAP_FORMS`).
    criterion: "bic" (default) or "aic": the information criterion of ``map = "auto"``.
    criterion_margin: the simplest form whose score is within this of the lowest is chosen
        (2: "positive evidence" on Kass and Raftery's scale is needed for more terms).
    """

    steady: SteadySettings = setting(SteadySettings(), "type", kind=SteadySettings)
    swarm: SwarmSettings = setting(SwarmSettings(), "type", kind=SwarmSettings)
    polish: bool = setting(True, "bool")
    period_mm: float | None = setting(None, "float", optional=True, minimum=0.0, strict_minimum=True)
    offset_V: float = setting(0.0, "float")
    vb_mm_s: float = setting(VB_DEFAULT_MM_S, "float", minimum=0.0, strict_minimum=True)
    min_runs: int = setting(4, "int", minimum=2)
    curve_points: int = setting(401, "int", minimum=2)
    map: str = setting("model", "choice", choices=MAP_CHOICES)
    criterion: str = setting("bic", "choice", choices=CRITERIA)
    criterion_margin: float = setting(2.0, "float", minimum=0.0)
