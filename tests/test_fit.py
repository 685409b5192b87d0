"""`mill-ident fit` end to end: parameter recovery against the twin's truth, outputs, CLI.

Tolerances are the issue's: K within 0.5 %, P within 0.05 %, the ripple function within 5 % RMS
of the truth's RMS (x over one period, u in ±1.5 V), the static map within 2 % RMS over
±[0.2, 25] mm/s, and the dynamic run re-simulated with identified vs true parameters within 5 %
of its travel.
"""

from __future__ import annotations

import dataclasses
import inspect
import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from conftest import DATASET
from mill_ident.cli import main
from mill_ident.errors import MillIdentError
from mill_ident.identify.accuracy import (dynamic_resimulation_error, relative_error, ripple_function_error,
                                          static_map_error)
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.pipeline import FitConfig, fit, point_fit
from mill_ident.model.params import Params
from mill_ident.schema.fit import read_fit_artifacts, write_fit

CASES = ["default_fit", "odd_fit", "heavy_fit"]


@pytest.fixture(params=CASES)
def fitted(request):
    return request.getfixturevalue(request.param)


def test_every_stage_ran(fitted):
    assert {n: o.status for n, o in fitted.result.stages.items()} == {
        "ripple": "ok", "rigid": "ok", "static": "ok", "dynamic": "ok"}
    for name, outcome in fitted.result.stages.items():
        assert outcome.result.stage == name and outcome.result.success, (name, outcome.result.message)


def test_fit_result_carries_plain_parameters_and_provenance(default_fit):
    """FitResult.params holds the model only; the stages' results, config and inputs sit beside it."""
    result = default_fit.result
    assert result.campaign_name == "thesis-x" == result.params.campaign
    assert result.config == FitConfig(intervals=IntervalSettings(method="none"))  # as conftest's default_fit
    assert result.input_hashes == default_fit.campaign.input_hashes()
    assert len(result.campaign_summary) == len(default_fit.campaign.runs)
    stages = result.stages
    assert result.params.motor == stages["rigid"].result.motor
    assert result.params.ripple == stages["ripple"].result.ripple
    assert result.params.friction == stages["dynamic"].result.friction
    assert result.params == Params(campaign="thesis-x", motor=result.params.motor, ripple=result.params.ripple,
                                   friction=result.params.friction)
    static = stages["static"].result.friction
    assert (static.a0, static.a1, static.v0, static.a2, static.a3) == tuple(
        getattr(result.params.friction, n) for n in ("a0", "a1", "v0", "a2", "a3"))
    for outcome in stages.values():  # plain parameter names everywhere: no unit suffixes
        assert all("_V" not in key and "_mm" not in key for key in outcome.result.uncertainty), outcome.name


def test_fit_takes_what_a_user_passes_and_the_stages_run_in_point_fit(default_fit):
    """`fit(campaign, config, *, progress)`; `point_fit` runs the stages (the bootstrap's replicates
    call it too) and keeps the known parameters the stages held, without intervals or warnings."""
    assert list(inspect.signature(fit).parameters) == ["campaign", "config", "progress"]
    rigid_only = dataclasses.replace(default_fit.campaign, runs=default_fit.campaign.runs_of("rigid"))
    config = FitConfig.from_mapping({"fixed": {"offset": 0.0}, "intervals": {"method": "none"}}, source="fit.toml")
    point = point_fit(rigid_only, config)
    assert point.known.fixed == {"offset": 0.0} and point.known.source == "fit.toml"
    assert point.intervals is None and point.warnings == ()
    assert [o.status for o in point.stages.values()] == ["skipped", "ok", "skipped", "skipped"]
    full = fit(rigid_only, config)
    assert full.params == point.params and full.known == point.known
    assert dict(full.intervals.diagnostics) == {"method": "none"} and full.intervals.fallback == ""


def test_motor_constant_within_half_a_percent(fitted):
    assert relative_error(fitted.params.motor.K, fitted.truth.motor.K) < 0.005


def test_ripple_period_orders_and_function(fitted):
    fit, truth = fitted.params.ripple, fitted.truth.ripple
    assert relative_error(fit.period, truth.period) < 0.0005
    assert [h.order for h in fit.harmonics] == [h.order for h in truth.harmonics]
    assert ripple_function_error(fitted.params, fitted.truth) < 0.05
    for h in fit.harmonics:  # model.md's sign convention
        assert h.b >= 0 and 0 <= h.phase < 2 * np.pi


