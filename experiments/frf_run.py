"""The twin's frf run (issue 22, twin/experiments.frf_run): its excitation over seeds, and its replay.

Part 1, over seeds 0-9 (the default thesis-x config: 1 s settling + 10 periods of 1 s, 1-200 Hz, 0.03 V
per line in u, 10 mm/s jog): the smoothed speed's range over the analysed span (mm/s), max |u| (V), the
crest factor of u's excitation (peak / rms of u minus its mean), the per-line u amplitude range (V),
the per-line SNR (line amplitude / std of its period mean) median and minimum (and at which line),
and the largest u line off the band (201-499 Hz, V).
Part 2 (seed 0): validate's fit % of the frf run (and of tracking) replayed on the truth, on the point
fit of the campaign without the frf run, and on K -20 %.

    PYTHONPATH=$PWD python3 experiments/frf_run.py
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from mill_ident.campaign import load_campaign
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.pipeline import FitConfig, fit
from mill_ident.twin import experiments as ex
from mill_ident.twin import make_campaign, preset
from mill_ident.twin.linear import run_stream
from mill_ident.twin.rig import perturbed_compensator
from mill_ident.validate import validate_campaign


def properties(seed: int) -> str:
    truth, cfg = preset("thesis-x")
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(seed, "rig_compensator"))
    _, cols = ex.frf_run(truth, cfg, run_stream(seed, "frf"), rig)
    T, n = cfg.sample_time, cfg.frf_periods
    P, s0 = int(round(cfg.frf_period_s / T)), int(round(cfg.frf_settle_s / T))
    speed = np.convolve(np.diff(cols["x"][s0:]) / T, np.full(5, 0.2), mode="valid")
    u = cols["u"]
    ac = u[s0:] - u[s0:].mean()
    spectra = np.fft.rfft(u[s0:].reshape(n, P), axis=1) * 2 / P
    mean = spectra.mean(axis=0)
    noise = np.abs(spectra - mean).std(axis=0) / np.sqrt(n)
    lines = np.arange(1, 201)
    snr = np.abs(mean[lines]) / noise[lines]
    return (f"{seed:4d}  {speed.min():6.2f} .. {speed.max():5.2f}  {np.abs(u).max():5.3f}  {np.abs(ac).max() / ac.std():5.2f}"
            f"  {np.abs(mean[lines]).min():.4f} .. {np.abs(mean[lines]).max():.4f}  {np.median(snr):6.0f}"
            f"  {snr.min():5.1f} ({lines[np.argmin(snr)]} Hz)  {snr[9:].min():5.1f}  {np.abs(mean[201:]).max():.1e}")


def replays() -> None:
    truth, cfg = preset("thesis-x")
    with tempfile.TemporaryDirectory() as tmp:
        folder = make_campaign(truth, Path(tmp) / "c", seed=0, config=cfg)
        everything = load_campaign(folder)
        without = load_campaign(folder, select=[r.file for r in everything.runs if r.kind != "frf"])
        identified = fit(without, FitConfig(seed=0, intervals=IntervalSettings(method="none"))).params
        wrong_k = truth.with_(motor=dataclasses.replace(truth.motor, K=truth.motor.K * 0.8))
        print("params       run          fit %  (signal)  x fit %  u fit %")
        for name, params in (("truth", truth), ("identified", identified), ("K-20%", wrong_k)):
            result = validate_campaign(everything, params)
            for run in result.runs:
                if run.kind in ("frf", "tracking"):
                    print(f"{name:11s}  {run.file:11s}  {run.fit_percent:6.2f}  ({run.fit_signal})       "
                          f"{run.x.fit_percent:7.3f}  {run.u.fit_percent:7.2f}")


if __name__ == "__main__":
    print("seed  speed (mm/s)     max|u|  crest  u line (V)        SNR med  SNR min        min>=10Hz  off-band (V)")
    for seed in range(10):
        print(properties(seed))
    print()
    replays()
