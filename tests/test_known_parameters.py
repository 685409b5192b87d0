"""Known parameters and priors (identify/known.py): parsing, and every stage holding or weighing them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from mill_ident.campaign.model import Run
from mill_ident.cli import main
from mill_ident.identify.known import (NO_KNOWN, KnownParameterError, KnownParameters, Prior, known_parameters,
                                       parse_known_parameters)
from mill_ident.identify.pipeline import FitConfig
from mill_ident.identify.rigid import fit_rigid
from mill_ident.identify.rigid_settings import RigidSettings
from mill_ident.identify.static import fit_static
from mill_ident.model.params import FrictionParams, MotorParams, Params
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop
from mill_ident.twin.rotary import RotaryConfig, rotary_runs

MOTOR = MotorParams(K=1145.9, c_v=0.0045, f_c=1.9)
FRICTION = FrictionParams(a0=2.0, a1=0.5, v0=8.0, a2=0.004, a3=0.15, sigma0=200.0, sigma1=0.4)
SPEEDS = (0.1, 0.4, 1.5, 6.0, 25.0, 90.0)


def _static_runs(seed: int = 1) -> list[Run]:
    cfg = RotaryConfig(static_speeds=SPEEDS, static_duration=2.5, rigid_duration=0.0, gravity_amplitude=0.0)
    return [Run(file=e["label"], kind="static", t=s["t"], u=s["u"], x=s["x"], speed=e["speed"], label=e["label"])
            for e, s in rotary_runs(Params(motor=MOTOR, friction=FRICTION), cfg, seed)]


@pytest.fixture(scope="module")
def runs():
    return _static_runs()


@pytest.fixture(scope="module")
def free_fit(runs):
    return fit_static(runs, rng=0)


# --- parsing ----------------------------------------------------------------------------------

def test_parse_fixed_and_priors_with_plain_and_qualified_names():
    known = parse_known_parameters({"fixed": {"K": 561.7, "friction.a3": 0}, "priors": {
        "sigma0": {"mean": 120.0, "std": 5}}, "name": "ignored"}, "campaign.toml")
    assert known.fixed == {"K": 561.7, "a3": 0.0}
    assert known.priors == {"sigma0": Prior(120.0, 5.0)}
    assert known.source == "campaign.toml" and not known.empty
    assert parse_known_parameters({}, "x").empty
    assert known.to_dict() == {"fixed": {"K": 561.7, "a3": 0.0}, "priors": {"sigma0": {"mean": 120.0, "std": 5.0}}}


@pytest.mark.parametrize("document, message", [
    ({"fixed": {"Kx": 1.0}}, r"campaign.toml: fixed.Kx: unknown parameter 'Kx'; did you mean 'K'\?"),
    ({"fixed": {"K": "fast"}}, r"campaign.toml: fixed.K must be a finite number, got 'fast'"),
    ({"fixed": {"K": math.inf}}, r"fixed.K must be a finite number"),
    ({"fixed": [1, 2]}, r"'fixed' must be a table"),
    ({"priors": {"sigma_0": {"mean": 1, "std": 1}}},
     r"priors.sigma_0: unknown parameter 'sigma_0'; did you mean 'sigma0'"),
    ({"priors": {"K": {"mean": 1, "std": 0}}}, r"priors.K.std must be > 0"),
    ({"priors": {"K": {"mean": 1}}}, r"priors.K: 'std' is missing"),
    ({"priors": {"K": {"mean": 1, "std": 1, "sd": 2}}}, r"priors.K: unknown key 'sd'"),
    ({"priors": {"K": 5.0}}, r"priors.K must be a table"),
    ({"fixed": {"K": 1.0}, "priors": {"K": {"mean": 1, "std": 1}}}, r"'K' is also fixed"),
])
def test_bad_entries_name_file_and_key(document, message):
    with pytest.raises(KnownParameterError, match=message):
        parse_known_parameters(document, "campaign.toml")


def test_config_tables_and_merging_with_the_manifest():
    config = FitConfig.from_mapping({"fixed": {"a2": 0.004}, "priors": {"K": {"mean": 500.0, "std": 5.0}}},
                                    source="fit.toml")
    assert config.known.fixed == {"a2": 0.004} and config.known.priors["K"].mean == 500.0
    assert config.to_dict()["fixed"] == {"a2": 0.004}
    assert "fixed" not in FitConfig().to_dict()  # nothing new in the default provenance
    manifest = KnownParameters({"K": 561.7, "a0": 1.0}, {}, "campaign.toml")
    merged = known_parameters(manifest, config.known)
    assert merged.fixed == {"a0": 1.0, "a2": 0.004}  # the config's prior on K replaces the manifest's value
    assert merged.priors["K"].std == 5.0
    assert "campaign.toml" in merged.source and "fit.toml" in merged.source
    with pytest.raises(Exception, match=r"fit.toml: fixed.v_0: unknown parameter 'v_0'; did you mean 'v0'"):
        FitConfig.from_mapping({"fixed": {"v_0": 1.0}}, source="fit.toml")


def test_cli_rejects_an_unknown_fixed_parameter_and_writes_nothing(tmp_path):
    config = tmp_path / "fit.toml"
    config.write_text("[fixed]\nKx = 561.7\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", "datasets/thesis-x", "--out", str(out), "--config", str(config),
                                       "--quiet"])
    assert result.exit_code == 2, result.output
    assert "unknown parameter 'Kx'" in result.output and "did you mean 'K'" in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


# --- the static stage -------------------------------------------------------------------------

def test_static_fixed_parameter_is_held_with_zero_width(runs, free_fit):
    known = KnownParameters({"a2": 0.0041}, {}, "fit.toml")
    held = fit_static(runs, rng=0, known=known)
    assert held.params["a2"] == 0.0041
    assert held.uncertainty["a2"] == 0.0
    assert held.intervals["a2"] == (0.0041, 0.0041)
    assert "a2" not in held.diagnostics["bounds"]  # out of the optimiser
    assert held.diagnostics["known"]["fixed"] == {"a2": 0.0041}
    # the others adapt: a0 moves to absorb the viscous change at the measured speeds
    assert held.params["a0"] != free_fit.params["a0"]
    assert held.params["a0"] == pytest.approx(FRICTION.a0, rel=0.05)


def test_static_prior_pulls_by_its_weight(runs, free_fit):
    free_a0, free_sd = free_fit.params["a0"], free_fit.uncertainty["a0"]
    target = free_a0 + 20 * free_sd
    tight = fit_static(runs, rng=0, known=KnownParameters({}, {"a0": Prior(target, free_sd / 10)}))
    loose = fit_static(runs, rng=0, known=KnownParameters({}, {"a0": Prior(target, free_sd * 1000)}))
    # a prior 10x sharper than the data lands near its mean; a vague one leaves the data's answer
    assert abs(tight.params["a0"] - target) < 0.05 * abs(target - free_a0)
    assert abs(loose.params["a0"] - free_a0) < 0.01 * abs(target - free_a0)
    # the interval reflects the prior: the posterior is sharper than either alone
    assert tight.uncertainty["a0"] < free_sd / 10
    assert loose.uncertainty["a0"] == pytest.approx(free_sd, rel=0.05)
    assert "prior_scale_V" in tight.diagnostics


# --- the rigid stage --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rigid_run():
    truth = Params(motor=MotorParams(K=342.24, c_v=0.005, f_c=0.16, offset=0.02),
                   friction=FrictionParams(0.16, 0.0, 2.0, 0.005, 0.0, sigma0=120.0, sigma1=0.6))
    rng = np.random.default_rng(4)
    n = 3000
    t = np.arange(n) * 1e-3
    u_open = 0.7 * np.sin(2 * np.pi * 1.0 * t) + 0.3 * np.sin(2 * np.pi * 3.1 * t)
    res = simulate_closed_loop(truth, sample_time=1e-3, reference=np.zeros(n), u_open=u_open,
                               settings=LoopSettings(encoder_resolution=2e-5),
                               disturbance=0.003 * rng.standard_normal(n))
    return [Run(file="rigid.csv", kind="rigid", t=t, u=res.u, x=res.x_meas)]


def test_rigid_fixed_K_is_held_and_the_rest_refitted(rigid_run):
    free = fit_rigid(rigid_run, settings=RigidSettings(estimator="ls"))
    held = fit_rigid(rigid_run, settings=RigidSettings(estimator="ls"), known=KnownParameters({"K": 350.0}, {}))
    assert held.params["K"] == 350.0 and held.uncertainty["K"] == 0.0
    assert held.intervals["K"] == (350.0, 350.0)
    assert held.diagnostics["known"]["fixed"] == {"K": 350.0}
    assert held.params["c_v"] != free.params["c_v"]
    assert free.params["K"] == pytest.approx(342.24, rel=0.02)


def test_rigid_prior_on_K(rigid_run):
    free = fit_rigid(rigid_run, settings=RigidSettings(estimator="ls"))
    sd = free.uncertainty["K"]
    target = free.params["K"] + 30 * sd
    tight = fit_rigid(rigid_run, settings=RigidSettings(estimator="ls"),
                      known=KnownParameters({}, {"K": Prior(target, sd / 10)}))
    assert abs(tight.params["K"] - target) < 0.05 * (target - free.params["K"])
    assert tight.uncertainty["K"] < sd / 5
    offset_fixed = fit_rigid(rigid_run, settings=RigidSettings(estimator="ls"),
                             known=KnownParameters({"offset": 0.0}, {}))
    assert offset_fixed.params["offset"] == 0.0 and offset_fixed.uncertainty["offset"] == 0.0


@pytest.fixture(scope="module")
def one_way_run():
    """A rigid run that only moves forwards (u > f_c + offset throughout), offset 0.02 V, f_c 0.16 V."""
    truth = Params(motor=MotorParams(K=342.24, c_v=0.005, f_c=0.16, offset=0.02),
                   friction=FrictionParams(0.16, 0.0, 2.0, 0.005, 0.0, sigma0=120.0, sigma1=0.6))
    n = 3000
    t = np.arange(n) * 1e-3
    u_open = 0.45 + 0.25 * np.sin(2 * np.pi * 1.0 * t) + 0.1 * np.sin(2 * np.pi * 3.1 * t)
    res = simulate_closed_loop(truth, sample_time=1e-3, reference=np.zeros(n), u_open=u_open,
                               settings=LoopSettings(encoder_resolution=2e-5),
                               disturbance=0.003 * np.random.default_rng(5).standard_normal(n))
    return [Run(file="one_way.csv", kind="rigid", t=t, u=res.u, x=res.x_meas)]


def test_a_known_offset_splits_f_c_on_one_direction_runs(one_way_run):
    """One direction gives f_c + offset*sign(v) only: a known offset is taken out of it, never dropped."""
    free = fit_rigid(one_way_run, settings=RigidSettings(estimator="ls"))
    assert free.diagnostics["offset_identifiable"] is False and free.params["offset"] == 0.0
    assert free.params["f_c"] == pytest.approx(0.18, abs=0.01)  # f_c + offset
    held = fit_rigid(one_way_run, settings=RigidSettings(estimator="ls"), known=KnownParameters({"offset": 0.02}, {}))
    assert held.params["offset"] == 0.02 and held.params["f_c"] == pytest.approx(free.params["f_c"] - 0.02)
    assert held.uncertainty["offset"] == 0.0 and held.intervals["offset"] == (0.02, 0.02)
    assert held.params["K"] == free.params["K"]  # the data's fit is unchanged, only split
    known = held.diagnostics["known"]
    assert known["fixed"] == {"offset": 0.02} and known["ignored"] == []
    assert "known offset 0.02 V (fixed) is taken out of f_c" in held.diagnostics["offset_note"]
    prior = fit_rigid(one_way_run, settings=RigidSettings(estimator="ls"),
                      known=KnownParameters({}, {"offset": Prior(0.02, 0.004)}))
    assert prior.params["offset"] == 0.02 and prior.uncertainty["offset"] == 0.004
    # f_c carries the prior's error too
    assert prior.uncertainty["f_c"] == pytest.approx(math.hypot(free.uncertainty["f_c"], 0.004))


def test_no_known_is_the_plain_fit(runs, free_fit):
    again = fit_static(runs, rng=0, known=NO_KNOWN)
    assert again.params == free_fit.params
    assert "known" not in again.diagnostics


# --- the dynamic stage ------------------------------------------------------------------------

def test_dynamic_fixed_parameter_is_held_exactly():
    from mill_ident.identify.dynamic import fit_dynamic
    from mill_ident.identify.dynamic_settings import DynamicSettings
    from mill_ident.identify.known import hold_in_boxes
    from mill_ident.identify.result import StageBase
    from mill_ident.identify.pso import SwarmSettings

    truth = Params(motor=MotorParams(K=342.24, c_v=0.005, f_c=0.16),
                   friction=FrictionParams(a0=0.16, a1=-0.05, v0=2.0, a2=0.005, a3=0.0, sigma0=120.0, sigma1=0.6,
                                           a0_neg=0.2, a1_neg=0.1, v0_neg=3.0, a2_neg=0.008, delta=1.4))
    n = 6000
    t = np.arange(n) * 1e-3
    res = simulate_closed_loop(truth, sample_time=1e-3, reference=np.zeros(n),
                               u_open=0.22 * np.sin(2 * np.pi * 2.0 * t),
                               settings=LoopSettings(encoder_resolution=2e-5),
                               disturbance=0.002 * np.random.default_rng(0).standard_normal(n))
    run = Run(file="dynamic.csv", kind="dynamic", t=t, u=res.u, x=res.x_meas)
    base = truth.with_(friction=replace(truth.friction, sigma0=None, sigma1=None))
    known = KnownParameters({"sigma1": 0.6}, {}, "fit.toml")
    settings = DynamicSettings(swarm=SwarmSettings(n_particles=12, max_iter=40))
    held = hold_in_boxes(settings, known)
    assert held.sigma1_bounds[0] == 0.6 and held.sigma1_bounds[1] - 0.6 < 1e-8
    result = fit_dynamic([run], StageBase(base, replicate=True), settings=settings, known=known, rng=0)
    assert result.params["sigma1"] == 0.6 and result.friction.sigma1 == 0.6
    assert result.uncertainty["sigma1"] == 0.0 and result.intervals["sigma1"] == (0.6, 0.6)
    assert result.params["sigma0"] == pytest.approx(120.0, rel=0.1)  # still fitted (free: 121.3)
    with pytest.raises(KnownParameterError, match="fixed.sigma0 = -1 is outside"):
        hold_in_boxes(DynamicSettings(), KnownParameters({"sigma0": -1.0}, {}, "fit.toml"))


def test_entries_no_stage_respects_are_refused_not_ignored():
    from mill_ident.identify.known import check_supported

    check_supported(KnownParameters({"K": 1.0, "sigma0": 100.0, "vb": 0.05}, {"a0": Prior(0.1, 0.01)}, "fit.toml"))
    with pytest.raises(KnownParameterError, match=r"fit.toml: fixed.period: fixing 'period' is not supported"):
        check_supported(KnownParameters({"period": 31.9}, {}, "fit.toml"))
    with pytest.raises(KnownParameterError, match=r"campaign.toml: priors.sigma0: a prior on 'sigma0' is not supported"):
        check_supported(KnownParameters({}, {"sigma0": Prior(120.0, 5.0)}, "campaign.toml"))
