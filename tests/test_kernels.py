"""The simulation kernels against their plain-Python twins (style habit 5), accuracy, determinism."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from mill_ident.model import _open_loop_kernels as olk
from mill_ident.model import _plant_kernels as pk
from mill_ident.model import _swarm_kernels as swk
from mill_ident.model import reference as ref
from mill_ident.model.simulate import (
    LoopSettings,
    compensator_arrays,
    plant_arrays,
    simulate_closed_loop,
    simulate_open_loop,
)
from mill_ident.units import SUBSTEPS_DEFAULT, SUBSTEPS_REFERENCE, U_SATURATION_V
from truths import TRUTH_THESIS

T = 1e-3

#: The dissertation's axis (model.md table).
TRUTH = TRUTH_THESIS
#: The default campaign's dynamic excitation: 1.1 (a0 + a1) sin(2 pi 2 Hz t).
DYNAMIC_AMPLITUDE_V = 1.1 * (0.16 + 0.19)
DYNAMIC_FREQUENCY_HZ = 2.0


def _plant(params=TRUTH):
    pa = plant_arrays(params)
    return pa, ref.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)


def _dynamic_u(n, amplitude=DYNAMIC_AMPLITUDE_V):
    return amplitude * np.sin(2 * math.pi * DYNAMIC_FREQUENCY_HZ * np.arange(n) * T)


def _kernel_open_loop(pa, u, substeps, x0=0.0, v0=0.0, z0=0.0, dist=None):
    n = u.size
    x, v = np.empty(n), np.empty(n)
    dist = np.zeros(n) if dist is None else dist
    olk._open_loop(u, T, substeps, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, x0, v0, z0, U_SATURATION_V, dist, x, v)
    return x, v


# --- kernels vs the reference -------------------------------------------------------------------

def test_ripple_affine_matches_direct_sum_and_slope():
    pa, plant = _plant()
    w = 2 * math.pi / pa.value("period")
    cq, sq = np.cos(pa.hq), np.sin(pa.hq)
    for x in (-40.0, -3.3, 0.0, 7.77, 123.4):
        for u in (-1.0, 0.0, 0.45):
            fr0, fr1 = pk._ripple_affine(x, u, w, pa.orders, pa.ha, pa.hb, cq, sq)
            assert fr0 == pytest.approx(plant.ripple(x, u), abs=1e-14)
            assert fr0 == pytest.approx(float(TRUTH.ripple.force(x, u)), abs=1e-14)
            assert fr1 == pytest.approx(plant.ripple_slope(x, u), abs=1e-13)


def test_ripple_affine_handles_unsorted_orders_and_no_harmonics():
    orders = np.array([6.0, 1.0, 3.0])
    ha, hb, hq = np.array([0.01, 0.0, 0.02]), np.array([0.001, 0.1, 0.03]), np.array([4.3, 2.9, 0.4])
    plant = ref.Plant.from_arrays(np.ones(pk.N_PLANT) * 31.93, orders, ha, hb, hq)
    fr0, fr1 = pk._ripple_affine(5.5, 0.3, 2 * math.pi / 31.93, orders, ha, hb, np.cos(hq), np.sin(hq))
    assert fr0 == pytest.approx(plant.ripple(5.5, 0.3), abs=1e-14)
    assert fr1 == pytest.approx(plant.ripple_slope(5.5, 0.3), abs=1e-13)
    empty = np.zeros(0)
    assert pk._ripple_affine(5.5, 0.3, 1.0, empty, empty, empty, empty, empty) == (0.0, 0.0)


@pytest.mark.parametrize("substeps", [1, 2, 3])
def test_open_loop_matches_reference(substeps):
    pa, plant = _plant()
    rng = np.random.default_rng(11)
    n = 2500
    u = _dynamic_u(n) + 0.05 * np.sin(2 * math.pi * 0.7 * np.arange(n) * T)
    dist = 0.002 * rng.standard_normal(n)
    x, v = _kernel_open_loop(pa, u, substeps, x0=3.0, v0=0.4, z0=1e-3, dist=dist)
    xr, vr = ref.open_loop(plant, u, T, substeps, x0=3.0, v0=0.4, z0=1e-3, disturbance=dist)
    assert np.ptp(x) > 0.3 and np.mean(np.abs(v) < 0.1) > 0.1  # it sticks and slips
    np.testing.assert_allclose(x, xr, rtol=0, atol=1e-10)
    np.testing.assert_allclose(v, vr, rtol=0, atol=1e-8)


def test_open_loop_matches_reference_at_the_search_box_corners():
    n = 1500
    u = _dynamic_u(n)
    for sigma0, sigma1, a3 in [(2000.0, 0.0, 0.0), (2000.0, 5.0, 0.35), (1.0, 5.0, 0.35), (1.0, 0.0, 0.0)]:
        fr = dataclasses.replace(TRUTH.friction, sigma0=sigma0, sigma1=sigma1, a3_dyn=a3)
        pa, plant = _plant(TRUTH.with_(friction=fr))
        x, v = _kernel_open_loop(pa, u, SUBSTEPS_DEFAULT)
        xr, vr = ref.open_loop(plant, u, T, SUBSTEPS_DEFAULT)
        np.testing.assert_allclose(x, xr, rtol=0, atol=1e-10)
        np.testing.assert_allclose(v, vr, rtol=0, atol=1e-8)


def test_open_loop_sse_matches_reference():
    pa, plant = _plant()
    n = 1500
    u = _dynamic_u(n)
    x_meas = np.round(_kernel_open_loop(pa, u + 0.01, 4)[0] / 2e-5) * 2e-5
    sse = olk._open_loop_sse(u, x_meas, T, 2, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0, U_SATURATION_V)
    assert sse > 0
    assert sse == pytest.approx(ref.open_loop_sse(plant, u, x_meas, T, 2), rel=1e-9)


CONTROLLERS = {
    "none": {},
    "p": {"kp": 0.5},
    "pi": {"kp": 20.0, "ki": 200.0},
    "pd": {"kp": 100.9, "kd": 0.749},
    "pid": {"kp": 30.67, "ki": 613.4, "kd": 0.511},
    "pv": {"kp": 160.18, "kv": 0.24345},
}


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_closed_loop_matches_reference_for_every_controller(controller):
    _, plant = _plant()
    n = 1500
    t = np.arange(n) * T
    r = 2.0 + 1.5 * np.sin(2 * math.pi * 0.8 * t)
    u_open = 0.4 * np.sin(2 * math.pi * 1.5 * t) if controller == "none" else None
    gains = CONTROLLERS[controller]
    res = simulate_closed_loop(TRUTH, sample_time=T, reference=r, controller_type=controller, u_open=u_open,
                               settings=LoopSettings(encoder_resolution=0.0, dac_bits=0), x0=2.0, **gains)
    out = ref.closed_loop(plant, sample_time=T, substeps=SUBSTEPS_DEFAULT, reference=r, controller=controller,
                          u_open=u_open, x0=2.0, **gains)
    for key, value in (("x", res.x), ("v", res.v), ("u", res.u), ("x_meas", res.x_meas)):
        scale = max(1.0, float(np.max(np.abs(out[key]))))
        np.testing.assert_allclose(value, out[key], rtol=0, atol=1e-9 * scale, err_msg=key)
    if controller != "none":
        assert np.std(res.u) > 0.01  # the loop acts


def test_closed_loop_feedforward_and_quantisation_match_reference():
    _, plant = _plant()
    comp_params = TRUTH.with_(friction=dataclasses.replace(TRUTH.friction, a0=0.15, a3=0.01))
    comp, corders, cha, chb, chq = compensator_arrays(comp_params)
    comp_plant = ref.Plant(K=1.0, offset=comp[7], period=comp[0], a0=comp[1], a1=comp[2], v0=comp[3], a2=comp[4],
                           a3=comp[5], sigma0=1.0, sigma1=0.0, vb=comp[6],
                           harmonics=tuple((int(o), a, b, q) for o, a, b, q in zip(corders, cha, chb, chq)))
    rng = np.random.default_rng(5)
    n = 2000
    t = np.arange(n) * T
    r = 5.0 * np.sin(2 * math.pi * 0.4 * t)
    on = t >= 1.0
    noise = 1e-5 * rng.standard_normal(n)
    dist = 0.002 * rng.standard_normal(n)
    settings = LoopSettings(encoder_resolution=2e-5, dac_bits=16)
    lsb = 20.0 / 2 ** 16
    common = dict(sample_time=T, reference=r, controller_type="pd", kp=100.9, kd=0.749, compensation=on,
                  settings=settings, x0=0.0, v0=12.5, measurement_noise=noise, disturbance=dist)
    model = simulate_closed_loop(TRUTH, compensator=comp_params, **common)
    out = ref.closed_loop(plant, sample_time=T, substeps=SUBSTEPS_DEFAULT, reference=r, controller="pd", kp=100.9,
                          kd=0.749, compensation=on, compensator=comp_plant, encoder_resolution=2e-5,
                          measurement_noise=noise, dac_lsb=lsb, disturbance=dist, v0=12.5)
    assert np.max(np.abs(model.u_comp[on])) > 0.1 and np.all(model.u_comp[~on] == 0)
    np.testing.assert_allclose(model.u_comp, out["u_comp"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(model.x, out["x"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(model.x_meas, out["x_meas"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(model.u, out["u"], rtol=0, atol=1e-9)
    counts = model.x_meas / 2e-5
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6  # encoder quantised
    levels = model.u / lsb
    assert np.max(np.abs(levels - np.round(levels))) < 1e-6  # DAC quantised
    # a given feedforward is applied as given
    given = simulate_closed_loop(TRUTH, u_comp_given=model.u_comp, **common)
    out_given = ref.closed_loop(plant, sample_time=T, substeps=SUBSTEPS_DEFAULT, reference=r, controller="pd",
                                kp=100.9, kd=0.749, compensation=on, u_comp_given=model.u_comp,
                                encoder_resolution=2e-5, measurement_noise=noise, dac_lsb=lsb, disturbance=dist,
                                v0=12.5)
    np.testing.assert_allclose(given.x, out_given["x"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(given.u_comp, model.u_comp)


def test_the_feedforward_compensates_a_per_direction_map_as_the_reference_does():
    """An identified asymmetric / generalized static map (issue 14) in the compensator: the kernel's
    feedforward equals the NumPy reference's in each direction, and differs from the model map's."""
    from mill_ident.model._closed_loop_kernels import _feedforward

    rich = TRUTH.with_(friction=dataclasses.replace(TRUTH.friction, a0_neg=0.25, a1_neg=-0.05, v0_neg=2.0,
                                                    a2_neg=0.004, delta=1.3))
    arrays = compensator_arrays(rich)
    plain = compensator_arrays(TRUTH)
    c = arrays[0]
    assert c.size == 13 and np.all(np.isnan(plain[0][8:12])) and plain[0][12] == 2.0
    comp_plant = ref.Plant(K=1.0, offset=c[7], period=c[0], a0=c[1], a1=c[2], v0=c[3], a2=c[4], a3=c[5], sigma0=1.0,
                           sigma1=0.0, vb=c[6], a0_neg=c[8], a1_neg=c[9], v0_neg=c[10], a2_neg=c[11], delta=c[12],
                           harmonics=tuple((int(o), a, b, q) for o, a, b, q in zip(*arrays[1:])))
    for v in (-40.0, -3.0, -0.5, -0.01, 0.0, 0.02, 1.5, 30.0):
        got = _feedforward(12.3, v, 0.4, *arrays)
        assert got == pytest.approx(ref.feedforward(12.3, v, 0.4, comp_plant), abs=1e-12), v
        if v < 0:
            assert abs(got - _feedforward(12.3, v, 0.4, *plain)) > 1e-3, v


@pytest.mark.parametrize("m", [1, 7, 20, 41])
def test_swarm_sse_matches_single_runs(m):
    """The SIMD swarm kernel (polynomial exp, rotating ripple phasor) against the scalar one."""
    pa, _ = _plant()
    n = 2000
    u = _dynamic_u(n)
    x_meas = _kernel_open_loop(pa, u, 4)[0]
    rng = np.random.default_rng(m)
    positions = np.column_stack([10 ** rng.uniform(0, 3.3, m), rng.uniform(0, 5, m), rng.uniform(0, 0.35, m)])
    index = pk.slot_index(("sigma0", "sigma1", "a3"))
    costs = swk._swarm_sse(u, x_meas, T, 2, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0, U_SATURATION_V,
                           positions, index)
    for p in range(m):
        particle = pa.with_values({"sigma0": positions[p, 0], "sigma1": positions[p, 1], "a3": positions[p, 2]})
        single = olk._open_loop_sse(u, x_meas, T, 2, particle.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0,
                                    U_SATURATION_V)
        x_free = simulate_open_loop(particle, u, T, substeps=2).x
        assert costs[p] == pytest.approx(single, rel=1e-9)
        assert single == pytest.approx(float(np.sum((x_free - x_meas) ** 2)), rel=1e-12)


def test_swarm_sse_exp_and_fast_moving_ripple():
    assert all(swk._exp_neg_lanes(y) == pytest.approx(math.exp(-y), rel=3e-16)
               for y in np.concatenate([np.geomspace(1e-12, 50.0, 400), [0.0, 0.3466, 0.3467, 0.6931]]))
    assert swk._exp_neg_lanes(80.0) == pytest.approx(math.exp(-50.0), rel=1e-15)
    # a plant pushed at 10 V moves over 0.2 rad of the ripple per sample: exact phasors take over
    pa, _ = _plant()
    pa = pa.with_values({"a2": 1e-4})
    u = np.full(1500, 10.0)
    x = _kernel_open_loop(pa, u, 2)[0]
    assert np.max(np.diff(x)) * 2 * math.pi / pa.value("period") > 0.2
    single = olk._open_loop_sse(u, x * 0, T, 2, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0,
                                U_SATURATION_V)
    swarm = swk._swarm_sse(u, x * 0, T, 2, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0, U_SATURATION_V,
                           np.array([[pa.value("sigma0")]] * 9), pk.slot_index(("sigma0",)))
    np.testing.assert_allclose(swarm, single, rtol=1e-9)


def test_failed_run_costs_inf():
    pa, _ = _plant()
    u = np.full(500, 5.0)
    for slot, value in ((pk.I_SIGMA1, np.nan), (pk.I_K, np.inf)):
        pl = pa.plant.copy()
        pl[slot] = value
        sse = olk._open_loop_sse(u, np.zeros(500), T, 1, pl, pa.orders, pa.ha, pa.hb, pa.hq, 0.0, 0.0, 0.0,
                                 U_SATURATION_V)
        assert sse == np.inf
    # a stiff but sane plant stays finite: the scheme is implicit in the damping
    pl = pa.with_values({"K": 1e9}).plant
    assert np.isfinite(olk._open_loop_sse(u, np.zeros(500), T, 1, pl, pa.orders, pa.ha, pa.hb, pa.hq,
                                          0.0, 0.0, 0.0, U_SATURATION_V))


# --- accuracy of the default setting ------------------------------------------------------------

def _twin_dynamic_x(substeps):
    """True position of the default campaign's dynamic run (twin rig, seeded) at ``substeps``."""
    rng = np.random.default_rng(0)
    n = 20000
    res = simulate_closed_loop(TRUTH, sample_time=T, reference=np.zeros(n), u_open=_dynamic_u(n),
                               settings=LoopSettings(encoder_resolution=2e-5, substeps=substeps),
                               x0=-7.5, disturbance=0.002 * rng.standard_normal(n))
    return res


