"""Validation (dissertation 2.6): metrics, the sampled ideal loop, replays of twin campaigns, the CLI."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from scipy import signal

from mill_ident import __version__
from mill_ident.atomic import sha256_file
from mill_ident.campaign import load_campaign
from mill_ident.campaign.model import Campaign, ControllerSpec, Run
from mill_ident.cli import main
from mill_ident.errors import StageError
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.pipeline import FitConfig, fit
from mill_ident.model.params import MotorParams, Params
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop
from mill_ident.schema import read_validation
from mill_ident.twin import truth_path
from mill_ident.validate import (ValidateSettings, analyse_tracking, compare, estimate_oscillation, fit_percent,
                                 ideal_p_loop, replay_run, sampled_loop_poles, validate_campaign, validate_run,
                                 write_validation)

VALIDATED_KINDS = ("rigid", "dynamic", "step", "tracking", "frf")


# --- metrics -------------------------------------------------------------------------------


def test_fit_percent_is_matlab_compare():
    rng = np.random.default_rng(1)
    y = np.sin(np.linspace(0, 6, 500)) + 0.1 * rng.standard_normal(500)
    y_hat = y + 0.05 * rng.standard_normal(500)
    expected = 100 * (1 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - y.mean()))
    m = compare(y, y_hat)
    assert m.fit_percent == pytest.approx(expected, rel=1e-12)
    assert m.nrmse == pytest.approx(1 - expected / 100, rel=1e-12)
    assert m.rmse == pytest.approx(np.sqrt(np.mean((y - y_hat) ** 2)), rel=1e-12)
    assert m.max_error == pytest.approx(np.max(np.abs(y - y_hat)), rel=1e-12)
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)
    assert fit_percent(y, -y + 2 * y.mean()) == pytest.approx(-100.0, abs=1e-9)


def test_compare_degenerate_signals():
    flat = compare(np.ones(10), np.ones(10) + 0.1)
    assert math.isnan(flat.fit_percent) and flat.to_dict("mm")["fit_percent"] is None
    assert flat.to_dict("mm")["rmse_mm"] == pytest.approx(0.1)
    diverged = compare(np.arange(5.0), np.array([0, 1, np.inf, 3, 4.0]))
    assert diverged.fit_percent == -math.inf
    with pytest.raises(StageError):
        compare(np.arange(5.0), np.arange(4.0))


# --- the sampled ideal loop (2.6.1, eq. 39-42) -----------------------------------------------


def _ideal_by_scipy(K, kp, T, r, x0):
    """The same loop the slow way: scipy's ZOH discretisation of K/s², then the P law, sample by sample."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [K]])
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), T, method="zoh")
    state = np.array([x0, 0.0])
    out = np.empty(r.size)
    for k in range(r.size):
        out[k] = state[0]
        state = ad @ state + bd[:, 0] * kp * (r[k] - state[0])
    return out


def test_ideal_loop_is_exact_zoh_and_grows_by_itself():
    K, kp, T = 342.24, 0.5, 1e-3
    t = np.arange(10000) * T
    r = np.where(t >= 0.5, -4.0, 0.0)
    fast = ideal_p_loop(K, kp, T, r, x0=0.0)
    slow = _ideal_by_scipy(K, kp, T, r, 0.0)
    assert np.max(np.abs(fast - slow)) < 1e-9
    poles = sampled_loop_poles(K, kp, T)
    omega = math.sqrt(K * kp)
    # Discrete poles: |z|^2 = 1 + K kp T^2 / 2, so the envelope grows by about pi*omega*T/2 per cycle.
    assert abs(poles.poles[0]) ** 2 == pytest.approx(1 + K * kp * T * T / 2, rel=1e-12)
    assert poles.growth_per_cycle == pytest.approx(math.pi * omega * T / 2, rel=0.02)
    assert poles.growth_per_cycle > 0.02
    assert poles.frequency_hz == pytest.approx(omega / (2 * math.pi), rel=1e-4)
    # The estimator reads the same growth and frequency off the simulated ideal response.
    est = estimate_oscillation(t[500:], fast[500:] + 4.0, hysteresis=0.08)
    assert est.growth_per_cycle == pytest.approx(poles.growth_per_cycle, abs=2e-4)
    assert est.growth_per_cycle_all == pytest.approx(poles.growth_per_cycle, abs=2e-4)
    assert est.frequency_hz == pytest.approx(poles.frequency_hz, rel=1e-5)


