"""The rigid-body stage on real data: the EMPS benchmark (Janot, Gautier, Brunot 2019).

The benchmark publishes its IDIM-LS estimates (Butterworth 4 at 100 Hz, filtfilt, central
differences, decimation by 10); docs/model.md converts them to this project's units. The data
and the campaign manifest of the README's example are shipped in datasets/EMPS (PROVENANCE.md).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

import mill_ident
from mill_ident.campaign import load_campaign
from mill_ident.identify.rigid import fit_rigid

EMPS_DIR = Path(__file__).resolve().parents[1] / "datasets" / "EMPS"

#: docs/model.md "Real data: the EMPS benchmark": K = gtau/M, c_v = Fv/gtau, f_c = Fc/gtau, offset/gtau.
PUBLISHED = {"K": 369.58, "c_v": 0.0057895, "f_c": 0.58018, "offset": -0.090035}
TOLERANCE = {"K": 0.01, "c_v": 0.01, "f_c": 0.01, "offset": 0.03}


@pytest.fixture(scope="module")
def emps_campaign():
    """datasets/EMPS as shipped: the README's example manifest over DATA_EMPS.mat."""
    return load_campaign(EMPS_DIR)


def test_shipped_files_match_the_provenance_hashes():
    """PROVENANCE.md's sha256 table is the one of the files beside it (the benchmark zip's, unchanged)."""
    table = dict(re.findall(r"^\| (DATA_EMPS\w*\.mat) \| \d+ \| ([0-9a-f]{64}) \|$",
                            (EMPS_DIR / "PROVENANCE.md").read_text(encoding="utf-8"), flags=re.M))
    assert sorted(table) == ["DATA_EMPS.mat", "DATA_EMPS_PULSES.mat"]
    for name, digest in table.items():
        assert hashlib.sha256((EMPS_DIR / name).read_bytes()).hexdigest() == digest, name


def test_emps_rigid_body_matches_the_published_values(emps_campaign):
    runs = emps_campaign.runs_of("rigid")
    assert len(runs) == 1 and runs[0].controller.type == "pv"
    res = fit_rigid(runs)
    fitted = {"K": res.motor.K, "c_v": res.motor.c_v, "f_c": res.motor.f_c, "offset": res.motor.offset}
    d = res.diagnostics
    print(f"\nEMPS rigid body ({d['estimator'].upper()}; LS beside it), published IDIM-LS in model.md units:")
    for name, ref in PUBLISHED.items():
        err = 100.0 * (fitted[name] / ref - 1.0)
        ls_err = 100.0 * (d["ls"][name] / ref - 1.0)
        print(f"  {name:6s} fitted {fitted[name]: .6g}  published {ref: .6g}  error {err:+.2f} %"
              f"  (LS {d['ls'][name]: .6g}, {ls_err:+.2f} %)  std {res.uncertainty[name]:.3g}")
    print(f"  relative error {res.relative_error_percent:.2f} % on the acceleration, "
          f"{d['relative_error_force_percent']:.2f} % on the force side (published 4.08 %); "
          f"condition number {res.condition_number:.3g} (column-normalised); "
          f"closed-loop velocity replay error {d['figure']['velocity_relative_error_percent']:.3f} % "
          "(published 0.229 %)")
    for name, ref in PUBLISHED.items():
        assert abs(fitted[name] / ref - 1.0) < TOLERANCE[name], name
    assert d["offset_identifiable"] is True
    assert d["runs"][0]["loop"] == "closed" and d["runs"][0]["decimation_factor"] == 10
    # The benchmark's own figures of merit, reproduced to within their noise.
    assert 3.0 < d["relative_error_force_percent"] < 5.0
    assert d["figure"]["velocity"].startswith("closed-loop simulation")
    assert d["figure"]["velocity_relative_error_percent"] < 0.5


def test_emps_ls_estimate_is_close_too(emps_campaign):
    """Plain IDIM-LS (the benchmark's estimator) with this stage's filters: K within 1 %."""
    res = fit_rigid(emps_campaign.runs_of("rigid"))
    ls = res.diagnostics["ls"]
    assert abs(ls["K"] / PUBLISHED["K"] - 1.0) < 0.01
    assert abs(ls["f_c"] / PUBLISHED["f_c"] - 1.0) < 0.01
    assert abs(ls["offset"] / PUBLISHED["offset"] - 1.0) < 0.03
    assert abs(ls["c_v"] / PUBLISHED["c_v"] - 1.0) < 0.015


#: Published standard deviations (PROVENANCE.md's table, converted like the values: / gtau).
PUBLISHED_STD = {"K": 369.58 * 0.1085 / 95.1089, "c_v": 0.0057895 * 1.1460 / 203.5034,
                 "f_c": 0.58018 * 0.1012 / 20.3935, "offset": 0.090035 * 0.0444 / 3.1648}


#: Newey-West (HAC, Bartlett lag 50) standard deviations of the IDIM-IV estimate on this record, which
#: allow for the residual's correlation (lag-1 autocorrelation 0.69): experiments/emps_intervals.py.
NEWEY_WEST_STD = {"K": 0.94, "c_v": 1.6e-4, "f_c": 0.012, "offset": 0.0054}


def test_emps_intervals_against_the_published_estimates(emps_campaign):
    """The bootstrap's 0.95 intervals on real data, checked against the benchmark's own estimates.

    The published numbers are another estimator's (IDIM-LS) on the same record, so they are not
    a truth, and their standard deviations assume a white residual. This record's residual is
    mostly below 1 Hz (model error), and the replicates carry its spectrum (noise_shape): their
    spread matches the Newey-West standard deviations, which allow for the correlation, and every
    interval holds the published value. Measured (experiments/README.md, EMPS): offset
    [-0.1058, -0.0854] V against the published -0.0900 V; a white disturbance gave
    [-0.0958, -0.0905] V, which missed it.
    """
    from mill_ident.identify.interval_settings import IntervalSettings
    from mill_ident.identify.pipeline import FitConfig

    fit = mill_ident.fit(emps_campaign, FitConfig(seed=0, intervals=IntervalSettings(replicates=20)))
    noise = fit.intervals.bootstrap.noise
    gains = np.asarray(noise.band_gains)
    assert gains[0] > 3.0 and gains[-3:-1].max() < 0.7  # the white model is rejected by the data
    motor = fit.params.motor
    for name, ref in PUBLISHED.items():
        low, high = fit.intervals.block["motor"][name]
        assert low <= ref <= high, (name, low, high, ref)
        assert low <= getattr(motor, name) <= high
        spread = float(np.std(fit.intervals.bootstrap.replicates[f"motor.{name}"], ddof=1))
        assert 0.5 < spread / NEWEY_WEST_STD[name] < 2.0, (name, spread)
        assert (high - low) / (2 * 1.96) > PUBLISHED_STD[name]  # never narrower than the white-residual sd
