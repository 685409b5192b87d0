"""Static friction stage (section 2.5.3, eq. 32, 37) and the steady-window helpers."""

from __future__ import annotations

import json
import numpy as np
import pytest

from mill_ident.campaign.model import ControllerSpec, Run
from mill_ident.errors import StageError
from mill_ident.identify._settings import InvalidSetting
from mill_ident.identify._steady import (SteadySettings, find_steady_window, fit_speed, mean_over_periods,
                                         whole_period_slice)
from mill_ident.identify.known import KnownParameters
from mill_ident.identify.pso import PSOResult, SwarmSettings
from mill_ident.identify.result import StageBase
from mill_ident.identify.static import (PARAM_NAMES, MapObjective, StaticResult, fit_static, search_bounds,
                                        steady_state_friction, steady_state_jacobian)
from mill_ident.identify.static_settings import StaticSettings
from mill_ident.units import VB_DEFAULT_MM_S
from mill_ident.model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop

K = 342.24
SPEEDS = (0.5, 1, 2, 3, 5, 8, 12, 16, 20, 25)  # mm/s, each with both signs
RIPPLE = RippleParams(31.93, (Harmonic(1, 0.0, 0.10, 2.93), Harmonic(2, 0.0105, 0.0067, 3.70),
                              Harmonic(6, 0.0049, 0.000685, 4.33)))
THESIS = Params(motor=MotorParams(K=K, c_v=0.005, f_c=0.16), ripple=RIPPLE,
                friction=FrictionParams(0.16, 0.19, 2.0, 0.005, 0.0066, sigma0=120.0, sigma1=0.6))
OTHER = THESIS.with_(friction=FrictionParams(0.3, 0.1, 5.0, 0.01, 0.02, sigma0=200.0, sigma1=1.0))


def static_runs(truth: Params, *, seed: int, speeds=SPEEDS, duration_s: float = 8.0,
                sample_time_s: float = 1e-3) -> list[Run]:
    """Constant-speed runs under PID position control of r = speed*t (triple pole at -60 rad/s),
    16-bit DAC, 2e-5 mm encoder, 2e-5 mm measurement noise and 5 mV process noise."""
    rng = np.random.default_rng(seed)
    pole = 60.0
    kp, ki, kd = 3 * pole ** 2 / K, pole ** 3 / K, 3 * pole / K
    n = int(round(duration_s / sample_time_s))
    t = np.arange(n) * sample_time_s
    runs = []
    for speed in [sign * s for s in speeds for sign in (1.0, -1.0)]:
        r = speed * t
        sim = simulate_closed_loop(truth, sample_time=sample_time_s, reference=r, controller_type="pid",
                                   kp=kp, ki=ki, kd=kd, settings=LoopSettings(encoder_resolution=2e-5),
                                   measurement_noise=rng.normal(0.0, 2e-5, n),
                                   disturbance=rng.normal(0.0, 0.005, n))
        runs.append(Run(file=f"static_{speed:+g}.csv", kind="static", t=t, u=sim.u, x=sim.x_meas, r=r,
                        speed=speed, controller=ControllerSpec("pid", kp, ki, kd)))
    return runs


def map_error(result: StaticResult, truth: FrictionParams) -> float:
    """RMS of (fitted - true) F_ss over v in +-[0.2, 25] mm/s (log-spaced), relative to the RMS of the truth."""
    v = np.concatenate([-np.geomspace(0.2, 25.0, 200), np.geomspace(0.2, 25.0, 200)])
    f_true = truth.steady_state(v)
    return float(np.sqrt(np.mean((result.steady_state(v) - f_true) ** 2)) / np.sqrt(np.mean(f_true ** 2)))


@pytest.fixture(scope="module")
def thesis_runs():
    return static_runs(THESIS, seed=0)


@pytest.fixture(scope="module")
def other_runs():
    return static_runs(OTHER, seed=1)


@pytest.fixture(scope="module")
def thesis_fit(thesis_runs):
    return fit_static(thesis_runs, Params(ripple=RIPPLE), rng=0)


