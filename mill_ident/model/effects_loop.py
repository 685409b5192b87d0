"""A closed-loop run on a rig with effects the model lacks: drive delay, a structural mode, dry
friction varying along the stroke (issue 22; `mill_ident.twin.effects.UnmodelledEffects`
defines them, `_effects_kernels` says how they are simulated).

- `closed_loop_with_effects`: `simulate.simulate_closed_loop` with the effects, returning an
  `EffectsLoopResult` (its fields and the scale's true reading and the applied command).
- `mode_matrices`: the exact (ZOH) discretisation of the mode q'' + 2 zeta w q' + w^2 q = -p a.

With every effect off `closed_loop_with_effects` gives `simulate_closed_loop`'s bits.
`reference_effects.closed_loop_with_effects` is the plain-Python twin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import StageError
from ..units import CONTROLLER_CODES
from ._effects_kernels import _closed_loop_effects
from .params import Params
from .simulate import (ClosedLoopResult, LoopSettings, PlantArrays, as_plant, check_finite, check_loop_arguments,
                       check_signal, feedforward_inputs)


@dataclass(frozen=True, eq=False)
class EffectsLoopResult(ClosedLoopResult):
    """A closed-loop run on a rig with effects: `ClosedLoopResult` (x_meas is the scale's reading
    after noise and encoder, x the motor's true position) and two more signals per sample."""

    x_scale: np.ndarray  # mm, x + q: what the scale reads before noise and quantisation
    u_applied: np.ndarray  # V, the command the drive held over the sample (u delayed)


def mode_matrices(frequency_hz: float, damping: float, participation: float,
                  step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad (2, 2), Bd (2,)): (q, q')_{next} = Ad (q, q') + Bd a over a step of ``step_s`` s with the
    acceleration a (mm/s^2) held, exactly, for q'' + 2 zeta w q' + w^2 q = -p a
    (w = 2 pi ``frequency_hz``, zeta ``damping``, p ``participation``; q mm).

    ``participation`` 0: identity and zeros (no mode). By `scipy.signal.cont2discrete` (ZOH).
    """
    if participation == 0.0:
        return np.eye(2), np.zeros(2)
    w = 2 * math.pi * frequency_hz
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * damping * w]])
    b = np.array([[0.0], [-participation]])
    from scipy.signal import cont2discrete  # on first use: scipy.signal costs every CLI start ~1 s

    ad, bd, *_ = cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), step_s, method="zoh")
    return np.ascontiguousarray(ad), np.ascontiguousarray(bd[:, 0])


def _check_effects(drive_delay_samples, mode, coulomb) -> None:
    """StageError naming the effect unless each is in its range (`UnmodelledEffects` has the same)."""
    if isinstance(drive_delay_samples, bool) or not isinstance(drive_delay_samples, (int, np.integer)) \
            or drive_delay_samples < 0:
        raise StageError(f"drive_delay_samples must be an integer >= 0, got {drive_delay_samples!r}")
    frequency, damping, participation = (check_finite(name, value) for name, value in zip(
        ("mode_frequency_hz", "mode_damping", "mode_participation"), mode))
    if not 0 <= participation < 1:
        raise StageError(f"mode_participation must be in [0, 1), got {participation!r}")
    if participation > 0 and not (frequency > 0 and damping > 0):
        raise StageError(f"a structural mode needs mode_frequency_hz > 0 and mode_damping > 0, "
                         f"got {frequency!r} and {damping!r}")
    variation, wavelength, _center = (check_finite(name, value) for name, value in zip(
        ("coulomb_variation", "coulomb_wavelength_mm", "coulomb_center_mm"), coulomb))
    if not 0 <= variation < 1:
        raise StageError(f"coulomb_variation must be in [0, 1), got {variation!r}")
    if not wavelength > 0:
        raise StageError(f"coulomb_wavelength_mm must be > 0, got {wavelength!r}")


def closed_loop_with_effects(params: Params | PlantArrays, *, sample_time: float, reference: np.ndarray,
                             controller_type: str = "none", kp: float = 0.0, ki: float = 0.0, kd: float = 0.0,
                             kv: float = 0.0, u_open: np.ndarray | None = None,
                             compensation: np.ndarray | None = None, compensator: Params | None = None,
                             u_comp_given: np.ndarray | None = None, settings: LoopSettings = LoopSettings(),
                             x0: float = 0.0, v0: float = 0.0, z0: float = 0.0,
                             measurement_noise: np.ndarray | None = None, disturbance: np.ndarray | None = None,
                             drive_delay_samples: int = 0, mode_frequency_hz: float = 0.0,
                             mode_damping: float = 0.04, mode_participation: float = 0.0,
                             coulomb_variation: float = 0.0, coulomb_wavelength_mm: float = 400.0,
                             coulomb_center_mm: float = 0.0) -> EffectsLoopResult:
    """`simulate.simulate_closed_loop` (the same arguments, units and checks) on a rig with effects.

    drive_delay_samples n: the drive holds u[k - n] over sample k (u[0] while k < n); the
    result's u is the command sent, u_applied the one held. A mode (Hz, 1, 1): the scale reads
    x + q, q'' + 2 zeta w q' + w^2 q = -p x'', w = 2 pi mode_frequency_hz. coulomb_variation c
    (1), coulomb_wavelength_mm lambda, coulomb_center_mm x_c: a0 and a1 of both directions times
    1 + c sin(2 pi (x - x_c) / lambda) at each sample's true x. A drift goes into ``disturbance``.
    """
    r, sample_time, (kp, ki, kd, kv), (x0, v0, z0) = check_loop_arguments(
        controller=(controller_type, CONTROLLER_CODES, "unknown"), settings=("settings", settings),
        reference=("reference", reference), sample_time=("sample_time", sample_time), gains=(kp, ki, kd, kv),
        state=(("x0", x0), ("v0", v0), ("z0", z0)))
    _check_effects(drive_delay_samples, (mode_frequency_hz, mode_damping, mode_participation),
                   (coulomb_variation, coulomb_wavelength_mm, coulomb_center_mm))
    n = r.size

    def signal(name, a):
        return np.zeros(n) if a is None else check_signal(name, a, n)

    comp_on, ff_mode, given, (comp, corders, cha, chb, chq) = feedforward_inputs(
        n, compensation, compensator, u_comp_given)
    ad, bd = mode_matrices(mode_frequency_hz, mode_damping, mode_participation, sample_time / settings.substeps)
    pa = as_plant(params)
    outs = [np.empty(n) for _ in range(7)]
    _closed_loop_effects(sample_time, int(settings.substeps), pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, x0, v0, z0,
                         CONTROLLER_CODES[controller_type], kp, ki, kd, kv, r, signal("u_open", u_open), comp_on,
                         ff_mode, given, comp, corders, cha, chb, chq, float(settings.encoder_resolution),
                         signal("measurement_noise", measurement_noise), float(settings.dac_lsb),
                         float(settings.u_saturation), signal("disturbance", disturbance),
                         int(drive_delay_samples), ad, bd, float(coulomb_variation),
                         2 * math.pi / float(coulomb_wavelength_mm), float(coulomb_center_mm), *outs)
    return EffectsLoopResult(*outs)
