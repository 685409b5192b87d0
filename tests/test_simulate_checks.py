"""The public simulation wrappers: saturation in one place, swarm costs, and bad arguments that raise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mill_ident.errors import StageError
from mill_ident.model import reference as ref
from mill_ident.model.friction import steady_state_friction
from mill_ident.model.params import FrictionParams, Params
from mill_ident.model.simulate import (LoopSettings, PlantArrays, plant_arrays, simulate_closed_loop,
                                       simulate_open_loop)
from mill_ident.model.swarm import PLANT_NAMES, open_loop_costs, open_loop_sse
from mill_ident.units import SUBSTEPS_DEFAULT, U_SATURATION_V
from truths import TRUTH_THESIS

T = 1e-3
TRUTH = TRUTH_THESIS
N = 600
U = 0.4 * np.sin(2 * math.pi * 2.0 * np.arange(N) * T)


def _reference_plant(pa: PlantArrays) -> ref.Plant:
    return ref.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)


# --- saturation ------------------------------------------------------------------------------------

def test_saturation_limit_is_an_argument_with_one_default():
    pa = plant_arrays(TRUTH)
    u = np.r_[np.full(200, 7.0), np.full(200, -12.0), np.full(200, 3.0)]
    default = simulate_open_loop(TRUTH, u, T).x
    np.testing.assert_array_equal(default, simulate_open_loop(TRUTH, u, T, u_saturation=U_SATURATION_V).x)
    low = simulate_open_loop(TRUTH, u, T, u_saturation=5.0).x
    x_ref, _ = ref.open_loop(_reference_plant(pa), u, T, SUBSTEPS_DEFAULT, u_saturation=5.0)
    np.testing.assert_allclose(low, x_ref, rtol=0, atol=1e-10)
    assert np.max(np.abs(low - default)) > 1.0  # the limit acts (7 V and -12 V are cut to +-5 V)
    assert LoopSettings().u_saturation == U_SATURATION_V
    assert LoopSettings(dac_bits=16).dac_lsb == 2 * U_SATURATION_V / 2 ** 16


# --- the swarm's cost ------------------------------------------------------------------------------

def test_open_loop_costs_are_the_single_run_costs():
    pa = plant_arrays(TRUTH)
    x_meas = simulate_open_loop(TRUTH, U + 0.02, T, x0=1.0).x
    rng = np.random.default_rng(4)
    positions = np.column_stack([10 ** rng.uniform(1, 3, 12), rng.uniform(0, 2, 12)])
    costs = open_loop_costs(pa, U, x_meas, T, positions, parameters=("sigma0", "sigma1"), x0=1.0)
    for p, (sigma0, sigma1) in enumerate(positions):
        particle = pa.with_values({"sigma0": sigma0, "sigma1": sigma1})
        single = open_loop_sse(particle, U, x_meas, T, x0=1.0)
        x = simulate_open_loop(particle, U, T, x0=1.0).x
        assert costs[p] == pytest.approx(single, rel=1e-9)
        assert single == pytest.approx(float(np.sum((x - x_meas) ** 2)), rel=1e-12)
    # a particle with a non-finite value costs +inf instead of raising
    bad = open_loop_costs(pa, U, x_meas, T, np.array([[np.nan, 0.5], [100.0, 0.5]]), parameters=("sigma0", "sigma1"))
    assert bad[0] == np.inf and math.isfinite(bad[1])


def test_plant_arrays_by_name():
    pa = plant_arrays(TRUTH)
    assert PlantArrays.names == PLANT_NAMES
    assert pa.value("K") == TRUTH.motor.K and pa.value("a3") == TRUTH.friction.a3_dyn
    changed = pa.with_values({"sigma0": 55.0, "K": 100.0})
    assert (changed.value("sigma0"), changed.value("K"), pa.value("sigma0")) == (55.0, 100.0, 120.0)
    with pytest.raises(StageError, match="unknown plant parameter"):
        pa.with_values({"mass": 1.0})
    with pytest.raises(StageError, match="sigma0 must be a finite number"):
        pa.with_values({"sigma0": math.nan})


def test_steady_state_friction_on_arrays_is_friction_params_steady_state():
    rows = np.array([[0.16, 0.19, 2.0, 0.005, 0.0066], [0.3, 0.0, 1.0, 0.01, 0.02]])
    v = np.array([-20.0, -1.0, -0.01, 0.0, 0.3, 4.0])
    swarm = steady_state_friction(*(rows[:, i:i + 1] for i in range(5)), v, 0.05)
    for row, got in zip(rows, swarm):
        np.testing.assert_array_equal(got, FrictionParams(*row).steady_state(v))
    assert swarm[1, 3] == 0.0 and swarm[1, 0] == pytest.approx(-0.3 - 0.2 - 0.02)


# --- bad arguments raise ---------------------------------------------------------------------------

@pytest.mark.parametrize("changes, name", [
    ({"substeps": 0}, "substeps"), ({"substeps": 1.5}, "substeps"), ({"dac_bits": -1}, "dac_bits"),
    ({"encoder_resolution": -1e-3}, "encoder_resolution"), ({"encoder_resolution": math.nan}, "encoder_resolution"),
    ({"u_saturation": 0.0}, "u_saturation"), ({"u_saturation": math.inf}, "u_saturation"),
])
def test_loop_settings_are_checked_when_built(changes, name):
    with pytest.raises(StageError, match=f"LoopSettings.{name}"):
        LoopSettings(**changes)


CLOSED = dict(sample_time=T, reference=np.zeros(N), controller_type="p", kp=0.5)


@pytest.mark.parametrize("changes, message", [
    ({"sample_time": 0.0}, "sample_time must be > 0"),
    ({"sample_time": -1e-3}, "sample_time must be > 0"),
    ({"sample_time": math.nan}, "sample_time must be a finite number"),
    ({"reference": np.zeros(0)}, "reference must be a non-empty 1-D array"),
    ({"reference": np.zeros((2, 3))}, "reference must be a non-empty 1-D array"),
    ({"reference": np.r_[np.zeros(N - 1), np.inf]}, f"reference must be finite; sample {N - 1}"),
    ({"u_open": np.zeros(N - 1)}, f"u_open has {N - 1} samples where {N} were expected"),
    ({"disturbance": np.full(N, np.nan)}, "disturbance must be finite"),
    ({"measurement_noise": np.zeros(N + 1)}, "measurement_noise has"),
    ({"compensation": np.ones(N - 2, bool), "compensator": TRUTH}, "compensation has shape"),
    ({"compensator": TRUTH}, "needs compensation"),
    ({"compensation": np.ones(N, bool), "compensator": TRUTH, "u_comp_given": np.zeros(N)}, "not both"),
    ({"kp": math.inf}, "kp must be a finite number"),
    ({"x0": math.nan}, "x0 must be a finite number"),
    ({"controller_type": "fuzzy"}, "unknown controller type 'fuzzy'"),
    ({"settings": {"substeps": 2}}, "settings must be a LoopSettings"),
])
def test_closed_loop_refuses_bad_arguments(changes, message):
    with pytest.raises(StageError, match=message):
        simulate_closed_loop(TRUTH, **{**CLOSED, **changes})


@pytest.mark.parametrize("changes, message", [
    ({"sample_time": 0.0}, "sample_time must be > 0"),
    ({"u": np.r_[U[:-1], np.nan]}, "u must be finite"),
    ({"u": np.zeros(0)}, "u must be a non-empty 1-D array"),
    ({"substeps": 0}, "substeps must be an integer >= 1"),
    ({"disturbance": np.zeros(N - 1)}, "disturbance has"),
    ({"v0": math.inf}, "v0 must be a finite number"),
    ({"u_saturation": -1.0}, "u_saturation must be > 0"),
])
def test_open_loop_refuses_bad_arguments(changes, message):
    args = {"u": U, "sample_time": T, **changes}
    with pytest.raises(StageError, match=message):
        simulate_open_loop(TRUTH, args.pop("u"), args.pop("sample_time"), **args)


def test_swarm_cost_refuses_bad_arguments():
    pa = plant_arrays(TRUTH)
    x = np.zeros(N)
    positions = np.ones((3, 2))
    with pytest.raises(StageError, match=r"positions must have shape \(m, 2\)"):
        open_loop_costs(pa, U, x, T, np.ones((3, 3)), parameters=("sigma0", "sigma1"))
    with pytest.raises(StageError, match="unknown plant parameter"):
        open_loop_costs(pa, U, x, T, positions, parameters=("sigma0", "stiffness"))
    with pytest.raises(StageError, match=f"x_measured has {N - 1} samples"):
        open_loop_costs(pa, U, x[:-1], T, positions, parameters=("sigma0", "sigma1"))
    with pytest.raises(StageError, match="sample_time must be > 0"):
        open_loop_sse(pa, U, x, 0.0)


def test_parameters_that_cannot_be_simulated_raise():
    with pytest.raises(StageError, match="motor constant K"):
        simulate_open_loop(Params(), U, T)
    bad = TRUTH.with_(friction=FrictionParams(a0=0.1, a1=0.1, v0=2.0, a2=math.inf, a3=0.0))
    with pytest.raises(StageError, match="plant parameter a2 must be a finite number"):
        plant_arrays(bad)
