"""The friction formulas on plain numbers and arrays (model.md; eq. 29, 37, 38), defined once.

`FrictionParams` (params.py) and the static stage's swarm call these; the numba kernels and
`reference` carry their own copies of the same arithmetic, which the tests compare with.
Units: V, mm, s (or the campaign's declared x and u units). Arguments broadcast (NumPy
rules), so one call can evaluate a swarm of parameter rows (shape (m, 1)) at many speeds
(shape (n,)).

The static map in its general form (model.md "Static map forms")
-----------------------------------------------------------------
Per direction d = + (v >= 0) or - (v < 0), with a shared exponent delta::

    g_d(v) = a0_d + a1_d exp(-|v / v0_d|^delta)           (eq. 29 generalised)
    F_ss(v) = sign(v) g_d(v) + a2_d v - a3 s(v)            (eq. 37 generalised)

a0_+ = a0, a1_+ = a1, v0_+ = v0, a2_+ = a2; the negative direction's a0_neg, a1_neg,
v0_neg, a2_neg default to the positive ones and delta to 2: then it is model.md's map
exactly, evaluated by the very same operations. a1_d < 0 is a breakaway level below
Coulomb ("negative Stribeck": friction rising from low speed); g_d must stay > 0.
"""

from __future__ import annotations

import math

import numpy as np

#: The Stribeck exponent of model.md (eq. 29).
DELTA_MODEL = 2.0
#: The general map's extra parameters (params.json ``friction``), None = as model.md.
GENERAL_NAMES = ("a0_neg", "a1_neg", "v0_neg", "a2_neg", "delta")


def stribeck(a0, a1, v0, v_mm_s, delta=None):
    """g(v) = a0 + a1 exp(-|v/v0|^delta), V (eq. 29; delta None or 2: model.md's (v/v0)^2)."""
    v = np.asarray(v_mm_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if delta is None:
            return a0 + a1 * np.exp(-(v / v0) ** 2)
        return a0 + a1 * np.exp(-np.abs(v / v0) ** delta)


def asymmetry_ramp(v_mm_s, vb_mm_s):
    """s(v) = clip(-v/vb, 0, 1) (eq. 38 as settled in model.md): 1 in the negative direction."""
    v = np.asarray(v_mm_s, dtype=float)
    return np.clip(-v / vb_mm_s, 0.0, 1.0)


def is_model_map(a0_neg=None, a1_neg=None, v0_neg=None, a2_neg=None, delta=None) -> bool:
    """True when none of the general map's extra parameters is given (model.md's map)."""
    return a0_neg is None and a1_neg is None and v0_neg is None and a2_neg is None and delta is None


def directional_stribeck(a0, a1, v0, v_mm_s, a0_neg=None, a1_neg=None, v0_neg=None, delta=None):
    """g_d(v) of the general map (module docstring), V: the positive set for v >= 0, the negative for v < 0."""
    v = np.asarray(v_mm_s, dtype=float)
    if a0_neg is None and a1_neg is None and v0_neg is None:
        return stribeck(a0, a1, v0, v, delta)
    neg = v < 0
    a0n = a0 if a0_neg is None else a0_neg
    a1n = a1 if a1_neg is None else a1_neg
    v0n = v0 if v0_neg is None else v0_neg
    return np.where(neg, stribeck(a0n, a1n, v0n, v, delta), stribeck(a0, a1, v0, v, delta))


def steady_state_friction(a0, a1, v0, a2, a3, v_mm_s, vb_mm_s, a0_neg=None, a1_neg=None, v0_neg=None,
                          a2_neg=None, delta=None):
    """F_ss(v) = sign(v) g_d(v) + a2_d v - a3 s(v), V (eq. 37 for |v| >= vb); 0 carries no Coulomb part.

    a0, a1, a3 V; v0, v, vb mm/s; a2 V s/mm; the negative direction's a0_neg, a1_neg (V),
    v0_neg (mm/s), a2_neg (V s/mm) and the exponent delta as in the module docstring (None:
    model.md's map, the same operations as before the general form existed).
    """
    v = np.asarray(v_mm_s, dtype=float)
    if is_model_map(a0_neg, a1_neg, v0_neg, a2_neg, delta):
        return np.sign(v) * stribeck(a0, a1, v0, v) + a2 * v - a3 * asymmetry_ramp(v, vb_mm_s)
    g = directional_stribeck(a0, a1, v0, v, a0_neg, a1_neg, v0_neg, delta)
    viscous = a2 if a2_neg is None else np.where(v < 0, a2_neg, a2)
    return np.sign(v) * g + viscous * v - a3 * asymmetry_ramp(v, vb_mm_s)


def steady_bristle_deflection(a0: float, a1: float, v0: float, sigma0: float, v_mm_s: float,
                              a0_neg: float | None = None, a1_neg: float | None = None,
                              v0_neg: float | None = None, delta: float | None = None) -> float:
    """z_ss(v) = sign(v) g_d(v) / sigma0, mm: the bristle state of steady sliding at v (dz/dt = 0
    in eq. 38); 0 at rest. Scalars, in plain float arithmetic (`math.exp`) like the kernels."""
    v = float(v_mm_s)
    if v == 0.0:
        return 0.0
    if v < 0.0:
        a0 = a0 if a0_neg is None else a0_neg
        a1 = a1 if a1_neg is None else a1_neg
        v0 = v0 if v0_neg is None else v0_neg
    if delta is None:
        g = a0 + a1 * math.exp(-(v / v0) ** 2)
    else:
        g = a0 + a1 * math.exp(-abs(v / v0) ** delta)
    return math.copysign(g / sigma0, v)
