"""The experiments of dissertation chapter 2, and the presliding run of model.md, as the twin rig logs them.

Each function returns ``(entry, columns)``: the ``[[runs]]`` manifest entry and the logged
columns (t s, u V, x mm, r mm, u_comp V) for `mill_ident.campaign.write_campaign`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..model.params import MotorParams, Params
from .rig import pid_gains, run_loop

if TYPE_CHECKING:
    from .config import TwinConfig

Columns = dict[str, np.ndarray]


def _time(cfg: TwinConfig, duration: float) -> np.ndarray:
    n = int(round(duration / cfg.sample_time))
    return np.arange(n) * cfg.sample_time


def _ramp(t: np.ndarray, x0: float, speed: float, acceleration: float, start: float = 0.2) -> np.ndarray:
    """Reference of a jog: rest until ``start``, constant acceleration to ``speed``, then constant speed."""
    ta = abs(speed) / acceleration
    tau = np.clip(t - start, 0.0, None)
    accel_part = 0.5 * np.sign(speed) * acceleration * np.minimum(tau, ta) ** 2
    return x0 + accel_part + speed * np.clip(tau - ta, 0.0, None)


def _log(t: np.ndarray, res, reference: np.ndarray | None, with_comp: bool) -> Columns:
    cols = {"t": t, "u": res.u, "x": res.x_meas}
    if reference is not None:
        cols["r"] = reference
    if with_comp:
        cols["u_comp"] = res.u_comp
    return cols


def ripple_jog(truth: Params, cfg: TwinConfig, rng, rig: Params, index: int, load: float):
    """Constant-speed jog under PID with a constant load (section 2.3, Fig. 12-15)."""
    period = truth.ripple.period if truth.ripple is not None else 30.0
    duration = cfg.ripple_settle + cfg.ripple_periods * period / cfg.ripple_speed
    t = _time(cfg, duration)
    x0 = float(rng.uniform(-100.0, 0.0))
    r = _ramp(t, x0, cfg.ripple_speed, cfg.ramp_acceleration)
    gains = pid_gains(rig.motor.K, cfg.pid_pole)
    ctrl = {"type": "pid", **gains}
    # A constant load force pulls on the mover: in V it adds to the disturbance d (eq. 14).
    res = _with_load(truth, cfg, rng, r, ctrl, x0, load)
    entry = {"file": f"ripple_load{index}", "kind": "ripple", "speed": cfg.ripple_speed,
             "load": f"{load:+.2f} V", "controller": ctrl}
    return entry, _log(t, res, r, False)


def _with_load(truth, cfg, rng, r, ctrl, x0, load):
    loaded = truth.with_(motor=MotorParams(truth.motor.K, truth.motor.c_v, truth.motor.f_c,
                                           truth.motor.offset + load))
    return run_loop(loaded, cfg, rng, reference=r, controller=ctrl, x0=x0)


def rigid_run(truth: Params, cfg: TwinConfig, rng, rig: Params):
    """Open-loop, high-speed, single-direction excitation (section 2.4, Fig. 22)."""
    t = _time(cfg, cfg.rigid_duration)
    fr = rig.friction
    breakaway = (fr.a0 + fr.a1 + fr.a3) if fr is not None else rig.motor.f_c
    level = max(cfg.rigid_level, 2.0 * breakaway + cfg.rigid_swing)
    u_open = -(level + cfg.rigid_swing * np.sin(2 * math.pi * 0.5 * t))
    x0 = float(rng.uniform(100.0, 200.0))
    res = run_loop(truth, cfg, rng, reference=np.zeros(t.size), u_open=u_open, x0=x0)
    entry = {"file": "rigid", "kind": "rigid"}
    return entry, _log(t, res, None, False)


def static_run(truth: Params, cfg: TwinConfig, rng, rig: Params, speed: float):
    """Constant-speed run under closed loop: one point of the static map (section 2.5.3)."""
    period = truth.ripple.period if truth.ripple is not None else 30.0
    duration = min(max(2.0 + period / abs(speed), cfg.static_min_duration), cfg.static_max_duration)
    t = _time(cfg, duration)
    x0 = float(rng.uniform(-50.0, 50.0))
    r = _ramp(t, x0, speed, cfg.ramp_acceleration)
    ctrl = {"type": "pid", **pid_gains(rig.motor.K, cfg.pid_pole)}
    res = run_loop(truth, cfg, rng, reference=r, controller=ctrl, x0=x0)
    sign = "p" if speed > 0 else "m"
    entry = {"file": f"static_{sign}{abs(speed):g}".replace(".", "_"), "kind": "static",
             "speed": float(speed), "controller": ctrl}
    return entry, _log(t, res, r, False)


def dynamic_run(truth: Params, cfg: TwinConfig, rng, rig: Params):
    """Open-loop small slow sinusoid that makes the axis stick and slip (Fig. 26)."""
    t = _time(cfg, cfg.dynamic_duration)
    fr = rig.friction
    breakaway = (fr.a0 + fr.a1) if fr is not None else rig.motor.f_c
    amplitude = cfg.dynamic_amplitude_ratio * breakaway
    u_open = amplitude * np.sin(2 * math.pi * cfg.dynamic_frequency * t)
    x0 = float(rng.uniform(-20.0, 20.0))
    res = run_loop(truth, cfg, rng, reference=np.zeros(t.size), u_open=u_open, x0=x0)
    entry = {"file": "dynamic", "kind": "dynamic"}
    return entry, _log(t, res, None, False)


def presliding_reference(cfg: TwinConfig) -> tuple[np.ndarray, tuple[tuple[float, slice], ...]]:
    """The presliding protocol as offsets from the hold point x0 (mm), and where each burst is.

    A hold of ``presliding_hold`` s at 0, then for each amplitude a of ``presliding_amplitudes``
    ``a sin(2 pi f t)`` over ``presliding_cycles`` whole cycles at ``presliding_frequency`` f
    followed by another hold. Returns (r - x0 per sample, ((a, samples of its burst), ...)).
    """
    hold = int(round(cfg.presliding_hold / cfg.sample_time))
    burst = int(round(cfg.presliding_cycles / cfg.presliding_frequency / cfg.sample_time))
    phase = 2 * math.pi * cfg.presliding_frequency * np.arange(burst) * cfg.sample_time
    parts, bursts, start = [np.zeros(hold)], [], hold
    for amplitude in cfg.presliding_amplitudes:
        parts += [amplitude * np.sin(phase), np.zeros(hold)]
        bursts.append((float(amplitude), slice(start, start + burst)))
        start += burst + hold
    return np.concatenate(parts), tuple(bursts)


def presliding_run(truth: Params, cfg: TwinConfig, rng, rig: Params):
    """Micro-reversals about a held point under PID, compensation off (model.md, "the presliding experiment").

    The reference is `presliding_reference` about a random x0. The bursts mean what
    they say only if x follows r: below breakaway the axis is a spring of stiffness
    sigma0 (V/mm) on the bristles, and the loop moves it by the reference amplitude
    only where the controller's dynamic stiffness |C(j 2 pi f)| is well above sigma0.
    The jogs' PID (triple pole at 60 rad/s) has |C| = 54 V/mm at 2 Hz, below the
    dissertation axis' 120 V/mm, and moves x by only 40 % of the smallest bursts. A
    triple pole at ``presliding_pid_pole`` = 150 rad/s gives |C| = 790 V/mm (6.6 sigma0;
    2.6 sigma0 at 300 V/mm): x follows r within a few percent, so the 0.5 and 1 µm bursts
    deflect the bristles well under (a0 + a1)/sigma0 (2.9 µm) and stay in pre-sliding, the
    2 µm ones approach it, and the 10-50 µm ones slide. (The ripple force at x0, held by
    the bristles, preloads them by up to a third of that range.) The pole is still slow
    against the sampling (pole x T = 0.15 at 1 ms, 0.3 at 2 ms), so the sampled loop
    behaves as designed, and near the dissertation's tracking loop (|pole| 189 rad/s).
    Gains from the rig's K.
    """
    offsets, _ = presliding_reference(cfg)
    t = np.arange(offsets.size) * cfg.sample_time
    x0 = float(rng.uniform(-20.0, 20.0))
    r = x0 + offsets
    ctrl = {"type": "pid", **pid_gains(rig.motor.K, cfg.presliding_pid_pole)}
    res = run_loop(truth, cfg, rng, reference=r, controller=ctrl, x0=x0)
    entry = {"file": "presliding", "kind": "presliding", "controller": ctrl, "compensation": False}
    return entry, _log(t, res, r, False)


def step_run(truth: Params, cfg: TwinConfig, rng, rig: Params):
    """P-controlled step of r with the rig's compensation on (section 2.6.1, Fig. 29)."""
    t = _time(cfg, cfg.step_duration)
    x0 = float(rng.uniform(-20.0, 20.0))
    r = np.where(t >= 0.5, x0 + cfg.step_size, x0)
    ctrl = {"type": "p", "kp": cfg.step_kp}
    res = run_loop(truth, cfg, rng, reference=r, controller=ctrl, x0=x0,
                   compensation=np.ones(t.size, dtype=bool), compensator=rig)
    entry = {"file": "step", "kind": "step", "controller": ctrl, "compensation": True}
    return entry, _log(t, res, r, True)


