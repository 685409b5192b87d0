"""The rotary twin: a direct-drive joint logged the way a friction test rig's own people log it.

Not the dissertation's feed axis: a rotary joint with angle in deg and torque in N m, a
gravity load m g l sin(x + phi) on the joint, per-direction friction that *rises* from low
speed (negative Stribeck: breakaway below Coulomb, the asymmetric map of model.md "Static
map forms"), a 15 ms logger, and one signal per two-column text file (``time value``,
whitespace). The campaign.toml declares it all (campaign-format.md): ``units = { x = "deg",
u = "N m" }``, ``axis_type = "rotary"``, ``u_limit``, ``known_load = { type = "gravity", ... }``,
``fixed = { offset = 0.0 }`` (the joint has no constant disturbance besides the known load),
and per run ``signals = { x = ..., u = ... }``. Fitting it needs no conversion code.

The joint (model.md's plant in deg and N m; K in deg/(s^2 N m)) runs at the drive's control
period ``sample_time`` (1 ms) under a PID; the logger keeps every ``log_period / sample_time``-th
sample of the encoder angle and of the torque command, both at the same instant. The logged
u is therefore not held over the log period: fit the rigid stage with ``[rigid]
zoh_alignment = false`` (`ROTARY_FIT_CONFIG`). Every run's ``controller`` table says what the
loop ran at: ``period_s = sample_time`` (campaign-format.md), so a replay runs the PID at 1 ms,
not at the logger's 15 ms (`mill_ident.model.replay`). Gravity enters as the load torque
A sin(x + phi) (phi in deg), evaluated at the true angle in the middle of each control
period; the closed loop is re-run with the load of the previous pass until the angle stops
changing (three passes reach 1e-9 deg), since the kernels take a load per sample, not per
position.

Runs (``kind``):

- ``static``: constant-velocity runs at ``static_speeds`` (0.1 ... 90 deg/s, both directions:
  40 runs of ``static_duration`` s), PID on a ramped reference: the static map. Logged with
  their reference (signal ``r``), so that a replay (the bootstrap's replicates) runs them in
  their loop rather than free on the logged torque.
- ``rigid``: a back-and-forth sinusoid under PID at high speed (``rigid_amplitude`` deg,
  ``rigid_frequency`` Hz): K, viscous and Coulomb of the rigid-body model. Logged with its
  reference (signal ``r``).

`make_rotary_campaign` (or `RotaryConfig.make_campaign`) writes the folder and the truth beside it
(``<out>.truth.json``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..campaign.writer import dumps_toml
from ..errors import MillIdentError
from ..model.params import FrictionParams, MotorParams, Params
from ..model.simulate import LoopSettings, simulate_closed_loop
from ..units import SUBSTEPS_DEFAULT
from .rig import pid_gains
from .truth_file import config_dict, write_truth

#: The fit config the rotary campaign is meant for (TOML text): the IC picks the static map, and
#: the rigid stage takes the logged u as sampled, not held (module docstring).
ROTARY_FIT_CONFIG = """[static]
map = "auto"
[rigid]
zoh_alignment = false
"""

#: Constant-velocity speeds of the static runs, deg/s (each in both directions): 20 log-spaced.
ROTARY_SPEEDS = tuple(float(f"{v:.3g}") for v in np.geomspace(0.1, 90.0, 20))


@dataclass(frozen=True)
class RotaryConfig:
    """How the rotary rig logs a campaign. Times s, angles deg, speeds deg/s, torques N m."""

    name: str = "rotary-joint"
    axis: str = "J2"
    sample_time: float = 1e-3  # s, the drive's control period (the simulation's sample)
    log_period: float = 0.015  # s, the logger's period (a multiple of sample_time)
    encoder_resolution: float = 1e-4  # deg per count
    dac_bits: int = 16  # over ±u_limit
    substeps: int = SUBSTEPS_DEFAULT
    process_noise: float = 0.01  # N m, std of the white torque disturbance per control period
    u_limit: float = 15.0  # N m, the drive's torque limit
    gravity_amplitude: float = 3.0  # N m, m g l
    gravity_phase: float = 30.0  # deg, phi in m g l sin(x + phi)
    pid_pole: float = 40.0  # rad/s, triple closed-loop pole of the PID
    ramp_acceleration: float = 400.0  # deg/s^2, start of every static run's reference
    static_speeds: tuple[float, ...] = ROTARY_SPEEDS
    static_duration: float = 3.0  # s
    rigid_amplitude: float = 25.0  # deg
    rigid_frequency: float = 2.5  # Hz
    rigid_duration: float = 8.0  # s (0: no rigid run)

    def __post_init__(self) -> None:
        ratio = self.log_period / self.sample_time
        if not self.sample_time > 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise MillIdentError(f"log_period ({self.log_period} s) must be a whole multiple of sample_time "
                                 f"({self.sample_time} s)")
        if not self.static_speeds or any(v <= 0 for v in self.static_speeds):
            raise MillIdentError(f"static_speeds must be positive (deg/s), got {self.static_speeds}")
        if not self.u_limit > 0:
            raise MillIdentError(f"u_limit must be > 0 N m, got {self.u_limit}")

    @property
    def decimation(self) -> int:
        """Control periods per logged sample."""
        return int(round(self.log_period / self.sample_time))

    def make_campaign(self, truth: Params, out_dir: str | Path, *, seed: int = 0) -> Path:
        """Write this rig's campaign of ``truth`` to ``out_dir`` (`make_rotary_campaign`)."""
        return make_rotary_campaign(truth, out_dir, seed=seed, config=self)