# --- the model --------------------------------------------------------------------------------

def test_vectorised_model_matches_friction_params():
    v = np.array([-25.0, -3.0, -0.04, 0.0, 0.01, 0.7, 2.0, 25.0])
    rows = np.array([[0.16, 0.19, 2.0, 0.005, 0.0066], [0.3, 0.1, 5.0, 0.01, 0.02]])
    out = steady_state_friction(rows, v)
    for row, got in zip(rows, out):
        np.testing.assert_allclose(got, FrictionParams(*row).steady_state(v), rtol=1e-14, atol=1e-15)


def test_jacobian_matches_finite_differences():
    theta = np.array([0.16, 0.19, 2.0, 0.005, 0.0066])
    v = np.array([-20.0, -2.5, -0.5, 0.5, 1.7, 9.0])
    jac = steady_state_jacobian(theta, v)
    for j in range(5):
        h = 1e-6 * max(abs(theta[j]), 1e-3)
        up, dn = theta.copy(), theta.copy()
        up[j] += h
        dn[j] -= h
        fd = (steady_state_friction(up, v) - steady_state_friction(dn, v)) / (2 * h)
        np.testing.assert_allclose(jac[:, j], fd, rtol=1e-6, atol=1e-9)


def _model_objective(**kw) -> MapObjective:
    """g_static of model.md's map on three points, every parameter free."""
    return MapObjective("model", np.array([-2.0, 1.0, 3.0]), np.array([-0.3, 0.3, 0.2]), VB_DEFAULT_MM_S,
                        PARAM_NAMES, {}, **kw)


def test_objective_is_vectorised_and_picklable():
    import pickle
    obj = _model_objective(analytic_jacobian=True)
    rows = np.array([[0.16, 0.19, 2.0, 0.005, 0.0066], [0.2, 0.0, 1.0, 0.0, 0.0]])
    batch = obj(rows)
    assert batch.shape == (2,)
    assert obj(rows[1]) == pytest.approx(batch[1], rel=1e-15)
    assert pickle.loads(pickle.dumps(obj))(rows)[0] == pytest.approx(batch[0], rel=1e-15)
    # the cost is the sum of squares of F_ss(v_i) - F_i (eq. 32)
    expected = np.sum((steady_state_friction(rows[0], obj.speed_mm_s) - obj.friction_V) ** 2)
    assert batch[0] == expected


def test_the_analytic_jacobian_is_the_central_differences_one():
    theta = np.array([0.16, 0.19, 2.0, 0.005, 0.0066])
    analytic = _model_objective(analytic_jacobian=True).jacobian(theta)
    np.testing.assert_array_equal(analytic, steady_state_jacobian(theta, np.array([-2.0, 1.0, 3.0])))
    np.testing.assert_allclose(analytic, _model_objective().jacobian(theta), rtol=1e-6, atol=1e-9)


def test_the_analytic_jacobian_is_refused_where_it_does_not_apply():
    with pytest.raises(StageError, match=r"MapObjective: analytic_jacobian needs the 'model' map with every "
                                         r"parameter of .* free and no prior, got form 'generalized'"):
        MapObjective("generalized", np.ones(3), np.ones(3), VB_DEFAULT_MM_S, PARAM_NAMES + ("delta",), {},
                     analytic_jacobian=True)
    with pytest.raises(StageError, match=r"free \('a0', 'a1', 'v0', 'a2'\)"):
        MapObjective("model", np.ones(3), np.ones(3), VB_DEFAULT_MM_S, PARAM_NAMES[:4], {"a3": 0.0},
                     analytic_jacobian=True)


