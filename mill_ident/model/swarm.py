"""Eq. 33 for many parameter sets at once: the dynamic stage's cost over a swarm (public).

g(theta) = sum_i (x_i - x'_i(theta))^2 (mm^2): x'_i is the free run of the plant on the
logged command u, with some of its parameters (named as in `PLANT_NAMES`) set to the
particle's position theta. `open_loop_costs` evaluates a whole swarm in one parallel kernel
(`_swarm_kernels._swarm_sse`, one particle per SIMD lane; the costs do not depend on the
thread count); `open_loop_sse` is the same cost of one parameter set by the scalar kernel.
A diverged or failed run costs +inf.
"""

from __future__ import annotations

import numpy as np

from ..errors import StageError
from ..units import SUBSTEPS_DEFAULT, U_SATURATION_V
from ._open_loop_kernels import _open_loop_sse
from ._plant_kernels import PLANT_NAMES
from ._swarm_kernels import _swarm_sse
from .params import Params
from .simulate import (PlantArrays, _slots, as_plant, check_count, check_finite, check_positive,
                       check_signal)

__all__ = ["PLANT_NAMES", "open_loop_costs", "open_loop_sse"]


def _checked(u, x_measured, sample_time, substeps, u_saturation, x0, v0, z0):
    u = check_signal("u", u)
    x_measured = check_signal("x_measured", x_measured, u.size)
    return (u, x_measured, check_positive("sample_time", sample_time), check_count("substeps", substeps, 1),
            check_positive("u_saturation", u_saturation), check_finite("x0", x0), check_finite("v0", v0),
            check_finite("z0", z0))


def open_loop_costs(plant: Params | PlantArrays, u: np.ndarray, x_measured: np.ndarray, sample_time: float,
                    positions: np.ndarray, *, parameters: tuple[str, ...], x0: float = 0.0, v0: float = 0.0,
                    z0: float = 0.0, substeps: int = SUBSTEPS_DEFAULT,
                    u_saturation: float = U_SATURATION_V) -> np.ndarray:
    """Eq. 33 (mm^2) of every particle: positions (m, d) give the values of ``parameters`` (d names
    from `PLANT_NAMES`, e.g. ("sigma0", "sigma1", "a3")); the rest of the plant comes from ``plant``.

    u (V) and x_measured (mm) are the run's command and position per sample (T = sample_time s);
    x0 (mm), v0 (mm/s), z0 (mm) the initial state. Returns (m,) costs, +inf where a run fails
    (a non-finite or diverging particle).
    """
    u, x_measured, sample_time, substeps, u_saturation, x0, v0, z0 = _checked(
        u, x_measured, sample_time, substeps, u_saturation, x0, v0, z0)
    index = _slots(tuple(parameters))
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != index.size:
        raise StageError(f"positions must have shape (m, {index.size}) for parameters {tuple(parameters)}, "
                         f"got {pos.shape}")
    pa = as_plant(plant)
    costs = _swarm_sse(u, x_measured, sample_time, substeps, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, x0, v0, z0,
                       u_saturation, pos, index)
    costs[~np.isfinite(costs)] = np.inf
    return costs


def open_loop_sse(plant: Params | PlantArrays, u: np.ndarray, x_measured: np.ndarray, sample_time: float, *,
                  x0: float = 0.0, v0: float = 0.0, z0: float = 0.0, substeps: int = SUBSTEPS_DEFAULT,
                  u_saturation: float = U_SATURATION_V) -> float:
    """Eq. 33 (mm^2) of one free run against x_measured (mm) by the scalar kernel; +inf if it diverges."""
    u, x_measured, sample_time, substeps, u_saturation, x0, v0, z0 = _checked(
        u, x_measured, sample_time, substeps, u_saturation, x0, v0, z0)
    pa = as_plant(plant)
    cost = float(_open_loop_sse(u, x_measured, sample_time, substeps, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq,
                                x0, v0, z0, u_saturation))
    return cost if np.isfinite(cost) else float("inf")
