"""Rigid-body stage (dissertation 2.4, eq. 21-28; model.md "Rigid body") on simulated truth.

Runs are simulated with the project's plant (LuGre friction, ripple) and logged as a rig
would: encoder quantised to 2e-5 mm, u through a 16-bit DAC over ±10 V. At high speed in
the negative direction the rigid-body truth is c_v = a2 and f_c = a0 + a3 (the Stribeck
term a1 exp(-(v/v0)^2) vanishes at speed).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mill_ident.campaign.model import ControllerSpec, Run
from mill_ident.errors import StageError
from mill_ident.identify._filters import (decimate_zero_phase, decimation_factor, effective_cutoff_hz,
                                          lowpass_zero_phase)
from mill_ident.identify.known import NO_KNOWN, KnownParameters, Prior
from mill_ident.identify.rigid import discrete_time_form, fit_rigid, zoh_centred
from mill_ident.identify.rigid_settings import RigidSettings
from mill_ident.identify.warnings import FitWarning
from mill_ident.model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop, simulate_open_loop

ENCODER_MM = 2e-5
DAC_LSB_V = 20.0 / 2 ** 16


def thesis_truth(offset: float = 0.0) -> Params:
    """The dissertation's axis (model.md table)."""
    harmonics = {1: (0.0, 0.10, 2.93), 2: (0.0105, 0.0067, 3.70), 6: (0.0049, 0.000685, 4.33)}
    return Params(
        motor=MotorParams(K=342.24, c_v=0.005, f_c=0.16, offset=offset),
        ripple=RippleParams(31.93, tuple(Harmonic(n, *v) for n, v in harmonics.items())),
        friction=FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066, sigma0=120.0, sigma1=0.6,
                                a3_dyn=0.0066))


def other_truth() -> Params:
    """Another axis: K 500, P 24 mm, harmonic orders {1, 3, 5}, other friction."""
    return Params(
        motor=MotorParams(K=500.0, c_v=0.008, f_c=0.25),
        ripple=RippleParams(24.0, (Harmonic(1, 0.0, 0.08, 1.0), Harmonic(3, 0.01, 0.01, 2.0),
                                   Harmonic(5, 0.004, 0.002, 3.0))),
        friction=FrictionParams(a0=0.25, a1=0.1, v0=1.5, a2=0.008, a3=0.01, sigma0=200.0, sigma1=0.8,
                                a3_dyn=0.01))


def quantise(values: np.ndarray, step: float) -> np.ndarray:
    return np.floor(values / step + 0.5) * step


def open_loop_run(truth: Params, *, sample_time: float = 1e-3, direction: float = -1.0, x0: float = 150.0,
                  duration: float = 3.0, level: float = 0.7, swing: float = 0.3, noise_v: float = 0.0,
                  seed: int = 0, file: str = "rigid.csv") -> tuple[Run, np.ndarray]:
    """Fig. 22 excitation u = ±(level + swing sin(2 pi 0.5 t)); returns the run and the true v."""
    t = np.arange(int(round(duration / sample_time))) * sample_time
    u = quantise(direction * (level + swing * np.sin(2 * math.pi * 0.5 * t)), DAC_LSB_V)
    disturbance = np.random.default_rng(seed).normal(0.0, noise_v, t.size) if noise_v else None
    sim = simulate_open_loop(truth, u, sample_time, x0=x0, disturbance=disturbance)
    return Run(file=file, kind="rigid", t=t, u=u, x=quantise(sim.x, ENCODER_MM)), sim.v


def moves_reference(sample_time: float, moves, *, acc: float = 1000.0, dwell: float = 0.2,
                    x0: float = 0.0) -> np.ndarray:
    """Trapezoidal moves [(distance mm, speed mm/s), ...] at ``acc`` mm/s^2 with dwells between."""
    pieces = [np.full(int(round(dwell / sample_time)), x0)]
    pos = x0
    for dist, speed in moves:
        length = abs(dist)
        ta = speed / acc
        cruise = (length - speed * ta) / speed
        total = 2 * ta + cruise
        tau = np.arange(int(math.ceil(total / sample_time))) * sample_time
        s = np.where(tau < ta, 0.5 * acc * tau ** 2,
                     np.where(tau < ta + cruise, 0.5 * acc * ta ** 2 + speed * (tau - ta),
                              length - 0.5 * acc * np.maximum(total - tau, 0.0) ** 2))
        pieces.append(pos + math.copysign(1.0, dist) * s)
        pos += dist
        pieces.append(np.full(int(round(dwell / sample_time)), pos))
    return np.concatenate(pieces)