def test_data_residuals_leave_the_prior_rows_out():
    theta = np.array([0.16, 0.19, 2.0, 0.005, 0.0066])
    with_prior = _model_objective(priors=(("v0", 1.0, 0.5),), prior_scale=0.01)
    full = with_prior.residuals(theta)
    assert full.shape == (4,) and full[3] == pytest.approx(0.01 * (2.0 - 1.0) / 0.5, rel=1e-15)
    np.testing.assert_array_equal(with_prior.data_residuals(theta), full[:3])
    np.testing.assert_array_equal(with_prior.data_residuals(theta),
                                  steady_state_friction(theta, with_prior.speed_mm_s) - with_prior.friction_V)


def test_search_bounds_contain_the_truths_and_keep_v0_positive():
    for fr in (THESIS.friction, OTHER.friction):
        v = np.array([sg * s for s in SPEEDS for sg in (1.0, -1.0)])
        bounds = search_bounds(v, fr.steady_state(v))
        truth = (fr.a0, fr.a1, fr.v0, fr.a2, fr.a3)
        assert all(lo <= x <= hi for x, (lo, hi) in zip(truth, bounds))
        assert bounds[2][0] == pytest.approx(0.05) and bounds[2][0] > 0


# --- steady windows ---------------------------------------------------------------------------

def test_steady_window_skips_transient_and_final_stop():
    t = np.arange(0.0, 6.0, 1e-3)
    speed = 4.0
    # accelerate over 0.3 s (starting after 1 s of standstill), cruise, stop at 5 s
    v = np.where(t < 1.0, 0.0, np.where(t < 1.3, speed * (t - 1.0) / 0.3, speed))
    v = np.where(t > 5.0, 0.0, v)
    x = np.cumsum(v) * 1e-3
    x = np.round(x / 2e-5) * 2e-5  # encoder counts
    w = find_steady_window(t, x, SteadySettings(skip_s=0.0))
    assert 1.25 <= w.t_start_s <= 1.35
    assert 4.95 <= w.t_stop_s <= 5.0
    assert w.speed_mm_s == pytest.approx(speed, rel=1e-4)
    assert w.median_velocity_mm_s == pytest.approx(speed, rel=1e-3)


def test_steady_window_rejects_standstill_and_short_windows():
    t = np.arange(0.0, 2.0, 1e-3)
    with pytest.raises(StageError, match="does not move"):
        find_steady_window(t, np.zeros_like(t), name="run7")
    short = t[t < 0.6]
    with pytest.raises(StageError, match="run8: steady-speed window is only 0.3.* s long"):
        find_steady_window(short, 5.0 * short, SteadySettings(skip_s=0.2), name="run8")


def test_fit_speed_is_least_squares_slope_on_quantised_encoder():
    t = np.arange(0.0, 1.0, 1e-3)
    x = np.round((0.37 * t + 1.0) / 2e-5) * 2e-5
    assert fit_speed(t, x) == pytest.approx(0.37, rel=1e-4)


def test_whole_periods_cancel_a_ripple():
    period = 10.0
    t = np.arange(0.0, 9.0, 1e-3)
    x = 3.3 * t  # 29.7 mm: two whole periods
    values = 0.2 + 0.1 * np.sin(2 * np.pi * x / period + 1.0)
    sl, n_periods = whole_period_slice(x, 0, t.size, period)
    assert n_periods == 2
    assert abs(x[sl.stop - 1] - x[0]) < 20.0 <= abs(x[sl.stop] - x[0])
    window = find_steady_window(t, x, SteadySettings(skip_s=0.0))
    mean, n, _ = mean_over_periods(values, x, window, period)
    assert n == 2 and mean == pytest.approx(0.2, abs=1e-4)
    raw = float(np.mean(values[window.start:window.stop]))
    assert abs(raw - 0.2) > 1e-3  # the whole window alone would be biased
    # shorter than a period, or no period: the whole window
    assert whole_period_slice(x, 0, 100, period) == (slice(0, 100), 0)
    assert whole_period_slice(x, 0, 100, None) == (slice(0, 100), 0)


# --- the stage on simulated rigs ------------------------------------------------------------