#: The rotary preset's truth: J = 0.05 kg m^2 -> K = 180/pi / 0.05 = 1145.9 deg/(s^2 N m); friction
#: rising from 1.3 N m (breakaway) to 2.0 N m (Coulomb) in the positive direction, 1.2 -> 1.8 N m
#: in the negative, with their own viscous terms.
ROTARY_TRUTH = Params(
    campaign="rotary-joint",
    motor=MotorParams(K=1145.9, c_v=0.0045, f_c=1.9, offset=0.0),
    friction=FrictionParams(a0=2.0, a1=-0.7, v0=2.0, a2=0.004, a3=0.0, sigma0=200.0, sigma1=0.4,
                            a0_neg=1.8, a1_neg=-0.6, v0_neg=2.5, a2_neg=0.005))


def gravity_load(x_deg: np.ndarray, amplitude_n_m: float, phase_deg: float) -> np.ndarray:
    """m g l sin(x + phi), N m, at angles x (deg); phi deg (campaign-format.md ``known_load``)."""
    return amplitude_n_m * np.sin(np.deg2rad(np.asarray(x_deg, dtype=float) + phase_deg))


def _loop(truth: Params, cfg: RotaryConfig, rng: np.random.Generator, reference: np.ndarray,
          gains: dict[str, float], x0: float):
    """One closed-loop run with the gravity load (fixed-point passes, module docstring)."""
    n = reference.size
    noise = cfg.process_noise * rng.standard_normal(n)
    settings = LoopSettings(encoder_resolution=cfg.encoder_resolution, dac_bits=cfg.dac_bits,
                            substeps=cfg.substeps, u_saturation=cfg.u_limit)
    load = np.zeros(n)
    res = None
    for _ in range(6):
        res = simulate_closed_loop(truth, sample_time=cfg.sample_time, reference=reference,
                                   controller_type="pid", settings=settings, x0=x0, v0=0.0,
                                   disturbance=noise + load, **gains)
        new_load = gravity_load(res.x + 0.5 * cfg.sample_time * res.v, cfg.gravity_amplitude, cfg.gravity_phase)
        if np.max(np.abs(new_load - load)) < 1e-12 * max(cfg.gravity_amplitude, 1.0):
            break
        load = new_load
    return res


def _ramp(t: np.ndarray, x0: float, speed: float, acceleration: float, start: float = 0.1) -> np.ndarray:
    ta = abs(speed) / acceleration
    tau = np.clip(t - start, 0.0, None)
    return x0 + 0.5 * np.sign(speed) * acceleration * np.minimum(tau, ta) ** 2 + speed * np.clip(tau - ta, 0.0, None)