def test_default_substeps_within_1um_of_50_substeps_on_the_dynamic_run():
    fine = _twin_dynamic_x(SUBSTEPS_REFERENCE)
    default = _twin_dynamic_x(SUBSTEPS_DEFAULT)
    travel = float(np.ptp(fine.x))
    error = float(np.max(np.abs(default.x - fine.x)))
    print(f"dynamic run: travel {travel:.3f} mm, default ({SUBSTEPS_DEFAULT}) vs {SUBSTEPS_REFERENCE} sub-steps: "
          f"{error * 1e3:.4f} µm")
    assert travel > 1.0 and np.mean(np.abs(fine.v) < 0.1) > 0.15  # a real stick-slip run
    assert error <= max(1e-3, 1e-4 * travel)
    # the re-simulation the dynamic stage does (open loop on the logged u) is as accurate
    x_default = simulate_open_loop(TRUTH, fine.u, T, x0=-7.5, substeps=SUBSTEPS_DEFAULT).x
    x_fine = simulate_open_loop(TRUTH, fine.u, T, x0=-7.5, substeps=SUBSTEPS_REFERENCE).x
    assert float(np.max(np.abs(x_default - x_fine))) <= max(1e-3, 1e-4 * float(np.ptp(x_fine)))


def test_default_substeps_within_1um_on_the_shipped_campaigns_dynamic_run():
    from pathlib import Path

    from mill_ident.campaign import load_campaign
    from mill_ident.model.params import load_params

    repo = Path(__file__).resolve().parents[1]
    campaign = load_campaign(repo / "datasets" / "thesis-x")
    truth = load_params(repo / "datasets" / "thesis-x.truth.json")
    run = campaign.runs_of("dynamic")[0]
    x_default = simulate_open_loop(truth, run.u, run.sample_time, x0=float(run.x[0])).x
    x_fine = simulate_open_loop(truth, run.u, run.sample_time, x0=float(run.x[0]), substeps=SUBSTEPS_REFERENCE).x
    travel = float(np.ptp(x_fine))
    error = float(np.max(np.abs(x_default - x_fine)))
    print(f"datasets/thesis-x dynamic run: travel {travel:.3f} mm, error {error * 1e3:.4f} µm")
    assert run.n_samples == 20000 and travel > 0.05
    assert error <= max(1e-3, 1e-4 * travel)