def test_thesis_truth_recovered_within_2_percent(thesis_fit):
    res = thesis_fit
    assert map_error(res, THESIS.friction) < 0.02
    # the map itself is much better than that: the parameters too
    assert map_error(res, THESIS.friction) < 1e-3
    np.testing.assert_allclose(res.x, [0.16, 0.19, 2.0, 0.005, 0.0066], rtol=0.01)
    assert res.diagnostics["residual_rms_V"] < 5e-4
    assert res.diagnostics["n_points"] == 20 and res.diagnostics["skipped_runs"] == []


def test_other_truth_recovered_within_2_percent(other_runs):
    res = fit_static(other_runs, Params(ripple=RIPPLE), rng=3)
    assert map_error(res, OTHER.friction) < 0.02
    np.testing.assert_allclose(res.x, [0.3, 0.1, 5.0, 0.01, 0.02], rtol=0.02)


def test_map_points_are_ripple_free_friction(thesis_fit, thesis_runs):
    res = thesis_fit
    assert len(res.map_points) == len(thesis_runs)
    for p in res.map_points:
        assert p.speed_mm_s == pytest.approx(p.commanded_speed_mm_s, rel=1e-3)
        assert p.friction_V == pytest.approx(float(THESIS.friction.steady_state(p.speed_mm_s)), abs=5e-4)
        assert p.window.t_start_s >= 0.5 and p.window.duration_s > 7.0
        travel = abs(p.speed_mm_s) * p.window.duration_s
        assert p.n_periods == int(travel // RIPPLE.period)


def test_uncertainty_is_consistent_with_the_error(thesis_fit):
    res = thesis_fit
    truth = np.array([0.16, 0.19, 2.0, 0.005, 0.0066])
    sd = np.array(list(res.uncertainty.values()))
    assert list(res.uncertainty) == ["a0", "a1", "v0", "a2", "a3"]
    assert np.all(sd > 0) and np.all(sd < 0.01 * truth)
    assert np.all(np.abs(res.x - truth) < 5 * sd)


def test_without_ripple_model_low_speeds_are_biased_and_periods_help(thesis_runs):
    raw = fit_static(thesis_runs, rng=0)
    by_period = fit_static(thesis_runs, settings=StaticSettings(period_mm=RIPPLE.period), rng=0)

    def worst(res, fast):
        return max(abs(p.friction_V - float(THESIS.friction.steady_state(p.speed_mm_s)))
                   for p in res.map_points if (abs(p.speed_mm_s) >= 5.0) == fast)

    assert worst(raw, fast=False) > 0.03  # uncompensated ripple (0.1 V) shows at low speed
    assert map_error(raw, THESIS.friction) > 0.05
    assert worst(raw, fast=True) > 5e-3  # a partial period in the mean leaves a bias ...
    assert worst(by_period, fast=True) < 5e-4  # ... which whole periods remove


def test_skip_zero_still_excludes_start_transient(thesis_runs):
    res = fit_static(thesis_runs, Params(ripple=RIPPLE), settings=StaticSettings(steady=SteadySettings(skip_s=0.0)),
                     rng=0)
    assert map_error(res, THESIS.friction) < 1e-3
    assert all(p.window.t_start_s > 0.05 for p in res.map_points)


def test_pso_result_kept_and_polish_never_worse(thesis_fit, thesis_runs):
    res = thesis_fit
    assert isinstance(res.pso, PSOResult) and res.pso.nit == 200 and res.pso.nfev == 4000
    assert res.diagnostics["cost_V2"] <= res.pso.fun
    unpolished = fit_static(thesis_runs, Params(ripple=RIPPLE), settings=StaticSettings(polish=False), rng=0)
    np.testing.assert_array_equal(unpolished.x, unpolished.pso.x)
    np.testing.assert_array_equal(unpolished.pso.x, res.pso.x)  # same seed, same swarm
    assert map_error(unpolished, THESIS.friction) < 0.02


def test_same_seed_same_result_and_progress(thesis_runs, thesis_fit):
    calls = []
    again = fit_static(thesis_runs, Params(ripple=RIPPLE), rng=0, progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_array_equal(again.x, thesis_fit.x)
    assert calls == [(i, 200) for i in range(1, 201)]


def test_artifacts_and_diagnostics(thesis_fit):
    res = thesis_fit
    a = res.artifacts
    assert set(a) >= {"static/speed_mm_s", "static/friction_V", "static/curve_speed_mm_s",
                      "static/curve_friction_V", "static/pso_history"}
    assert a["static/speed_mm_s"].shape == a["static/friction_V"].shape == (20,)
    assert np.all(np.diff(a["static/speed_mm_s"]) > 0)
    assert a["static/curve_speed_mm_s"].shape == a["static/curve_friction_V"].shape == (401,)
    np.testing.assert_allclose(a["static/curve_friction_V"], res.steady_state(a["static/curve_speed_mm_s"]))
    assert a["static/pso_history"].shape == (200,)
    d = json.loads(json.dumps(res.diagnostics))
    assert d["bounds"]["v0"][0] > 0 and d["at_bounds"] == []
    assert len(d["map"]) == 20 and "window" in d["map"][0]
    fr = res.friction
    assert fr.sigma0 is None and fr.a0 == res.params["a0"] and fr.vb == 0.05


def test_result_shape_optimiser_and_apply(thesis_fit):
    res = thesis_fit
    assert res.stage == "static" and res.success and "maximum number of iterations" in res.message
    assert res.nit == res.pso.nit == 200 and res.nfev == 4000 + res.diagnostics["polish_nfev"]
    assert list(res.params) == ["a0", "a1", "v0", "a2", "a3"]
    np.testing.assert_array_equal(res.x, [getattr(res.friction, n) for n in res.params])
    assert res.optimiser["method"] == "particle swarm (eq. 34-36)"
    assert (res.optimiser["n_particles"], res.optimiser["max_iter"], res.optimiser["nfev"]) == (20, 200, 4000)
    json.dumps(res.optimiser)
    applied = res.apply(THESIS)  # THESIS has sigma0 = 120: the static friction replaces the whole set
    assert applied.friction == res.friction and applied.friction.sigma0 is None
    assert applied.motor == THESIS.motor and applied.ripple == THESIS.ripple


def test_swarm_settings_reach_the_swarm(thesis_runs):
    res = fit_static(thesis_runs, Params(ripple=RIPPLE), settings=StaticSettings(swarm=SwarmSettings(n_particles=7,
                                                                                            max_iter=9)), rng=0)
    assert (res.pso.nit, res.pso.nfev) == (9, 63)
    assert res.optimiser["n_particles"] == 7 and res.optimiser["max_iter"] == 9


def test_offset_is_subtracted(thesis_runs):
    res = fit_static(thesis_runs[:8], Params(ripple=RIPPLE), settings=StaticSettings(offset_V=0.01), rng=0)
    base = fit_static(thesis_runs[:8], Params(ripple=RIPPLE), rng=0)
    for p, q in zip(res.map_points, base.map_points):
        assert p.friction_V == pytest.approx(q.friction_V - 0.01, abs=1e-12)


# --- refusing impossible input ---------------------------------------------------------------

def test_needs_four_runs_with_both_signs(thesis_runs):
    positive = [r for r in thesis_runs if r.speed > 0]
    with pytest.raises(StageError, match=r"both positive and negative speeds; got 10 \(10 positive, 0 negative\)"):
        fit_static(positive, Params(ripple=RIPPLE), rng=0)
    with pytest.raises(StageError, match=r"at least 4 usable 'static' runs.*got 3"):
        fit_static(thesis_runs[:3], Params(ripple=RIPPLE), rng=0)
    other_kind = [replace_kind(r, "ripple") for r in thesis_runs]
    with pytest.raises(StageError, match="got 0 .* of 0 static runs"):
        fit_static(other_kind, Params(ripple=RIPPLE), rng=0)


def replace_kind(run: Run, kind: str) -> Run:
    return Run(file=run.file, kind=kind, t=run.t, u=run.u, x=run.x, speed=run.speed)


def test_unusable_run_is_skipped_and_reported(thesis_runs):
    t = thesis_runs[0].t
    still = Run(file="stuck.csv", kind="static", t=t, u=np.zeros_like(t), x=np.zeros_like(t), speed=1.0)
    res = fit_static(list(thesis_runs[:6]) + [still], Params(ripple=RIPPLE), rng=0)
    assert res.diagnostics["n_points"] == 6
    assert res.diagnostics["skipped_runs"][0]["file"] == "stuck.csv"
    assert "does not move" in res.diagnostics["skipped_runs"][0]["reason"]
    assert [s.to_dict() for s in res.skipped_runs] == res.diagnostics["skipped_runs"]
    assert res.runs_used == tuple(r.file for r in thesis_runs[:6])
    # the stage's own warning says it, with the steady window's reason
    (dropped,) = [w for w in res.warnings if w.cls == "dropped_run"]
    assert (dropped.stage, dropped.run) == ("static", "stuck.csv")
    assert dropped.message == f"not used: {res.skipped_runs[0].reason}"
    with pytest.raises(StageError, match="skipped: .*does not move"):
        fit_static(list(thesis_runs[:3]) + [still], Params(ripple=RIPPLE), rng=0)


def test_typed_fields_are_the_diagnostics_numbers(thesis_fit, thesis_runs):
    d = thesis_fit.diagnostics
    assert thesis_fit.bounds == {n: tuple(box) for n, box in d["bounds"].items()}
    assert list(thesis_fit.bounds) == ["a0", "a1", "v0", "a2", "a3"]
    assert thesis_fit.bounds == dict(zip(("a0", "a1", "v0", "a2", "a3"), map(tuple, search_bounds(
        np.array([p.speed_mm_s for p in thesis_fit.map_points]),
        np.array([p.friction_V for p in thesis_fit.map_points])))))
    assert thesis_fit.at_bounds == tuple(d["at_bounds"]) and thesis_fit.notes == tuple(d["warnings"]) == ()
    assert thesis_fit.skipped_runs == () and thesis_fit.runs_used == tuple(r.file for r in thesis_runs)
    # model.md's map by default: the choice is on the result, and (as before) not in the diagnostics
    selection = thesis_fit.map_selection
    assert (selection.form, selection.choice, selection.criterion) == ("model", "model", "bic")
    assert selection.reason == "user choice [static] map = 'model'" and not selection.reported
    assert "static_map" not in d and thesis_fit.map_form == "model"
    auto = fit_static(thesis_runs, Params(ripple=RIPPLE), rng=0, settings=StaticSettings(map="auto"))
    assert auto.map_selection.reported and auto.map_selection.to_dict() == auto.diagnostics["static_map"]
    assert auto.map_form == auto.diagnostics["static_map"]["form"]


def test_commanded_speed_mismatch_is_warned(thesis_runs):
    r = thesis_runs[4]
    wrong = Run(file=r.file, kind="static", t=r.t, u=r.u, x=r.x, speed=2 * r.speed)
    res = fit_static([wrong] + list(thesis_runs[5:9]), Params(ripple=RIPPLE), rng=0)
    assert len(res.diagnostics["warnings"]) == 1 and "differs from the commanded" in res.diagnostics["warnings"][0]


@pytest.mark.parametrize("changes, message", [
    (dict(vb_mm_s=0.0), "StaticSettings: vb_mm_s must be > 0"),
    (dict(period_mm=-1.0), "StaticSettings: period_mm must be > 0"),
    (dict(min_runs=1), "StaticSettings: min_runs must be >= 2"),
    (dict(offset_V=np.nan), "StaticSettings: offset_V must be a finite number"),
    (dict(polish="yes"), "StaticSettings: polish must be true or false"),
    (dict(swarm=dict(n_particles=30)), "StaticSettings: swarm must be a SwarmSettings"),
])
def test_bad_settings_raise_when_built(changes, message):
    with pytest.raises(StageError, match=message):
        StaticSettings(**changes)


def test_bad_steady_and_swarm_settings_raise_when_built():
    with pytest.raises(StageError, match="SteadySettings: smoothing_s must be > 0"):
        SteadySettings(smoothing_s=0.0)
    with pytest.raises(StageError, match="SwarmSettings: n_particles must be >= 2, got 1"):
        SwarmSettings(n_particles=1)
    with pytest.raises(StageError, match="SwarmSettings: w must be >= 0"):
        SwarmSettings(w=-0.1)
    with pytest.raises(StageError, match="SwarmSettings: max_iter must be an integer"):
        SwarmSettings(max_iter=2.5)


def test_the_base_a_params_or_a_stage_base_and_rng_none_is_seed_0(thesis_runs):
    """A `Params` is read as StageBase(params=...); rng None is default_rng(0); the motor's offset
    and a fixed vb set the settings' offset_V and vb_mm_s as the pipeline did."""
    plain = fit_static(thesis_runs[:8], Params(ripple=RIPPLE), rng=None)
    based = fit_static(thesis_runs[:8], StageBase(Params(ripple=RIPPLE)), rng=0)
    assert plain.params == based.params and plain.pso.fun == based.pso.fun
    motor = MotorParams(K=342.0, c_v=0.005, f_c=0.16, offset=0.01)
    by_motor = fit_static(thesis_runs[:8], Params(ripple=RIPPLE, motor=motor), rng=0)
    by_settings = fit_static(thesis_runs[:8], Params(ripple=RIPPLE), settings=StaticSettings(offset_V=0.01), rng=0)
    assert by_motor.params == by_settings.params and by_motor.diagnostics["offset_V"] == 0.01
    held = fit_static(thesis_runs[:8], Params(ripple=RIPPLE), known=KnownParameters({"vb": 0.08}, {}), rng=0)
    assert held.friction.vb == 0.08 and held.diagnostics["vb_mm_s"] == 0.08
    with pytest.raises(InvalidSetting, match="^fit_static: base must be a StageBase or a Params, got RippleParams$"):
        fit_static(thesis_runs[:8], RIPPLE, rng=0)


def test_bad_arguments_raise_before_any_work():
    # no runs at all: the arguments are refused first
    with pytest.raises(StageError, match="rng"):
        fit_static([], Params(Params(ripple=RIPPLE)), rng=-1)
    with pytest.raises(StageError, match="settings must be a StaticSettings"):
        fit_static([], Params(ripple=RIPPLE), settings=SwarmSettings(), rng=0)


def test_the_steady_window_of_any_short_coarse_run_is_found_or_refused_by_name():
    """Runs of 15 ms samples whose speed wanders (as a bootstrap replicate of a badly replayed run
    does): a window or a StageError naming the run, never an IndexError. The longest band run at
    the very end, shorter than a smoothing window, once indexed past the end."""
    from hypothesis import given, settings as hsettings, strategies as st

    @hsettings(max_examples=150, deadline=None, derandomize=True)
    @given(st.lists(st.floats(-20.0, 20.0), min_size=8, max_size=220), st.sampled_from([0.001, 0.015]))
    def check(speeds, dt):
        v = np.asarray(speeds)
        t = np.arange(v.size) * dt
        x = np.concatenate([[0.0], np.cumsum(v[:-1] * dt)])
        try:
            window = find_steady_window(t, x, SteadySettings(), name="static_p0_1")
        except StageError as exc:
            assert str(exc).startswith("static_p0_1: ")
        else:
            assert 0 <= window.start < window.stop <= v.size

    check()
    # hypothesis's shrunk case of the IndexError (3000 examples against the old code): a stand-still
    # with one step, whose band run shrunk by half a smoothing window lies past the end
    v = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    t = np.arange(v.size) * 0.001
    with pytest.raises(StageError, match="static_p0_1: "):
        find_steady_window(t, np.concatenate([[0.0], np.cumsum(v[:-1] * 0.001)]), SteadySettings(), name="static_p0_1")
