"""Calibration of the stroke test (validate/stroke.py, issue 22 item 3): false alarms and sizes.

For each case the twin of the shipped axis logs the runs the test needs (5 ripple jogs, the rigid
run, the 20 static runs; the same streams as `make_campaign`, so a seed's runs are those of the
full campaign), `mill_ident.fit` point-fits them (ripple, rigid, static; no intervals) and
`stroke_friction` tests the static runs with the fitted parameters. Cases:

- matching: the preset twin, seeds 0..19 (no effect: any failed finding is a false alarm);
- noisy: process noise 0.01 V (5x) and a slow drift of 0.01 V (period 60 s, random phase per
  run), seeds 0..19; and noisy_drift30, the same with a 0.03 V drift, as a margin;
- coulomb 20 % / 35 %: dry friction scaled by 1 + c sin(2 pi (x - center) / 400 mm), a few seeds
  each, one with the wave shifted (center 60 mm, wavelength 300 mm), and ±20 % on the noisy
  variant (power against the drift's scatter); the size found is compared with the true
  half-range of the scaling over the stroke the static runs cover, by the test's own measure.

Until the twin simulates `UnmodelledEffects.coulomb_variation` and ``drift_V`` (branch p4-effects),
they are emulated: the static runs' logged u gets sign(v) g(v) c(x) added, and the ripple and
static runs' u the drift (what the closed loop adds at constant speed, both effects being slow
against the loop's bandwidth; the open-loop rigid run is left without them); the table says which
("mode").

Campaigns and fitted params stay under /tmp/p4-stroke/calibration (reruns are cheap). Run from the
repository root::

    PYTHONPATH=$PWD python3 experiments/stroke_calibration.py > experiments/stroke_calibration.txt
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

import mill_ident as mi
from mill_ident.campaign import write_campaign
from mill_ident.twin import experiments as ex
from mill_ident.twin.effects import UnmodelledEffects
from mill_ident.twin.linear import _named, run_stream
from mill_ident.twin.rig import perturbed_compensator
from mill_ident.validate.stroke import relative_half_range, stroke_friction

ROOT = Path("/tmp/p4-stroke/calibration")
SEEDS = range(20)
EFFECT_SEEDS = range(5)


def twin_has_coulomb_variation() -> bool:
    """True when the twin's kernel simulates coulomb_variation (a static run's u changes with it)."""
    truth, cfg = mi.preset("thesis-x")
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(0, "rig_compensator"))
    varied = dataclasses.replace(cfg, effects=UnmodelledEffects(coulomb_variation=0.35))
    u0 = ex.static_run(truth, cfg, run_stream(0, "static", 0), rig, -25.0)[1]["u"]
    u1 = ex.static_run(truth, varied, run_stream(0, "static", 0), rig, -25.0)[1]["u"]
    return not np.array_equal(np.asarray(u0), np.asarray(u1))


def emulate(columns: dict, entry: dict, truth: mi.Params, effects: UnmodelledEffects) -> dict:
    """The static run's columns with the dry friction's variation added to u (module docstring)."""
    speed = float(entry["speed"])
    x = np.asarray(columns["x"], dtype=float)
    g = float(truth.friction.stribeck(np.array([speed]))[0])
    scale = effects.coulomb_variation * np.sin(2 * np.pi * (x - effects.coulomb_center_mm)
                                               / effects.coulomb_wavelength_mm)
    return {**columns, "u": np.asarray(columns["u"], dtype=float) + np.sign(speed) * g * scale}


def emulate_drift(columns: dict, effects: UnmodelledEffects, rng: np.random.Generator) -> dict:
    """The run's columns with the slow drift drift_V sin(2 pi t / period + phase) added to u."""
    if effects.drift_V == 0:
        return columns
    t = np.asarray(columns["t"], dtype=float)
    drift = effects.drift_V * np.sin(2 * np.pi * t / effects.drift_period_s + rng.uniform(0, 2 * np.pi))
    return {**columns, "u": np.asarray(columns["u"], dtype=float) + drift}


def make_runs(folder: Path, cfg, seed: int, emulated: bool) -> None:
    """Write the ripple, rigid and static runs of the twin ``cfg`` at ``seed`` to ``folder``."""
    truth, _ = mi.preset("thesis-x")
    sim_cfg = dataclasses.replace(cfg, effects=UnmodelledEffects()) if emulated else cfg
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(seed, "rig_compensator"))
    drift_rng = np.random.default_rng([seed, 22])
    runs = []
    for i, load in enumerate(cfg.ripple_loads):
        entry, cols = _named(ex.ripple_jog(truth, sim_cfg, run_stream(seed, "ripple", i), rig, i, load), ".h5")
        runs.append((entry, emulate_drift(cols, cfg.effects, drift_rng) if emulated else cols))
    runs.append(_named(ex.rigid_run(truth, sim_cfg, run_stream(seed, "rigid"), rig), ".csv"))
    for i, speed in enumerate(cfg.static_speeds):
        entry, cols = _named(ex.static_run(truth, sim_cfg, run_stream(seed, "static", i), rig, speed), ".h5")
        if emulated:
            cols = emulate_drift(cols, cfg.effects, drift_rng)
            if cfg.effects.coulomb_variation > 0:
                cols = emulate(cols, entry, truth, cfg.effects)
        runs.append((entry, cols))
    manifest = {"name": cfg.name, "axis": cfg.axis, "encoder_resolution": cfg.encoder_resolution,
                "source": f"stroke calibration, seed {seed}"}
    write_campaign(folder, manifest, runs)


