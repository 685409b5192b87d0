"""`model.ensemble`: closed-loop ensembles against single closed loops, thread independence, the EKF noise level."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from mill_ident.campaign.model import ControllerSpec, Run
from mill_ident.errors import StageError
from mill_ident.model import reference as ref
from mill_ident.model.ensemble import (
    EnsembleResult,
    closed_loop_ensemble,
    estimate_process_noise,
    process_noise_nll,
)
from mill_ident.model.params import load_params
from mill_ident.model.replay import MODE_CLOSED_LOOP, MODE_OPEN_LOOP, simulate_run
from mill_ident.model.simulate import LoopSettings, plant_arrays, simulate_closed_loop, simulate_open_loop
from mill_ident.twin.rig import pid_gains
from conftest import REPO
from truths import TRUTH_THESIS

T = 1e-3
RIG = LoopSettings(encoder_resolution=2e-5, dac_bits=16)
PARAMETERS = ("sigma0", "sigma1", "a3")
#: The presliding run's PID (triple pole at 150 rad/s on the thesis axis' K).
PID = pid_gains(TRUTH_THESIS.motor.K, 150.0)
X0_MM = 3.7


def _presliding_reference(amplitudes_mm=(0.001, 0.005, 0.02), hold_s=0.2, cycles=2, frequency_hz=2.0):
    """A short presliding protocol about X0_MM: holds and whole-cycle sine bursts (model.md)."""
    hold = int(round(hold_s / T))
    burst = int(round(cycles / frequency_hz / T))
    phase = 2 * math.pi * frequency_hz * np.arange(burst) * T
    parts = [np.zeros(hold)]
    for amplitude in amplitudes_mm:
        parts += [amplitude * np.sin(phase), np.zeros(hold)]
    return X0_MM + np.concatenate(parts)


def _ensemble(positions, noise, noise_std, controller="pid", gains=PID, r=None, rig=RIG, plant=None):
    r = _presliding_reference() if r is None else r
    return closed_loop_ensemble(plant_arrays(TRUTH_THESIS) if plant is None else plant, sample_time_s=T,
                                reference_mm=r, controller_type=controller, positions=positions,
                                parameters=PARAMETERS, noise=noise, noise_std_V=noise_std, rig=rig, x0_mm=X0_MM,
                                **gains)


POSITIONS = np.array([[120.0, 0.6, 0.0066], [60.0, 0.2, 0.0], [300.0, 1.5, 0.02], [900.0, 0.05, 0.01],
                      [25.0, 3.0, 0.001]])


# --- members are single closed loops ------------------------------------------------------------

@pytest.mark.parametrize("controller,gains", [("pid", PID), ("pd", {"kp": 100.9, "kd": 0.749}),
                                              ("pv", {"kp": 160.18, "kv": 0.24345}), ("pi", {"kp": 20.0, "ki": 200.0}),
                                              ("p", {"kp": 50.0})])
def test_every_member_is_the_closed_loop_of_its_plant_and_noise(controller, gains):
    r = _presliding_reference()
    noise = np.random.default_rng(3).standard_normal((3, r.size))
    result = _ensemble(POSITIONS, noise, 0.004, controller=controller, gains=gains, r=r)
    assert isinstance(result, EnsembleResult)
    assert result.u_V.shape == result.x_measured_mm.shape == (5, 3, r.size)
    pa = plant_arrays(TRUTH_THESIS)
    for p in range(POSITIONS.shape[0]):
        plant = pa.with_values(dict(zip(PARAMETERS, POSITIONS[p])))
        for m in range(noise.shape[0]):
            one = simulate_closed_loop(plant, sample_time=T, reference=r, controller_type=controller, settings=RIG,
                                       x0=X0_MM, disturbance=0.004 * noise[m], **gains)
            np.testing.assert_array_equal(result.u_V[p, m], one.u)
            np.testing.assert_array_equal(result.x_measured_mm[p, m], one.x_meas)
    # the members and the particles differ: the noise and the positions act
    assert np.max(np.abs(result.u_V[0, 0] - result.u_V[0, 1])) > 1e-3
    assert np.max(np.abs(result.u_V[0, 0] - result.u_V[1, 0])) > 1e-3


def test_member_matches_the_plain_python_closed_loop():
    r = _presliding_reference(amplitudes_mm=(0.002, 0.02), hold_s=0.1, cycles=1)
    noise = np.random.default_rng(4).standard_normal((2, r.size))
    result = _ensemble(POSITIONS[1:3], noise, 0.002, r=r)
    pa = plant_arrays(TRUTH_THESIS).with_values(dict(zip(PARAMETERS, POSITIONS[2])))
    plant = ref.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)
    out = ref.closed_loop(plant, sample_time=T, substeps=RIG.substeps, reference=r, controller="pid",
                          encoder_resolution=RIG.encoder_resolution, dac_lsb=RIG.dac_lsb, disturbance=0.002 * noise[1],
                          x0=X0_MM, **PID)
    np.testing.assert_allclose(result.u_V[1, 1], out["u"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.x_measured_mm[1, 1], out["x_meas"], rtol=0, atol=1e-12)


def test_without_noise_the_members_agree_and_follow_the_bursts():
    r = _presliding_reference()
    noise = np.random.default_rng(5).standard_normal((4, r.size))
    result = _ensemble(POSITIONS[:1], noise, 0.0, r=r)
    for m in range(1, 4):
        np.testing.assert_array_equal(result.u_V[0, m], result.u_V[0, 0])
    counts = result.x_measured_mm / RIG.encoder_resolution
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6  # the encoder quantises
    # x follows the 20 µm burst within a few counts (the loop is stiff against sigma0)
    last = slice(r.size - 200 - 1000, r.size - 200)
    assert np.ptp(result.x_measured_mm[0, 0, last]) == pytest.approx(np.ptp(r[last]), rel=0.1)


def test_bad_arguments_raise_stage_error():
    r = _presliding_reference()
    noise = np.zeros((2, r.size))
    with pytest.raises(StageError, match="controller type 'none'"):
        _ensemble(POSITIONS, noise, 0.0, controller="none", gains={}, r=r)
    with pytest.raises(StageError, match="controller type 'lqr'"):
        _ensemble(POSITIONS, noise, 0.0, controller="lqr", gains={}, r=r)
    with pytest.raises(StageError, match="positions must have shape"):
        _ensemble(POSITIONS[:, :2], noise, 0.0, r=r)
    with pytest.raises(StageError, match="noise must have shape"):
        _ensemble(POSITIONS, noise[:, :-1], 0.0, r=r)
    with pytest.raises(StageError, match="positions must be finite"):
        _ensemble(np.array([[np.nan, 0.6, 0.0]]), noise, 0.0, r=r)
    with pytest.raises(StageError, match="noise_std_V must be >= 0"):
        _ensemble(POSITIONS, noise, -0.001, r=r)
    with pytest.raises(StageError, match="unknown plant parameter"):
        closed_loop_ensemble(plant_arrays(TRUTH_THESIS), sample_time_s=T, reference_mm=r, controller_type="pid",
                             positions=POSITIONS[:, :1], parameters=("sigma9",), noise=noise, noise_std_V=0.0,
                             rig=RIG, x0_mm=X0_MM, **PID)


_ENSEMBLE_SCRIPT = textwrap.dedent("""
    import hashlib, json, numba, numpy as np
    from mill_ident.model.ensemble import closed_loop_ensemble
    from mill_ident.model.params import Params
    from mill_ident.model.simulate import LoopSettings, plant_arrays
    params = Params.from_dict(json.loads({params!r}))
    r = np.array({r!r})
    noise = np.random.default_rng(11).standard_normal((3, r.size))
    pos = np.array({positions!r})
    res = closed_loop_ensemble(plant_arrays(params), sample_time_s=1e-3, reference_mm=r, controller_type="pid",
                               positions=pos, parameters=("sigma0", "sigma1", "a3"), noise=noise, noise_std_V=0.003,
                               rig=LoopSettings(encoder_resolution=2e-5, dac_bits=16), x0_mm={x0!r}, **{gains!r})
    digest = hashlib.sha256(res.u_V.tobytes() + res.x_measured_mm.tobytes()).hexdigest()
    print(json.dumps({{"threads": numba.get_num_threads(), "digest": digest,
                      "spread": float(np.ptp(res.u_V[:, :, -1]))}}))