def test_scheme_is_second_order_and_converges_to_the_continuous_model():
    pa, plant = _plant()
    n = 1500
    u = _dynamic_u(n)
    x_ode, _ = ref.ode_open_loop(plant, u, T)
    errors = [float(np.max(np.abs(_kernel_open_loop(pa, u, s)[0] - x_ode))) for s in (2, 4, 8, SUBSTEPS_REFERENCE)]
    print("error vs solve_ivp (µm) at 2, 4, 8, 50 sub-steps:", [f"{e * 1e3:.2e}" for e in errors])
    assert errors[0] / errors[1] > 3.0 and errors[1] / errors[2] > 3.0  # ~4: second order
    assert errors[3] < 1e-6  # 50 sub-steps: 1 nm of the continuous model


def test_stable_at_the_search_box_corners_on_the_dynamic_run():
    n = 20000
    u = _dynamic_u(n)
    for sigma0, sigma1, a3 in [(2000.0, 0.0, 0.0), (2000.0, 5.0, 0.35), (1.0, 5.0, 0.35), (1.0, 0.0, 0.0)]:
        params = TRUTH.with_(friction=dataclasses.replace(TRUTH.friction, sigma0=sigma0, sigma1=sigma1, a3_dyn=a3))
        x = simulate_open_loop(params, u, T).x
        x_fine = simulate_open_loop(params, u, T, substeps=SUBSTEPS_REFERENCE).x
        assert np.all(np.isfinite(x))
        assert float(np.max(np.abs(x - x_fine))) < max(5e-3, 1e-3 * float(np.ptp(x_fine))), (sigma0, sigma1, a3)


