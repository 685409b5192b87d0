"""False alarms and detections of the FRF comparison (validate/frf_compare.py) over 20 seeds.

Rigs: the thesis-x twin's frf run (twin/experiments.frf_run, loaded as a campaign:
tests/frf_twin.py) with the twin's unmodelled effects (twin/effects.py); the model
compared is always the truth, except the gain row, where the model's K is the truth's / 1.1:

- matching: the twin as the model has it; noisy: 5x the process noise (0.01 V) and a slow drift
  (0.05 V, 60 s period); Coulomb +-35 % along the stroke (not what the FRF tests): every
  finding should pass (false alarms counted);
- delay: 1 sample; mode: 38 Hz, zeta 0.04, p 0.02; gain: +10 %: the named finding should fail,
  the size within 25 % (delay within 0.25 samples).

Also the measured variance against the spread over seeds (the Monte Carlo check of
frf.py's formula), per band. Prints markdown tables; about 15 s.

    PYTHONPATH=$PWD python3 experiments/frf_false_alarms.py > experiments/frf_false_alarms.txt
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from frf_twin import twin_frf_run  # noqa: E402

from mill_ident.twin.effects import UnmodelledEffects as Effects  # noqa: E402
from mill_ident.twin.presets import preset  # noqa: E402
from mill_ident.validate.frf import measure_frf  # noqa: E402
from mill_ident.validate.frf_compare import compare_frf  # noqa: E402
from mill_ident.validate.frf_model import model_frf  # noqa: E402

SEEDS = range(20)
TRUTH, _ = preset("thesis-x")
K_LOW = TRUTH.with_(motor=replace(TRUTH.motor, K=TRUTH.motor.K / 1.1))
CASES = {  # name: (twin_frf_run keywords, model, the finding that should fail or None)
    "matching": ({}, TRUTH, None),
    "noisy (5x noise, drift 0.05 V)": ({"effects": Effects(drift_V=0.05), "process_noise": 0.01}, TRUTH, None),
    "Coulomb +-35 % along the stroke": ({"effects": Effects(coulomb_variation=0.35)}, TRUTH, None),
    "delay 1 sample": ({"effects": Effects(drive_delay_samples=1)}, TRUTH, "frf.delay"),
    "mode 38 Hz, zeta 0.04, p 0.02": ({"effects": Effects(mode_frequency_hz=38.0, mode_damping=0.04,
                                                          mode_participation=0.02)}, TRUTH, "frf.mode"),
    "gain +10 % (model K / 1.1)": ({}, K_LOW, "frf.gain"),
}


def size_of(comparison, test: str) -> float:
    if test == "frf.delay":
        return comparison.delay_samples
    if test == "frf.gain":
        return 100 * (comparison.gain - 1)
    return comparison.mode.frequency_hz if comparison.mode is not None else np.nan


def main() -> None:
    print("| rig | all pass | delay fails | gain fails | mode fails | named size: median (min-max) | mode damping "
          "| max abs(g - 1), % | max abs(tau), samples |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (kwargs, model, named) in CASES.items():
        fails = {"frf.delay": 0, "frf.gain": 0, "frf.mode": 0}
        clean, sizes, dampings, gains, delays = 0, [], [], [], []
        for seed in SEEDS:
            comparison = compare_frf(measure_frf(twin_frf_run(seed, **kwargs)), model)
            result = {f.test: f.passed for f in comparison.findings()}
            for test in fails:
                fails[test] += result[test] is False
            clean += all(result.values())
            gains.append(abs(comparison.gain - 1))
            delays.append(abs(comparison.delay_samples))
            if named is not None:
                sizes.append(size_of(comparison, named))
                if named == "frf.mode" and comparison.mode is not None:
                    dampings.append(comparison.mode.damping)
        size = f"{np.median(sizes):.3f} ({np.min(sizes):.3f}-{np.max(sizes):.3f})" if sizes else "-"
        damping = f"{np.median(dampings):.4f} ({np.min(dampings):.4f}-{np.max(dampings):.4f})" if dampings else "-"
        print(f"| {name} | {clean}/20 | {fails['frf.delay']}/20 | {fails['frf.gain']}/20 | {fails['frf.mode']}/20 "
              f"| {size} | {damping} | {100 * max(gains):.3f} | {max(delays):.4f} |")
    variance_check()


def variance_check() -> None:
    """E|G - G_true|^2 over the seeds against the mean reported var(G), per band (1: exact)."""
    responses, variances, g_true = [], [], []
    for seed in SEEDS:
        measured = measure_frf(twin_frf_run(seed))
        e = measured.excited
        responses.append(measured.response_mm_per_V[e])
        variances.append(measured.variance_mm2_per_V2[e])
        f = measured.f_hz[e]
        g_true.append(model_frf(TRUTH, f, 1e-3, measured.speed_mm_s, positions_mm=measured.crossed_positions_mm()))
    empirical = np.mean(np.abs(np.array(responses) - g_true) ** 2, axis=0)
    reported = np.mean(np.array(variances), axis=0)
    print("\n| band, Hz | observed / reported variance (median over the band's lines) |")
    print("| --- | --- |")
    for low, high in ((1, 5), (5, 10), (10, 20), (20, 50), (50, 100), (100, 150), (150, 201)):
        k = (f >= low) & (f < high)
        print(f"| {low}-{high} | {np.median(empirical[k] / reported[k]):.3f} |")


if __name__ == "__main__":
    main()
