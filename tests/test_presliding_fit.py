"""The dynamic stage on presliding runs (issue 10): bursts, harmonics, the ensemble cost, recovery, flags."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mill_ident.campaign import load_campaign
from mill_ident.errors import StageError
from mill_ident.identify.dynamic import fit_dynamic
from mill_ident.identify.dynamic_settings import DynamicSettings
from mill_ident.identify.presliding import (STATS_PER_BURST, PreslidingObjective, burst_basis, burst_statistics,
                                            find_bursts, hold_point)
from mill_ident.identify.result import StageBase
from mill_ident.model.params import Params, load_params
from mill_ident.model.simulate import LoopSettings, plant_arrays
from mill_ident.schema import names
from mill_ident.schema.fit import FitDocument

from conftest import DATASET

TRUTH_FILE = DATASET.parent / "thesis-x.truth.json"
AMPLITUDES_UM = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)


@pytest.fixture(scope="module")
def shipped():
    campaign = load_campaign(DATASET)
    return campaign, campaign.runs_of("presliding")[0], load_params(TRUTH_FILE)


# --- bursts and their harmonics --------------------------------------------------------------------

def test_bursts_of_the_shipped_run(shipped):
    campaign, run, _ = shipped
    bursts = find_bursts(run.r, run.sample_time, where=run.file, encoder_resolution_mm=campaign.encoder_resolution)
    assert [b.start for b in bursts] == [500 + 2000 * j for j in range(7)]
    assert {(b.length, b.cycles) for b in bursts} == {(1500, 3)}
    np.testing.assert_allclose([b.frequency_hz for b in bursts], 2.0, rtol=1e-9)
    np.testing.assert_allclose([1e3 * b.amplitude_mm for b in bursts], AMPLITUDES_UM, rtol=1e-9)
    assert hold_point(run.r) == pytest.approx(float(run.r[0]))


def test_bursts_of_whole_cycles_at_any_frequency():
    T, x0 = 2e-3, 12.3
    parts = [np.zeros(300)]
    for f, cycles, a in ((1.5, 2, 3e-3), (3.0, 1, 4e-4), (0.7, 4, 2e-2)):
        k = np.arange(int(round(cycles / f / T)) + 1)
        parts += [a * np.sin(2 * np.pi * f * k * T), np.zeros(200)]
    r = x0 + np.concatenate(parts)
    bursts = find_bursts(r, T, encoder_resolution_mm=1e-4)
    assert [b.cycles for b in bursts] == [2, 1, 4]
    np.testing.assert_allclose([b.frequency_hz for b in bursts], [1.5, 3.0, 0.7], rtol=2e-3)
    np.testing.assert_allclose([b.amplitude_mm for b in bursts], [3e-3, 4e-4, 2e-2], rtol=1e-2)
    assert [b.length for b in bursts] == [667, 167, 2857]
    assert bursts[0].start == 300 and bursts[1].start == 300 + 668 + 200
    # the second burst is within one count of a coarser encoder: left out; all within one count: refused
    assert [b.cycles for b in find_bursts(r, T, encoder_resolution_mm=5e-4)] == [2, 4]
    with pytest.raises(StageError, match="p.h5: no burst .* above one encoder count"):
        find_bursts(r, T, where="p.h5", encoder_resolution_mm=0.05)
    with pytest.raises(StageError, match="never leaves the hold point"):
        find_bursts(np.full(1000, x0), T)


def test_burst_statistics_are_the_first_and_third_harmonics():
    T, n = 1e-3, 4000
    bursts = find_bursts(np.concatenate([np.zeros(500), 1e-3 * np.sin(2 * np.pi * 2.0 * np.arange(1501) * T),
                                         np.zeros(n - 2001)]), T)
    basis = burst_basis(bursts, n, T)
    (b,) = bursts
    phase = np.zeros(n)
    phase[b.start:b.stop] = 2 * np.pi * 2.0 * np.arange(b.length) * T
    r = np.where(phase > 0, 1e-3 * np.sin(phase), 0.0)
    u = 0.7 + 0.3 * np.cos(phase) - 0.05 * np.sin(phase) + 0.02 * np.sin(3 * phase) + 0.01 * np.cos(5 * phase)
    x = r - 2e-5 * np.cos(phase) - 1e-5 * np.sin(phase)  # e = r - x
    stats = burst_statistics(u, x, r, basis)
    assert basis.n_stats == STATS_PER_BURST == stats.size
    np.testing.assert_allclose(stats, [0.3, -0.05, 0.0, 0.02, 2e-5, 1e-5], atol=1e-12)
    batched = burst_statistics(np.stack([u, 2 * u])[None], np.stack([x, x])[None], r, basis)
    assert batched.shape == (1, 2, 6)
    np.testing.assert_allclose(batched[0, 1, :4], 2 * stats[:4], atol=1e-12)
    assert basis.labels()[:2] == ("b0.u1c", "b0.u1s")


def test_the_ensemble_cost_is_lowest_at_the_truth(shipped):
    campaign, run, truth = shipped
    bursts = find_bursts(run.r, run.sample_time, encoder_resolution_mm=campaign.encoder_resolution)
    basis = burst_basis(bursts, run.n_samples, run.sample_time)
    rng = np.random.default_rng(1)
    c = run.controller
    objective = PreslidingObjective(
        file=run.file, plant=plant_arrays(truth), parameters=("sigma0", "sigma1"), sample_time_s=run.sample_time,
        reference_mm=np.asarray(run.r), controller_type=c.type,
        gains={"kp": c.kp, "ki": c.ki, "kd": c.kd, "kv": c.kv}, rig=LoopSettings(encoder_resolution=2e-5),
        x0_mm=float(run.x[0]), basis=basis, data_stats=burst_statistics(run.u, run.x, run.r, basis),
        noise=rng.standard_normal((4, run.n_samples)), noise_std_V=0.002, weights=np.ones(basis.n_stats))
    spread = objective.statistics(np.array([[120.0, 0.6]]), rng.standard_normal((32, run.n_samples)))[0]
    objective = objective.with_(weights=1.0 / spread.var(axis=0, ddof=1))
    positions = np.array([[120.0, 0.6], [126.0, 0.6], [114.0, 0.6], [120.0, 0.72], [120.0, 0.48]])
    chi2 = objective(positions)
    print("\nchi2 at the truth and at sigma0 +-5 %, sigma1 +-20 %:", np.round(chi2, 1))
    assert chi2.shape == (5,) and objective.residuals(positions).shape == (5, 42)
    assert chi2[0] < 3 * 42  # about one record's variance per statistic (x (1 + 1/M))
    assert np.all(chi2[1:] > 20 * chi2[0])


# --- the stage on the shipped campaign ---------------------------------------------------------------

def test_shipped_campaign_recovers_the_bristles(default_fit):
    """Each estimate near the truth, and the stage's own 0.95 intervals missing it as rarely as their
    level says: with three of them, two or more misses happen on 0.7 % of realisations (binomial),
    all three covering on only 86 %. (On the shipped realisation a3_dyn's, [0.006610, ...], misses
    0.0066 by 0.15 %; the bootstrap's interval of params.json, [0.00648, 0.00691], covers it.)"""
    dynamic = default_fit.result.stages["dynamic"].result
    truth = default_fit.truth.friction
    misses = []
    for name, tolerance in (("sigma0", 0.10), ("sigma1", 0.25), ("a3_dyn", 0.25)):
        value, (low, high), true = dynamic.params[name], dynamic.intervals[name], getattr(truth, name)
        print(f"\n{name}: {value:.5g} ({100 * (value / true - 1):+.2f} %), 0.95 interval [{low:.5g}, {high:.5g}], "
              f"truth {true}")
        assert abs(value / true - 1) < tolerance
        if not low <= true <= high:
            misses.append((name, low, high, true))
    assert len(misses) <= 1, misses
    assert abs(dynamic.sigma0 / truth.sigma0 - 1) < 0.01 and abs(dynamic.sigma1 / truth.sigma1 - 1) < 0.03
    assert dynamic.poorly_determined == {}
    assert default_fit.params.friction.sigma0 == dynamic.sigma0


def test_shipped_diagnostics_say_what_was_fitted_on_what(default_fit):
    d = default_fit.result.stages["dynamic"].result.diagnostics
    assert d["runs_used"] == ["dynamic.csv", "presliding.h5"]
    open_loop, presliding = d["runs"]
    assert (open_loop["kind"], presliding["kind"]) == ("dynamic", "presliding")
    assert d["joint_cost"] == pytest.approx(open_loop["cost"] + presliding["cost"])
    assert d["members"] == 4 and presliding["n_statistics"] == 42
    # the twin's process noise is 2 mV per sample
    assert d["noise_std_V"]["presliding.h5"] == pytest.approx(0.002, rel=0.3)
    assert [round(1e3 * b["amplitude_mm"], 3) for b in presliding["bursts"]] == list(AMPLITUDES_UM)
    assert sum(b["chi2"] for b in presliding["bursts"]) == pytest.approx(presliding["chi2"])
    for b in presliding["bursts"]:  # measured and simulated first harmonic of u agree within 2 %
        data, model = b["u1_amplitude_V"]
        assert model == pytest.approx(data, rel=0.02)
    assert d["released"] == {} and d["prior_cost"] == 0.0  # a0, a1 held by default
    assert presliding["members"] == d["final_members"] == 8 and d["rounds"][-1]["members"] == [8]
    assert d["rounds"][-1]["level"] == "full" and all(r["level"] == "quick" for r in d["rounds"][:-1])
    assert d["consistency"][0]["file"] == "dynamic.csv" and d["consistency"][0]["scale_factor"] == 1.0
    assert d["intervals_method"] == "delta" and d["rounds"]
    assert {"motor.K", "friction.v0", "friction.a2", "noise_std_V[presliding.h5]"} <= set(d["covariance"]["propagated"])


def test_shipped_typed_fields_say_what_the_diagnostics_say(default_fit):
    dynamic = default_fit.result.stages["dynamic"].result
    d = dynamic.diagnostics
    open_loop, presliding = dynamic.runs
    assert dynamic.runs_used == ("dynamic.csv", "presliding.h5") and dynamic.joint_cost == d["joint_cost"]
    assert (open_loop.kind, open_loop.file, presliding.kind, presliding.file) == ("dynamic", "dynamic.csv",
                                                                                  "presliding", "presliding.h5")
    assert open_loop.sse_mm2 == d["runs"][0]["sse_mm2"] and open_loop.chi2 is None and presliding.sse_mm2 is None
    assert dynamic.rms_position_error_mm == open_loop.rms_position_error_mm == math.sqrt(
        d["runs"][0]["sse_mm2"] / d["runs"][0]["n_samples"])
    assert (presliding.chi2, presliding.n_statistics, presliding.hold_point_mm) == (
        d["runs"][1]["chi2"], 42, d["runs"][1]["hold_point_mm"])
    assert presliding.burst_chi2 == tuple(b["chi2"] for b in d["runs"][1]["bursts"]) and len(presliding.burst_chi2) == 7
    assert dynamic.noise_std_V == d["noise_std_V"] == {"presliding.h5": presliding.noise_std_V}
    assert dynamic.bounds == {name: tuple(box) for name, box in d["bounds"].items()}
    assert set(dynamic.bounds) == {"sigma0", "sigma1", "a3_dyn"} and dynamic.at_bounds == tuple(d["at_bounds"])


def test_shipped_artifacts_are_declared_and_complete(default_fit):
    dynamic = default_fit.result.stages["dynamic"].result
    arts = dynamic.artifacts
    assert all(names.is_fit_dataset(k) for k in arts)
    run = default_fit.campaign.runs_of("presliding")[0]
    n = run.n_samples

    def get(name):
        return arts[names.presliding_run(name, 0)]

    for name in (names.PRESLIDING_T, names.PRESLIDING_R, names.PRESLIDING_X_MEASURED, names.PRESLIDING_X_SIMULATED,
                 names.PRESLIDING_U_MEASURED, names.PRESLIDING_U_SIMULATED, names.PRESLIDING_FRICTION_MEASURED,
                 names.PRESLIDING_FRICTION_MODEL, names.PRESLIDING_DEFLECTION_MODEL):
        assert get(name).shape == (n,) and np.all(np.isfinite(get(name))), name
    np.testing.assert_array_equal(get(names.PRESLIDING_U_MEASURED), run.u)
    np.testing.assert_array_equal(get(names.PRESLIDING_BURST_START), [500 + 2000 * j for j in range(7)])
    np.testing.assert_array_equal(get(names.PRESLIDING_BURST_LENGTH), 1500)
    # the ensemble mean follows the logged run (whose own noise and dither make most of the difference)
    u_rms = float(np.sqrt(np.mean((get(names.PRESLIDING_U_SIMULATED) - run.u) ** 2)))
    x_rms = float(np.sqrt(np.mean((get(names.PRESLIDING_X_SIMULATED) - run.x) ** 2)))
    print(f"\nensemble mean vs logged: u {1e3 * u_rms:.2f} mV rms of {np.ptp(run.u):.3f} V, x {1e6 * x_rms:.1f} nm rms")
    assert u_rms < 0.03 * np.ptp(run.u) and x_rms < 5e-5
    # the model's hysteresis loop: about (a0 + a1) in friction at 50 µm, microns of deflection
    last = slice(12500, 14000)
    friction = default_fit.params.friction
    assert np.ptp(get(names.PRESLIDING_FRICTION_MODEL)[last]) == pytest.approx(2 * (friction.a0 + friction.a1),
                                                                                rel=0.15)
    assert np.max(np.abs(get(names.PRESLIDING_DEFLECTION_MODEL)[last])) == pytest.approx(0.05, rel=0.05)


def test_params_json_states_the_intervals_and_flags(default_fit):
    document = FitDocument.from_result(default_fit.result).to_dict()
    block = document["intervals"]
    assert block["level"] == 0.95 and "delta" in block["method"]
    dynamic = default_fit.result.stages["dynamic"].result
    for name in ("sigma0", "sigma1", "a3_dyn"):
        assert block["friction"][name] == [pytest.approx(v) for v in dynamic.intervals[name]]
    assert document["poorly_determined"] == {}


def test_released_static_parameters_stay_near_their_prior(default_fit):
    base = _static_base(default_fit)
    static = default_fit.result.stages["static"].result
    held = {f"friction.{name}": std for name, std in static.uncertainty.items()}
    settings = DynamicSettings(release_static=True, noise_std_V=0.002, rounds=1, presliding_iterations=10)
    out = fit_dynamic(default_fit.campaign.runs_of("presliding"), StageBase(base, std=held, encoder_resolution_mm=2e-5),
                      settings=settings, rng=3)
    d = out.diagnostics
    assert out.released == ("a0", "a1") and set(d["released"]) == {"a0", "a1"}
    assert out.bounds["a0"] == tuple(d["released"]["a0"]["band"]) and set(out.bounds) == set(d["bounds"])
    assert d["joint_cost"] == pytest.approx(d["runs"][0]["cost"] + d["prior_cost"])
    expected = sum(e["change_in_static_sd"] ** 2 for e in d["released"].values())
    assert d["prior_cost"] == pytest.approx(expected)
    for name, entry in d["released"].items():
        assert entry["static"] == getattr(base.friction, name)
        assert abs(entry["change_in_static_sd"]) < 5.0 and entry["band"][0] <= entry["fitted"] <= entry["band"][1]
        assert getattr(out.friction, name) == entry["fitted"] == getattr(out.apply(base).friction, name)
    assert "released a0, a1" in d["notes"][0]
    assert abs(out.sigma0 / 120.0 - 1) < 0.01 and abs(out.sigma1 / 0.6 - 1) < 0.05


# --- without a presliding run ------------------------------------------------------------------------

def _static_base(fit) -> Params:
    params = Params(campaign=fit.campaign.name)
    for stage in ("ripple", "rigid", "static"):
        params = fit.result.stages[stage].result.apply(params)
    return params


def test_without_presliding_the_old_path_and_honest_flags(default_fit):
    base = _static_base(default_fit)
    held = {f"{section}.{name}": std for stage, section in (("rigid", "motor"), ("static", "friction"))
            for name, std in default_fit.result.stages[stage].result.uncertainty.items()}
    out = fit_dynamic(default_fit.campaign.runs_of("dynamic"), StageBase(base, std=held), rng=np.random.default_rng(
        np.random.SeedSequence(0).spawn(4)[3]))
    # the stick-slip run alone: the swarm of eq. 33 as before. Its values on this twin realisation
    # (the twin's per-run streams of issue 27; truth sigma0 120, sigma1 0.6): sigma0 120.22
    assert out.params["sigma0"] == pytest.approx(120.22, rel=5e-3)
    assert out.params["sigma1"] == pytest.approx(default_fit.truth.friction.sigma1, rel=0.1)
    assert out.diagnostics["released"] == {} and out.diagnostics["members"] == 0
    truth = default_fit.truth.friction
    for name in ("sigma0", "sigma1"):
        low, high = out.intervals[name]
        assert low <= getattr(truth, name) <= high or name in out.poorly_determined


# --- a twin axis of another K, sigma0 and sample time ---------------------------------------------------

@pytest.fixture(scope="module")
def other_axis(tmp_path_factory):
    """K 250, sigma0 300, sigma1 1.0, T 2 ms, 3x the noise (tests/truths.py TRUTH_HEAVY, fine encoder)."""
    from truths import CONFIG_HEAVY, TRUTH_HEAVY

    from mill_ident.identify.interval_settings import IntervalSettings
    from mill_ident.identify.pipeline import FitConfig, fit
    from mill_ident.twin import make_campaign

    config = dataclasses.replace(CONFIG_HEAVY, measurement_noise=0.0, encoder_resolution=2e-5)
    folder = make_campaign(TRUTH_HEAVY, tmp_path_factory.mktemp("axis") / "axis", seed=12, config=config)
    result = fit(load_campaign(folder), FitConfig(intervals=IntervalSettings(method="none")))
    return result, TRUTH_HEAVY


def test_another_axis_recovers_the_bristles_inside_their_intervals(other_axis):
    result, truth = other_axis
    dynamic = result.stages["dynamic"].result
    for name, tolerance in (("sigma0", 0.10), ("sigma1", 0.25)):
        value, (low, high), true = dynamic.params[name], dynamic.intervals[name], getattr(truth.friction, name)
        print(f"\n{name}: {value:.5g} ({100 * (value / true - 1):+.2f} %), [{low:.5g}, {high:.5g}], truth {true}")
        assert abs(value / true - 1) < tolerance and low <= true <= high
    assert dynamic.poorly_determined == {}
    assert dynamic.diagnostics["noise_std_V"]["presliding.h5"] == pytest.approx(0.006, rel=0.3)
    assert math.isclose(dynamic.diagnostics["runs"][1]["bursts"][0]["frequency_hz"], 2.0, rel_tol=1e-6)
