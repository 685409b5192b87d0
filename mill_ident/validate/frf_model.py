"""The identified model's own frequency response x/u about a jog (issue 22), sampled as the campaign is.

About a steady jog at speed v the plant of model.md (eq. 14, 37) is, for small deviations,

    d(dv)/dt = K (du - c dv),      c = dF_ss/dv at v = a2_d + sign(v) g_d'(v)   (V s/mm)

the slope of the steady friction (viscous plus the Stribeck slope of the static map in the form
identified; the rigid stage's c_v when there is no friction section). The LuGre bristles
follow the steady map within their time constant g/(sigma0 |v|) (67 µs at 20 mm/s on the
dissertation's axis), short against the sample at jog speeds well above the Stribeck velocity.
The ripple (eq. 16-17) scales the command by 1 - sum a_n sin th_n and adds a stiffness
sum (a_n u + b_n)(2 pi n/P) cos th_n: both periodic in x, so over whole ripple periods they
average out (their variation makes sidebands at f +- n v/P, not a change at f). So

    G(s) = K / (s (s + K c))                  (mm/V)

and with the campaign's sample convention (row k: x at t_k, u[k] held over [t_k, t_k + T))
the response from the logged u to the logged x is its zero-order-hold discretisation G(z),
x[k+1] = A_d x[k] + B_d u[k], evaluated at z = exp(j 2 pi f T). Over a stretch that is not a
whole number of ripple periods the ripple's averages are not zero (on the thesis-x twin's 10 s
frf run at 10 mm/s, 3.1 periods, they move the gain by up to 5e-4, twice its standard error,
and the stiffness matters below ~3 Hz); `model_frf` takes them into account when given the
positions the jog crossed.
"""

from __future__ import annotations

import math

import numpy as np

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


def ripple_average(params: Params, positions_mm: np.ndarray, command_V: float) -> tuple[float, float]:
    """The ripple's first-order terms about a jog over ``positions_mm`` (mm), at the mean command ``command_V``:
    (mean df_r/du = mean sum a_n sin th_n (1), mean df_r/dx = mean sum (a_n u0 + b_n)(2 pi n/P) cos th_n
    (V/mm)), th_n = 2 pi n x/P + q_n (eq. 16-17). (0, 0) without a ripple section."""
    ripple = params.ripple
    if ripple is None or not ripple.harmonics:
        return 0.0, 0.0
    x = np.asarray(positions_mm, dtype=float)
    du = dx = 0.0
    for h in ripple.harmonics:
        theta = 2 * np.pi * h.order * x / ripple.period + h.phase
        du += h.a * float(np.mean(np.sin(theta)))
        dx += (h.a * command_V + h.b) * 2 * np.pi * h.order / ripple.period * float(np.mean(np.cos(theta)))
    return du, dx


def steady_command_V(params: Params, speed_mm_s: float) -> float:
    """The model's mean command at a steady jog (V): F_ss(v) + offset (c_v v + f_c sign v + offset without friction)."""
    offset = params.motor.offset if params.motor is not None else 0.0
    if params.friction is None:
        return float(params.motor.c_v * speed_mm_s + params.motor.f_c * np.sign(speed_mm_s) + offset)
    return float(params.friction.steady_state(np.array([speed_mm_s]))[0] + offset)


def model_frf(params: Params, f_hz: np.ndarray, sample_time_s: float, speed_mm_s: float, *,
              positions_mm: np.ndarray | None = None) -> np.ndarray:
    """The model's response x/u (mm/V, complex) at ``f_hz`` (Hz) about a jog at ``speed_mm_s`` (mm/s).

    K / (s (s + K c)) (module docstring) discretised with a zero-order hold at ``sample_time_s``
    (s), c from `friction_slope_V_s_per_mm`. With ``positions_mm`` (the positions the jog
    crossed, mm), the ripple's terms averaged over them (`ripple_average`): over a stretch that
    is not a whole number of ripple periods they do not vanish, and the plant is
    K g_r / (s^2 + K c s + K k_r) with g_r = 1 - mean df_r/du and k_r = mean df_r/dx (V/mm).
    Frequencies must lie in [0, Nyquist).
    """
    if params.motor is None:
        raise StageError("the model's frequency response needs the 'motor' section (K)")
    if not (isinstance(sample_time_s, (int, float)) and math.isfinite(sample_time_s) and sample_time_s > 0):
        raise StageError(f"sample_time_s must be a number > 0 (s), got {sample_time_s!r}")
    f = np.asarray(f_hz, dtype=float)
    if f.size and (not np.all(np.isfinite(f)) or f.min() < 0 or f.max() >= 0.5 / sample_time_s):
        raise StageError(f"f_hz must lie in [0, {0.5 / sample_time_s:g}) Hz (below Nyquist)")
    K = float(params.motor.K)
    damping = K * friction_slope_V_s_per_mm(params, speed_mm_s)  # 1/s
    du, dx = (0.0, 0.0) if positions_mm is None else \
        ripple_average(params, positions_mm, steady_command_V(params, speed_mm_s))
    a = np.array([[0.0, 1.0], [-K * dx, -damping]])
    b = np.array([[0.0], [K * (1 - du)]])
    from scipy import signal  # on first use: scipy.signal costs every CLI start ~1 s

    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, np.array([[1.0, 0.0]]), np.zeros((1, 1))), sample_time_s,
                                             method="zoh")
    z = np.exp(2j * np.pi * f * sample_time_s)
    # C (zI - A_d)^-1 B_d for the 2x2 A_d, by its adjugate
    det = (z - ad[0, 0]) * (z - ad[1, 1]) - ad[0, 1] * ad[1, 0]
    first = ((z - ad[1, 1]) * bd[0, 0] + ad[0, 1] * bd[1, 0]) / det
    return cd[0, 0] * first + dd[0, 0]
