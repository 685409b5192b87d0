"""Dynamic friction stage (2.5.3, eq. 33, 38): known truth simulated, fitted, checked (style habit 7)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numba
import numpy as np
import pytest

from mill_ident.campaign.model import Run
from mill_ident.errors import StageError
from mill_ident.identify.dynamic import (
    PARAM_NAMES,
    dynamic_cost,
    fit_dynamic,
    search_bounds,
)
from mill_ident.identify._settings import InvalidSetting
from mill_ident.identify.dynamic_settings import DynamicSettings
from mill_ident.identify.pso import SwarmSettings
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop
from mill_ident.model.threads import thread_limit
from truths import TRUTH_THESIS

T = 1e-3
TRUTH = TRUTH_THESIS
THETA_TRUE = np.array([120.0, 0.6, 0.0066])
#: Everything the earlier stages give: the truth without the dynamic parameters.
BASE = TRUTH.with_(friction=dataclasses.replace(TRUTH.friction, sigma0=None, sigma1=None, a3_dyn=None))


def dynamic_run(duration_s: float = 8.0, *, seed: int = 0, x0: float = 5.0) -> Run:
    """The default campaign's dynamic experiment on the twin rig: 1.1 (a0+a1) sin(2 pi 2 Hz t), open loop,
    16-bit DAC, 0.02 µm encoder, 2 mV process noise."""
    n = int(round(duration_s / T))
    t = np.arange(n) * T
    rng = np.random.default_rng(seed)
    u_open = 1.1 * (0.16 + 0.19) * np.sin(2 * math.pi * 2.0 * t)
    res = simulate_closed_loop(TRUTH, sample_time=T, reference=np.zeros(n), u_open=u_open,
                               settings=LoopSettings(encoder_resolution=2e-5), x0=x0,
                               disturbance=0.002 * rng.standard_normal(n))
    return Run(file="dynamic.csv", kind="dynamic", t=t, u=res.u, x=res.x_meas)


@pytest.fixture(scope="module")
def run():
    return dynamic_run()


@pytest.fixture(scope="module")
def fitted(run):
    settings = DynamicSettings()  # 20 particles, 200 iterations as the dissertation
    return fit_dynamic(run, BASE, settings=settings, rng=np.random.default_rng(3))


def test_fit_recovers_the_truths_response(run, fitted):
    objective = dynamic_cost(run, BASE)
    x_true, v_true = objective.simulate(THETA_TRUE)
    x_fit = fitted.artifacts["dynamic/x_simulated_mm"]
    travel = float(np.ptp(x_true))
    deviation = float(np.max(np.abs(x_fit - x_true)))
    errors = (fitted.x - THETA_TRUE) / THETA_TRUE
    print(f"\ndynamic stage: sigma0 {fitted.sigma0:.3f} V/mm ({100 * errors[0]:+.2f}%), sigma1 {fitted.sigma1:.4f} "
          f"V s/mm ({100 * errors[1]:+.2f}%), a3_dyn {fitted.a3_dyn:.5f} V ({100 * errors[2]:+.2f}%); "
          f"re-simulation within {deviation * 1e3:.2f} µm = {100 * deviation / travel:.3f}% of the "
          f"{travel:.2f} mm travel")
    assert travel > 1.0 and 0.15 < np.mean(np.abs(v_true) < 0.1) < 0.6  # real stick-slip
    assert deviation <= 0.05 * travel
    assert fitted.runs[0].sse_mm2 <= float(objective(THETA_TRUE[None, :])[0]) * 1.01
    # on this informative run the parameters themselves come back too
    assert abs(errors[0]) < 0.05 and abs(errors[1]) < 0.2


def test_result_reports_diagnostics_sensitivity_and_artifacts(run, fitted):
    d = fitted.diagnostics
    json.dumps(d)  # JSON-ready
    n = run.n_samples
    assert d["evaluations"] == fitted.pso.nfev == 20 * fitted.pso.nit
    # the open-loop run's numbers are in its entry of diagnostics "runs" (no block at the top)
    assert not {"rms_position_error_mm", "cost_mm2", "travel_mm", "fraction_stuck"} & set(d)
    (entry,) = d["runs"]
    assert fitted.rms_position_error_mm == math.sqrt(entry["sse_mm2"] / n)
    assert entry["travel_mm"] == pytest.approx(float(np.ptp(run.x)))
    assert 0.15 < entry["fraction_stuck"] < 0.6
    x_sim = fitted.artifacts["dynamic/x_simulated_mm"]
    assert entry["max_position_error_mm"] == float(np.max(np.abs(x_sim - fitted.artifacts["dynamic/x_measured_mm"])))
    assert d["threads"] >= 1 and d["wall_time_s"] > 0
    assert d["presliding_displacement_um"] == pytest.approx(0.35 / fitted.sigma0 * 1e3)
    for name in PARAM_NAMES:
        s = d["sensitivity"][name]
        # at the optimum every +-10 % step raises the cost, and visibly on this run
        assert s["relative_cost_increase_minus"] > 0.01 and s["relative_cost_increase_plus"] > 0.01, name
    assert d["insensitive"] == []
    assert "pre-sliding" in d["identifiability"] and "add a presliding run" in d["identifiability"]
    assert set(fitted.uncertainty) == {"sigma0", "sigma1", "a3_dyn"}
    assert all(v is not None and v > 0 for v in fitted.uncertainty.values())
    # the delta method's 0.95 intervals: sigma0 log-normal, the others normal, about the estimate
    assert d["intervals_method"] == "delta"
    for name, (low, high) in fitted.intervals.items():
        value, std = fitted.params[name], fitted.uncertainty[name]
        assert low < value < high
        if name == "sigma0":
            assert math.log(high / value) == pytest.approx(1.959964 * std / value, rel=1e-6)
        else:
            assert high - value == pytest.approx(1.959964 * std, rel=1e-6)
    # one open-loop run, no presliding run: nothing released, no ensemble, every run listed with its cost
    assert d["runs_used"] == ["dynamic.csv"] and d["released"] == {} and d["members"] == 0
    assert entry["sse_mm2"] == fitted.runs[0].sse_mm2
    assert entry["cost"] == pytest.approx(entry["sse_mm2"] / entry["scale_mm2"])
    assert entry["scale_mm2"] == pytest.approx(entry["residual_std_mm"] ** 2 * entry["residual_correlation_samples"])
    arts = fitted.artifacts
    for key in ("dynamic/t_s", "dynamic/u_V", "dynamic/x_measured_mm", "dynamic/x_simulated_mm"):
        assert arts[key].shape == (n,)
    assert arts["dynamic/pso_history"].shape == (fitted.pso.nit,)
    assert np.all(np.diff(arts["dynamic/pso_history"]) <= 0)
    np.testing.assert_array_equal(arts["dynamic/x_measured_mm"], run.x)


def test_result_shape_optimiser_and_apply(fitted):
    assert fitted.stage == "dynamic" and fitted.success and "maximum number of iterations" in fitted.message
    assert (fitted.nit, fitted.nfev) == (fitted.pso.nit, fitted.pso.nfev)
    assert list(fitted.params) == list(PARAM_NAMES) == ["sigma0", "sigma1", "a3_dyn"]
    assert (fitted.sigma0, fitted.sigma1, fitted.a3_dyn) == tuple(fitted.params.values())
    assert fitted.friction == dataclasses.replace(BASE.friction, **fitted.params)
    assert fitted.optimiser["n_particles"] == 20 and fitted.optimiser["search_space"].startswith("log10")
    applied = fitted.apply(BASE)
    assert applied.friction == fitted.friction and applied.motor == BASE.motor
    with pytest.raises(StageError, match="no static friction"):
        fitted.apply(BASE.with_(friction=None))


def test_insensitive_parameter_is_reported():
    # a run that never moves in the negative direction says nothing about a3_dyn
    n = 4000
    t = np.arange(n) * T
    u_open = 0.5 + 0.1 * np.sin(2 * math.pi * 2.0 * t)
    res = simulate_closed_loop(TRUTH, sample_time=T, reference=np.zeros(n), u_open=u_open,
                               settings=LoopSettings(encoder_resolution=2e-5), x0=5.0)
    run = Run(file="pos.csv", kind="dynamic", t=t, u=res.u, x=res.x_meas)
    assert np.all(res.v[1:] > 0)
    out = fit_dynamic(run, BASE, settings=DynamicSettings(swarm=SwarmSettings(max_iter=15, n_particles=10)), rng=1)
    assert "a3_dyn" in out.diagnostics["insensitive"]
    assert "the runs do not determine it" in out.diagnostics["identifiability"]
    assert "a3_dyn" in out.poorly_determined and "slips in both directions" in out.poorly_determined["a3_dyn"]


def test_cost_is_eq33_and_evaluates_the_swarm_at_once(run):
    objective = dynamic_cost(run, BASE)
    positions = np.array([THETA_TRUE, THETA_TRUE * [1.3, 1.0, 1.0], THETA_TRUE * [1.0, 2.0, 1.0], [2000.0, 5.0, 0.35]])
    costs = objective(positions)
    assert costs.shape == (4,)
    for p, c in zip(positions, costs):
        x, _ = objective.simulate(p)
        assert c == pytest.approx(float(np.sum((x - run.x) ** 2)), rel=1e-12)
    assert costs[0] < costs[1] and costs[0] < costs[2] and costs[0] < costs[3]
    with pytest.raises(StageError, match="shape"):
        objective(THETA_TRUE)


def test_same_seed_same_result_and_threads_restored(run):
    short = Run(file="d.csv", kind="dynamic", t=run.t[:2000], u=run.u[:2000], x=run.x[:2000])
    settings = DynamicSettings(swarm=SwarmSettings(max_iter=8, n_particles=6), threads=1)
    before = numba.get_num_threads()
    a = fit_dynamic(short, BASE, settings=settings, rng=9)
    assert numba.get_num_threads() == before
    assert a.diagnostics["threads"] == 1
    b = fit_dynamic(short, BASE, settings=dataclasses.replace(settings, threads=None), rng=9)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.pso.history, b.pso.history)
    calls = []
    fit_dynamic(short, BASE, settings=settings, rng=9, progress=lambda done, total: calls.append((done, total)))
    assert calls[0] == (1, 8) and calls[-1][0] == len(calls)


def test_bounds_default_to_the_static_breakaway():
    bounds = search_bounds(BASE, DynamicSettings())
    assert bounds == [(1.0, 2000.0), (0.0, 5.0), (0.0, pytest.approx(0.35))]
    assert search_bounds(BASE, DynamicSettings(a3_dyn_bounds=(0.0, 0.5)))[2] == (0.0, 0.5)


@pytest.mark.parametrize("change, message", [
    ({"sigma0_bounds": (0.0, 100.0)}, r"DynamicSettings: sigma0_bounds must have low > 0, got \(0.0, 100.0\)"),
    ({"sigma1_bounds": (1.0, 1.0)}, "low < high"),
    ({"a3_dyn_bounds": (-1.0, 0.5)}, ">= 0"),
    ({"substeps": 0}, "substeps"),
    ({"initial_velocity": "guess"}, "initial_velocity"),
    ({"sensitivity_step": 0.0}, "sensitivity_step"),
    ({"threads": 0}, "DynamicSettings: threads must be >= 1"),
    ({"swarm": SwarmSettings(), "log_sigma0": "yes"}, "DynamicSettings: log_sigma0 must be true or false"),
    ({"members": 0}, "DynamicSettings: members must be >= 1"),
    ({"final_members": 0}, "final_members must be >= 1"),
    ({"weight_members": 4}, "weight_members must be >= 8"),
    ({"noise_std_V": -0.1}, "noise_std_V must be >= 0"),
    ({"release_band_se": 0.0}, "release_band_se must be > 0"),
    ({"rounds": 0}, "rounds must be >= 1"),
    ({"presliding_iterations": 0}, "presliding_iterations must be >= 1"),
])
def test_bad_settings_are_refused(run, change, message):
    with pytest.raises(StageError, match=message):
        fit_dynamic(run, BASE, settings=DynamicSettings(**change), rng=0)


def test_settings_problems_raise_invalid_setting_naming_the_class_and_the_field(run):
    with pytest.raises(InvalidSetting, match="^fit_dynamic: settings must be a DynamicSettings, got dict$"):
        fit_dynamic(run, BASE, settings={"members": 4}, rng=0)
    limit = thread_limit()
    with pytest.raises(InvalidSetting, match=rf"^DynamicSettings: threads must be <= {limit} \(numba's thread pool, "
                                             rf"NUMBA_NUM_THREADS\), got {limit + 1}$") as caught:
        DynamicSettings(threads=limit + 1)
    assert (caught.value.owner, caught.value.setting) == ("DynamicSettings", "threads")
    with pytest.raises(InvalidSetting, match="^DynamicSettings: threads must be an integer, got 1.5$"):
        DynamicSettings(threads=1.5)
    assert DynamicSettings(threads=limit).threads == limit


def test_the_settings_module_does_not_load_numba():
    """Building the dynamic settings (a FitConfig, a config file's [dynamic] table) needs no numba."""
    code = ("import sys; from mill_ident.identify.dynamic_settings import DynamicSettings; "
            "s = DynamicSettings(members=3); print('numba' in sys.modules, s.members)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "3"]


def test_missing_earlier_stages_are_refused(run):
    with pytest.raises(StageError, match="motor constant"):
        fit_dynamic(run, BASE.with_(motor=None), rng=0)
    with pytest.raises(StageError, match="static friction"):
        fit_dynamic(run, BASE.with_(friction=None), rng=0)
    tiny = Run(file="t.csv", kind="dynamic", t=run.t[:50], u=run.u[:50], x=run.x[:50])
    with pytest.raises(StageError, match="at least 100"):
        fit_dynamic(tiny, BASE, rng=0)


def test_encoder_initial_velocity_is_the_first_samples_slope():
    n = 3000
    t = np.arange(n) * T
    res = simulate_closed_loop(TRUTH, sample_time=T, reference=np.zeros(n), u_open=np.full(n, 0.5), x0=1.0,
                               v0=3.0)
    run = Run(file="m.csv", kind="dynamic", t=t, u=res.u, x=res.x_meas)
    objective = dynamic_cost(run, BASE, DynamicSettings(initial_velocity="encoder", initial_velocity_samples=5))
    assert objective.v0 == pytest.approx(3.0, rel=0.02)
    assert dynamic_cost(run, BASE).v0 == 0.0


def test_interval_is_log_normal_for_sigma0_and_clipped_to_the_box():
    from mill_ident.identify.dynamic import _interval

    low, high = _interval("sigma0", 100.0, 10.0, 1.0, 2000.0)
    assert (low, high) == (pytest.approx(100.0 * math.exp(-0.1959964)), pytest.approx(100.0 * math.exp(0.1959964)))
    assert _interval("sigma1", 0.5, 0.1, 0.0, 5.0) == (pytest.approx(0.5 - 0.1959964), pytest.approx(0.5 + 0.1959964))
    assert _interval("sigma1", 0.1, 0.1, 0.0, 5.0) == (0.0, pytest.approx(0.2959964))  # reaches the box
    assert _interval("a3_dyn", 0.01, None, 0.0, 0.35) is None


def test_flags_name_the_reason_and_the_run_that_would_pin_it():
    from mill_ident.identify.dynamic import _flags

    lo, hi = np.array([1.0, 0.0, 0.0]), np.array([2000.0, 5.0, 0.35])
    theta = np.array([100.0, 0.5, 0.01])
    uncorrelated = np.eye(3)
    narrow = {"sigma0": (95.0, 105.0), "sigma1": (0.45, 0.55), "a3_dyn": (0.009, 0.011)}
    assert _flags(("sigma0", "sigma1", "a3"), theta, [2.5, 0.025, 5e-4], narrow, uncorrelated, lo, hi,
                  False, "dynamic.csv") == {}
    wide = {**narrow, "sigma0": (40.0, 250.0), "sigma1": (0.0, 1.5)}
    flags = _flags(("sigma0", "sigma1", "a3"), theta, [40.0, 0.6, 5e-4], wide, uncorrelated, lo, hi, False,
                   "dynamic.csv")
    assert set(flags) == {"sigma0", "sigma1"}
    assert "spans more than a factor of 2" in flags["sigma0"] and "reaches the search box" in flags["sigma1"]
    assert all(text.endswith("on dynamic.csv: add a presliding run (docs/campaign-format.md).")
               for text in flags.values())
    # no standard deviation, an estimate on the box, two parameters trading off
    correlated = np.array([[1.0, 0.995, 0.0], [0.995, 1.0, 0.0], [0.0, 0.0, 1.0]])
    flags = _flags(("sigma0", "sigma1", "a3"), np.array([100.0, 0.5, 0.0]), [2.5, 0.025, None], narrow, correlated,
                   lo, hi, True, "presliding.h5")
    assert "trades off against sigma1" in flags["sigma0"] and "trades off against sigma0" in flags["sigma1"]
    assert "on the edge of the search box" in flags["a3_dyn"] and "does not change with it" in flags["a3_dyn"]
    assert "a presliding run with more bursts" in flags["sigma0"]


def test_an_axis_that_does_not_move_gets_no_confident_number():
    """u all zeros: every candidate re-simulates the same standstill, so nothing is determined."""
    n = 4000
    t = np.arange(n) * T
    x = 5.0 + 2e-5 * np.round(np.random.default_rng(4).standard_normal(n) * 0.3)
    run = Run(file="still.csv", kind="dynamic", t=t, u=np.zeros(n), x=x)
    out = fit_dynamic(run, BASE, settings=DynamicSettings(swarm=SwarmSettings(max_iter=5, n_particles=6)), rng=2)
    assert set(out.poorly_determined) == {"sigma0", "sigma1", "a3_dyn"}
    for name in ("sigma0", "sigma1"):
        # only the ripple force's preload of the bristles at x0 depends on them, a little: the
        # interval is missing, spans a factor of 2 or runs into the search box
        interval, (lo, hi) = out.intervals.get(name), out.diagnostics["bounds"][name]
        assert interval is None or interval[0] <= max(lo, 0) or interval[1] >= hi or interval[1] / interval[0] > 2
        assert out.poorly_determined[name].endswith("add a presliding run (docs/campaign-format.md).")


def test_every_run_is_fitted_jointly():
    runs = [dynamic_run(4.0, seed=1, x0=2.0), dynamic_run(4.0, seed=2, x0=-3.0)]
    runs[1] = dataclasses.replace(runs[1], file="dynamic_2.csv")
    out = fit_dynamic(runs, BASE, settings=DynamicSettings(swarm=SwarmSettings(max_iter=30)), rng=5)
    d = out.diagnostics
    assert d["runs_used"] == ["dynamic.csv", "dynamic_2.csv"]
    # the typed fields other modules read say what the diagnostics say
    assert out.runs_used == ("dynamic.csv", "dynamic_2.csv") == tuple(r.file for r in out.runs)
    assert out.joint_cost == d["joint_cost"] == pytest.approx(sum(r.cost for r in out.runs))
    assert [r.cost for r in out.runs] == [r["cost"] for r in d["runs"]]
    assert [r.sse_mm2 for r in out.runs] == [r["sse_mm2"] for r in d["runs"]]
    assert out.rms_position_error_mm == math.sqrt(d["runs"][0]["sse_mm2"] / 4000)
    assert out.runs[1].rms_position_error_mm == math.sqrt(d["runs"][1]["sse_mm2"] / 4000)
    assert {r.kind for r in out.runs} == {"dynamic"} and all(r.chi2 is None for r in out.runs)
    assert out.bounds == {name: tuple(box) for name, box in d["bounds"].items()}
    assert out.bounds["sigma0"] == (1.0, 2000.0) and out.at_bounds == tuple(d["at_bounds"])
    assert out.noise_std_V == {} == d["noise_std_V"]
    assert [r["file"] for r in d["runs"]] == d["runs_used"]
    assert d["joint_cost"] == pytest.approx(sum(r["cost"] for r in d["runs"]))
    assert [c["file"] for c in d["consistency"]] == d["runs_used"]
    assert out.artifacts["dynamic/x_measured_mm"].shape == (4000,)
    np.testing.assert_array_equal(out.artifacts["dynamic/open_loop/1/x_measured_mm"], runs[1].x)
    errors = (out.x - THETA_TRUE) / THETA_TRUE
    assert abs(errors[0]) < 0.1 and abs(errors[1]) < 0.3


def test_a_run_of_another_kind_is_refused(run):
    with pytest.raises(StageError, match="not 'static'"):
        fit_dynamic(dataclasses.replace(run, kind="static"), BASE, rng=0)
    presliding = dataclasses.replace(run, kind="presliding", file="p.h5")
    with pytest.raises(StageError, match="p.h5: a presliding run needs its reference r"):
        fit_dynamic(presliding, BASE, rng=0)


def test_the_bootstrap_reads_the_stage_from_its_typed_fields(fitted):
    """replicate_config fixes the noise level at the median of `DynamicResult.noise_std_V`, and
    bootstrap_flags reads the box from `DynamicResult.bounds`: the diagnostics dict is not read."""
    from types import SimpleNamespace

    from mill_ident.identify.bootstrap import bootstrap_flags, replicate_config
    from mill_ident.identify.pipeline import FitConfig

    result = dataclasses.replace(fitted, diagnostics={}, noise_std_V={"a.h5": 0.003, "b.h5": 0.001, "c.h5": 0.002})
    point = SimpleNamespace(config=FitConfig(), stages={"dynamic": SimpleNamespace(status="ok", result=result)})
    config = replicate_config(point)
    assert config.dynamic.noise_std_V == 0.002 and config.intervals.method == "none"
    campaign = SimpleNamespace(runs_of=lambda kind: [])
    flags = bootstrap_flags(campaign, point, {"friction.sigma0": (1.0, 1.5)}, {})
    assert flags == {"friction.sigma0": "its 95 % bootstrap interval [1, 1.5] reaches the search bound [1, 2000]: "
                                        "the stick-slip run does not determine it; a presliding run would pin it"}