BACK_AND_FORTH = ((150, 120), (-150, 60), (150, 30), (-150, 90), (150, 45), (-150, 120))


def closed_loop_run(truth: Params, *, sample_time: float = 1e-3, noise_v: float = 0.002, seed: int = 0,
                    kp: float = 100.0, kv: float = 0.2, x0: float = -75.0) -> Run:
    """Back-and-forth trapezoidal moves at several speeds under a pv loop (as EMPS is run)."""
    r = moves_reference(sample_time, BACK_AND_FORTH, x0=x0)
    t = np.arange(r.size) * sample_time
    disturbance = np.random.default_rng(seed).normal(0.0, noise_v, t.size)
    sim = simulate_closed_loop(truth, sample_time=sample_time, reference=r, controller_type="pv", kp=kp, kv=kv,
                               settings=LoopSettings(encoder_resolution=ENCODER_MM), x0=x0,
                               disturbance=disturbance)
    return Run(file="back_and_forth.csv", kind="rigid", t=t, u=sim.u, x=sim.x_meas, r=r,
               controller=ControllerSpec("pv", kp=kp, kv=kv))


def rel(value: float, truth: float) -> float:
    return abs(value / truth - 1.0)


# --- open loop, single direction (the dissertation's experiment) -------------------------------

@pytest.mark.parametrize("sample_time", [5e-4, 1e-3, 2e-3])
def test_open_loop_thesis_truth(sample_time):
    truth = thesis_truth()
    fr = truth.friction
    run, v_true = open_loop_run(truth, sample_time=sample_time)
    assert np.all(v_true[1:] < 0), "the excitation must keep the axis in one direction"
    res = fit_rigid([run], Params(ripple=truth.ripple))
    p = res.motor
    assert rel(p.K, 342.24) < 0.005
    assert rel(p.c_v, fr.a2) < 0.01
    assert rel(p.f_c, fr.a0 + fr.a3) < 0.01
    assert p.offset == 0.0
    d = res.diagnostics
    assert d["offset_identifiable"] is False
    assert any("one direction" in m for m in d["messages"])
    assert "offset" not in res.uncertainty
    assert res.relative_error_percent < 1.0
    assert d["runs"][0]["decimation_factor"] == round(0.01 / sample_time)
    assert res.stage == "rigid" and res.success and res.nfev == 1 + res.nit and res.nit >= 1
    assert res.params == {"K": p.K, "c_v": p.c_v, "f_c": p.f_c, "offset": 0.0}
    assert res.apply(Params(campaign="c")).motor == p


@pytest.mark.parametrize("sample_time", [5e-4, 1e-3, 2e-3])
def test_open_loop_other_truth(sample_time):
    truth = other_truth()
    fr = truth.friction
    run, v_true = open_loop_run(truth, sample_time=sample_time, x0=10.0)
    assert np.all(v_true[1:] < 0)
    res = fit_rigid([run], Params(ripple=truth.ripple))
    assert rel(res.motor.K, 500.0) < 0.005
    assert rel(res.motor.c_v, fr.a2) < 0.01
    assert rel(res.motor.f_c, fr.a0 + fr.a3) < 0.01