def test_static_map_within_two_percent(fitted):
    assert static_map_error(fitted.params, fitted.truth) < 0.02


def test_dynamic_resimulation_within_five_percent_of_travel(fitted):
    run = fitted.campaign.runs_of("dynamic")[0]
    err = dynamic_resimulation_error(fitted.params, fitted.truth, run)
    fr, tr = fitted.params.friction, fitted.truth.friction
    print(f"\n{fitted.truth.campaign}: dynamic re-simulation RMS {err['rms_mm'] * 1e3:.2f} µm "
          f"({100 * err['rms_of_travel']:.3f} % of {err['travel_mm']:.2f} mm travel); "
          f"sigma0 {fr.sigma0:.1f} vs {tr.sigma0} V/mm ({100 * (fr.sigma0 / tr.sigma0 - 1):+.1f} %), "
          f"sigma1 {fr.sigma1:.3f} vs {tr.sigma1} V s/mm ({100 * (fr.sigma1 / tr.sigma1 - 1):+.1f} %), "
          f"a3_dyn {fr.a3_dyn:.4f} vs {tr.a3_dyn} V")
    assert err["rms_of_travel"] < 0.05
    assert err["max_of_travel"] < 0.10


def test_params_json_has_the_format_keys_and_provenance(default_fit, tmp_path):
    paths = write_fit(default_fit.result, tmp_path)
    doc = json.loads(paths["params"].read_text())
    assert doc["schema"] == "mill-ident/params/1"
    assert doc["campaign"] == "thesis-x"
    assert set(doc["motor"]) == {"K", "c_v", "f_c", "offset"}
    assert set(doc["ripple"]) == {"period", "harmonics"}
    assert all(set(h) == {"order", "a", "b", "phase"} for h in doc["ripple"]["harmonics"])
    assert set(doc["friction"]) == {"a0", "a1", "v0", "a2", "a3", "sigma0", "sigma1", "a3_dyn", "vb"}
    prov = doc["provenance"]
    assert prov["tool_version"]
    assert prov["seed"] == 0
    assert prov["input_hashes"]["campaign.toml"] == default_fit.campaign.manifest_sha256
    assert len(prov["input_hashes"]) == len(default_fit.campaign.runs) + 1
    assert prov["optimiser"]["static"]["n_particles"] == 20
    # with a presliding run the swarm screens (presliding_iterations) before the least-squares polish
    assert prov["optimiser"]["dynamic"]["max_iter"] == default_fit.result.config.dynamic.presliding_iterations
    assert doc["uncertainty"]["motor"]["K"] > 0
    assert {"a0", "sigma0"} <= set(doc["uncertainty"]["friction"])
    artifacts = read_fit_artifacts(paths["artifacts"])
    for name in ("static/speed_mm_s", "dynamic/x_simulated_mm", "rigid/v_measured_mm_s", "ripple/orders"):
        assert name in artifacts, name
    np.testing.assert_allclose(artifacts["ripple/orders"], [1, 2, 6])


def test_a_stage_without_runs_is_skipped_and_left_out(tmp_path, default_fit):
    """Only rigid runs: the other stages are skipped with a reason and absent from params.json."""
    src = default_fit.folder
    (tmp_path / "rigid.csv").write_bytes((src / "rigid.csv").read_bytes())
    (tmp_path / "campaign.toml").write_text('name = "only-rigid"\n\n[[runs]]\nfile = "rigid.csv"\nkind = "rigid"\n')
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(tmp_path), "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    assert "skipped: the campaign has no 'ripple' runs" in result.output
    doc = json.loads((out / "params.json").read_text())
    assert "motor" in doc and "ripple" not in doc and "friction" not in doc
    assert doc["stages"]["dynamic"]["status"] == "skipped"
    # without the ripple model the rigid run's ripple is not compensated: K is only roughly right
    assert relative_error(doc["motor"]["K"], default_fit.truth.motor.K) < 0.03
    assert relative_error(default_fit.params.motor.K, default_fit.truth.motor.K) < 0.005