# --- determinism --------------------------------------------------------------------------------

_SWARM_SCRIPT = textwrap.dedent("""
    import json, numba, numpy as np
    from mill_ident.model.simulate import plant_arrays
    from mill_ident.model.swarm import open_loop_costs
    from mill_ident.model.params import Params
    params = Params.from_dict(json.loads({params!r}))
    pa = plant_arrays(params)
    n = 3000
    u = 0.385 * np.sin(2 * np.pi * 2.0 * np.arange(n) * 1e-3)
    rng = np.random.default_rng(42)
    x_meas = np.cumsum(rng.normal(0, 1e-4, n))
    pos = np.column_stack([rng.uniform(1, 2000, 9), rng.uniform(0, 5, 9), rng.uniform(0, 0.35, 9)])
    costs = open_loop_costs(pa, u, x_meas, 1e-3, pos, parameters=("sigma0", "sigma1", "a3"), substeps=2)
    print(json.dumps({{"threads": numba.get_num_threads(), "costs": [c.hex() for c in costs]}}))
""")


def test_swarm_costs_identical_with_one_and_two_threads():
    script = _SWARM_SCRIPT.format(params=json.dumps(TRUTH.to_dict()))
    answers = []
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                              timeout=120, check=False)
        assert done.returncode == 0, done.stderr
        answers.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert [a["threads"] for a in answers] == [1, 2]
    assert answers[0]["costs"] == answers[1]["costs"]
    assert len(set(answers[0]["costs"])) == 9  # the particles differ


