"""The friction formulas on plain numbers and arrays (model.md; eq. 29, 37, 38), defined once.

`FrictionParams` (params.py) and the static stage's swarm call these; the numba kernels and
`reference` carry their own copies of the same arithmetic, which the tests compare with.
Units: V, mm, s. Arguments broadcast (NumPy rules), so one call can evaluate a swarm of
parameter rows (shape (m, 1)) at many speeds (shape (n,)).
"""

from __future__ import annotations

import math

import numpy as np


def stribeck(a0, a1, v0, v_mm_s):
    """g(v) = a0 + a1 exp(-(v/v0)^2), V (eq. 29); a0, a1 V, v0 and v mm/s."""
    v = np.asarray(v_mm_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return a0 + a1 * np.exp(-(v / v0) ** 2)


def asymmetry_ramp(v_mm_s, vb_mm_s):
    """s(v) = clip(-v/vb, 0, 1) (eq. 38 as settled in model.md): 1 in the negative direction."""
    v = np.asarray(v_mm_s, dtype=float)
    return np.clip(-v / vb_mm_s, 0.0, 1.0)


def steady_state_friction(a0, a1, v0, a2, a3, v_mm_s, vb_mm_s):
    """F_ss(v) = sign(v) g(v) + a2 v - a3 s(v), V (eq. 37 for |v| >= vb); 0 carries no Coulomb part.

    a0, a1, a3 V; v0, v, vb mm/s; a2 V s/mm.
    """
    v = np.asarray(v_mm_s, dtype=float)
    return np.sign(v) * stribeck(a0, a1, v0, v) + a2 * v - a3 * asymmetry_ramp(v, vb_mm_s)


def steady_bristle_deflection(a0: float, a1: float, v0: float, sigma0: float, v_mm_s: float) -> float:
    """z_ss(v) = sign(v) g(v) / sigma0, mm: the bristle state of steady sliding at v (dz/dt = 0
    in eq. 38); 0 at rest. Scalars, in plain float arithmetic (`math.exp`) like the kernels."""
    v = float(v_mm_s)
    if v == 0.0:
        return 0.0
    g = a0 + a1 * math.exp(-(v / v0) ** 2)
    return math.copysign(g / sigma0, v)
