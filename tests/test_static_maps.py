"""The richer static maps (model.md "Static map forms") and the information criterion that picks one.

Twin campaigns of each form (static runs only: the rotary rig's constant-velocity runs, short)
are fitted with ``map = "auto"``; BIC must pick the true form, i.e. the smallest form that
contains the truth: model.md's map, the per-direction (asymmetric) map, the generalized
exponent, and a breakaway level below Coulomb (negative Stribeck, symmetric: only the
generalized form holds a1 < 0 with one exponent; per direction: the asymmetric form).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mill_ident.errors import StageError
from mill_ident.identify._settings import InvalidSetting
from mill_ident.identify.result import StageBase
from mill_ident.identify.static import fit_static, form_friction, information_criteria
from mill_ident.identify.static_settings import MAP_FORMS, StaticSettings
from mill_ident.campaign.model import Run
from mill_ident.model import friction as fr
from mill_ident.model.params import FrictionParams, MotorParams, Params
from mill_ident.model.simulate import plant_arrays
from mill_ident.twin.rotary import ROTARY_TRUTH, RotaryConfig, rotary_runs

SPEEDS = (0.1, 0.2, 0.4, 0.8, 1.5, 3.0, 6.0, 12.0, 25.0, 50.0, 90.0)  # deg/s, both signs: 22 runs
CONFIG = RotaryConfig(static_speeds=SPEEDS, static_duration=2.5, rigid_duration=0.0)
MOTOR = MotorParams(K=1145.9, c_v=0.0045, f_c=1.9)
BRISTLES = {"sigma0": 200.0, "sigma1": 0.4}

TRUTHS = {
    "model": FrictionParams(a0=2.0, a1=0.5, v0=8.0, a2=0.004, a3=0.15, **BRISTLES),
    "asymmetric": FrictionParams(a0=2.0, a1=0.6, v0=2.0, a2=0.004, a3=0.0, a0_neg=1.7, a1_neg=0.3,
                                 v0_neg=4.0, a2_neg=0.006, **BRISTLES),
    "generalized": FrictionParams(a0=2.0, a1=0.8, v0=3.0, a2=0.004, a3=0.1, delta=0.7, **BRISTLES),
    "negative Stribeck": FrictionParams(a0=2.0, a1=-0.7, v0=2.0, a2=0.004, a3=0.1, delta=2.0, **BRISTLES),
    "negative Stribeck per direction": ROTARY_TRUTH.friction,
}
EXPECTED = {"model": "model", "asymmetric": "asymmetric", "generalized": "generalized",
            "negative Stribeck": "generalized", "negative Stribeck per direction": "asymmetric"}


def _runs(friction: FrictionParams, seed: int = 3) -> list[Run]:
    """The rotary twin's static runs of ``friction`` (gravity left out: this is the map's test)."""
    truth = Params(motor=MOTOR, friction=friction)
    cfg = replace(CONFIG, gravity_amplitude=0.0)
    out = []
    for entry, sig in rotary_runs(truth, cfg, seed):
        if entry["kind"] != "static":
            continue
        out.append(Run(file=entry["label"], kind="static", t=sig["t"], u=sig["u"], x=sig["x"],
                       speed=entry["speed"], label=entry["label"]))
    return out


@pytest.fixture(scope="module")
def fits():
    return {name: fit_static(_runs(truth), settings=StaticSettings(map="auto"), rng=0)
            for name, truth in TRUTHS.items()}


@pytest.mark.parametrize("name", list(TRUTHS))
def test_the_criterion_picks_the_true_form(fits, name):
    result = fits[name]
    chosen = result.diagnostics["static_map"]
    scores = chosen["scores"]
    assert set(scores) == set(MAP_FORMS)
    assert chosen["form"] == EXPECTED[name], (name, {f: round(s["bic"], 1) for f, s in scores.items()})
    assert result.map_form == EXPECTED[name]
    if EXPECTED[name] == "model":  # no richer form earns its terms
        assert all(s["bic"] > scores["model"]["bic"] - result.diagnostics["static_map"]["criterion_margin"]
                   for s in scores.values())
    else:  # the richer truth is far beyond what model.md's map can draw
        assert scores["model"]["bic"] - scores[EXPECTED[name]]["bic"] > 20.0, scores
    # every run is used, or the stage says why not (stick-slip below the Stribeck velocity)
    assert len(result.map_points) + len(result.diagnostics["skipped_runs"]) == 2 * len(SPEEDS)
    assert all("steady" in s["reason"] for s in result.diagnostics["skipped_runs"])


@pytest.mark.parametrize("name", list(TRUTHS))
def test_the_chosen_map_reproduces_the_true_curve(fits, name):
    result, truth = fits[name], TRUTHS[name]
    v = np.concatenate([-np.geomspace(0.1, 90.0, 50), np.geomspace(0.1, 90.0, 50)])
    error = np.max(np.abs(result.friction.steady_state(v) - truth.steady_state(v)))
    assert error < 0.01  # N m, of friction 1.2 ... 2.4 N m


def test_per_direction_terms_are_recovered(fits):
    got, truth = fits["asymmetric"].params, TRUTHS["asymmetric"]
    for name in ("a0", "a2", "a0_neg", "a2_neg"):
        assert got[name] == pytest.approx(getattr(truth, name), rel=0.02), name
    got = fits["negative Stribeck"].params
    assert got["a1"] == pytest.approx(-0.7, rel=0.03)
    assert got["delta"] == pytest.approx(2.0, rel=0.05)
    assert fits["generalized"].params["delta"] == pytest.approx(0.7, rel=0.05)


def test_user_choice_is_kept_and_reported(fits):
    runs = _runs(TRUTHS["asymmetric"])
    forced = fit_static(runs, settings=StaticSettings(map="generalized"), rng=0)
    assert forced.map_form == "generalized"
    info = forced.diagnostics["static_map"]
    assert info["choice"] == "generalized" and set(info["scores"]) == {"generalized"}
    assert "user choice" in info["reason"]
    # the wrong form fits worse than the true one on the same points
    assert info["scores"]["generalized"]["rss_V2"] > 10 * fits["asymmetric"].diagnostics["static_map"][
        "scores"]["asymmetric"]["rss_V2"]


def test_default_is_model_md_map_with_no_new_keys():
    result = fit_static(_runs(TRUTHS["model"]), rng=0)
    assert "static_map" not in result.diagnostics
    assert set(result.params) == {"a0", "a1", "v0", "a2", "a3"}
    assert result.friction.is_model_map
    assert result.params["a1"] >= 0


def test_information_criteria_formulas():
    aic, aicc, bic = information_criteria(2.0, 40, 5, 1.0)
    assert aic == pytest.approx(40 * np.log(2.0 / 40) + 10)
    assert bic == pytest.approx(40 * np.log(2.0 / 40) + 5 * np.log(40))
    assert aicc == pytest.approx(aic + 2 * 5 * 6 / (40 - 6))
    assert information_criteria(0.0, 10, 9, 1.0)[1] is None  # n <= k + 1


def test_general_map_formula_and_its_special_case():
    v = np.linspace(-30, 30, 121)
    model = fr.steady_state_friction(0.16, 0.19, 2.0, 0.005, 0.0066, v, 0.05)
    same = fr.steady_state_friction(0.16, 0.19, 2.0, 0.005, 0.0066, v, 0.05, a0_neg=0.16, a1_neg=0.19,
                                    v0_neg=2.0, a2_neg=0.005, delta=2.0)
    np.testing.assert_allclose(same, model, rtol=0, atol=1e-15)
    general = fr.steady_state_friction(1.0, -0.3, 2.0, 0.01, 0.0, v, 0.05, a0_neg=0.8, a1_neg=0.2,
                                       v0_neg=3.0, a2_neg=0.02, delta=1.5)
    neg, pos = v < 0, v > 0
    np.testing.assert_allclose(general[pos], 1.0 - 0.3 * np.exp(-np.abs(v[pos] / 2.0) ** 1.5) + 0.01 * v[pos])
    np.testing.assert_allclose(general[neg], -(0.8 + 0.2 * np.exp(-np.abs(v[neg] / 3.0) ** 1.5)) + 0.02 * v[neg])
    assert form_friction("asymmetric", {"a0": 1.0, "a1": -0.3, "v0": 2.0, "a2": 0.01, "a0_neg": 0.8,
                                        "a1_neg": 0.2, "v0_neg": 3.0, "a2_neg": 0.02}, v, 0.05)[0] == pytest.approx(
        -(0.8 + 0.2 * np.exp(-(30 / 3.0) ** 2)) - 0.6)


def test_plant_vector_model_map_follows_a0():
    """A NaN negative-direction slot follows the positive one (with_values moves both directions)."""
    params = Params(motor=MOTOR, friction=TRUTHS["model"])
    pa = plant_arrays(params)
    assert np.isnan(pa.value("a0_neg")) and pa.value("delta") == 2.0
    asym = plant_arrays(Params(motor=MOTOR, friction=TRUTHS["asymmetric"]))
    assert asym.value("a0_neg") == 1.7 and asym.value("a2_neg") == 0.006


def test_bad_map_settings_raise():
    with pytest.raises(InvalidSetting, match="map must be one of"):
        StaticSettings(map="fancy")
    with pytest.raises(InvalidSetting, match="criterion must be one of"):
        StaticSettings(criterion="hqic")


def test_stopped_run_is_still_used():
    """A run whose joint stops for most of its length: the plateau of the moving samples."""
    runs = _runs(TRUTHS["model"])
    run = runs[10]
    stop = int(np.searchsorted(run.t, 1.2))  # moving 0.5 ... 1.2 s after the skip, stopped 1.2 ... 2.5 s
    x = np.asarray(run.x).copy()
    x[stop:] = x[stop]
    stopped = replace(run, x=x)
    result = fit_static([stopped] + runs[:10] + runs[11:], rng=0)
    assert result.diagnostics["skipped_runs"] == []
    point = [p for p in result.map_points if p.file == run.file][0]
    assert point.window.t_stop_s <= run.t[stop] + 1e-9
    assert point.speed_mm_s == pytest.approx(run.speed, rel=0.02)
    with pytest.raises(StageError, match="does not move"):
        fit_static([replace(r, x=np.full(r.t.size, 1.0)) for r in runs], rng=0)


# --- the kernels on the general map (against the slow reference) ---------------------------------

GENERAL = Params(motor=MotorParams(K=342.24, c_v=0.005, f_c=0.16),
                 friction=FrictionParams(a0=0.16, a1=-0.05, v0=2.0, a2=0.005, a3=0.0, sigma0=120.0, sigma1=0.6,
                                         a0_neg=0.2, a1_neg=0.1, v0_neg=3.0, a2_neg=0.008, delta=1.4))


def _u(n: int) -> np.ndarray:
    t = np.arange(n) * 1e-3
    return 0.45 * np.sin(2 * np.pi * 2.0 * t) + 0.05 * np.sin(2 * np.pi * 7.0 * t)


def test_open_loop_kernel_matches_reference_on_the_general_map():
    from mill_ident.model import _open_loop_kernels as olk
    from mill_ident.model import reference as ref
    from mill_ident.units import U_SATURATION_V

    pa = plant_arrays(GENERAL)
    plant = ref.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)
    assert (plant.a0_neg, plant.a2_neg, plant.delta) == (0.2, 0.008, 1.4)
    n = 2000
    u = _u(n)
    x, v = np.empty(n), np.empty(n)
    olk._open_loop(u, 1e-3, 4, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0, U_SATURATION_V,
                   np.zeros(n), x, v)
    xr, vr = ref.open_loop(plant, u, 1e-3, 4)
    assert np.ptp(x) > 0.1 and np.min(v) < -1.0 < 1.0 < np.max(v)  # both directions slide
    np.testing.assert_allclose(x, xr, rtol=0, atol=1e-10)
    np.testing.assert_allclose(v, vr, rtol=0, atol=1e-8)
    # and the map matters: model.md's map from the positive direction gives another run
    model_pa = plant_arrays(GENERAL.with_(friction=replace(GENERAL.friction, a0_neg=None, a1_neg=None,
                                                           v0_neg=None, a2_neg=None, delta=None)))
    xm, _ = np.empty(n), np.empty(n)
    olk._open_loop(u, 1e-3, 4, model_pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0, U_SATURATION_V,
                   np.zeros(n), xm, _)
    assert np.max(np.abs(xm - x)) > 1e-3


def test_swarm_kernel_matches_the_open_loop_cost_on_the_general_map():
    from mill_ident.model import _open_loop_kernels as olk
    from mill_ident.model.swarm import open_loop_costs
    from mill_ident.units import U_SATURATION_V

    pa = plant_arrays(GENERAL)
    n = 1500
    u = _u(n)
    x, v = np.empty(n), np.empty(n)
    olk._open_loop(u + 0.01, 1e-3, 2, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0, U_SATURATION_V,
                   np.zeros(n), x, v)
    positions = np.array([[120.0, 0.6, 0.0], [150.0, 0.3, 0.01], [90.0, 1.0, 0.002]])
    costs = open_loop_costs(pa, u, x, 1e-3, positions, parameters=("sigma0", "sigma1", "a3"), substeps=2)
    for row, cost in zip(positions, costs):
        one = pa.with_values({"sigma0": row[0], "sigma1": row[1], "a3": row[2]})
        sse = olk._open_loop_sse(u, x, 1e-3, 2, one.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0,
                                 U_SATURATION_V)
        assert cost == pytest.approx(sse, rel=1e-9)


def test_the_dynamic_stage_simulates_the_identified_map():
    """sigma0, sigma1 of a stick-slip run on the general map, the map held as identified."""
    from mill_ident.identify.dynamic import fit_dynamic
    from mill_ident.identify.dynamic_settings import DynamicSettings
    from mill_ident.identify.pso import SwarmSettings
    from mill_ident.model.simulate import LoopSettings, simulate_closed_loop

    n = 6000
    t = np.arange(n) * 1e-3
    u = 0.22 * np.sin(2 * np.pi * 2.0 * t)
    res = simulate_closed_loop(GENERAL, sample_time=1e-3, reference=np.zeros(n), u_open=u,
                               settings=LoopSettings(encoder_resolution=2e-5),
                               disturbance=0.002 * np.random.default_rng(0).standard_normal(n))
    run = Run(file="dynamic.csv", kind="dynamic", t=t, u=res.u, x=res.x_meas)
    base = GENERAL.with_(friction=replace(GENERAL.friction, sigma0=None, sigma1=None))
    result = fit_dynamic([run], StageBase(base, replicate=True),
                         settings=DynamicSettings(swarm=SwarmSettings(n_particles=12, max_iter=40)), rng=0)
    assert result.params["sigma0"] == pytest.approx(120.0, rel=0.03)
    assert result.params["sigma1"] == pytest.approx(0.6, rel=0.05)
    applied = result.apply(base).friction
    assert (applied.a0_neg, applied.a2_neg, applied.delta) == (0.2, 0.008, 1.4)
