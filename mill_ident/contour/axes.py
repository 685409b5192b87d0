"""The two axes of the contour lab: loaded from a params.json, or the chapter 3 twin (dissertation 3.4).

An axis is a `Params` (model.md): the plant that is simulated and, unchanged, the model the
controllers use (the DSMCC's nominal b = K of eq. 52 and 58, the optional friction and ripple
feedforward). The cases of 3.4.4 change the plant only: the payload scales the Y axis's K
by m / (m + dm) (`payload_params`), the step disturbance is a signal (`simulate`).

What chapter 3 does not give, chosen here (and in docs/contour.md):

- The twin's axes are the dissertation's axis of chapter 2 (the thesis-x preset: ripple,
  LuGre friction) with K = 200.2 (X) and 341.7 (Y) mm/(s^2 V), the gains b_x and b_y of 3.4.
- The control period, 1 ms: the only one under which the defaults are consistent, since
  1 - q T = (0.8, 0.6) = C1p for q = (200, 400) 1/s (eq. 47 needs 0 < 1 - qT < 1: T < 2.5 ms).
- The moving mass of the Y axis, `AXIS_MASS_KG`: 16 kg (see the constant).
- Encoder 0.02 um (section 2.1), DAC 16 bit over +-10 V, white process noise 0.002 V per
  sample (the chapter 2 twin's rig), no further measurement noise.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import ContourError, MillIdentError
from ..model.params import MotorParams, Params, load_params
from ..twin import preset

#: The axes of the X-Y table, in the order of every (n, 2) signal.
AXES = ("X", "Y")
#: Gains b_x, b_y of dissertation 3.4: K of the X and Y twins, mm/(s^2 V).
TWIN_K = {"X": 200.2, "Y": 341.7}
#: Control period of the contour loops, s (see the module docstring).
CONTROL_PERIOD_S = 1e-3
#: Encoder resolution of X and Y, mm (0.02 um, dissertation 2.1).
ENCODER_RESOLUTION_MM = 2e-5
#: Std of the white force disturbance per sample, V (the chapter 2 twin's `TwinConfig.process_noise`).
PROCESS_NOISE_V = 0.002
#: Moving mass of each axis, kg. Not in the text. Y: chosen so that the PID's circle error
#: under the 4 kg payload grows as 3.4.4 reports (7.95 -> 8.7 um: the PID's radial error on
#: Y is about a / (K kp), so its 9 % growth on top of X's error needs m / (m + 4) ~ 0.8).
#: X carries Y: its mass follows from K_X / K_Y at the same motor (1.71 times Y's).
AXIS_MASS_KG = {"X": 16.0 * TWIN_K["Y"] / TWIN_K["X"], "Y": 16.0}
#: Payload of case B of 3.4.4, kg, on the Y axis.
PAYLOAD_KG = 4.0
PAYLOAD_AXIS = "Y"


def twin_axis(name: str) -> Params:
    """The chapter 3 twin of axis ``name`` ("X" or "Y"): the thesis-x truth with K = `TWIN_K`."""
    if name not in TWIN_K:
        raise ContourError(f"unknown axis {name!r}; expected one of {', '.join(AXES)}")
    truth, _ = preset("thesis-x")
    motor = replace(truth.motor, K=TWIN_K[name])
    return replace(truth, campaign=f"ch3-{name.lower()}", motor=motor)


def load_axis(path: str | Path, name: str) -> Params:
    """The model of a params.json (a fit's or a twin truth) for axis ``name``; ContourError when unusable.

    The contour lab needs the ``motor`` section (K of eq. 52, 58); ripple and friction are
    simulated when present.
    """
    p = Path(path)
    try:
        params = load_params(p)
    except MillIdentError as exc:
        raise ContourError(f"--{name.lower()}: {exc}") from None
    if params.motor is None:
        raise ContourError(f"{p}: 'motor' section is missing; the {name} axis needs its motor constant K "
                           f"(run 'mill-ident fit' with a rigid run)")
    return params


def payload_params(params: Params, *, axis_mass_kg: float, payload_kg: float) -> Params:
    """``params`` carrying a payload: K scaled by m / (m + dm) (K = kd km / m, model.md eq. 14).

    Friction and ripple are forces over kd km (V) and stay as they are.
    """
    if not axis_mass_kg > 0 or not payload_kg >= 0:
        raise ContourError(f"payload needs an axis mass > 0 kg and a payload >= 0 kg, got {axis_mass_kg}, {payload_kg}")
    motor: MotorParams = params.motor
    return replace(params, motor=replace(motor, K=motor.K * axis_mass_kg / (axis_mass_kg + payload_kg)))
