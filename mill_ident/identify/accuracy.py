"""How close a fitted parameter set is to a known truth (the twin's): the issue's accuracy measures.

Used by the tests and by anyone who checks the workbench against simulated data.
"""

from __future__ import annotations

import numpy as np

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import Params
from ..model.simulate import simulate_open_loop
from .ripple import ripple_function_error

__all__ = ["ripple_function_error", "static_map_error", "dynamic_resimulation_error", "relative_error"]


def relative_error(fitted: float, truth: float) -> float:
    """|fitted - truth| / |truth| (unit-free)."""
    return abs(fitted - truth) / abs(truth)


def static_map_error(fitted: Params, truth: Params, *, speed_range_mm_s: tuple[float, float] = (0.2, 25.0),
                     n: int = 400) -> float:
    """RMS(F_ss,fit - F_ss,true) / RMS(F_ss,true) over v in ±[low, high] mm/s (eq. 37)."""
    if fitted.friction is None or truth.friction is None:
        raise StageError("static_map_error needs friction in both parameter sets")
    low, high = speed_range_mm_s
    v = np.geomspace(low, high, n)
    v = np.concatenate([-v[::-1], v])
    f_true = truth.friction.steady_state(v)
    f_fit = fitted.friction.steady_state(v)
    return float(np.sqrt(np.mean((f_fit - f_true) ** 2)) / np.sqrt(np.mean(f_true ** 2)))


def dynamic_resimulation_error(fitted: Params, truth: Params, run: Run, *, substeps: int | None = None) -> dict:
    """The dynamic run's measured u re-simulated with ``fitted`` and with ``truth`` (eq. 33, 38).

    Returns RMS and max position difference (mm) and both relative to the true response's travel.
    """
    kw = {} if substeps is None else {"substeps": substeps}
    x_true = simulate_open_loop(truth, run.u, run.sample_time, x0=float(run.x[0]), **kw).x
    x_fit = simulate_open_loop(fitted, run.u, run.sample_time, x0=float(run.x[0]), **kw).x
    travel = float(np.ptp(x_true))
    diff = x_fit - x_true
    rms = float(np.sqrt(np.mean(diff ** 2)))
    return {"rms_mm": rms, "max_mm": float(np.max(np.abs(diff))), "travel_mm": travel,
            "rms_of_travel": rms / travel if travel > 0 else float("inf"),
            "max_of_travel": float(np.max(np.abs(diff))) / travel if travel > 0 else float("inf")}