@pytest.mark.parametrize("make_truth", [thesis_truth, other_truth])
def test_ripple_compensation_does_not_hurt_K(make_truth):
    """Subtracting the identified ripple (eq. 18) gives a K error no larger than leaving it in."""
    truth = make_truth()
    errors_with, errors_without = [], []
    for x0 in (0.0, 6.0, 12.0, 18.0):  # different ripple phases along the run
        run, _ = open_loop_run(truth, x0=x0)
        with_ripple = fit_rigid([run], Params(ripple=truth.ripple))
        without = fit_rigid([run])
        errors_with.append(rel(with_ripple.motor.K, truth.motor.K))
        errors_without.append(rel(without.motor.K, truth.motor.K))
        assert with_ripple.relative_error_percent < without.relative_error_percent
        assert with_ripple.diagnostics["ripple_compensated"] and not without.diagnostics["ripple_compensated"]
    assert max(errors_with) < 0.005
    assert max(errors_with) <= max(errors_without)
    assert np.mean(errors_with) <= np.mean(errors_without)


def test_two_directions_identify_offset():
    """Open-loop runs in both directions separate f_c from a constant offset."""
    truth = thesis_truth(offset=0.05)
    fr = truth.friction
    neg, _ = open_loop_run(truth, direction=-1.0, file="neg.csv")
    pos, _ = open_loop_run(truth, direction=+1.0, x0=-150.0, file="pos.csv")
    res = fit_rigid([neg, pos], Params(ripple=truth.ripple))
    assert res.diagnostics["offset_identifiable"] is True
    # Asymmetric friction: +a0 for v > 0, -(a0 + a3) for v < 0 = (a0 + a3/2) sign(v) - a3/2.
    assert rel(res.motor.f_c, fr.a0 + fr.a3 / 2) < 0.01
    assert rel(res.motor.offset, 0.05 - fr.a3 / 2) < 0.02
    assert rel(res.motor.K, truth.motor.K) < 0.005
    assert set(res.uncertainty) == {"K", "c_v", "f_c", "offset"}


def test_typed_fields_answer_what_the_pipeline_asks():
    """RigidResult's fields are the diagnostics' numbers; unidentified_offset_direction is +1/-1 only
    for a one-direction campaign whose offset the user did not give."""
    truth = thesis_truth()
    neg, _ = open_loop_run(truth, direction=-1.0, file="neg.csv")
    pos, _ = open_loop_run(truth, direction=+1.0, x0=-150.0, file="pos.csv")
    settings = RigidSettings(estimator="ls")
    one_way = fit_rigid([neg], Params(ripple=truth.ripple), settings=settings)
    both = fit_rigid([neg, pos], Params(ripple=truth.ripple), settings=settings)
    d = one_way.diagnostics
    assert (one_way.offset_identifiable, both.offset_identifiable) == (False, True)
    assert (one_way.n_samples_positive_v, one_way.n_samples_negative_v) == (0, d["n_samples_used"]) == (
        d["n_samples_positive_v"], d["n_samples_negative_v"])
    assert both.n_samples_positive_v == both.diagnostics["n_samples_positive_v"] > 0
    assert one_way.estimator == d["estimator"] == "ls" and one_way.settings is settings
    assert one_way.messages == tuple(d["messages"]) and one_way.messages[0].startswith("runs move in one direction")
    assert one_way.notes == tuple(d["warnings"])
    assert (one_way.runs_used, both.runs_used) == (("neg.csv",), ("neg.csv", "pos.csv"))
    assert one_way.unidentified_offset_direction(NO_KNOWN) == -1
    assert one_way.unidentified_offset_direction(KnownParameters({"K": 342.0}, {})) == -1
    assert one_way.unidentified_offset_direction(KnownParameters({"offset": 0.0}, {})) == 0
    assert one_way.unidentified_offset_direction(KnownParameters({}, {"offset": Prior(0.0, 0.01)})) == 0
    assert both.unidentified_offset_direction(NO_KNOWN) == 0
    forwards = fit_rigid([pos], Params(ripple=truth.ripple), settings=settings)
    assert forwards.unidentified_offset_direction(NO_KNOWN) == 1


# --- closed loop, back and forth (EMPS-like) ------------------------------------------------