@pytest.mark.parametrize("growth,offset", [(-0.2, 0.0), (-0.03, 0.0), (0.0, 0.3), (0.05, 0.3)])
def test_estimate_oscillation_recovers_a_known_envelope(growth, offset):
    f, T = 2.0, 1e-3
    t = np.arange(int(8 / T)) * T
    sigma = math.log1p(growth) * f
    d = 4.0 * np.exp(sigma * t) * np.cos(2 * math.pi * f * t) + offset  # a constant offset cancels
    est = estimate_oscillation(t, d, hysteresis=0.02 * 4.0)
    assert est.frequency_hz == pytest.approx(f, rel=2e-3)
    assert est.growth_per_cycle == pytest.approx(growth, abs=0.01)
    assert not est.died_out


def test_estimate_oscillation_of_a_motion_that_dies():
    T = 1e-3
    t = np.arange(5000) * T
    d = 4.0 * np.exp(-40 * t)  # overdamped: no crossing at all
    est = estimate_oscillation(t, d, hysteresis=0.08, expected_frequency_hz=2.0)
    assert est.died_out and math.isnan(est.frequency_hz)
    assert est.growth_per_cycle < -0.9


def test_tracking_analysis_windows_and_reduction():
    T = 1e-3
    t = np.arange(50000) * T
    r = 5 * np.sin(2 * np.pi * 0.4 * t)
    e = np.where(t < 25, 0.002, 0.0005) * np.sin(2 * np.pi * 0.8 * t)
    e[:100] = 1.0  # a start transient, left out by the settle window
    x = r - e
    tr = analyse_tracking(t, r, x, x, t >= 25.0, settle_s=0.25)
    assert tr.switch_time_s == pytest.approx(25.0)
    assert tr.measured.rms_before_mm == pytest.approx(0.002 / math.sqrt(2), rel=2e-3)
    assert tr.measured.max_after_mm == pytest.approx(0.0005, rel=1e-3)
    assert tr.measured.reduction_rms == pytest.approx(4.0, rel=3e-3)
    assert tr.reduction_ratio == pytest.approx(1.0)
    with pytest.raises(StageError):
        analyse_tracking(t, r, x, x, np.ones(t.size, dtype=bool))


# --- replays of every controller type --------------------------------------------------------

SIMPLE = Params(motor=MotorParams(K=342.24, c_v=0.005, f_c=0.17, offset=0.02))

CONTROLLERS = {
    "p": ControllerSpec("p", kp=0.5),
    "pi": ControllerSpec("pi", kp=3.0, ki=20.0),  # unstable on K/s^2 alone, fine over 1.5 s with friction
    "pd": ControllerSpec("pd", kp=103.8, kd=0.771),
    "pid": ControllerSpec("pid", kp=31.6, ki=631.0, kd=0.526),
    "pv": ControllerSpec("pv", kp=160.18, kv=0.24345),
}


@pytest.mark.parametrize("ctype", sorted(CONTROLLERS))
def test_replay_reproduces_each_controller_type(ctype):
    """A run logged by the simulator itself (ideal rig) is replayed to rounding, whatever the controller."""
    spec = CONTROLLERS[ctype]
    T = 1e-3
    t = np.arange(1500) * T
    r = 2.0 * np.sin(2 * np.pi * 1.0 * t) + np.where(t > 0.3, -1.0, 0.0)
    loop = simulate_closed_loop(SIMPLE, sample_time=T, reference=r, controller_type=ctype, kp=spec.kp,
                                ki=spec.ki, kd=spec.kd, kv=spec.kv, compensation=t >= 0.7, compensator=SIMPLE,
                                settings=LoopSettings(dac_bits=0))
    run = Run(file=f"{ctype}.csv", kind="tracking", t=t, u=loop.u, x=loop.x_meas, r=r, controller=spec,
              compensation_from=0.7)
    rv = validate_run(run, SIMPLE, settings=ValidateSettings(tracking_settle_s=0.05))
    assert rv.replay.mode == "closed_loop" and rv.replay.compensation_source == "model"
    np.testing.assert_allclose(rv.replay.x_replayed, loop.x_meas, atol=1e-9)
    np.testing.assert_allclose(rv.replay.u_replayed, loop.u, atol=1e-9)
    assert rv.fit_signal == "e" and rv.fit_percent > 99.999999
    # The model feedforward is switched by compensation_from, as the run had it.
    assert np.all(rv.replay.u_comp_replayed[t < 0.7] == 0.0)
    assert np.any(rv.replay.u_comp_replayed[t >= 0.7] != 0.0)


