"""The decoupled PID of dissertation 3.4: one PID per axis on its own position error, no feedforward.

u = kp e + ki sum(e T) + kd (e_k - e_k-1) / T, e = r - x_m (V, mm, s), as the rig's `pid`
(`model._closed_loop_kernels._feedback`). Continuous closed loop on the double integrator
K / s^2 (eq. 51): s^3 + K kd s^2 + K kp s + K ki = 0; `pid_poles` gives its dominant pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ContourError


@dataclass(frozen=True)
class PIDGains:
    """Gains of one axis: kp V/mm, ki V/(mm s), kd V s/mm (dissertation 3.4)."""

    kp: float
    ki: float
    kd: float

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ContourError(f"PID gain {name} must be a finite number >= 0, got {value!r}")


#: Dissertation 3.4: X kp 600, kd 2.5, ki 50; Y kp 400, kd 1.6, ki 40.
DISSERTATION_PID = {"X": PIDGains(kp=600.0, ki=50.0, kd=2.5), "Y": PIDGains(kp=400.0, ki=40.0, kd=1.6)}


@dataclass(frozen=True)
class PolePair:
    """The dominant complex pole pair of a loop: natural frequency rad/s, damping ratio, and all poles."""

    natural_frequency_rad_s: float
    damping: float
    poles: tuple[complex, ...]


def pid_poles(gains: PIDGains, K: float) -> PolePair:
    """Poles of s^3 + K kd s^2 + K kp s + K ki (PID on K / s^2, K in mm/(s^2 V)) and the complex pair's
    natural frequency and damping (3.4: about 346 rad/s, 0.72 for X; 369 rad/s, 0.74 for Y)."""
    poles = np.roots([1.0, K * gains.kd, K * gains.kp, K * gains.ki])
    pair = [p for p in poles if p.imag > 0]
    if not pair:
        raise ContourError(f"PID {gains} on K = {K} has no complex pole pair")
    p = pair[0]
    wn = abs(p)
    return PolePair(float(wn), float(-p.real / wn), tuple(complex(x) for x in poles))