def tracking_run(truth: Params, cfg: TwinConfig, rng, rig: Params):
    """PD pole-placement tracking of a sinusoid, compensation on from part way (2.6.2, Fig. 30-31)."""
    t = _time(cfg, cfg.tracking_duration)
    re, im = cfg.tracking_poles
    ctrl = {"type": "pd", "kp": (re * re + im * im) / rig.motor.K, "kd": 2.0 * re / rig.motor.K}
    x0 = float(rng.uniform(-20.0, 20.0))
    omega = 2 * math.pi * cfg.tracking_frequency
    r = x0 + cfg.tracking_amplitude * np.sin(omega * t)
    # The log starts with the axis already following the sinusoid (as a rig's trigger would).
    res = run_loop(truth, cfg, rng, reference=r, controller=ctrl, x0=x0, v0=cfg.tracking_amplitude * omega,
                   compensation=t >= cfg.tracking_compensation_from, compensator=rig)
    entry = {"file": "tracking", "kind": "tracking", "controller": ctrl,
             "compensation_from": cfg.tracking_compensation_from}
    return entry, _log(t, res, r, True)


def frf_lines(cfg: TwinConfig) -> np.ndarray:
    """The multisine's line frequencies, Hz: the multiples k / frf_period_s of the period's grid
    from frf_f_min_hz to frf_f_max_hz (both included when on the grid)."""
    period = cfg.frf_period_s
    k = np.arange(math.ceil(cfg.frf_f_min_hz * period - 1e-9), math.floor(cfg.frf_f_max_hz * period + 1e-9) + 1)
    return k / period