def test_open_loop_and_closed_loop_rigid_runs():
    T = 1e-3
    t = np.arange(2000) * T
    u = -(0.7 + 0.3 * np.sin(2 * np.pi * 0.5 * t))
    from mill_ident.model.simulate import simulate_open_loop

    free = simulate_open_loop(SIMPLE, u, T, x0=3.0)
    open_run = Run(file="rigid_ol.csv", kind="rigid", t=t, u=u, x=free.x)
    rv = validate_run(open_run, SIMPLE)
    assert rv.replay.mode == "open_loop" and rv.fit_signal == "x" and rv.u is None and rv.e is None
    assert rv.fit_percent > 99.9999
    r = 50.0 * np.sin(2 * np.pi * 0.5 * t)
    loop = simulate_closed_loop(SIMPLE, sample_time=T, reference=r, controller_type="pv", kp=160.18, kv=0.24345,
                                settings=LoopSettings(dac_bits=0))
    closed_run = Run(file="rigid_cl.csv", kind="rigid", t=t, u=loop.u, x=loop.x_meas, r=r,
                     controller=ControllerSpec("pv", kp=160.18, kv=0.24345))
    rv = validate_run(closed_run, SIMPLE)
    assert rv.replay.mode == "closed_loop" and rv.fit_signal == "e" and rv.replay.compensation_source == "none"
    assert rv.fit_percent > 99.9999 and rv.x.fit_percent > rv.e.fit_percent - 1e-9


def test_step_run_without_ideal_loop_or_step_is_noted():
    T = 1e-3
    t = np.arange(3000) * T
    r = np.where(t >= 0.2, -1.0, 0.0)
    spec = CONTROLLERS["pd"]
    loop = simulate_closed_loop(SIMPLE, sample_time=T, reference=r, controller_type="pd", kp=spec.kp, kd=spec.kd,
                                compensation=np.ones(t.size, bool), compensator=SIMPLE,
                                settings=LoopSettings(dac_bits=0))
    pd_step = Run(file="pd_step.csv", kind="step", t=t, u=loop.u, x=loop.x_meas, r=r, controller=spec,
                  compensation=True)
    rv = validate_run(pd_step, SIMPLE)
    assert rv.step is not None and rv.step.ideal is None and rv.x_ideal is None
    assert rv.step.envelope_ok is None and any("not P" in n for n in rv.notes)
    no_step = Run(file="flat.csv", kind="step", t=t, u=np.zeros(t.size), x=np.zeros(t.size), r=np.zeros(t.size),
                  controller=ControllerSpec("p", kp=0.5), compensation=False)
    rv = validate_run(no_step, SIMPLE)
    assert rv.step is None and any("no oscillation test" in n for n in rv.notes)
    assert rv.to_dict()["step"] is None


def test_bad_runs_are_refused():
    t = np.arange(100) * 1e-3
    step_without_r = Run(file="s.csv", kind="step", t=t, u=np.zeros(100), x=np.zeros(100),
                         controller=ControllerSpec("p", kp=0.5))
    with pytest.raises(StageError, match="reference"):
        validate_run(step_without_r, SIMPLE)
    t_jittery = np.cumsum(np.r_[0.0, 1e-3 * (1 + 0.3 * (-1.0) ** np.arange(99))])
    jittery = Run(file="j.csv", kind="rigid", t=t_jittery, u=np.zeros(100), x=np.zeros(100))
    with pytest.raises(StageError, match="uniform"):
        replay_run(jittery, SIMPLE)
    with pytest.raises(StageError, match="motor"):
        validate_run(dataclasses.replace(jittery, t=t), Params())
    empty = Campaign(root=Path("."), name="e", axis=None, encoder_resolution=None, runs=())
    with pytest.raises(StageError, match="no run"):
        validate_campaign(empty, SIMPLE)