def test_closed_loop_back_and_forth_identifies_offset():
    truth = thesis_truth(offset=0.05)
    fr = truth.friction
    run = closed_loop_run(truth)
    f_c_truth, offset_truth = fr.a0 + fr.a3 / 2, 0.05 - fr.a3 / 2
    res = fit_rigid([run], Params(ripple=truth.ripple))
    assert res.diagnostics["offset_identifiable"] is True
    assert rel(res.motor.K, truth.motor.K) < 0.005
    # Defaults keep samples next to the reversals, where the Stribeck hump (a1 = 0.19 V at
    # v0 = 2 mm/s) is smeared by the anti-alias filter: f_c and offset a few % off.
    assert rel(res.motor.f_c, f_c_truth) < 0.05
    assert rel(res.motor.offset, offset_truth) < 0.06
    guarded = fit_rigid([run], Params(ripple=truth.ripple), settings=RigidSettings(low_speed_guard_s=0.02))
    assert rel(guarded.motor.K, truth.motor.K) < 0.005
    assert rel(guarded.motor.c_v, fr.a2) < 0.01
    assert rel(guarded.motor.f_c, f_c_truth) < 0.01
    assert rel(guarded.motor.offset, offset_truth) < 0.02
    assert guarded.diagnostics["n_samples_used"] < res.diagnostics["n_samples_used"]


def test_iv_and_ls_on_closed_loop_with_process_noise():
    """IDIM-IV (default) converges; the LS estimate is reported beside it; both are accurate."""
    truth = thesis_truth(offset=0.05)
    run = closed_loop_run(truth, noise_v=0.05, seed=3)
    settings = RigidSettings(low_speed_guard_s=0.02)
    iv = fit_rigid([run], Params(ripple=truth.ripple), settings=settings)
    ls = fit_rigid([run], Params(ripple=truth.ripple), settings=RigidSettings(low_speed_guard_s=0.02, estimator="ls"))
    assert iv.diagnostics["estimator"] == "iv" and ls.diagnostics["estimator"] == "ls"
    assert iv.diagnostics["iv"]["converged"] is True
    assert iv.diagnostics["ls"]["K"] == pytest.approx(ls.motor.K, rel=1e-12)
    for res in (iv, ls):
        assert rel(res.motor.K, truth.motor.K) < 0.005
        assert rel(res.motor.c_v, truth.friction.a2) < 0.02
    assert abs(iv.motor.K - ls.motor.K) / truth.motor.K < 0.005


# --- the dissertation's discrete-time form ------------------------------------------------

def test_discrete_time_form_reproduces_table_2():
    """Table 2 (T = 2 ms, v < 0): p_d 0.998, theta2 0.211, theta3 0.684 -> K 342.24 (model.md)."""
    p_d, theta2, theta3, T = 0.998, 0.211, 0.684, 2e-3
    c_v = (1 - p_d) / theta3
    K = -math.log(p_d) / (T * c_v)
    assert K == pytest.approx(342.24, rel=5e-4)
    form = discrete_time_form(MotorParams(K=K, c_v=c_v, f_c=theta2 / theta3), T)
    assert form["p_d"] == pytest.approx(p_d, abs=1e-12)
    assert form["theta3_mm_per_s_V"] == pytest.approx(theta3, rel=1e-12)
    assert form["theta2_negative_v_mm_s"] == pytest.approx(theta2, rel=1e-12)
    assert form["theta2_positive_v_mm_s"] == pytest.approx(-theta2, rel=1e-12)


def test_discrete_time_form_of_the_fit_predicts_the_true_velocity():
    """The fitted (p_d, theta2, theta3) at the run's T predict v[k+1] from v[k], u[k] (eq. 23, 27)."""
    truth = thesis_truth()
    T = 2e-3
    run, v_true = open_loop_run(truth.with_(ripple=None), sample_time=T)
    res = fit_rigid([run])
    form = res.diagnostics["discrete_time"][0]
    assert form["sample_time_s"] == pytest.approx(T)
    k = slice(250, -1)  # at speed: past the start from rest
    predicted = form["p_d"] * v_true[k] + form["theta2_negative_v_mm_s"] + form["theta3_mm_per_s_V"] * run.u[k]
    step = np.diff(v_true)[k]
    error = predicted - v_true[1:][k.start:]
    assert np.sqrt(np.mean(error ** 2)) < 0.01 * np.sqrt(np.mean(step ** 2))