def reference_to_command(frequencies_hz: np.ndarray, motor_constant: float, gains: dict[str, float],
                         sample_time: float) -> np.ndarray:
    """T_ur(e^{j w T}) = C / (1 + C P), V/mm: the sampled loop's command per reference, at ``frequencies_hz``.

    P(z): the zero-order-hold equivalent of K / s^2 (`scipy.signal.cont2discrete`: x[k+1] is the
    first position u[k] moves; K mm/(s^2 V)); C(z) = kp + ki T z / (z - 1) + kd (1 - 1/z) / T, the
    PID law of the closed-loop kernel (integral updated before use, backward-difference derivative).
    Viscous friction (K c_v ~ 2 1/s) is left out: it matters only far below the lines.
    """
    from scipy.signal import cont2discrete  # on first use: scipy.signal costs every CLI start ~1 s

    num, den, _ = cont2discrete(([motor_constant], [1.0, 0.0, 0.0]), sample_time, method="zoh")
    z = np.exp(1j * 2 * math.pi * np.asarray(frequencies_hz) * sample_time)
    plant = np.polyval(np.ravel(num), z) / np.polyval(den, z)
    kp, ki, kd = gains["kp"], gains.get("ki", 0.0), gains.get("kd", 0.0)
    control = kp + ki * sample_time * z / (z - 1.0) + kd * (1.0 - 1.0 / z) / sample_time
    return control / (1.0 + control * plant)