# --- twin campaigns ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def twin(twin_thesis):
    folder, truth = twin_thesis
    campaign = load_campaign(folder)
    wrong_k = truth.with_(motor=dataclasses.replace(truth.motor, K=truth.motor.K * 0.8))
    wrong_a0 = truth.with_(friction=dataclasses.replace(truth.friction, a0=truth.friction.a0 * 2))
    # every stage: ripple, rigid, static, dynamic; the point fit (validation replays parameters, not intervals)
    identified = fit(campaign, FitConfig(seed=0, intervals=IntervalSettings(method="none"))).params
    results = {name: validate_campaign(campaign, p) for name, p in
               (("truth", truth), ("identified", identified), ("K-20%", wrong_k), ("a0x2", wrong_a0))}
    return folder, campaign, truth, results


def _by_kind(result):
    return {r.kind: r for r in result.runs}


def test_the_verdict_holds_the_right_models_and_names_what_the_wrong_ones_miss(twin):
    """The adequacy verdict on the seed-7 twin (docs/adequacy.md; over 20 seeds:
    experiments/adequacy_table.py): its truth and its point fit are adequate; K 20 % low is named by
    the frf run's gain, 25 % (1/0.8 - 1) within 1 %, with the K the data imply within 1 % of the
    truth's; a0 doubled leaves the dynamic run's residual correlated with its command."""
    _, _, truth, results = twin
    assert results["truth"].adequacy.verdict == "adequate", [f.message for f in results["truth"].adequacy.failed]
    assert results["identified"].adequacy.verdict == "adequate"
    wrong_k = results["K-20%"].adequacy
    gain = next(f for f in wrong_k.failed if f.test == "frf.gain")
    sizes = {q.name: q.value for q in gain.quantities}
    assert wrong_k.verdict == "inadequate" and sizes["gain_error"] == pytest.approx(25.0, abs=1.0)
    assert sizes["K_implied"] == pytest.approx(truth.motor.K, rel=0.01)
    assert "the data imply K = " in gain.message
    wrong_a0 = results["a0x2"].adequacy
    assert wrong_a0.verdict == "inadequate"
    assert {(f.test, f.run) for f in wrong_a0.failed} == {("residual_cross_correlation", "dynamic.csv")}


def test_twin_replays_every_validated_run(twin):
    _, campaign, _, results = twin
    truth = results["truth"]
    assert sorted(r.kind for r in truth.runs) == sorted(VALIDATED_KINDS)
    assert {k for _, k, _ in truth.skipped} == {"ripple", "static", "presliding"}
    runs = _by_kind(truth)
    assert runs["step"].replay.compensation_source == "logged"
    assert runs["tracking"].replay.compensation_source == "logged"
    assert runs["rigid"].replay.mode == "open_loop" and runs["dynamic"].replay.mode == "open_loop"
    assert runs["tracking"].fit_signal == "e" and runs["step"].fit_signal == "x"
    assert runs["frf"].fit_signal == "e" and runs["frf"].replay.mode == "closed_loop"
    assert truth.provenance["encoder_resolution_mm"] == campaign.encoder_resolution == 2e-5


@pytest.mark.parametrize("model,floor", [("truth", 98.0), ("identified", 95.0)])
def test_twin_fit_with_good_parameters(twin, model, floor):
    runs = _by_kind(twin[3][model])
    fits = {k: round(r.fit_percent, 3) for k, r in runs.items()}
    print(f"{model}: fit % {fits}")
    for kind, run in runs.items():
        assert run.fit_percent >= floor, (kind, fits)
    assert runs["tracking"].x.fit_percent > 99.9  # x alone is dominated by r: why e is the fit signal


def test_twin_oscillation_test_passes_with_truth(twin):
    step = _by_kind(twin[3]["truth"])["step"].step
    print("truth oscillation:", json.dumps({k: v for k, v in step.to_dict().items() if "ok" in k or "error" in k
                                            or "departure" in k}))
    assert step.ideal_poles.growth_per_cycle > 0.015  # the sampled ideal loop is not undamped
    assert abs(step.frequency_error_percent("measured")) < 1.0
    assert step.envelope_ok is True and step.frequency_ok is True
    assert step.replayed.growth_per_cycle == pytest.approx(step.measured.growth_per_cycle, abs=0.005)


