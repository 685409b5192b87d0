"""The rigid-body stage on real data: the EMPS benchmark (Janot, Gautier, Brunot 2019).

The benchmark publishes its IDIM-LS estimates (Butterworth 4 at 100 Hz, filtfilt, central
differences, decimation by 10); model.md converts them to this project's units. The data
stay in the shared folder beside the repository and are copied into a temporary campaign.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from mill_ident.campaign import load_campaign
from mill_ident.identify.rigid import fit_rigid

EMPS_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "EMPS"

#: model.md "Real data: the EMPS benchmark": K = gtau/M, c_v = Fv/gtau, f_c = Fc/gtau, offset/gtau.
PUBLISHED = {"K": 369.58, "c_v": 0.0057895, "f_c": 0.58018, "offset": -0.090035}
TOLERANCE = {"K": 0.01, "c_v": 0.01, "f_c": 0.01, "offset": 0.03}

CAMPAIGN_TOML = """\
name = "EMPS"
axis = "EMPS ball-screw drive"

[[runs]]
file = "DATA_EMPS.mat"
kind = "rigid"
columns = { t = "t", u = "vir", x = "qm", r = "qg" }
scale = { x = 1000.0, r = 1000.0 }
controller = { type = "pv", kp = 160.18, kv = 0.24345 }
"""


@pytest.fixture(scope="module")
def emps_campaign(tmp_path_factory):
    source = EMPS_DIR / "DATA_EMPS.mat"
    assert source.is_file(), f"EMPS data not found at {source} (shared/ must sit beside the repository)"
    folder = tmp_path_factory.mktemp("emps")
    shutil.copyfile(source, folder / "DATA_EMPS.mat")
    (folder / "campaign.toml").write_text(CAMPAIGN_TOML, encoding="utf-8")
    return load_campaign(folder)


def test_emps_rigid_body_matches_the_published_values(emps_campaign):
    runs = emps_campaign.runs_of("rigid")
    assert len(runs) == 1 and runs[0].controller.type == "pv"
    res = fit_rigid(runs)
    fitted = {"K": res.params.K, "c_v": res.params.c_v, "f_c": res.params.f_c, "offset": res.params.offset}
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