# --- the ensemble kernel (model.ensemble) -------------------------------------------------------

def test_ensemble_kernel_lanes_are_closed_loop_runs_for_every_plant_slot():
    """Particles that move K, the period and the offset (the slots `_prepare` turns into the lane
    constants w and offset) and an odd pair count (a half-filled last block) stay `_closed_loop` runs."""
    from mill_ident.model._closed_loop_kernels import _closed_loop
    from mill_ident.model._ensemble_kernels import LANES, _closed_loop_ensemble

    pa, _ = _plant()
    n = 1200
    t = np.arange(n) * T
    r = 1.0 + 0.02 * np.sin(2 * math.pi * 2.0 * t)
    names = ("K", "period", "offset", "sigma0")
    index = pk.slot_index(names)
    positions = np.array([[342.24, 31.93, 0.0, 120.0], [300.0, 25.0, 0.01, 80.0], [400.0, 40.0, -0.02, 500.0]])
    noise = np.random.default_rng(21).standard_normal((1, n))
    assert (positions.shape[0] * noise.shape[0]) % LANES != 0
    lsb = 20.0 / 2 ** 16
    u_out = np.empty((3, 1, n))
    xm_out = np.empty((3, 1, n))
    _closed_loop_ensemble(T, SUBSTEPS_DEFAULT, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, 1.0, 0.0, 0.0, 4, 30.67,
                          613.4, 0.511, 0.0, r, 2e-5, lsb, U_SATURATION_V, positions, index, noise, 0.003,
                          u_out, xm_out)
    zeros = np.zeros(n)
    empty = np.zeros(0)
    for p in range(3):
        plant = pa.plant.copy()
        plant[index] = positions[p]
        outs = [np.empty(n) for _ in range(5)]
        _closed_loop(T, SUBSTEPS_DEFAULT, plant, pa.orders, pa.ha, pa.hb, pa.hq, 1.0, 0.0, 0.0, 4, 30.67, 613.4, 0.511,
                     0.0, r, zeros, np.zeros(n, dtype=np.bool_), 0, zeros, np.zeros(8), empty, empty, empty, empty,
                     2e-5, zeros, lsb, U_SATURATION_V, 0.003 * noise[0], *outs)
        np.testing.assert_array_equal(xm_out[p, 0], outs[0])
        np.testing.assert_array_equal(u_out[p, 0], outs[1])
    assert np.ptp(u_out[:, 0, -1]) > 1e-3  # the particles differ