@pytest.mark.parametrize("wrong", ["K-20%", "a0x2"])
def test_twin_wrong_model_scores_worse_and_is_flagged(twin, wrong):
    good, bad = _by_kind(twin[3]["truth"]), _by_kind(twin[3][wrong])
    print(f"{wrong}: fit % " + ", ".join(f"{k} {good[k].fit_percent:.2f} -> {bad[k].fit_percent:.2f}" for k in good))
    for kind in ("step", "rigid", "dynamic"):
        assert bad[kind].fit_percent < good[kind].fit_percent - 10.0, kind
    assert bad["tracking"].fit_percent < good["tracking"].fit_percent - 5.0
    step = bad["step"].step
    assert step.envelope_ok is False
    assert abs(step.envelope_departure("replayed")) > 2 * step.envelope_tolerance_per_cycle
    if wrong == "K-20%":
        assert step.frequency_ok is False
        # sqrt(1/0.8) - 1: the measured oscillation is 11.8 % faster than the model's ideal loop
        assert step.frequency_error_percent("measured") == pytest.approx(11.8, abs=1.0)


def test_twin_tracking_reduction(twin):
    for model in ("truth", "identified"):
        tr = _by_kind(twin[3][model])["tracking"].tracking
        print(f"{model}: reduction measured {tr.measured.reduction_rms:.3f}, replayed {tr.replayed.reduction_rms:.3f}")
        assert tr.measured.reduction_rms > 2.0  # compensation cuts the tracking error
        assert tr.reduction_ratio == pytest.approx(1.0, abs=0.2)
    assert _by_kind(twin[3]["a0x2"])["tracking"].tracking.reduction_ratio < 0.8


def test_write_validation_files(twin, tmp_path):
    _, campaign, truth, results = twin
    result = results["truth"]
    paths = write_validation(result, tmp_path / "out")
    data = json.loads(paths["json"].read_text())
    assert data["provenance"]["tool_version"] == __version__
    assert data["provenance"]["input_hashes"] == campaign.input_hashes()
    assert read_validation(tmp_path / "out").to_dict() == data  # the reader gives back what was written
    entry = {r["kind"]: r for r in data["runs"]}
    for kind in VALIDATED_KINDS:
        row = entry[kind]
        assert {"file", "kind", "fit_percent", "rmse_mm", "nrmse", "max_error_mm", "fit_signal"} <= row.keys()
        assert row["fit_percent"] == pytest.approx(_by_kind(result)[kind].fit_percent)
    assert entry["step"]["step"]["envelope_ok"] is True
    assert entry["tracking"]["tracking"]["measured"]["reduction_rms"] > 2.0
    with h5py.File(paths["h5"], "r") as h5:
        step = h5[entry["step"]["group"]]
        for name in ("t_s", "x_measured_mm", "x_replayed_mm", "u_measured_V", "u_replayed_V", "r_mm", "x_ideal_mm",
                     "u_comp_measured_V", "u_comp_replayed_V"):
            assert step[name].shape == step["t_s"].shape, name
        run = _by_kind(result)["step"]
        np.testing.assert_array_equal(step["x_replayed_mm"][()], run.replay.x_replayed)
        tracking = h5[entry["tracking"]["group"]]
        assert "x_ideal_mm" not in tracking
        replay = _by_kind(result)["tracking"].replay
        np.testing.assert_array_equal(tracking["e_replayed_mm"][()], replay.r - replay.x_replayed)
        np.testing.assert_array_equal(tracking["u_feedback_measured_V"][()], replay.u_measured - replay.u_comp_measured)
        # Fig. 31's numbers: RMS of the feedback part before and after the switch, as the stage wrote them
        control = entry["tracking"]["control"]
        off = replay.t < entry["tracking"]["tracking"]["switch_time_s"]
        feedback = replay.u_replayed - replay.u_comp_replayed
        assert control["signal"] == "u - u_comp"
        assert control["replayed"]["rms_off_V"] == pytest.approx(np.sqrt(np.mean(feedback[off] ** 2)), rel=1e-12)
        assert control["replayed"]["rms_on_V"] == pytest.approx(np.sqrt(np.mean(feedback[~off] ** 2)), rel=1e-12)
        # without compensation the controller supplies friction and ripple: its effort drops once it is on
        assert control["measured"]["rms_on_V"] < 0.5 * control["measured"]["rms_off_V"]
        assert entry["step"]["control"] is None
    assert not list((tmp_path / "out").glob(".*.tmp"))