""")


def test_ensemble_identical_with_one_and_two_threads():
    r = _presliding_reference(amplitudes_mm=(0.002, 0.02), hold_s=0.1, cycles=1)
    script = _ENSEMBLE_SCRIPT.format(params=json.dumps(TRUTH_THESIS.to_dict()), r=r.tolist(),
                                     positions=POSITIONS.tolist(), x0=X0_MM, gains=PID)
    answers = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                              timeout=300, check=False)
        assert done.returncode == 0, done.stderr
        answers.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert [a["threads"] for a in answers] == [1, 2]
    assert answers[0]["digest"] == answers[1]["digest"]
    assert answers[0]["spread"] > 1e-3  # the 15 pairs differ


# --- the process-noise level (EKF) --------------------------------------------------------------

def _logged_presliding(truth, noise_std_V, seed, drift_end_V=0.0):
    """A presliding run as the twin logs it (model.md protocol, PID at 150 rad/s, encoder 20 nm, 16-bit DAC),
    under white process noise and, optionally, a random-walk drift reaching ``drift_end_V`` (std) at the end."""
    from mill_ident.twin.config import TwinConfig
    from mill_ident.twin.experiments import presliding_reference

    offsets, _ = presliding_reference(TwinConfig())
    rng = np.random.default_rng(seed)
    n = offsets.size
    d = noise_std_V * rng.standard_normal(n)
    if drift_end_V > 0:
        d += np.cumsum(rng.standard_normal(n)) * drift_end_V / math.sqrt(n)
    run = simulate_closed_loop(truth, sample_time=T, reference=X0_MM + offsets, controller_type="pid", settings=RIG,
                               x0=X0_MM, disturbance=d, **pid_gains(truth.motor.K, 150.0))
    return run.u, run.x_meas


def test_ekf_kernel_matches_the_plain_python_filter():
    pa = plant_arrays(TRUTH_THESIS)
    plant = ref.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)
    r = _presliding_reference(amplitudes_mm=(0.002, 0.02), hold_s=0.1, cycles=1)
    d = 0.003 * np.random.default_rng(8).standard_normal(r.size)
    run = simulate_closed_loop(TRUTH_THESIS, sample_time=T, reference=r, controller_type="pid", settings=RIG,
                               x0=X0_MM, disturbance=d, **PID)
    nll = process_noise_nll(pa, sample_time_s=T, u_V=run.u, x_measured_mm=run.x_meas, noise_std_V=0.003,
                            drift_std_V=5e-5, encoder_resolution_mm=RIG.encoder_resolution, x0_mm=X0_MM)
    nll_ref, innovations = ref.ekf_nll(plant, run.u, run.x_meas, T, RIG.substeps, noise_std=0.003, drift_std=5e-5,
                                       measurement_variance=RIG.encoder_resolution ** 2 / 12, x0=X0_MM)
    assert nll == pytest.approx(nll_ref, rel=1e-9)
    assert np.std(innovations) == pytest.approx(1.0, abs=0.3)  # a filter that fits: unit innovations


def test_process_noise_estimate_within_15_percent_on_a_twin_presliding_run():
    truth = load_params(REPO / "datasets" / "thesis-x.truth.json")
    u, x_measured = _logged_presliding(truth, 0.002, seed=1)
    pa = plant_arrays(truth)
    kw = dict(sample_time_s=T, u_V=u, x_measured_mm=x_measured, encoder_resolution_mm=RIG.encoder_resolution,
              x0_mm=float(x_measured[0]))
    est = estimate_process_noise(pa, **kw)
    assert est.noise_std_V == pytest.approx(0.002, rel=0.15)
    assert 0 < est.drift_std_V <= 1e-3
    assert est.nll == pytest.approx(process_noise_nll(pa, noise_std_V=est.noise_std_V, drift_std_V=est.drift_std_V,
                                                      **kw), rel=1e-12)
    for factor in (0.5, 2.0):  # the maximum is a maximum
        assert process_noise_nll(pa, noise_std_V=factor * est.noise_std_V, drift_std_V=est.drift_std_V,
                                 **kw) > est.nll + 10


def test_process_noise_estimate_with_drift_needs_the_drift_estimated():
    """5x noise and a drift of 0.01 V: the joint estimate holds the white level, a fixed tight drift inflates it."""
    truth = load_params(REPO / "datasets" / "thesis-x.truth.json")
    u, x_measured = _logged_presliding(truth, 0.01, seed=2, drift_end_V=0.01)
    kw = dict(sample_time_s=T, u_V=u, x_measured_mm=x_measured, encoder_resolution_mm=RIG.encoder_resolution,
              x0_mm=float(x_measured[0]))
    assert estimate_process_noise(truth, **kw).noise_std_V == pytest.approx(0.01, rel=0.15)
    fixed = estimate_process_noise(truth, drift_std_V=3e-5, **kw)
    assert fixed.drift_std_V == 3e-5
    assert fixed.noise_std_V > 0.015


def test_process_noise_bad_arguments_raise_stage_error():
    u = np.zeros(100)
    kw = dict(sample_time_s=T, u_V=u, x_measured_mm=np.zeros(100), encoder_resolution_mm=2e-5, x0_mm=0.0)
    with pytest.raises(StageError, match="x_measured_mm has 99 samples"):
        process_noise_nll(TRUTH_THESIS, **dict(kw, x_measured_mm=np.zeros(99)), noise_std_V=0.002, drift_std_V=0.0)
    with pytest.raises(StageError, match="noise_std_V and drift_std_V must be >= 0"):
        process_noise_nll(TRUTH_THESIS, **kw, noise_std_V=-0.002, drift_std_V=0.0)
    with pytest.raises(StageError, match="encoder_resolution_mm must be >= 0"):
        process_noise_nll(TRUTH_THESIS, **dict(kw, encoder_resolution_mm=-1.0), noise_std_V=0.002, drift_std_V=0.0)
    with pytest.raises(StageError, match="drift_std_V must be >= 0"):
        estimate_process_noise(TRUTH_THESIS, **kw, drift_std_V=-1.0)
    with pytest.raises(StageError, match="u_V must be finite"):
        estimate_process_noise(TRUTH_THESIS, **dict(kw, u_V=np.full(100, np.nan)))


# --- simulate_run as the run was done, with noise -----------------------------------------------

def _presliding_run():
    r = _presliding_reference(amplitudes_mm=(0.002, 0.02), hold_s=0.1, cycles=1)
    t = np.arange(r.size) * T
    logged = simulate_closed_loop(TRUTH_THESIS, sample_time=T, reference=r, controller_type="pid", settings=RIG,
                                  x0=X0_MM, disturbance=0.002 * np.random.default_rng(9).standard_normal(r.size),
                                  **PID)
    return Run(file="presliding.h5", kind="presliding", t=t, u=logged.u, x=logged.x_meas, r=r,
               controller=ControllerSpec("pid", **PID), compensation=False)


def test_simulate_run_with_process_and_measurement_noise_in_closed_loop():
    run = _presliding_run()
    rng = np.random.default_rng(10)
    d = 0.002 * rng.standard_normal(run.n_samples)
    e = 1e-5 * rng.standard_normal(run.n_samples)
    sim = simulate_run(run, TRUTH_THESIS, rig=RIG, v0=0.0, z0=0.0, process_noise_V=d, measurement_noise_mm=e)
    assert sim.mode == MODE_CLOSED_LOOP
    loop = simulate_closed_loop(TRUTH_THESIS, sample_time=T, reference=run.r, controller_type="pid", settings=RIG,
                                x0=float(run.x[0]), disturbance=d, measurement_noise=e, **PID)
    np.testing.assert_array_equal(sim.u, loop.u)
    np.testing.assert_array_equal(sim.x, loop.x_meas)
    # the ensemble member of the same noise is the same run (measurement noise aside)
    member = closed_loop_ensemble(TRUTH_THESIS, sample_time_s=T, reference_mm=run.r, controller_type="pid",
                                  positions=np.array([[120.0, 0.6, 0.0066]]), parameters=PARAMETERS,
                                  noise=(d / 0.002)[None, :], noise_std_V=0.002, rig=RIG, x0_mm=float(run.x[0]),
                                  **PID)
    only_d = simulate_run(run, TRUTH_THESIS, rig=RIG, v0=0.0, z0=0.0, process_noise_V=0.002 * (d / 0.002))
    np.testing.assert_array_equal(member.u_V[0, 0], only_d.u)
    # without noise arguments: the noise-free run as before
    quiet = simulate_run(run, TRUTH_THESIS, rig=RIG)
    before = simulate_closed_loop(TRUTH_THESIS, sample_time=T, reference=run.r, controller_type="pid", settings=RIG,
                                  x0=float(run.x[0]), v0=quiet.v0, z0=quiet.z0, **PID)
    np.testing.assert_array_equal(quiet.u, before.u)
    assert np.max(np.abs(sim.u - quiet.u)) > 0.01


def test_simulate_run_with_noise_in_open_loop():
    t = np.arange(1500) * T
    u = 0.6 + 0.3 * np.sin(2 * math.pi * 2.0 * t)
    run = Run(file="dynamic.csv", kind="dynamic", t=t, u=u, x=simulate_open_loop(TRUTH_THESIS, u, T, x0=4.0).x)
    d = 0.002 * np.random.default_rng(12).standard_normal(t.size)
    sim = simulate_run(run, TRUTH_THESIS, rig=RIG, v0=0.0, z0=0.0, process_noise_V=d)
    assert sim.mode == MODE_OPEN_LOOP
    free = simulate_open_loop(TRUTH_THESIS, u, sim.sample_time, x0=4.0, disturbance=d)
    np.testing.assert_array_equal(sim.x_true, free.x)
    np.testing.assert_array_equal(sim.x, free.x)  # no measurement noise: the true position, as before
    assert np.max(np.abs(free.x - simulate_open_loop(TRUTH_THESIS, u, T, x0=4.0).x)) > 1e-4
    e = 1e-5 * np.random.default_rng(13).standard_normal(t.size)
    read = simulate_run(run, TRUTH_THESIS, rig=RIG, v0=0.0, z0=0.0, process_noise_V=d, measurement_noise_mm=e)
    np.testing.assert_array_equal(read.x_true, free.x)
    np.testing.assert_array_equal(read.x, np.floor((free.x + e) / 2e-5 + 0.5) * 2e-5)
    with pytest.raises(StageError, match="dynamic.csv: process_noise_V has 10 samples"):
        simulate_run(run, TRUTH_THESIS, process_noise_V=np.zeros(10))
    with pytest.raises(StageError, match="measurement_noise_mm must be finite"):
        simulate_run(run, TRUTH_THESIS, measurement_noise_mm=np.full(t.size, np.inf))
