"""Calibration of the stroke test (validate/stroke.py, issue 22 item 3): false alarms and sizes.

For each case the twin of the shipped axis logs the runs the test needs (5 ripple jogs, the rigid
run, the 20 static runs; the same streams as `make_campaign`, so a seed's runs are those of the
full campaign), `mill_ident.fit` point-fits them (ripple, rigid, static; no intervals) and
`stroke_friction` tests the static runs with the fitted parameters. Cases:

- matching: the preset twin, seeds 0..19 (no effect: any failed finding is a false alarm);
- noisy: process noise 0.01 V (5x) and, when the twin has it, a slow drift, seeds 0..19;
- coulomb 20 % / 35 %: dry friction scaled by 1 + c sin(2 pi (x - center) / 400 mm), a few seeds
  each, and one with the wave shifted (center 60 mm, wavelength 300 mm); the size found is
  compared with the true half-range of the scaling over the stroke the static runs cover.

Until the twin simulates `UnmodelledEffects.coulomb_variation` (branch p4-effects), the effect is
emulated: the static runs' logged u gets sign(v) g(v) c(x) added (what the closed loop would add,
the effect being slow against the loop's bandwidth); the table says which ("mode").

Campaigns and fitted params stay under /tmp/p4-stroke/calibration (reruns are cheap). Run from the
repository root::

    PYTHONPATH=$PWD python3 experiments/stroke_calibration.py > experiments/stroke_calibration.txt
"""

from __future__ import annotations

import dataclasses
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
from mill_ident.validate.stroke import stroke_friction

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


def make_runs(folder: Path, cfg, seed: int, emulated: bool) -> None:
    """Write the ripple, rigid and static runs of the twin ``cfg`` at ``seed`` to ``folder``."""
    truth, _ = mi.preset("thesis-x")
    sim_cfg = dataclasses.replace(cfg, effects=UnmodelledEffects()) if emulated else cfg
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(seed, "rig_compensator"))
    runs = [_named(ex.ripple_jog(truth, sim_cfg, run_stream(seed, "ripple", i), rig, i, load), ".h5")
            for i, load in enumerate(cfg.ripple_loads)]
    runs.append(_named(ex.rigid_run(truth, sim_cfg, run_stream(seed, "rigid"), rig), ".csv"))
    for i, speed in enumerate(cfg.static_speeds):
        entry, cols = _named(ex.static_run(truth, sim_cfg, run_stream(seed, "static", i), rig, speed), ".h5")
        if emulated and cfg.effects.coulomb_variation > 0:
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
    return mi.load_campaign(folder / "campaign"), mi.load_params(params_file)


def true_half_range_percent(effects: UnmodelledEffects, span_mm: tuple[float, float]) -> float:
    """Half-range (%) of the true scaling c sin(...) over the covered span."""
    x = np.linspace(span_mm[0], span_mm[1], 2001)
    c = effects.coulomb_variation * np.sin(2 * np.pi * (x - effects.coulomb_center_mm) / effects.coulomb_wavelength_mm)
    return 50.0 * float(c.max() - c.min())


def true_lowest_mm(effects: UnmodelledEffects, span_mm: tuple[float, float]) -> float:
    x = np.linspace(span_mm[0], span_mm[1], 2001)
    return float(x[np.argmin(np.sin(2 * np.pi * (x - effects.coulomb_center_mm) / effects.coulomb_wavelength_mm))])


def cases(has_drift: bool):
    truth, base = mi.preset("thesis-x")
    noisy_effects = UnmodelledEffects(drift_V=0.01) if has_drift else UnmodelledEffects()
    yield "matching", base, SEEDS
    yield "noisy", dataclasses.replace(base, process_noise=0.01, effects=noisy_effects), SEEDS
    for variation in (0.20, 0.35):
        yield f"coulomb{int(variation * 100)}", dataclasses.replace(
            base, effects=UnmodelledEffects(coulomb_variation=variation)), EFFECT_SEEDS
    yield "coulomb35_shifted", dataclasses.replace(base, effects=UnmodelledEffects(
        coulomb_variation=0.35, coulomb_center_mm=60.0, coulomb_wavelength_mm=300.0)), EFFECT_SEEDS


def main() -> None:
    kernel = twin_has_coulomb_variation()
    # the drift needs the twin's kernel too (p4-effects); without it the noisy variant is 5x noise only
    has_drift = kernel
    print(f"twin simulates coulomb_variation: {kernel} (else emulated on the static runs' u); "
          f"noisy variant with drift: {has_drift}")
    print(f"{'case':18s} {'seed':>4s} {'dry':>5s} {'F_dry':>9s} {'size%':>6s} {'true%':>6s} {'err%':>6s} "
          f"{'low_mm':>7s} {'true_low':>8s} {'force':>5s} {'F_force':>8s} {'force_V':>8s} {'resid_mV':>8s}")
    summary = []
    for case, cfg, seeds in cases(has_drift):
        emulated = cfg.effects.coulomb_variation > 0 and not kernel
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
                  f"{1e3 * result.residual_std_V:8.3f}   ({time.time() - t0:.0f} s)", flush=True)
        summary.append((case, len(seeds), alarms, errors, "emulated" if emulated else "twin"))
    print("\nsummary (false alarm: a failed finding the case has no effect for)")
    print(f"{'case':18s} {'seeds':>5s} {'false alarms':>12s} {'max |size err| %':>16s} mode")
    for case, n, alarms, errors, mode in summary:
        worst = f"{max(abs(e) for e in errors):.1f}" if errors else "-"
        print(f"{case:18s} {n:5d} {alarms:12d} {worst:>16s} {mode}")


if __name__ == "__main__":
    sys.exit(main())