# --- artifacts and diagnostics --------------------------------------------------------------

def test_artifacts_open_loop_velocity_simulation():
    truth = thesis_truth()
    run, _ = open_loop_run(truth)
    res = fit_rigid([run], Params(ripple=truth.ripple))
    art = res.artifacts
    n = run.t.size
    for key in ("rigid/t_s", "rigid/v_measured_mm_s", "rigid/v_simulated_mm_s", "rigid/v_error_mm_s"):
        assert art[key].shape == (n,)
    np.testing.assert_allclose(art["rigid/v_error_mm_s"], art["rigid/v_measured_mm_s"] - art["rigid/v_simulated_mm_s"])
    v_rms = np.sqrt(np.mean(art["rigid/v_measured_mm_s"] ** 2))
    assert np.sqrt(np.mean(art["rigid/v_error_mm_s"] ** 2)) < 0.01 * v_rms
    m = art["rigid/t_regression_s"].size
    assert m == res.diagnostics["n_samples_used"]
    for key in ("rigid/a_measured_mm_s2", "rigid/a_predicted_mm_s2", "rigid/a_error_mm_s2"):
        assert art[key].shape == (m,)
    assert res.diagnostics["figure"]["velocity"].startswith("open-loop")
    assert res.diagnostics["figure"]["run"] == run.file


def test_artifacts_closed_loop_acceleration_and_loop_simulation():
    truth = thesis_truth(offset=0.05)
    run = closed_loop_run(truth)
    res = fit_rigid([run], Params(ripple=truth.ripple), settings=RigidSettings(estimator="ls"))
    art = res.artifacts
    a_meas, a_pred = art["rigid/a_measured_mm_s2"], art["rigid/a_predicted_mm_s2"]
    assert np.linalg.norm(a_meas - a_pred) / np.linalg.norm(a_meas) * 100 == pytest.approx(
        res.relative_error_percent, rel=1e-9)
    assert res.relative_error_percent < 3.0
    fig = res.diagnostics["figure"]
    assert fig["velocity"].startswith("closed-loop simulation")
    assert fig["velocity_relative_error_percent"] < 1.0
    assert art["rigid/v_simulated_mm_s"].shape == run.t.shape


def test_diagnostics_are_json_and_uncertainty_is_sane():
    truth = thesis_truth(offset=0.05)
    res = fit_rigid([closed_loop_run(truth)], Params(ripple=truth.ripple))
    json.dumps(res.diagnostics)
    assert set(res.uncertainty) == {"K", "c_v", "f_c", "offset"}
    assert all(0 < s and math.isfinite(s) for s in res.uncertainty.values())
    assert res.uncertainty["K"] < 0.005 * res.motor.K
    assert 1.0 <= res.condition_number < 100.0
    d = res.diagnostics
    assert d["n_samples_positive_v"] > 0 and d["n_samples_negative_v"] > 0
    assert "errors_in_variables" in d and "IDIM-IV" in d["errors_in_variables"]
    assert len(d["theta"]) == 4 and d["theta"][0] == pytest.approx(res.motor.K)


# --- refusals -------------------------------------------------------------------------------

def test_no_rigid_runs_raise():
    truth = thesis_truth()
    run, _ = open_loop_run(truth)
    static = Run(file="static.csv", kind="static", t=run.t, u=run.u, x=run.x)
    with pytest.raises(StageError, match="kind 'rigid'"):
        fit_rigid([static])
    with pytest.raises(StageError, match="kind 'rigid'"):
        fit_rigid([])


def test_other_kinds_are_ignored():
    truth = thesis_truth()
    run, _ = open_loop_run(truth)
    static = Run(file="static.csv", kind="static", t=run.t, u=np.zeros_like(run.u), x=np.zeros_like(run.x))
    a = fit_rigid([run], Params(ripple=truth.ripple))
    b = fit_rigid([static, run], Params(ripple=truth.ripple))
    assert a.motor == b.motor