def rotary_runs(truth: Params, cfg: RotaryConfig, seed: int = 0) -> list[tuple[dict, dict[str, np.ndarray]]]:
    """Every run as (manifest entry without ``signals``, logged signals {"t", "x", "u"[, "r"]} at log_period)."""
    if truth.motor is None or truth.friction is None or not truth.friction.has_dynamic:
        raise MillIdentError("the rotary twin needs a full truth: motor, friction with sigma0 and sigma1")
    gains = pid_gains(truth.motor.K, cfg.pid_pole)
    # the loop ran at the drive's control period, not at the logger's (campaign-format.md controller.period_s)
    controller = {"type": "pid", **gains, "period_s": cfg.sample_time}
    step = cfg.decimation
    runs = []
    speeds = [s * v for v in cfg.static_speeds for s in (1.0, -1.0)]
    for i, speed in enumerate(speeds):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2, i)))
        n = int(round(cfg.static_duration / cfg.sample_time))
        t = np.arange(n) * cfg.sample_time
        x0 = float(rng.uniform(-90.0, 90.0))
        r = _ramp(t, x0, speed, cfg.ramp_acceleration)
        res = _loop(truth, cfg, rng, r, gains, x0)
        label = f"static_{'p' if speed > 0 else 'm'}{abs(speed):g}".replace(".", "_")
        entry = {"label": label, "kind": "static", "speed": float(speed),
                 "controller": controller}
        runs.append((entry, {"t": t[::step], "x": res.x_meas[::step], "u": res.u[::step], "r": r[::step]}))
    if cfg.rigid_duration <= 0:
        return runs  # static runs only
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,)))
    n = int(round(cfg.rigid_duration / cfg.sample_time))
    t = np.arange(n) * cfg.sample_time
    x0 = 0.0
    w = 2 * math.pi * cfg.rigid_frequency
    # a smooth start: the amplitude grows over the first period
    r = x0 + cfg.rigid_amplitude * np.sin(w * t) * np.clip(t * cfg.rigid_frequency, 0.0, 1.0)
    res = _loop(truth, cfg, rng, r, gains, x0)
    entry = {"label": "rigid", "kind": "rigid", "controller": controller}
    runs.append((entry, {"t": t[::step], "x": res.x_meas[::step], "u": res.u[::step],
                         "r": r[::step]}))
    return runs


def _two_column(t: np.ndarray, values: np.ndarray, header: str) -> str:
    lines = [f"# {header}", "time value"]
    lines += [f"{a:.6f} {b:.10g}" for a, b in zip(t, values)]
    return "\n".join(lines) + "\n"


def rotary_manifest(cfg: RotaryConfig, entries: list[dict], seed: int) -> dict:
    """The campaign.toml document (campaign-format.md keys: units, axis_type, u_limit, known_load, signals)."""
    return {"name": cfg.name, "axis": cfg.axis, "encoder_resolution": cfg.encoder_resolution,
            "units": {"x": "deg", "u": "N m"}, "axis_type": "rotary", "u_limit": cfg.u_limit,
            "known_load": {"type": "gravity", "amplitude": cfg.gravity_amplitude, "phase": cfg.gravity_phase},
            # no constant disturbance besides the known gravity load: a known parameter (identify/known.py)
            "fixed": {"offset": 0.0},
            "source": f"mill-ident rotary twin, seed {seed}", "runs": entries}


def make_rotary_campaign(truth: Params, out_dir: str | Path, *, seed: int = 0,
                         config: RotaryConfig | None = None) -> Path:
    """Write the rotary campaign (campaign.toml + two text files per run) and its truth beside it."""
    cfg = config or RotaryConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    signal_names = {"x": ("pos", "angle, deg"), "u": ("tau", "torque command, N m"), "r": ("ref", "reference, deg")}
    for entry, signals in rotary_runs(truth, cfg, seed):
        label = entry["label"]
        files = {}
        for name, values in signals.items():
            if name == "t":
                continue
            stem, what = signal_names[name]
            file = f"{label}_{stem}.txt"
            write_text_atomic(out / file, _two_column(signals["t"], values, f"{label}: time s, {what}"))
            files[name] = file
        entries.append({**entry, "signals": files})
    write_text_atomic(out / "campaign.toml", dumps_toml(rotary_manifest(cfg, entries, seed)))
    write_truth(out, truth, cfg.name, {"seed": seed, "config": config_dict(cfg), "units": {"x": "deg", "u": "N m"}})
    return out
