"""`model.replay.simulate_run`: a logged run simulated as it was done, and the wrappers that use it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mill_ident.campaign.model import ControllerSpec, Run
from mill_ident.errors import StageError
from mill_ident.model.params import Params
from mill_ident.model.replay import (IDEAL_RIG, MODE_CLOSED_LOOP, MODE_OPEN_LOOP, REST_VELOCITY, initial_bristle,
                                     initial_velocity, is_closed_loop, simulate_run)
from mill_ident.model.simulate import (DEFAULT_PRESLIDING_MM, LoopSettings, simulate_closed_loop, simulate_open_loop,
                                       simulated_friction)
from mill_ident.validate import replay_run
from truths import TRUTH_THESIS

T = 1e-3
TRUTH = TRUTH_THESIS
NO_RIPPLE = TRUTH.with_(ripple=None)
PD = ControllerSpec("pd", kp=100.9, kd=0.749)


def _closed_run(**changes):
    """A PD tracking run logged by the simulator (ideal rig), compensated by TRUTH from t = 0.6 s."""
    t = np.arange(1200) * T
    r = 3.0 * np.sin(2 * math.pi * 1.0 * t)
    loop = simulate_closed_loop(TRUTH, sample_time=T, reference=r, controller_type="pd", kp=PD.kp, kd=PD.kd,
                                compensation=t >= 0.6, compensator=TRUTH, settings=IDEAL_RIG)
    run = Run(file="track.csv", kind="tracking", t=t, u=loop.u, x=loop.x_meas, r=r, controller=PD,
              compensation_from=0.6)
    return dataclasses.replace(run, **changes), loop


# --- open or closed loop, and the compensation source ------------------------------------------

def test_open_loop_run_is_free_run_from_the_estimated_state():
    t = np.arange(1500) * T
    u = 0.6 + 0.3 * np.sin(2 * math.pi * 2.0 * t)
    free = simulate_open_loop(TRUTH, u, T, x0=4.0)
    run = Run(file="ol.csv", kind="rigid", t=t, u=u, x=free.x)
    sim = simulate_run(run, TRUTH)
    assert not is_closed_loop(run) and sim.mode == MODE_OPEN_LOOP and sim.compensation_source == "none"
    assert sim.u_comp is None and sim.x0 == 4.0 and sim.z0 == initial_bristle(TRUTH, sim.v0)
    assert abs(sim.v0) < 0.1  # the first-sample estimate of a start from rest (breakaway) is small
    again = simulate_open_loop(TRUTH, u, sim.sample_time, x0=4.0, v0=sim.v0, z0=sim.z0)
    np.testing.assert_array_equal(sim.x, again.x)
    np.testing.assert_array_equal(sim.x_true, again.x)
    np.testing.assert_array_equal(sim.v, again.v)
    np.testing.assert_array_equal(sim.u, u)
    np.testing.assert_allclose(simulate_run(run, TRUTH, v0=0.0).x, free.x, rtol=0, atol=1e-12)


def test_closed_loop_with_model_feedforward_switched_as_the_run():
    run, loop = _closed_run()
    sim = simulate_run(run, TRUTH, v0=0.0)
    assert is_closed_loop(run) and sim.mode == MODE_CLOSED_LOOP and sim.compensation_source == "model"
    np.testing.assert_allclose(sim.x, loop.x_meas, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.u_comp, loop.u_comp, rtol=0, atol=1e-12)
    assert np.all(sim.u_comp[run.t < 0.6] == 0.0) and np.max(np.abs(sim.u_comp[run.t >= 0.6])) > 0.1


def test_logged_feedforward_is_applied_as_logged():
    run, loop = _closed_run()
    logged = dataclasses.replace(run, u_comp=loop.u_comp)
    # The plant differs from the run's compensator: the logged u_comp, not the plant's model, is applied.
    plant = TRUTH.with_(motor=dataclasses.replace(TRUTH.motor, K=300.0))
    sim = simulate_run(logged, plant)
    assert sim.compensation_source == "logged"
    np.testing.assert_array_equal(sim.u_comp[run.t >= 0.6], loop.u_comp[run.t >= 0.6])
    assert np.all(sim.u_comp[run.t < 0.6] == 0.0)
    # No switch stated in the manifest: the logged column acts on every sample.
    unswitched = dataclasses.replace(logged, compensation_from=None, u_comp=np.full(run.n_samples, 0.05))
    assert np.all(simulate_run(unswitched, plant).u_comp == 0.05)


def test_compensation_off_and_controller_none():
    run, _ = _closed_run(compensation_from=None, compensation=False)
    sim = simulate_run(run, TRUTH)
    assert sim.mode == MODE_CLOSED_LOOP and sim.compensation_source == "none" and np.all(sim.u_comp == 0.0)
    # A controller of type "none" applies the logged u: the run is free-run on it.
    none = dataclasses.replace(run, controller=ControllerSpec("none"))
    assert not is_closed_loop(none) and simulate_run(none, TRUTH).mode == MODE_OPEN_LOOP


def test_rig_encoder_and_dac_of_the_simulated_loop():
    run, _ = _closed_run()
    rig = LoopSettings(encoder_resolution=1e-3, dac_bits=12)
    sim = simulate_run(run, TRUTH, rig=rig)
    counts = sim.x / 1e-3
    assert np.max(np.abs(counts - np.round(counts))) < 1e-9 and np.max(np.abs(sim.x - sim.x_true)) > 1e-4
    levels = sim.u / rig.dac_lsb
    assert np.max(np.abs(levels - np.round(levels))) < 1e-6


def test_replay_run_is_simulate_run():
    run, _ = _closed_run()
    rp = replay_run(run, TRUTH, encoder_resolution=2e-5)
    sim = simulate_run(run, TRUTH, rig=LoopSettings(encoder_resolution=2e-5, dac_bits=0))
    np.testing.assert_array_equal(rp.x_replayed, sim.x)
    np.testing.assert_array_equal(rp.u_replayed, sim.u)
    np.testing.assert_array_equal(rp.u_comp_replayed, sim.u_comp)
    assert (rp.mode, rp.compensation_source, rp.v0, rp.sample_time) == (sim.mode, sim.compensation_source,
                                                                        sim.v0, sim.sample_time)


# --- the initial state ----------------------------------------------------------------------------

def test_initial_velocity_and_bristle_of_a_run_that_starts_sliding():
    """A run logged from steady sliding at 8 mm/s: v0 is recovered from its first sample, and z0 at
    steady sliding makes the replay start without the bristle transient of z0 = 0."""
    v_start = 8.0
    fr = NO_RIPPLE.friction
    u_hold = float(fr.steady_state(v_start, dynamic_asymmetry=True)) + NO_RIPPLE.motor.offset
    t = np.arange(400) * T
    u = np.full(t.size, u_hold)
    z_start = initial_bristle(NO_RIPPLE, v_start)
    g = fr.a0 + fr.a1 * math.exp(-(v_start / fr.v0) ** 2)
    assert z_start == pytest.approx(g / fr.sigma0, rel=1e-15)
    truth = simulate_open_loop(NO_RIPPLE, u, T, x0=1.0, v0=v_start, z0=z_start)
    np.testing.assert_allclose(truth.v, v_start, rtol=0, atol=1e-9)  # steady: it stays at 8 mm/s
    run = Run(file="slide.csv", kind="dynamic", t=t, u=u, x=truth.x)
    assert initial_velocity(run, NO_RIPPLE, T) == pytest.approx(v_start, rel=1e-9)
    sim = simulate_run(run, NO_RIPPLE)
    assert sim.v0 == pytest.approx(v_start, rel=1e-9) and sim.z0 == initial_bristle(NO_RIPPLE, sim.v0)
    assert np.max(np.abs(sim.x - truth.x)) < 1e-9
    relaxed = simulate_run(run, NO_RIPPLE, v0=v_start, z0=0.0)
    assert relaxed.z0 == 0.0 and np.max(np.abs(relaxed.x - truth.x)) > 1e-4


def test_initial_velocity_at_rest_and_under_quantisation():
    t = np.arange(10) * T
    still = Run(file="still.csv", kind="dynamic", t=t, u=np.zeros(10), x=np.zeros(10))
    assert initial_velocity(still, TRUTH, T) == 0.0 and initial_bristle(TRUTH, 0.0) == 0.0
    one_count = dataclasses.replace(still, x=np.r_[0.0, np.full(9, 2e-5)])
    assert initial_velocity(one_count, TRUTH, T, encoder_resolution=2e-5) == 0.0
    # held u0 balancing the friction: the estimate is the first difference, 0.02 mm/s, under REST_VELOCITY
    balanced = dataclasses.replace(one_count, u=np.full(10, float(TRUTH.friction.steady_state(2e-5 / T))))
    assert 2e-5 / T < REST_VELOCITY and initial_velocity(balanced, TRUTH, T) == 0.0
    faster = dataclasses.replace(balanced, x=np.r_[0.0, np.full(9, 1e-4)])
    assert initial_velocity(faster, TRUTH, T) == pytest.approx(0.1 - 342.24 * (
        float(TRUTH.friction.steady_state(2e-5 / T)) - float(TRUTH.friction.steady_state(0.1))) * T / 2, rel=1e-12)
    assert initial_velocity(faster, TRUTH, T, encoder_resolution=1e-4) == 0.0
    # a presliding run logged at 2 ms that creeps 2 counts in its first sample under a near-zero u:
    # at rest (the sliding friction of the correction does not act). It once came out 0.14 mm/s, a
    # slide, so the bootstrap's replicates started sliding and their sigma0 came out 2 % high.
    slow = 2e-3
    creeping = Run(file="presliding.csv", kind="presliding", t=np.arange(10) * slow, u=np.full(10, 3e-4),
                   x=np.r_[0.0, np.full(9, 4e-5)])
    assert 4e-5 / slow < REST_VELOCITY and initial_velocity(creeping, TRUTH, slow, encoder_resolution=2e-5) == 0.0


def test_bristle_of_a_set_without_dynamic_stage_is_the_default_stiff_one():
    static_only = TRUTH.with_(friction=dataclasses.replace(TRUTH.friction, sigma0=None, sigma1=None))
    fr = simulated_friction(static_only)
    assert fr.sigma0 == pytest.approx((fr.a0 + fr.a1) / DEFAULT_PRESLIDING_MM) and fr.sigma1 == 0.0
    assert initial_bristle(static_only, -3.0) == pytest.approx(-float(fr.stribeck(-3.0)) / fr.sigma0, rel=1e-15)
    motor_only = Params(motor=dataclasses.replace(TRUTH.motor, f_c=-0.01, c_v=-0.1))
    fr = simulated_friction(motor_only)
    assert (fr.a0, fr.a1, fr.a2) == (1e-6, 0.0, 0.0)  # clipped: the bristle update divides by g(v)
    assert math.isfinite(initial_bristle(motor_only, 2.0))


# --- refused runs ---------------------------------------------------------------------------------

def test_runs_that_cannot_be_simulated_raise():
    run, _ = _closed_run()
    with pytest.raises(StageError, match="motor"):
        simulate_run(run, Params())
    jitter = run.t + np.where(np.arange(run.n_samples) % 2 == 1, 0.3 * T, 0.0)
    with pytest.raises(StageError, match="uniform"):
        simulate_run(dataclasses.replace(run, t=jitter), TRUTH)
    with pytest.raises(StageError, match="controller type 'bang-bang'"):
        simulate_run(dataclasses.replace(run, controller=ControllerSpec("bang-bang")), TRUTH)
    bad_x = run.x.copy()
    bad_x[7] = np.nan
    with pytest.raises(StageError, match="track.csv: x must be finite; sample 7"):
        simulate_run(dataclasses.replace(run, x=bad_x), TRUTH)
    with pytest.raises(StageError, match="track.csv: r has 1199 samples"):
        simulate_run(dataclasses.replace(run, r=run.r[:-1]), TRUTH)
    with pytest.raises(StageError, match="rig must be a LoopSettings"):
        simulate_run(run, TRUTH, rig={"encoder_resolution": 0.0})
    with pytest.raises(StageError, match="v0 must be a finite number"):
        simulate_run(run, TRUTH, v0=math.inf)