def test_run_at_rest_is_too_little_motion():
    t = np.arange(3000) * 1e-3
    rest = Run(file="rest.csv", kind="rigid", t=t, u=np.full(t.size, 0.05), x=np.full(t.size, 12.0))
    with pytest.raises(StageError, match="too little motion"):
        fit_rigid([rest])


def _constant_command_run(truth: Params) -> Run:
    t = np.arange(4000) * 1e-3
    u = np.full(t.size, -0.9)
    sim = simulate_open_loop(truth, u, 1e-3, x0=100.0, v0=-(0.9 - 0.1666) / 0.005)
    return Run(file="const.csv", kind="rigid", t=t, u=u, x=quantise(sim.x, ENCODER_MM))


def test_constant_command_is_rank_deficient():
    """A constant u at steady speed (no ripple) cannot separate K from c_v and f_c."""
    with pytest.raises(StageError, match="rank-deficient"):
        fit_rigid([_constant_command_run(thesis_truth().with_(ripple=None))])


def test_weak_excitation_warns():
    """With a ripple model the ripple alone excites u' and v: K survives, c_v and f_c are flagged."""
    truth = thesis_truth()
    res = fit_rigid([_constant_command_run(truth)], Params(ripple=truth.ripple))
    assert rel(res.motor.K, truth.motor.K) < 0.005
    assert res.condition_number > 100
    assert any("weak excitation" in w for w in res.diagnostics["warnings"])


@pytest.mark.parametrize("bad", [dict(estimator="gls"), dict(sign_regressor="raw"), dict(cutoff_hz=0.0),
                                 dict(min_speed_fraction=1.0), dict(filter_order=0), dict(edge_time_s=-1.0),
                                 dict(max_cutoff_fraction_of_nyquist=1.0), dict(zoh_alignment=1),
                                 dict(iv_tolerance=float("nan"))])
def test_bad_settings_raise(bad):
    (name,) = bad
    with pytest.raises(StageError, match=f"RigidSettings: {name} must"):
        RigidSettings(**bad)


def test_unconverged_iv_is_not_a_success():
    """IDIM-IV cut off after one iteration returns its estimate but says it did not converge."""
    truth = thesis_truth()
    run, _ = open_loop_run(truth)
    res = fit_rigid([run], Params(ripple=truth.ripple), settings=RigidSettings(iv_max_iterations=1, iv_tolerance=1e-15))
    assert not res.success and res.nit == 1
    assert "IDIM-IV: not converged after 1 iterations" in res.message
    assert res.diagnostics["iv"]["converged"] is False
    assert res.warnings[0] == FitWarning("stage_failed", f"the result is not usable: {res.message}", "rigid")
    assert fit_rigid([run], Params(ripple=truth.ripple)).success


def test_a_failed_iv_is_the_stage_s_own_fallback_warning(monkeypatch):
    """IDIM-IV failing: the LS estimate, and the stage says so in its warnings (class fallback)."""
    import mill_ident.identify.rigid as rigid

    truth = thesis_truth()
    run, _ = open_loop_run(truth)
    monkeypatch.setattr(rigid, "_refine_iv", lambda *a, **k: (None, None, {"message": "instruments diverged"}))
    res = fit_rigid([run], Params(ripple=truth.ripple))
    fallbacks = [w for w in res.warnings if w.cls == "fallback"]
    assert res.estimator == "ls" and [w.message for w in fallbacks] == [
        "IV was asked for, LS was used: " + "; ".join(res.messages)]
    assert "IDIM-IV failed (instruments diverged); the LS estimate is returned" in res.messages


def test_non_finite_data_raise():
    truth = thesis_truth()
    run, _ = open_loop_run(truth)
    x = run.x.copy()
    x[100] = np.nan
    with pytest.raises(StageError, match="non-finite"):
        fit_rigid([Run(file="bad.csv", kind="rigid", t=run.t, u=run.u, x=x)])


# --- the shared filters ---------------------------------------------------------------------