# --- CLI -------------------------------------------------------------------------------------------


def test_cli_exit_codes_files_and_json(twin, tmp_path):
    folder, _, truth, _ = twin
    params_file = truth_path(folder)
    runner = CliRunner()
    out = tmp_path / "v"
    res = runner.invoke(main, ["validate", str(folder), "--params", str(params_file), "--out", str(out),
                               "--fail-under", "90"])
    assert res.exit_code == 0, res.output
    assert "tracking" in res.output and "envelope_ok True" in res.output
    assert "\nmodel adequacy: adequate\n" in res.output and "FAILED" not in res.output
    assert (out / "validate.json").is_file() and (out / "validate.h5").is_file()
    data = json.loads((out / "validate.json").read_text())
    assert data["provenance"]["params_sha256"] == sha256_file(params_file)

    # --json prints what it writes (the step run alone: the printing is under test, not the replays)
    res = runner.invoke(main, ["validate", str(folder), "--params", str(params_file), "--out", str(out), "--json",
                               "--runs", "step*"])
    assert res.exit_code == 0, res.output
    printed = json.loads(res.stdout)
    assert printed == json.loads((out / "validate.json").read_text())

    wrong = truth.with_(friction=dataclasses.replace(truth.friction, a0=truth.friction.a0 * 2))
    wrong_file = tmp_path / "wrong.json"
    wrong_file.write_text(json.dumps(wrong.to_dict()))
    res = runner.invoke(main, ["validate", str(folder), "--params", str(wrong_file), "--out", str(tmp_path / "w"),
                               "--fail-under", "90"])
    assert res.exit_code == 1, res.output
    assert "fit under 90 %" in res.stderr
    # --strict: an inadequate model exits 1, after writing validate.json, and the finding is printed
    strict = tmp_path / "s"
    res = runner.invoke(main, ["validate", str(folder), "--params", str(wrong_file), "--out", str(strict),
                               "--runs", "dynamic*", "--strict"])
    assert res.exit_code == 1, res.output
    assert "model adequacy: inadequate" in res.stdout and "FAILED residual_cross_correlation dynamic.csv" in res.stdout
    assert "--strict: the model is inadequate (1 failed finding)" in res.stderr
    assert json.loads((strict / "validate.json").read_text())["adequacy"]["verdict"] == "inadequate"
    res = runner.invoke(main, ["validate", str(folder), "--params", str(params_file), "--out", str(strict),
                               "--runs", "dynamic*", "--strict"])
    assert res.exit_code == 0, res.output

    no_motor = tmp_path / "no_motor.json"
    no_motor.write_text(json.dumps({"schema": "mill-ident/params/1", "campaign": "x"}))
    res = runner.invoke(main, ["validate", str(folder), "--params", str(no_motor), "--out", str(tmp_path / "n")])
    assert res.exit_code == 2 and "error:" in res.stderr and "motor" in res.stderr
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    res = runner.invoke(main, ["validate", str(folder), "--params", str(broken), "--out", str(tmp_path / "b")])
    assert res.exit_code == 2 and "error:" in res.stderr


def test_validation_repr_is_one_line_and_summary_reads_per_run():
    """The shipped campaign's step and rigid runs on the golden parameters (issue 27's notebook pass)."""
    from mill_ident.model.params import load_params

    repo = Path(__file__).resolve().parents[1]
    params = load_params(repo / "tests" / "golden" / "thesis-x" / "params.json")
    result = validate_campaign(load_campaign(repo / "datasets" / "thesis-x"), params,
                               settings=ValidateSettings(kinds=("step", "rigid")))
    text = repr(result)
    assert text.startswith("<ValidationResult 'thesis-x': 2 runs (1 rigid, 1 step); min fit ")
    assert text.endswith(" %; 29 skipped>") and len(text) < 200
    lines = result.summary().splitlines()
    assert lines[0] == "validation of 'thesis-x': 2 runs"
    assert lines[2].startswith("  step.csv") and lines[2].endswith("on x; envelope ok, frequency ok")
    assert lines[3].startswith("  skipped 5 runs (kind 'ripple' is not validated): ripple_load0.h5, ")
    assert result.summary_record()["n_runs"] == 2
