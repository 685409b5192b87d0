"""The identified model's own frequency response x/u about a jog (issue 22), sampled as the campaign is.

About a steady jog at speed v the plant of model.md (eq. 14, 37) is, for small deviations,

    d(dv)/dt = K (du - c dv),      c = dF_ss/dv at v = a2_d + sign(v) g_d'(v)   (V s/mm)

the slope of the steady friction (viscous plus the Stribeck slope of the static map in the form
identified; the rigid stage's c_v when there is no friction section). The LuGre bristles
follow the steady map within their time constant g/(sigma0 |v|) (67 µs at 20 mm/s on the
dissertation's axis), short against the sample at jog speeds well above the Stribeck velocity,
and the ripple's terms are periodic in x: they average out over whole ripple periods. So

    G(s) = K / (s (s + K c))                  (mm/V)

and with the campaign's sample convention (row k: x at t_k, u[k] held over [t_k, t_k + T))
the response from the logged u to the logged x is its zero-order-hold discretisation G(z),
x[k+1] = A_d x[k] + B_d u[k], evaluated at z = exp(j 2 pi f T).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ..errors import StageError
from ..model.params import Params


def friction_slope_V_s_per_mm(params: Params, speed_mm_s: float) -> float:
    """c = dF_ss/dv at ``speed_mm_s`` (V s/mm), by a central difference of the steady map (module docstring).

    With no friction section, the rigid stage's c_v. Raises StageError without either.
    """
    if params.friction is None:
        if params.motor is None:
            raise StageError("the model's frequency response needs the 'motor' section (K, c_v)")
        return float(params.motor.c_v)
    step = 1e-4 * max(abs(speed_mm_s), 1.0)
    v = np.array([speed_mm_s - step, speed_mm_s + step])
    if abs(speed_mm_s) - step <= params.friction.vb:
        raise StageError(f"the jog speed {speed_mm_s:g} mm/s is too slow for a linear model about it: the "
                         f"friction's sign changes within {step:g} mm/s (vb {params.friction.vb:g} mm/s)")
    force = params.friction.steady_state(v)
    return float((force[1] - force[0]) / (2 * step))


def model_frf(params: Params, f_hz: np.ndarray, sample_time_s: float, speed_mm_s: float) -> np.ndarray:
    """The model's response x/u (mm/V, complex) at ``f_hz`` (Hz) about a jog at ``speed_mm_s`` (mm/s).

    K / (s (s + K c)) (module docstring) discretised with a zero-order hold at ``sample_time_s``
    (s), c from `friction_slope_V_s_per_mm`. Frequencies must lie in [0, Nyquist).
    """
    if params.motor is None:
        raise StageError("the model's frequency response needs the 'motor' section (K)")
    if not (isinstance(sample_time_s, (int, float)) and math.isfinite(sample_time_s) and sample_time_s > 0):
        raise StageError(f"sample_time_s must be a number > 0 (s), got {sample_time_s!r}")
    f = np.asarray(f_hz, dtype=float)
    if f.size and (not np.all(np.isfinite(f)) or f.min() < 0 or f.max() >= 0.5 / sample_time_s):
        raise StageError(f"f_hz must lie in [0, {0.5 / sample_time_s:g}) Hz (below Nyquist)")
    K = float(params.motor.K)
    pole = K * friction_slope_V_s_per_mm(params, speed_mm_s)  # 1/s
    a = np.array([[0.0, 1.0], [0.0, -pole]])
    b = np.array([[0.0], [K]])
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, np.array([[1.0, 0.0]]), np.zeros((1, 1))), sample_time_s,
                                             method="zoh")
    z = np.exp(2j * np.pi * f * sample_time_s)
    # C (zI - A_d)^-1 B_d for the 2x2 A_d, by its adjugate
    det = (z - ad[0, 0]) * (z - ad[1, 1]) - ad[0, 1] * ad[1, 0]
    first = ((z - ad[1, 1]) * bd[0, 0] + ad[0, 1] * bd[1, 0]) / det
    return cd[0, 0] * first + dd[0, 0]
