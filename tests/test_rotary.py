"""The rotary twin (issue 14): a joint in deg and N m with gravity, per-direction and rising
low-speed friction, logged at 15 ms in two-column text files, fits with no conversion code.

`mill-ident simulate --preset rotary` writes the campaign; `mill-ident fit` with the preset's
fit config (``[static] map = "auto"``) reads it as it is. Every run is used, the criterion
picks the per-direction map, and the per-direction Coulomb and viscous terms come within 3 %
of the truth.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from mill_ident.cli import main
from mill_ident.twin import preset, truth_path
from mill_ident.twin.rotary import ROTARY_FIT_CONFIG, ROTARY_SPEEDS, gravity_load


@pytest.fixture(scope="module")
def rotary(tmp_path_factory):
    root = tmp_path_factory.mktemp("rotary")
    campaign = root / "joint"
    runner = CliRunner()
    result = runner.invoke(main, ["simulate", "--preset", "rotary", "--out", str(campaign)])
    assert result.exit_code == 0, result.output
    config = root / "fit.toml"
    config.write_text(ROTARY_FIT_CONFIG)
    out = root / "fit"
    result = runner.invoke(main, ["fit", str(campaign), "--out", str(out), "--config", str(config),
                                  "--no-intervals", "--quiet"])
    assert result.exit_code == 0, result.output
    params = json.loads((out / "params.json").read_text())
    truth = json.loads(truth_path(campaign).read_text())
    return campaign, params, truth, result.output


def test_campaign_is_logged_as_the_rig_does(rotary):
    campaign, _, truth, _ = rotary
    manifest = tomllib.loads((campaign / "campaign.toml").read_text())
    assert manifest["units"] == {"x": "deg", "u": "N m"}
    assert manifest["axis_type"] == "rotary"
    assert manifest["u_limit"] == 15.0
    assert manifest["known_load"] == {"type": "gravity", "amplitude": 3.0, "phase": 30.0}
    static = [r for r in manifest["runs"] if r["kind"] == "static"]
    assert len(static) == 2 * len(ROTARY_SPEEDS) == 40
    assert sorted({abs(r["speed"]) for r in static}) == sorted(ROTARY_SPEEDS)
    assert min(ROTARY_SPEEDS) == 0.1 and max(ROTARY_SPEEDS) == 90.0
    first = static[0]
    assert set(first["signals"]) == {"x", "u", "r"}  # r: the speed loop's reference (controller.period_s replays it)
    data = np.loadtxt(campaign / first["signals"]["x"], comments="#", skiprows=2)
    assert data.shape[1] == 2
    assert np.allclose(np.diff(data[:, 0]), 0.015, atol=1e-6)  # a 15 ms logger
    assert data[-1, 0] == pytest.approx(3.0 - 0.015, abs=1e-6)  # 3 s runs: 200 samples
    assert truth["friction"]["a1"] < 0 and truth["friction"]["a1_neg"] < 0  # rising from low speed


def test_every_run_is_used_and_the_map_is_per_direction(rotary):
    _, params, _, output = rotary
    static = params["diagnostics"]["static"]
    assert static["n_points"] == 40 and static["skipped_runs"] == []
    assert params["diagnostics"]["static"]["static_map"]["form"] == "asymmetric"
    scores = static["static_map"]["scores"]
    assert scores["asymmetric"]["bic"] < scores["generalized"]["bic"] - 20
    assert scores["asymmetric"]["bic"] < scores["model"]["bic"] - 20
    assert "rigid" in params["stages"] and params["stages"]["rigid"]["status"] == "ok"
    assert "N·m" in output and "deg/s" in output


def test_per_direction_coulomb_and_viscous_within_3_percent(rotary):
    _, params, truth, _ = rotary
    got, true = params["friction"], truth["friction"]
    errors = {name: 100 * (got[name] / true[name] - 1) for name in ("a0", "a0_neg", "a2", "a2_neg")}
    assert all(abs(e) < 3.0 for e in errors.values()), errors
    # and the rising low-speed branch: the breakaway level a0 + a1 per direction within 3 %
    for a0, a1 in (("a0", "a1"), ("a0_neg", "a1_neg")):
        assert got[a0] + got[a1] == pytest.approx(true[a0] + true[a1], rel=0.03)
    # K from the 15 ms log (zoh_alignment = false: the sampled torque through the same triangle
    # average as the double-gradient acceleration): -2.6 %, was -4.2 % (the same twin logged at 1 ms: -0.4 %)
    assert params["motor"]["K"] == pytest.approx(truth["motor"]["K"], rel=0.035)
    # the fixed offset of the manifest is held: zero-width
    assert params["motor"]["offset"] == 0.0
    assert params["uncertainty"]["motor"]["offset"] == 0.0


def test_the_validation_table_names_degrees(rotary, tmp_path):
    """The rigid run replayed in its 1 ms loop (controller.period_s) with gravity as the known load:
    the CLI table's lengths in deg, and the replay follows the joint."""
    campaign, params, _, _ = rotary
    params_file = tmp_path / "params.json"
    params_file.write_text(json.dumps(params), encoding="utf-8")
    result = CliRunner().invoke(main, ["validate", str(campaign), "--params", str(params_file), "--out",
                                       str(tmp_path / "val")])
    assert result.exit_code == 0, result.output
    header = next(line for line in result.output.splitlines() if line.startswith("file "))
    assert "rmse deg" in header and "max deg" in header and " mm" not in header
    rigid = json.loads((tmp_path / "val" / "validate.json").read_text())["runs"][0]
    assert rigid["kind"] == "rigid" and rigid["fit_percent"] > 90.0


def test_gravity_formula_and_preset():
    truth, config = preset("rotary")
    assert config.log_period == 0.015 and config.u_limit == 15.0
    assert not truth.friction.is_model_map
    assert gravity_load(np.array([60.0]), 3.0, 30.0)[0] == pytest.approx(3.0)
    assert gravity_load(np.array([-30.0]), 3.0, 30.0)[0] == pytest.approx(0.0, abs=1e-12)