def test_cli_json_and_config(tmp_path, default_fit):
    config = tmp_path / "fit.toml"
    # [intervals] method = "none": this checks how a config reaches the stages; the bootstrap has its own tests
    config.write_text("seed = 4\n[static.swarm]\nmax_iter = 30\n[dynamic]\nrounds = 1\nmembers = 2\nfinal_members = 2\n"
                      "weight_members = 8\n[dynamic.swarm]\nmax_iter = 5\nn_particles = 8\n[intervals]\nmethod = \"none\"\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(default_fit.folder), "--out", str(out), "--config", str(config),
                                       "--json", "--quiet"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc == json.loads((out / "params.json").read_text())
    assert doc["provenance"]["seed"] == 4
    assert doc["provenance"]["optimiser"]["dynamic"]["n_particles"] == 8
    assert doc["provenance"]["optimiser"]["static"]["max_iter"] == 30
    assert doc["provenance"]["settings"]["dynamic"]["swarm"]["max_iter"] == 5
    assert doc["provenance"]["settings"]["dynamic"]["rounds"] == 1
    assert doc["provenance"]["settings"]["dynamic"]["final_members"] == 2
    with h5py.File(out / "fit.h5") as f:
        assert f["dynamic/pso_history"].shape[0] <= 5


@pytest.mark.parametrize("text, message", [
    ("[dynamic]\nmax_iters = 5\n", "unknown setting 'max_iters'"),
    ("[dynamic]\nmax_iter = 5\n", "fit.toml: [dynamic] unknown setting 'max_iter'"),
    ("[dynamic.swarm]\nn_particles = 0\n", "fit.toml: [dynamic.swarm] n_particles must be >= 2, got 0"),
    ("[static.swarm]\nw = -1.0\n", "fit.toml: [static.swarm] w must be >= 0, got -1.0"),
    ("[static]\nswarm = 3\n", "fit.toml: [static] swarm must be a table [static.swarm], got 3"),
    ("[ripple.steady]\nsmoothing_s = 0\n", "fit.toml: [ripple.steady] smoothing_s must be > 0, got 0.0"),
    ("[rigid]\nestimator = 'gls'\n", "fit.toml: [rigid] estimator must be one of 'ls', 'iv', got 'gls'"),
    ("[rigid]\nfilter_order = 2.5\n", "fit.toml: [rigid] filter_order must be of type int, got 2.5"),
    ("[dynamic]\nsigma1_bounds = [1.0, 0.5]\n",
     "fit.toml: [dynamic] sigma1_bounds must be two finite numbers low < high, got (1.0, 0.5)"),
    ("[dynamik]\n", "unknown key 'dynamik'"),
    ("seed = -1\n", "fit.toml: seed must be >= 0, got -1"),
    ("[static\n", "not valid TOML"),
])
def test_bad_config_is_a_clear_error_and_writes_nothing(tmp_path, text, message):
    config = tmp_path / "fit.toml"
    config.write_text(text)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(DATASET), "--out", str(out), "--config", str(config)])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_config_tables_nest_and_keep_the_defaults():
    """[static.swarm] reaches StaticSettings.swarm only; everything else keeps its default."""
    config = FitConfig.from_mapping({"seed": 3, "static": {"swarm": {"n_particles": 30, "w": 1}},
                                     "dynamic": {"sigma0_bounds": [2, 500.0]}}, source="fit.toml")
    assert config.seed == 3
    assert config.static.swarm.n_particles == 30 and config.static.swarm.w == 1.0
    assert config.static.swarm.max_iter == 200 and config.dynamic.swarm == FitConfig().dynamic.swarm
    assert config.dynamic.sigma0_bounds == (2, 500.0) and config.static.steady == FitConfig().static.steady
    d = config.to_dict()
    assert d["static"]["swarm"] == {"n_particles": 30, "max_iter": 200, "w": 1.0, "c1": 1.49, "c2": 1.49,
                                    "stall_iterations": 50, "tol": 1e-10}
    assert d["dynamic"]["sigma0_bounds"] == [2, 500.0] and d["seed"] == 3
    json.dumps(d)
    with pytest.raises(MillIdentError, match="FitConfig: seed must be >= 0, got -2"):
        FitConfig(seed=-2)


def test_bad_campaign_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(tmp_path / "missing"), "--out", str(out)])
    assert result.exit_code == 2
    assert "missing: no such campaign folder" in result.output
    assert not out.exists()