def fitted(case: str, cfg, seed: int, emulated: bool):
    """(campaign, fitted params) of one case and seed, from the cache when there."""
    folder = ROOT / case / ("emulated" if emulated else "twin") / f"seed{seed}"
    params_file = folder / "fit" / "params.json"
    if not params_file.exists():
        make_runs(folder / "campaign", cfg, seed, emulated)
        campaign = mi.load_campaign(folder / "campaign")
        result = mi.fit(campaign, mi.FitConfig(seed=0, intervals=mi.IntervalSettings(method="none")))
        mi.write_fit(result, folder / "fit")
    # from_dict, not load_params: a fit the effect wrecked (f_c < 0) is still what the test gets
    return mi.load_campaign(folder / "campaign"), mi.Params.from_dict(json.loads(params_file.read_text()))


def true_half_range_percent(effects: UnmodelledEffects, span_mm: tuple[float, float]) -> float:
    """Half-range (%) of the true scaling 1 + c sin(...) about its mid-level over the covered span
    (the test's measure, `relative_half_range`)."""
    x = np.linspace(span_mm[0], span_mm[1], 2001)
    c = effects.coulomb_variation * np.sin(2 * np.pi * (x - effects.coulomb_center_mm) / effects.coulomb_wavelength_mm)
    return 100.0 * relative_half_range(c)


def true_lowest_mm(effects: UnmodelledEffects, span_mm: tuple[float, float]) -> float:
    x = np.linspace(span_mm[0], span_mm[1], 2001)
    return float(x[np.argmin(np.sin(2 * np.pi * (x - effects.coulomb_center_mm) / effects.coulomb_wavelength_mm))])


def cases():
    truth, base = mi.preset("thesis-x")
    yield "matching", base, SEEDS
    for name, drift in (("noisy", 0.01), ("noisy_drift30", 0.03)):
        yield name, dataclasses.replace(base, process_noise=0.01, effects=UnmodelledEffects(drift_V=drift)), SEEDS
    for variation in (0.20, 0.35):
        yield f"coulomb{int(variation * 100)}", dataclasses.replace(
            base, effects=UnmodelledEffects(coulomb_variation=variation)), EFFECT_SEEDS
    yield "coulomb35_shifted", dataclasses.replace(base, effects=UnmodelledEffects(
        coulomb_variation=0.35, coulomb_center_mm=60.0, coulomb_wavelength_mm=300.0)), EFFECT_SEEDS
    # power where the noisy variant's drift sets the runs' scatter
    yield "coulomb20_noisy", dataclasses.replace(base, process_noise=0.01, effects=UnmodelledEffects(
        coulomb_variation=0.20, drift_V=0.01)), EFFECT_SEEDS


def main() -> None:
    kernel = twin_has_coulomb_variation()
    print(f"twin simulates coulomb_variation and drift_V: {kernel} (else emulated on the logged u)")
    print(f"{'case':18s} {'seed':>4s} {'dry':>5s} {'F_dry':>9s} {'size%':>6s} {'true%':>6s} {'err%':>6s} "
          f"{'low_mm':>7s} {'true_low':>8s} {'force':>5s} {'F_force':>8s} {'force_V':>8s} {'resid_mV':>8s} "
          f"{'deg':>4s} {'fit_a0':>6s} {'fit_f_c':>7s}")
    summary = []
    for case, cfg, seeds in cases():
        emulated = cfg.effects.any and not kernel
        alarms, errors = 0, []
        for seed in seeds:
            t0 = time.time()
            campaign, params = fitted(case, cfg, seed, emulated)
            result = stroke_friction(campaign, params)
            dry, force = result.findings()
            true = true_half_range_percent(cfg.effects, result.span_mm)
            size = result.dry.half_range
            err = 100.0 * (size / true - 1.0) if true > 0 else float("nan")
            if true > 0:
                errors.append(err)
            alarms += int((dry.passed is False and true == 0) or force.passed is False)
            print(f"{case:18s} {seed:4d} {str(dry.passed):>5s} {dry.statistic:9.3g} {size:6.1f} {true:6.1f} "
                  f"{err:6.1f} {result.dry.x_lowest_mm:7.0f} {true_lowest_mm(cfg.effects, result.span_mm):8.0f} "
                  f"{str(force.passed):>5s} {force.statistic:8.3g} {result.force.half_range:8.2g} "
                  f"{1e3 * result.residual_std_V:8.3f} {result.degrees[0]},{result.degrees[1]} "
                  f"{params.friction.a0:6.3f} {params.motor.f_c:7.3f}   ({time.time() - t0:.0f} s)", flush=True)
        summary.append((case, len(seeds), alarms, errors, "emulated" if emulated else "twin"))
    print("\nsummary (false alarm: a failed finding the case has no effect for)")
    print(f"{'case':18s} {'seeds':>5s} {'false alarms':>12s} {'max |size err| %':>16s} mode")
    for case, n, alarms, errors, mode in summary:
        worst = f"{max(abs(e) for e in errors):.1f}" if errors else "-"
        print(f"{case:18s} {n:5d} {alarms:12d} {worst:>16s} {mode}")


if __name__ == "__main__":
    sys.exit(main())