def frf_excitation(cfg: TwinConfig, rig: Params, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The multisine added to the frf run's reference: (line frequencies Hz, r offset per sample mm).

    Designed in the command: every line should put ``frf_amplitude`` V into u, with Schroeder
    phases phi_k = -pi k (k - 1) / N (k = 1..N; a low crest factor for equal lines) or, with
    ``frf_phases = "random"``, phases uniform on [0, 2 pi) from the run's stream ``rng``. The
    reference line k is that command line divided by the nominal loop's T_ur (`reference_to_command`,
    the rig's K and the jogs' PID), so r falls off as 1/f^2 below the loop's bandwidth and as 1/f
    above it, while u stays flat. The sum is periodic in ``frf_period_s``; it fades in with a
    raised cosine over ``frf_fade_s`` once the jog has reached its speed, and is whole from then on.
    """
    freqs = frf_lines(cfg)
    count = freqs.size
    if cfg.frf_phases == "random":
        phases = rng.uniform(0.0, 2 * math.pi, count)
    else:
        k = np.arange(1, count + 1)
        phases = -math.pi * k * (k - 1) / count
    gain = reference_to_command(freqs, rig.motor.K, pid_gains(rig.motor.K, cfg.pid_pole), cfg.sample_time)
    amplitude = cfg.frf_amplitude / np.abs(gain)  # mm per line
    t = _time(cfg, cfg.frf_settle_s + cfg.frf_periods * cfg.frf_period_s)
    offset = np.zeros(t.size)
    for f, a, phase in zip(freqs, amplitude, phases - np.angle(gain)):
        offset += a * np.cos(2 * math.pi * f * t + phase)
    fade_from = _ramp_end(cfg)
    fade = 0.5 - 0.5 * np.cos(math.pi * np.clip((t - fade_from) / cfg.frf_fade_s, 0.0, 1.0))
    return freqs, offset * fade


def _ramp_end(cfg: TwinConfig) -> float:
    """s: when the frf jog's reference reaches its speed (`_ramp` starts at 0.2 s)."""
    return 0.2 + abs(cfg.frf_speed) / cfg.ramp_acceleration


def frf_run(truth: Params, cfg: TwinConfig, rng, rig: Params):
    """A measured frequency response's run (issue 22): the jogs' PID on a constant-speed jog with a
    periodic multisine (`frf_excitation`) added to the reference.

    The jog keeps the axis moving one way, so friction stays kinetic (no velocity reversal: the
    multisine's speed swing stays well below ``frf_speed``); ``frf_settle_s`` s of rest, ramp,
    fade-in and settling come before the ``frf_periods`` whole periods the analysis uses
    (``excitation.start_s``). x0 is drawn from ``rng`` before the phases.
    """
    duration = cfg.frf_settle_s + cfg.frf_periods * cfg.frf_period_s
    t = _time(cfg, duration)
    x0 = float(rng.uniform(-100.0, 0.0))
    _, offset = frf_excitation(cfg, rig, rng)
    r = _ramp(t, x0, cfg.frf_speed, cfg.ramp_acceleration) + offset
    ctrl = {"type": "pid", **pid_gains(rig.motor.K, cfg.pid_pole)}
    res = run_loop(truth, cfg, rng, reference=r, controller=ctrl, x0=x0)
    excitation = {"signal": "multisine", "added_to": "reference", "f_min_hz": float(cfg.frf_f_min_hz),
                  "f_max_hz": float(cfg.frf_f_max_hz), "period_s": float(cfg.frf_period_s),
                  "start_s": float(cfg.frf_settle_s)}
    entry = {"file": "frf", "kind": "frf", "speed": float(cfg.frf_speed), "controller": ctrl,
             "excitation": excitation}
    return entry, _log(t, res, r, False)
