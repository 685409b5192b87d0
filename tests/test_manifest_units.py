"""Declared units, axis type, u_limit and known loads in campaign.toml (issue 14, items 1 and 4),
and every unknown key an error naming it."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import entry_for, run_columns, write_manifest
from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.campaign.manifest import read_manifest
from mill_ident.cli import main
from mill_ident.errors import CampaignError
from mill_ident.model.registry import parameter, unit
from mill_ident.units import CampaignUnits

REPO = Path(__file__).resolve().parents[1]


def _rigid(tmp_path: Path, top: dict | None = None, entry: dict | None = None, columns: dict | None = None) -> Path:
    cols = columns if columns is not None else run_columns("rigid", n=600)
    return write_campaign(tmp_path / "c", {"name": "u", **(top or {})},
                          [({**entry_for("rigid", "r.csv"), **(entry or {})}, cols)], check=False)


def _error(folder: Path) -> str:
    with pytest.raises(CampaignError) as info:
        load_campaign(folder)
    return str(info.value)


# --- unknown keys ----------------------------------------------------------------------------------
@pytest.mark.parametrize("top, entry, message", [
    ({"unit": {"x": "deg"}}, {}, "campaign.toml: top level: unknown key 'unit' (did you mean 'units'?)"),
    ({"units": {"x": "deg", "y": "V"}}, {}, "campaign.toml: units: unknown key 'y'; known keys: x, u"),
    ({"known_load": {"type": "constant", "value": 1.0, "phase": 2.0}}, {},
     "campaign.toml: known_load (type 'constant'): unknown key 'phase'"),
    ({}, {"enable": False}, "campaign.toml: [[runs]] entry 1 (file 'r.csv'): unknown key 'enable' (did you mean "
                            "'enabled'?)"),
    ({}, {"operator": "me"}, "campaign.toml: [[runs]] entry 1 (file 'r.csv'): unknown key 'operator'; known keys: "),
    ({}, {"controller": {"type": "p", "kp": 0.02, "kv": 1.0}}, "unknown gain(s) 'kv'"),
])
def test_every_unknown_key_is_an_error_naming_it(tmp_path, top, entry, message):
    assert message in _error(_rigid(tmp_path, top, entry))


def test_shipped_campaigns_use_only_known_keys():
    for name in ("thesis-x", "EMPS"):
        manifest = read_manifest(REPO / "datasets" / name)
        assert manifest.units.is_default and manifest.known_load is None and manifest.u_limit is None


# --- units -----------------------------------------------------------------------------------------
def test_the_conversion_table():
    u = CampaignUnits.parse("rad", "mN m")
    assert (u.axis_type, u.x, u.u) == ("rotary", "deg", "N m")
    assert u.x_factor == pytest.approx(180.0 / math.pi, rel=1e-15) and u.u_factor == 1e-3
    assert CampaignUnits.parse("in", "mV").x_factor == 25.4
    assert CampaignUnits.parse("rev", "Nm").x_factor == 360.0
    assert u.label("V s/mm") == "N·m s/deg" and u.label("mm/(s² V)") == "deg/(s² N·m)" and u.label("µm") == "mdeg"
    assert CampaignUnits().label("V s/mm") == "V s/mm"
    assert unit("friction", "sigma0", u) == "N·m/deg" and unit("friction", "sigma0") == "V/mm"
    assert parameter("motor", "K").unit_for(CampaignUnits.parse("m", "N")) == "mm/(s² N)"


@pytest.mark.parametrize("top, message", [
    ({"units": {"x": "furlong"}}, "unknown x unit 'furlong'; accepted: mm, m, um"),
    ({"units": {"u": "W"}}, "unknown u unit 'W'"),
    ({"units": {"x": "mm"}, "axis_type": "rotary"}, "axis_type = 'rotary' but units.x = 'mm' is a linear unit"),
    ({"axis_type": "spherical"}, "axis_type must be one of linear, rotary"),
    ({"u_limit": -3.0}, "u_limit must be a finite positive number"),
])
def test_bad_units_are_errors(tmp_path, top, message):
    assert message in _error(_rigid(tmp_path, top))


def test_unknown_unit_through_the_cli_is_exit_2_and_nothing_written(tmp_path):
    folder = _rigid(tmp_path, {"units": {"x": "furlong"}})
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--quiet"])
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "error: campaign.toml: unknown x unit 'furlong'; accepted: mm, m, um, µm, in, deg, rad, rev"]
    assert not out.exists()


def test_declared_units_are_converted_once_to_the_canonical_ones(tmp_path):
    """x, r, speed, encoder resolution and gains in rad and mN m become deg and N m."""
    cols = run_columns("step", n=600)
    cols = {"t": cols["t"], "u": cols["u"] * 1e3, "x": np.deg2rad(cols["x"]), "r": np.deg2rad(cols["r"])}
    folder = write_campaign(tmp_path / "c", {"name": "rot", "units": {"x": "rad", "u": "mN m"},
                                             "encoder_resolution": 1e-6},
                            [({"file": "s.csv", "kind": "step", "controller": {"type": "pd", "kp": 2.0, "kd": 0.5}},
                              cols)], check=False)
    campaign = load_campaign(folder)
    run = campaign.runs[0]
    ref = run_columns("step", n=600)
    np.testing.assert_allclose(run.x, ref["x"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(run.u, ref["u"], rtol=1e-9, atol=1e-12)
    assert campaign.axis_type == "rotary" and campaign.units.x == "deg" and campaign.units.u == "N m"
    assert campaign.encoder_resolution == pytest.approx(1e-6 * 180 / math.pi, rel=1e-12)
    # u/x gains: mN m per rad -> N m per deg
    assert run.controller.kp == pytest.approx(2.0 * 1e-3 * math.pi / 180, rel=1e-12)
    assert run.controller.kd == pytest.approx(0.5 * 1e-3 * math.pi / 180, rel=1e-12)


def test_u_limit_replaces_the_10_volt_saturation(tmp_path):
    """A rotary rig limited to 15 N m: |u| up to 12 N m is no saturation; at 14.985 N m (99.9 %) it is."""
    cols = run_columns("rigid", n=600)
    cols["u"] = 12.0 * np.sin(2 * np.pi * 2.0 * cols["t"])
    top = {"units": {"x": "deg", "u": "N m"}, "axis_type": "rotary", "u_limit": 15.0}
    campaign = load_campaign(_rigid(tmp_path, top, columns=cols))
    assert campaign.u_limit == 15.0 and campaign.runs[0].warnings == ()
    assert campaign.limit_of(campaign.runs[0]) == 15.0
    cols["u"][:30] = 15.0
    (run,) = load_campaign(_rigid(tmp_path / "b", top, columns=cols)).runs
    assert run.warnings == ("u saturated (|u| >= 14.985 N·m) on 30 of 600 samples (5.0%)",)
    # per run: a lower limit of this run
    (run,) = load_campaign(_rigid(tmp_path / "c", top, {"u_limit": 12.0}, columns=cols)).runs
    assert run.u_limit == 12.0
    n_sat = int(np.count_nonzero(np.abs(cols["u"]) >= 11.988))  # the 30 at 15 and the sine's crests
    assert n_sat == 44
    assert run.warnings[0] == f"u saturated (|u| >= 11.988 N·m) on {n_sat} of 600 samples (7.3%)"
    assert run.warnings[1] == "u reaches 15 N·m, beyond the ±12 N·m drive range"


# --- known loads -----------------------------------------------------------------------------------
def test_gravity_load_is_subtracted_before_any_stage(tmp_path):
    """u_eff = u - A sin(x + phase), x and phase in deg, the sine of the angle in rad."""
    cols = run_columns("rigid", n=600)
    cols["x"] = 90.0 * cols["t"]  # deg
    top = {"units": {"x": "deg", "u": "N m"}, "axis_type": "rotary", "u_limit": 15.0,
           "known_load": {"type": "gravity", "amplitude": 4.0, "phase": 30.0}}
    run = load_campaign(_rigid(tmp_path, top, columns=cols)).runs[0]
    expected_load = 4.0 * np.sin(np.deg2rad(cols["x"] + 30.0))
    np.testing.assert_allclose(run.u_load, expected_load, rtol=1e-12)
    np.testing.assert_allclose(run.u, cols["u"] - expected_load, rtol=1e-9, atol=1e-12)
    # declared in rad: the phase is in rad too
    top_rad = {**top, "units": {"x": "rad", "u": "N m"}, "known_load": {"type": "gravity", "amplitude": 4.0,
                                                                          "phase": math.pi / 6}}
    cols_rad = {**cols, "x": np.deg2rad(cols["x"])}
    run_rad = load_campaign(_rigid(tmp_path / "rad", top_rad, columns=cols_rad)).runs[0]
    np.testing.assert_allclose(run_rad.u_load, expected_load, rtol=1e-9, atol=1e-12)


def test_constant_and_column_loads(tmp_path):
    cols = run_columns("rigid", n=600)
    run = load_campaign(_rigid(tmp_path, {"known_load": {"type": "constant", "value": 0.25}}, columns=cols)).runs[0]
    np.testing.assert_allclose(run.u, cols["u"] - 0.25, rtol=0, atol=1e-10)  # the CSV's 10 digits
    logged = {**cols, "grav": 0.1 * np.cos(cols["t"])}
    top = {"known_load": {"type": "column"}}
    run = load_campaign(_rigid(tmp_path / "b", top, {"columns": {"u_load": "grav"}}, columns=logged)).runs[0]
    np.testing.assert_allclose(run.u_load, logged["grav"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(run.u, cols["u"] - logged["grav"], rtol=0, atol=1e-10)
    assert "missing column (known_load = { type = \"column\" } in campaign.toml: every run logs u_load)" in \
        _error(_rigid(tmp_path / "c", top, columns=cols))
    # without a known load a u_load column is not read; naming one is an error, not silence
    assert load_campaign(_rigid(tmp_path / "d", columns={**cols, "u_load": cols["u"]})).runs[0].u_load is None
    assert "names a u_load signal, but the campaign has no known_load = { type = \"column\" }" in \
        _error(_rigid(tmp_path / "e", {}, {"columns": {"u_load": "grav"}}, columns=logged))


def test_gravity_on_a_linear_axis_is_an_error(tmp_path):
    message = _error(_rigid(tmp_path, {"known_load": {"type": "gravity", "amplitude": 1.0}}))
    assert "known_load type 'gravity' (amplitude * sin(x + phase)) is for a rotary axis" in message
    assert "known_load.type must be one of gravity, constant, column, got 'gravty' (did you mean 'gravity'?)" in \
        _error(_rigid(tmp_path / "b", {"known_load": {"type": "gravty"}}))


def test_fixed_and_priors_are_parsed_by_the_known_parameters_reader(tmp_path):
    from mill_ident.identify.known import KnownParameters

    folder = _rigid(tmp_path, {"fixed": {"K": 342.0}})
    manifest = read_manifest(folder)
    assert isinstance(manifest.known, KnownParameters) and dict(manifest.known.fixed) == {"K": 342.0}
    assert manifest.known.source == "campaign.toml"
    assert dict(load_campaign(folder).known.fixed) == {"K": 342.0}


def test_a_campaign_without_fixed_or_priors_knows_nothing(tmp_path):
    from mill_ident.identify.known import NO_KNOWN

    folder = _rigid(tmp_path, {})
    assert read_manifest(folder).known is NO_KNOWN
    assert load_campaign(folder).known is NO_KNOWN


def test_a_fixed_parameter_that_does_not_exist_is_exit_2_and_nothing_written(tmp_path):
    folder = _rigid(tmp_path, {"fixed": {"Kx": 342.0}})
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--quiet"])
    assert result.exit_code == 2, result.output
    (line,) = result.output.strip().splitlines()
    assert line.startswith("error: campaign.toml: fixed.Kx: ") and "'Kx'" in line
    assert not out.exists()


# --- a fit labelled in the campaign's units --------------------------------------------------------
def test_a_rotary_campaign_is_labelled_in_deg_and_newton_metres(tmp_path):
    """EMPS declared as a rotary axis in deg and N m: the CLI table, params.json and the report say so;
    the numbers are those of the linear fit (the same data, the same canonical values)."""
    from mill_ident.report.html import render_html
    from mill_ident.report.load import load_report_data

    folder = tmp_path / "emps"
    shutil.copytree(REPO / "datasets" / "EMPS", folder, ignore=shutil.ignore_patterns("*PULSES*", "*.md"))
    text = (folder / "campaign.toml").read_text()
    head, runs = text.split("[[runs]]", 1)
    (folder / "campaign.toml").write_text(head + 'units = { x = "deg", u = "N m" }\naxis_type = "rotary"\n'
                                          'u_limit = 15.0\n\n[[runs]]' + runs)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--no-intervals", "--quiet"])
    assert result.exit_code == 0, result.output
    rows = {line.split()[0]: line for line in result.output.splitlines() if line[:1].isalpha()}
    assert rows["K"].rstrip().endswith("deg/(s² N·m)") and rows["c_v"].rstrip().endswith("N·m s/deg")
    assert rows["f_c"].rstrip().endswith("N·m")
    assert "units: rotary axis, x in deg, u in N·m (declared deg, N m)" in result.output
    params = json.loads((out / "params.json").read_text())
    assert params["units"] == {"axis_type": "rotary", "x": "deg", "u": "N m", "declared_x": "deg",
                               "declared_u": "N m"}
    page = render_html(load_report_data(out), [], [])
    assert "Identification of the rotary axis (x in deg, u in N·m) from campaign" in page
    assert re.search(r"<td[^>]*>deg/\(s² N·m\)</td>", page) and "travel (deg)" in page and "u min (N·m)" in page
    assert "feed axis" not in page.split("<body", 1)[1].split("Provenance")[0]
    inspect = CliRunner().invoke(main, ["inspect", str(folder)])
    assert "travel (deg)" in inspect.output and "speed (deg/s)" in inspect.output and "u (N·m)" in inspect.output


def test_a_rotary_rig_logged_as_it_comes_fits_with_no_conversion_code(tmp_path):
    """The issue's rig in miniature: a joint in deg and N m, gravity 4 N m sin(x + 30 deg), 15 ms
    two-column files, 14 constant-speed runs from 1 to 90 deg/s in both directions. The known load
    is subtracted by the loader, every run is used (no warning, --strict passes), and the static
    map comes out at the truth, labelled in N·m and deg."""
    rng = np.random.default_rng(0)
    sample_time = 0.015
    runs = []
    for v in (1, 2, 5, 10, 20, 40, 90, -1, -2, -5, -10, -20, -40, -90):
        duration = max(4.0, 300.0 / abs(v)) if abs(v) < 10 else 720.0 / abs(v)
        t = np.arange(int(duration / sample_time)) * sample_time
        x = 10.0 + v * t
        friction = np.sign(v) * (1.3 + 0.4 * np.exp(-(v / 5.0) ** 2)) + 0.008 * v
        u = friction + 4.0 * np.sin(np.deg2rad(x + 30.0)) + 0.01 * rng.standard_normal(t.size)
        runs.append(({"kind": "static", "signals": {"x": f"pos_{v}.t", "u": f"tau_{v}.t"}, "speed": float(v)},
                     {"t": t, "x": x, "u": u}))
    folder = write_campaign(tmp_path / "rig", {"name": "rig", "units": {"x": "deg", "u": "N m"}, "axis_type": "rotary",
                                               "u_limit": 15.0,
                                               "known_load": {"type": "gravity", "amplitude": 4.0, "phase": 30.0}},
                            runs)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--no-intervals", "--quiet", "--strict"])
    assert result.exit_code == 0, result.output
    assert "warnings (" not in result.output
    friction = json.loads((out / "params.json").read_text())["friction"]
    assert friction["a0"] == pytest.approx(1.3, rel=0.01) and friction["a2"] == pytest.approx(0.008, rel=0.01)
    assert friction["a1"] == pytest.approx(0.4, rel=0.02) and friction["v0"] == pytest.approx(5.0, rel=0.02)
    rows = {line.split()[0]: line for line in result.output.splitlines() if line[:1].isalpha()}
    assert rows["a0"].rstrip().endswith("N·m") and rows["a2"].rstrip().endswith("N·m s/deg")
    assert rows["v0"].rstrip().endswith("deg/s")
