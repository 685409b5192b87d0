"""Slow, obviously-correct twin of `_effects_kernels` (style habit 5). Not for production.

Written from the effects' definitions (`mill_ident.twin.effects`) on top of `reference`'s
sub-step and feedforward: plain Python floats, the mode's step by `scipy.linalg.expm` of the
augmented matrix [[A, B], [0, 0]] h (Van Loan), the dry friction scaled by building a new
`reference.Plant` every sample. Units: x mm, v mm/s, u V, t s.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.linalg import expm

from ..units import U_SATURATION_V
from . import reference as ref


def mode_step(frequency_hz: float, damping: float, participation: float, h: float) -> np.ndarray:
    """The 3x3 matrix M with (q, q', a)_{next} = M (q, q', a) for q'' + 2 zeta w q' + w^2 q = -p a,
    a held over h s: expm([[0, 1, 0], [-w^2, -2 zeta w, -p], [0, 0, 0]] h)."""
    w = 2 * math.pi * frequency_hz
    augmented = np.array([[0.0, 1.0, 0.0], [-w * w, -2 * damping * w, -participation], [0.0, 0.0, 0.0]])
    return expm(augmented * h)


def _dry_scaled(plant: ref.Plant, factor: float) -> ref.Plant:
    """``plant`` with a0, a1 of both directions times ``factor``."""
    def times(value):
        return None if value is None else value * factor
    return replace(plant, a0=plant.a0 * factor, a1=plant.a1 * factor, a0_neg=times(plant.a0_neg),
                   a1_neg=times(plant.a1_neg))


def _controller(controller, kp, ki, kd, kv, e, e_before, integral, v_est, sample_time):
    """(u_fb V, integral mm s) of campaign-format.md's controllers, as `reference.closed_loop`."""
    if controller in ("pi", "pid"):
        integral += e * sample_time
    u_fb = {"none": 0.0, "p": kp * e, "pi": kp * e + ki * integral,
            "pd": kp * e + kd * (e - e_before) / sample_time,
            "pid": kp * e + ki * integral + kd * (e - e_before) / sample_time,
            "pv": kv * (kp * e - v_est)}[controller]
    return u_fb, integral


def closed_loop_with_effects(plant: ref.Plant, *, sample_time: float, substeps: int, reference,
                             controller: str = "none", kp: float = 0.0, ki: float = 0.0, kd: float = 0.0,
                             kv: float = 0.0, u_open=None, compensation=None, compensator: ref.Plant | None = None,
                             encoder_resolution: float = 0.0, measurement_noise=None, dac_lsb: float = 0.0,
                             u_saturation: float = U_SATURATION_V, disturbance=None, x0: float = 0.0,
                             v0: float = 0.0, delay: int = 0, mode: tuple[float, float, float] | None = None,
                             coulomb: tuple[float, float, float] | None = None) -> dict[str, np.ndarray]:
    """`reference.closed_loop` on a rig with effects: keys x_meas, u, x, v, x_scale, u_applied.

    delay: samples, the drive holds u[k - delay] (u[0] before); mode (Hz, zeta, p): the scale
    reads x + q, q driven by each sub-step's mean acceleration; coulomb (c, wavelength mm,
    centre mm): a0, a1 times 1 + c sin(2 pi (x_k - centre) / wavelength) over sample k.
    """
    n = len(reference)
    zeros = np.zeros(n)
    u_open = zeros if u_open is None else u_open
    dist = zeros if disturbance is None else disturbance
    noise = zeros if measurement_noise is None else measurement_noise
    comp_on = np.zeros(n, dtype=bool) if compensation is None else compensation
    out = {key: np.empty(n) for key in ("x_meas", "u", "x", "v", "x_scale", "u_applied")}
    h = sample_time / substeps
    step = mode_step(*mode, h) if mode is not None else np.eye(3)
    x, v, v_before, z, q, q_rate = float(x0), float(v0), float(v0), 0.0, 0.0, 0.0
    integral = 0.0
    e_before = x_meas_before = None
    for k in range(n):
        x_meas = x + q + float(noise[k])
        if encoder_resolution > 0:
            x_meas = math.floor(x_meas / encoder_resolution + 0.5) * encoder_resolution
        x_meas_before = x_meas if x_meas_before is None else x_meas_before
        e = float(reference[k]) - x_meas
        e_before = e if e_before is None else e_before
        v_est = (x_meas - x_meas_before) / sample_time
        u_fb, integral = _controller(controller, kp, ki, kd, kv, e, e_before, integral, v_est, sample_time)
        u_fb += float(u_open[k])
        u_ff = ref.feedforward(x_meas, v_est, u_fb, compensator) if (comp_on[k] and compensator is not None) else 0.0
        u = u_fb + u_ff
        if dac_lsb > 0:
            u = math.floor(u / dac_lsb + 0.5) * dac_lsb
        u = min(max(u, -u_saturation), u_saturation)
        out["x_meas"][k], out["u"][k], out["x"][k], out["v"][k], out["x_scale"][k] = x_meas, u, x, v, x + q
        held = out["u"][max(k - delay, 0)]
        out["u_applied"][k] = held
        p = plant if coulomb is None else _dry_scaled(
            plant, 1 + coulomb[0] * math.sin(2 * math.pi * (x - coulomb[2]) / coulomb[1]))
        drive = held - p.offset - float(dist[k]) - p.ripple(x, held)
        slope = p.ripple_slope(x, held)
        x_sample = x
        for _ in range(substeps):
            v_start = v
            x, v, v_before, z = ref.substep(p, x, v, v_before, z, drive, slope, x_sample, h)
            q, q_rate, _ = step @ np.array([q, q_rate, (v - v_start) / h])
            q, q_rate = float(q), float(q_rate)
        e_before, x_meas_before = e, x_meas
    return out
