"""What the twin's unmodelled effects do to the shipped campaign's runs (issue 22): simulated, not fitted.

For each set of effects the whole thesis-x campaign (seed 0) is logged and every run is
compared with the same run without effects: the largest |u| (V), the share of samples where the
drive saturates (|u| within one DAC step of 10 V), the closed-loop tracking error rms and max
|x - r| (mm; x the scale's reading, as logged), and the rms of the 20-80 Hz band of u (V: a
structural mode or a delay that rings shows there). Open-loop runs (rigid, dynamic) have no r:
their column is the largest |x - x_without| instead.

    PYTHONPATH=$PWD python3 experiments/effects/campaign_effects.py > experiments/effects/campaign_effects.txt
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.signal import butter, sosfiltfilt

from mill_ident.twin.effects import UnmodelledEffects
from mill_ident.twin.linear import campaign_runs
from mill_ident.twin.presets import preset
from mill_ident.units import U_SATURATION_V

CASES = {
    "none": UnmodelledEffects(),
    "delay 1": UnmodelledEffects(drive_delay_samples=1),
    "delay 2": UnmodelledEffects(drive_delay_samples=2),
    "delay 5": UnmodelledEffects(drive_delay_samples=5),
    "mode 38 Hz z0.04 p0.02": UnmodelledEffects(mode_frequency_hz=38.0, mode_damping=0.04, mode_participation=0.02),
    "mode 38 Hz z0.04 p0.05": UnmodelledEffects(mode_frequency_hz=38.0, mode_damping=0.04, mode_participation=0.05),
    "mode 38 Hz z0.04 p0.20": UnmodelledEffects(mode_frequency_hz=38.0, mode_damping=0.04, mode_participation=0.20),
    "coulomb 0.35/400mm": UnmodelledEffects(coulomb_variation=0.35),
    "drift 0.01V/60s": UnmodelledEffects(drift_V=0.01),
    "drift 0.05V/60s": UnmodelledEffects(drift_V=0.05),
    "delay1+mode p0.05+coulomb0.35": UnmodelledEffects(drive_delay_samples=1, mode_frequency_hz=38.0,
                                                       mode_damping=0.04, mode_participation=0.05,
                                                       coulomb_variation=0.35),
}


#: Sizes scanned for where the campaign's loops stop working (one line per size: `scan`).
SCAN = {**{f"delay {n}": UnmodelledEffects(drive_delay_samples=n) for n in (1, 2, 3, 4, 5)},
        **{f"mode 38 Hz z0.04 p{p:.2f}": UnmodelledEffects(mode_frequency_hz=38.0, mode_damping=0.04,
                                                          mode_participation=p)
           for p in (0.05, 0.08, 0.10, 0.12, 0.15)},
        **{f"mode 20 Hz z0.04 p{p:.2f}": UnmodelledEffects(mode_frequency_hz=20.0, mode_damping=0.04,
                                                          mode_participation=p) for p in (0.02, 0.05)},
        **{f"mode 80 Hz z0.04 p{p:.2f}": UnmodelledEffects(mode_frequency_hz=80.0, mode_damping=0.04,
                                                          mode_participation=p) for p in (0.05, 0.2)},
        "coulomb 0.9/400mm": UnmodelledEffects(coulomb_variation=0.9)}


def _band_rms(u: np.ndarray, sample_time: float) -> float:
    sos = butter(4, (20.0, 80.0), btype="bandpass", fs=1 / sample_time, output="sos")
    return float(np.sqrt(np.mean(sosfiltfilt(sos, u) ** 2)))


def _row(entry, cols, base_cols, cfg) -> tuple:
    u = cols["u"]
    lsb = 2 * U_SATURATION_V / 2 ** cfg.dac_bits
    saturated = float(np.mean(np.abs(u) >= U_SATURATION_V - lsb))
    if "r" in cols:
        err = cols["x"] - cols["r"]
        track = (float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err))))
    else:
        track = (float("nan"), float(np.max(np.abs(cols["x"] - base_cols["x"]))))
    return (entry["file"], float(np.max(np.abs(u))), saturated, *track, _band_rms(u, cfg.sample_time))


def scan(truth, cfg, base) -> None:
    """Per size: the runs that saturate (> 1 % of samples) or whose max |x - r| grows over 3x the
    run without effects, with (saturated %, max |e| mm, none's max |e| mm)."""
    print("\n## scan: runs saturated (> 1 %) or with max|e| > 3x the run without effects")
    for name, effects in SCAN.items():
        _, runs, _ = campaign_runs(truth, config=replace(cfg, effects=effects), seed=0)
        bad = []
        for (entry, cols), (_, base_cols) in zip(runs, base):
            row, ref_row = _row(entry, cols, base_cols, cfg), _row(entry, base_cols, base_cols, cfg)
            if "r" in cols and (row[2] > 0.01 or row[4] > 3 * ref_row[4]):
                bad.append(f"{row[0]} ({100 * row[2]:.0f} %, {row[4]:.3g}, {ref_row[4]:.3g})")
        print(f"{name:24s} {', '.join(bad) if bad else 'none'}")


def main() -> None:
    truth, cfg = preset("thesis-x")
    base = None
    for name, effects in CASES.items():
        _, runs, _ = campaign_runs(truth, config=replace(cfg, effects=effects), seed=0)
        if base is None:
            base = runs
        print(f"\n## {name}")
        print(f"{'run':22s} {'max|u| V':>9s} {'sat %':>7s} {'rms e mm':>10s} {'max|e| mm':>10s} "
              f"{'u 20-80Hz V':>11s}   (none: rms e, max|e|, band)")
        for (entry, cols), (_, base_cols) in zip(runs, base):
            row = _row(entry, cols, base_cols, cfg)
            ref_row = _row(entry, base_cols, base_cols, cfg)
            print(f"{row[0]:22s} {row[1]:9.3f} {100 * row[2]:7.2f} {row[3]:10.5f} {row[4]:10.5f} {row[5]:11.5f}"
                  f"   ({ref_row[3]:.5f}, {ref_row[4]:.5f}, {ref_row[5]:.5f})")
    scan(truth, cfg, base)


if __name__ == "__main__":
    main()