def test_filters_follow_the_sample_time():
    assert decimation_factor(1e-3, 100.0) == 10
    assert decimation_factor(5e-4, 100.0) == 20
    assert decimation_factor(2e-3, 100.0) == 5
    assert effective_cutoff_hz(1e-3, 100.0) == 100.0
    assert effective_cutoff_hz(4e-3, 100.0) == pytest.approx(0.4 * 125.0)


def test_lowpass_is_zero_phase_and_decimation_aligned():
    T = 1e-3
    t = np.arange(5000) * T
    y = np.sin(2 * math.pi * 2.0 * t)  # well inside the pass band
    inner = slice(200, -200)
    # No lag: a 1-sample delay would leave an error of 2 pi 2 Hz * 1 ms = 1.3e-2 here.
    assert np.max(np.abs(lowpass_zero_phase(y, T, 100.0)[inner] - y[inner])) < 1e-4
    noise = np.random.default_rng(0).standard_normal(t.size)
    # White noise keeps about the pass-band share of its power (100 of 500 Hz).
    assert np.std(lowpass_zero_phase(noise, T, 100.0)[inner]) < 0.5 * np.std(noise)
    for factor in (10, 20):  # 20: two stages
        dec = decimate_zero_phase(y, factor)
        assert dec.size == y[::factor].size
        # Aligned with y[::factor]; amplitude within the Chebyshev pass-band ripple (0.1 dB per stage).
        inner_dec = slice(200 // factor, -200 // factor)
        np.testing.assert_allclose(dec[inner_dec], y[::factor][inner_dec], atol=0.015)
        # Unit gain at DC, so a regression's constant column needs no filtering.
        np.testing.assert_allclose(decimate_zero_phase(np.full(t.size, 3.0), factor), 3.0, rtol=1e-12)


def test_zoh_centring():
    np.testing.assert_allclose(zoh_centred(np.array([1.0, 3.0, 5.0])), [1.0, 2.0, 4.0])


# --- the digital twin's campaign ------------------------------------------------------------

def test_twin_campaign_rigid_run(twin_thesis):
    """The twin's logged rigid run (read back by load_campaign) with the true ripple model."""
    from mill_ident.campaign import load_campaign

    folder, truth = twin_thesis
    campaign = load_campaign(folder)
    fr = truth.friction
    res = fit_rigid(campaign.runs, Params(ripple=truth.ripple))
    assert len(res.diagnostics["runs"]) == len(campaign.runs_of("rigid")) >= 1
    assert rel(res.motor.K, truth.motor.K) < 0.005
    assert rel(res.motor.c_v, fr.a2) < 0.02
    assert rel(res.motor.f_c, fr.a0 + fr.a3) < 0.02
    assert res.diagnostics["offset_identifiable"] is False


def test_the_triangle_average_smooths_a_sampled_command_as_two_central_differences_smooth_x():
    """A 2.5 Hz motion logged at 15 ms (the rotary twin's rigid run): np.gradient twice damps x'' by
    sinc²(ωT) = 0.9816; `triangle_average` of the sampled x'' damps it by cos²(ωT/2) = 0.9862, so the
    regression's two sides differ by 0.5 % instead of the raw samples' 1.8 %."""
    from mill_ident.identify.rigid import triangle_average

    T, w = 0.015, 2 * np.pi * 2.5
    t = np.arange(400) * T
    inner = slice(5, -5)
    double_gradient = np.gradient(np.gradient(np.sin(w * t), T), T)[inner]
    true_second = -w ** 2 * np.sin(w * t)
    gap_raw = np.max(np.abs(true_second[inner] - double_gradient)) / w ** 2
    gap_tri = np.max(np.abs(triangle_average(true_second)[inner] - double_gradient)) / w ** 2
    assert gap_raw == pytest.approx(1 - np.sinc(w * T / np.pi) ** 2, rel=1e-3)
    assert gap_tri == pytest.approx(np.cos(w * T / 2) ** 2 - np.sinc(w * T / np.pi) ** 2, rel=1e-2)
    assert gap_tri < 0.3 * gap_raw
    assert triangle_average(np.array([0.0, 4.0, 0.0]))[1] == 2.0 and triangle_average(np.array([1.0]))[0] == 1.0
