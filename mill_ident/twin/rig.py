"""The twin rig: its imperfect compensator, its noise, and running one logged experiment."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..model.effects_loop import closed_loop_with_effects
from ..model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams
from ..model.simulate import ClosedLoopResult, LoopSettings, simulate_closed_loop

if TYPE_CHECKING:
    from .config import TwinConfig


def perturbed_compensator(truth: Params, relative_error: float, rng: np.random.Generator) -> Params:
    """The rig's feedforward model: the truth with each parameter off by ~``relative_error``.

    Amplitudes, friction and K scale by (1 + e N(0,1)); phases shift by e N(0,1) rad; the
    period, whose error accumulates over travel, by e/50 relative. Non-negative stays so.
    """
    def scale(value: float) -> float:
        return float(value * (1.0 + relative_error * rng.standard_normal()))

    motor = truth.motor
    if motor is not None:
        motor = MotorParams(K=scale(motor.K), c_v=abs(scale(motor.c_v)), f_c=abs(scale(motor.f_c)),
                            offset=scale(motor.offset))
    ripple = truth.ripple
    if ripple is not None:
        ripple = RippleParams(
            period=float(ripple.period * (1.0 + relative_error / 50.0 * rng.standard_normal())),
            harmonics=tuple(Harmonic(h.order, scale(h.a), scale(h.b),
                                     float(h.phase + relative_error * rng.standard_normal()))
                            for h in ripple.harmonics))
    friction = truth.friction
    if friction is not None:
        friction = FrictionParams(a0=abs(scale(friction.a0)), a1=abs(scale(friction.a1)),
                                  v0=abs(scale(friction.v0)), a2=abs(scale(friction.a2)),
                                  a3=abs(scale(friction.a3)), sigma0=friction.sigma0,
                                  sigma1=friction.sigma1, a3_dyn=friction.a3_dyn, vb=friction.vb)
    return replace(truth, motor=motor, ripple=ripple, friction=friction)


def pid_gains(motor_constant: float, pole_rad_s: float) -> dict[str, float]:
    """PID gains placing a triple closed-loop pole at -pole on K/s^2 (V/mm, V/(mm s), V s/mm).

    s^3 + K kd s^2 + K kp s + K ki = (s + w)^3. (A PI law cannot stabilise a double
    integrator, so the dissertation's "PI" jog controller is read as PID.)
    """
    w = pole_rad_s
    return {"kp": 3 * w * w / motor_constant, "ki": w ** 3 / motor_constant, "kd": 3 * w / motor_constant}


def run_loop(truth: Params, cfg: TwinConfig, rng: np.random.Generator, *, reference: np.ndarray,
             controller: dict | None = None, u_open: np.ndarray | None = None,
             compensation: np.ndarray | None = None, compensator: Params | None = None,
             x0: float = 0.0, v0: float = 0.0) -> ClosedLoopResult:
    """One experiment on the rig: noise drawn from ``rng``, encoder and DAC quantisation, saturation.

    With ``cfg.effects`` all off, `simulate_closed_loop` (the campaigns of before, bit for bit);
    otherwise `effects_loop.closed_loop_with_effects` with the effects of `twin.effects`, the
    drift's phase drawn from ``rng`` after the noise (`drift_disturbance`).
    """
    n = reference.size
    controller = controller or {"type": "none"}
    dist = cfg.process_noise * rng.standard_normal(n) if cfg.process_noise > 0 else None
    meas = cfg.measurement_noise * rng.standard_normal(n) if cfg.measurement_noise > 0 else None
    settings = LoopSettings(encoder_resolution=cfg.encoder_resolution, dac_bits=cfg.dac_bits,
                            substeps=cfg.substeps)
    loop = dict(sample_time=cfg.sample_time, reference=reference, controller_type=controller["type"],
                kp=controller.get("kp", 0.0), ki=controller.get("ki", 0.0), kd=controller.get("kd", 0.0),
                kv=controller.get("kv", 0.0), u_open=u_open, compensation=compensation, compensator=compensator,
                settings=settings, x0=x0, v0=v0, measurement_noise=meas)
    fx = cfg.effects
    if not fx.any:
        return simulate_closed_loop(truth, disturbance=dist, **loop)
    if fx.drift_V > 0:
        drift = drift_disturbance(fx.drift_V, fx.drift_period_s, n, cfg.sample_time, rng)
        dist = drift if dist is None else dist + drift
    return closed_loop_with_effects(
        truth, disturbance=dist, drive_delay_samples=fx.drive_delay_samples,
        mode_frequency_hz=fx.mode_frequency_hz, mode_damping=fx.mode_damping,
        mode_participation=fx.mode_participation, coulomb_variation=fx.coulomb_variation,
        coulomb_wavelength_mm=fx.coulomb_wavelength_mm, coulomb_center_mm=fx.coulomb_center_mm, **loop)


def drift_disturbance(amplitude_V: float, period_s: float, n: int, sample_time_s: float,
                      rng: np.random.Generator) -> np.ndarray:
    """The slow drift (V per sample): amplitude sin(2 pi t_k / period + phase), t_k = k T from the
    run's start, the phase uniform on [0, 2 pi) from one draw of ``rng``."""
    phase = float(rng.uniform(0.0, 2 * np.pi))
    return amplitude_V * np.sin(2 * np.pi * (np.arange(n) * sample_time_s) / period_s + phase)