def test_an_edited_inlined_file_drops_the_cached_kernels_of_its_users(tmp_path):
    """numba checks a cached kernel against its own file only: `_jit.drop_stale_cache` deletes a
    module's .nbi/.nbc when a file it inlines changed (its sha256 stamp), and keeps them otherwise."""
    from mill_ident.model._jit import drop_stale_cache

    module, helper = tmp_path / "_kernels.py", tmp_path / "_helpers.py"
    module.write_text("# a kernel module\n")
    helper.write_text("def _step(): return 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()

    def cached():
        for name in ("_kernels.run-12.py311.nbi", "_kernels.run-12.py311.1.nbc"):
            (cache / name).write_bytes(b"compiled")
        (cache / "_other.run-3.py311.nbi").write_bytes(b"another module's")

    cached()
    drop_stale_cache(module, (helper,))  # no stamp yet: whatever is cached may be stale
    assert sorted(p.name for p in cache.iterdir()) == ["_kernels.deps", "_other.run-3.py311.nbi"]
    cached()
    drop_stale_cache(module, (helper,))  # unchanged helper: the cache stays
    assert len(list(cache.glob("_kernels.*.nb[ic]"))) == 2
    helper.write_text("def _step(): return 2\n")
    drop_stale_cache(module, (helper,))
    assert list(cache.glob("_kernels.*.nb[ic]")) == [] and (cache / "_other.run-3.py311.nbi").is_file()
    # every model kernel module that inlines another file's helpers is stamped when imported
    import mill_ident.model.ensemble  # noqa: F401  (imports _ensemble_kernels, _closed_loop_kernels)

    stamped = {p.stem for p in (Path(pk.__file__).parent / "__pycache__").glob("*.deps")}
    assert {"_closed_loop_kernels", "_ensemble_kernels", "_swarm_kernels", "_open_loop_kernels"} <= stamped
