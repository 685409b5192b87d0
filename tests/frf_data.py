"""Stand-in frf runs for the FRF analysis (validate/frf*.py) until the twin logs its own frf run.

A constant-speed jog under the rig's PID (twin.rig.pid_gains, triple pole at -60 rad/s) with a
Schroeder-phased multisine added to the reference, simulated by
`mill_ident.model.simulate.simulate_closed_loop` through `twin.rig.run_loop` (process noise
0.002 V white, encoder 2e-5 mm, 16-bit DAC, 1 ms: the thesis-x rig). Its lines are every
1/period_s from f_low_hz to f_high_hz, shaped so that each moves u by about the same amplitude
(the nominal loop's |C S| from the rig's K).

The rig's defects are made after the simulation, each as an exact statement about the logged
(r, x, u) that the joint estimate G = S_rx / S_ru sees:

- a drive delay of n samples: the log's u[k] is the command the drive applies at k + n (the
  controller's output n samples earlier in the drive's time), so x/u_logged = z^-n G;
- a structural mode: the logged x is x passed through x_scale/x = 1 - p s^2/(s^2 + 2 zeta w s
  + w^2) (bilinear, prewarped at w). The loop itself closed on the true x, which does not change
  what S_rx / S_ru estimates (u and r are unchanged).

Run as a script it prints nothing; tests/test_frf.py reads its non-periodic run for the Welch path
(the twin logs periodic multisines only).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy import signal

from mill_ident.campaign.model import ControllerSpec, Excitation, Run
from mill_ident.model.params import Params
from mill_ident.twin.presets import preset
from mill_ident.twin.rig import pid_gains, run_loop


def multisine(t: np.ndarray, freqs_hz: np.ndarray, amplitudes: np.ndarray) -> np.ndarray:
    """sum_k a_k cos(2 pi f_k t + phi_k) with Schroeder's phases phi_k = -pi k (k - 1) / N (low crest factor)."""
    k = np.arange(1, freqs_hz.size + 1)
    phases = -math.pi * k * (k - 1) / freqs_hz.size
    return np.sum(amplitudes[:, None] * np.cos(2 * math.pi * freqs_hz[:, None] * t[None, :] + phases[:, None]),
                  axis=0)


def loop_command_gain(K: float, gains: dict, f_hz: np.ndarray) -> np.ndarray:
    """|C S| (V/mm) of the continuous PID on K/s^2 at ``f_hz``: how much u one mm of r moves."""
    s = 2j * math.pi * f_hz
    c = gains["kp"] + gains["ki"] / s + gains["kd"] * s
    g = K / s ** 2
    return np.abs(c / (1 + g * c))


def frf_run(seed: int, *, truth: Params | None = None, speed_mm_s: float = 20.0, period_s: float = 1.0,
            periods: int = 8, transient_s: float = 0.5, f_low_hz: float = 2.0, f_high_hz: float = 200.0,
            u_line_V: float = 0.05, delay_samples: int = 0, mode: tuple[float, float, float] | None = None,
            process_noise_V: float | None = None, periodic: bool = True) -> Run:
    """One frf run of the thesis-x rig (module docstring); ``mode`` = (frequency Hz, zeta, participation).

    periodic False: random phases on lines 1/duration apart (the same band and u level per Hz): an
    excitation with no period, logged without ``excitation.period_s``, for the Welch path.
    """
    preset_truth, cfg = preset("thesis-x")
    truth = preset_truth if truth is None else truth
    if process_noise_V is not None:
        cfg = replace(cfg, process_noise=process_noise_V)
    rng = np.random.default_rng(seed)
    dt = cfg.sample_time
    n = int(round((transient_s + periods * period_s) / dt)) + 1 + delay_samples
    t = np.arange(n) * dt
    spacing_s = period_s if periodic else n * dt
    lines = np.arange(int(round(f_low_hz * spacing_s)), int(round(f_high_hz * spacing_s)) + 1) / spacing_s
    gains = pid_gains(preset_truth.motor.K, cfg.pid_pole)
    amplitudes = u_line_V * math.sqrt(period_s / spacing_s) / loop_command_gain(preset_truth.motor.K, gains, lines)
    x0 = float(rng.uniform(-100.0, -50.0))
    if periodic:
        excitation = multisine(t, lines, amplitudes)
    else:
        spectrum = np.zeros(n // 2 + 1, dtype=complex)  # lines on the record's DFT grid, 1/(n dt) apart
        bins = np.round(lines * n * dt).astype(int)
        spectrum[bins] = amplitudes * n / 2 * np.exp(1j * rng.uniform(0, 2 * math.pi, lines.size))
        excitation = np.fft.irfft(spectrum, n)
    r = x0 + speed_mm_s * t + excitation
    res = run_loop(truth, cfg, rng, reference=r, controller={"type": "pid", **gains}, x0=r[0], v0=speed_mm_s)
    x, u = res.x_meas, res.u
    if delay_samples:
        t, r, x, u = t[:-delay_samples], r[:-delay_samples], x[:-delay_samples], u[delay_samples:]
    if mode is not None:
        x = mode_filter(x, t, speed_mm_s, dt, *mode)
    excitation = Excitation("multisine" if periodic else "noise", "reference", f_low_hz, f_high_hz,
                            period_s if periodic else None, transient_s)
    entry = {"file": "frf", "kind": "frf", "speed": speed_mm_s, "excitation": excitation.to_dict()}
    return Run(file="frf", kind="frf", t=t, u=u, x=x, r=r, speed=speed_mm_s,
               controller=ControllerSpec("pid", gains["kp"], gains["ki"], gains["kd"]), manifest=entry,
               excitation=excitation)


def mode_filter(x: np.ndarray, t: np.ndarray, speed_mm_s: float, dt: float, frequency_hz: float, zeta: float,
                participation: float) -> np.ndarray:
    """x through 1 - p s^2/(s^2 + 2 zeta w s + w^2) (bilinear, prewarped at w so the mode keeps its
    frequency). The filter passes a ramp unchanged (s^2 of a ramp is 0), so only the deviation
    from the jog's ramp x[0] + v t goes through it, from rest: no start transient rings."""
    w = 2 * math.pi * frequency_hz
    num = [1 - participation, 2 * zeta * w, w * w]
    den = [1.0, 2 * zeta * w, w * w]
    b, a = signal.bilinear(num, den, fs=w / (2 * math.tan(w * dt / 2)))
    ramp = x[0] + speed_mm_s * t
    return ramp + signal.lfilter(b, a, x - ramp)
