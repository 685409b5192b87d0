"""The run's drive limit ``u_limit`` and a campaign's known load in the simulations (issue 14).

(a) A run whose ``u_limit`` is below what the plant needs: the dynamic stage's open-loop
objective (swarm costs, `simulate` and so the polish), `simulate_run` (what the bootstrap
re-simulates) and validation's closed-loop replay clip at that limit, not at 10 V.
(b) A linear twin campaign with a constant known load: the twin cannot log a known load on a
linear axis, so the loaded runs are made here with the twin's own step and tracking
experiments on the truth with offset + 0.05 V (a constant load is exactly that: model.md
"known load"), and campaign.toml declares ``known_load = { type = "constant", value = 0.05 }``.
The twin runs noise-free (process_noise = 0) so that the fits compare the load handling, not
noise realisations: with 2 mV of process noise the stick-slip step run alone moves the fit by
~2 % (measured 97.6 % declared, 96.5 % ignored, 99.98 % without a load).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.campaign.model import ControllerSpec, Run
from mill_ident.identify.dynamic import PLANT_PARAMETERS, dynamic_cost, fit_dynamic
from mill_ident.identify.result import StageBase
from mill_ident.model.replay import MODE_CLOSED_LOOP, simulate_run
from mill_ident.model.simulate import LoopSettings, plant_arrays, simulate_closed_loop, simulate_open_loop
from mill_ident.model.swarm import open_loop_costs
from mill_ident.twin import experiments as ex
from mill_ident.twin import preset, run_stream
from mill_ident.twin.rig import perturbed_compensator
from mill_ident.units import U_SATURATION_V
from mill_ident.validate.replay import ValidateSettings, replay_run, validate_campaign
from truths import TRUTH_THESIS

T = 1e-3
THETA_TRUE = np.array([120.0, 0.6, 0.0066])  # sigma0 V/mm, sigma1 V s/mm, a3_dyn V of TRUTH_THESIS
#: V: below the dynamic run's 0.385 V amplitude (and the step run's 2 V kick), above Coulomb's 0.17 V
LIMIT_V = 0.25


def _dynamic_run(u_limit: float | None, duration_s: float = 3.0) -> Run:
    """The twin's dynamic experiment (1.1 (a0 + a1) sin(2 pi 2 Hz t), open loop) logged on a drive
    limited to ``u_limit`` V (None: 10 V): x is the truth's response to the clipped command."""
    n = int(round(duration_s / T))
    t = np.arange(n) * T
    u = 1.1 * (0.16 + 0.19) * np.sin(2 * math.pi * 2.0 * t)
    x = simulate_open_loop(TRUTH_THESIS, u, T, x0=5.0, u_saturation=u_limit or U_SATURATION_V).x
    return Run(file="dynamic.csv", kind="dynamic", t=t, u=u, x=np.round(x / 2e-5) * 2e-5, u_limit=u_limit)


def test_dynamic_objective_saturates_at_the_runs_limit():
    limited, free = _dynamic_run(LIMIT_V), _dynamic_run(None)
    base = TRUTH_THESIS
    obj = dynamic_cost(limited, base)
    assert obj.u_saturation == LIMIT_V and dynamic_cost(free, base).u_saturation == U_SATURATION_V
    plant = plant_arrays(base)
    # simulate (the polish's residuals) equals a direct simulation clipped at the limit ...
    x_obj, _ = obj.simulate(THETA_TRUE)
    x_direct = simulate_open_loop(plant, limited.u, T, x0=obj.x0, v0=obj.v0, u_saturation=LIMIT_V).x
    x_10 = simulate_open_loop(plant, limited.u, T, x0=obj.x0, v0=obj.v0).x
    np.testing.assert_array_equal(x_obj, x_direct)
    assert np.max(np.abs(x_10 - x_direct)) > 1.0  # mm: the 10 V drive slides much further
    # ... and reproduces the limited log to its encoder count, which the 10 V one does not
    assert np.max(np.abs(obj.residuals(THETA_TRUE))) <= 1.01e-5
    # the swarm's costs: the kernel clipped at the limit, mm^2
    positions = np.array([THETA_TRUE, [60.0, 1.2, 0.003]])
    costs = obj(positions)
    expected = open_loop_costs(plant, limited.u, limited.x, T, positions, parameters=PLANT_PARAMETERS,
                               x0=obj.x0, v0=obj.v0, u_saturation=LIMIT_V)
    unclipped = open_loop_costs(plant, limited.u, limited.x, T, positions, parameters=PLANT_PARAMETERS,
                                x0=obj.x0, v0=obj.v0)
    np.testing.assert_allclose(costs, expected, rtol=1e-12)
    np.testing.assert_allclose(costs[0], np.sum(obj.residuals(THETA_TRUE) ** 2), rtol=1e-6, atol=1e-12)
    assert costs[0] < 1e-6 < 1e3 * costs[0] < unclipped[0]


def test_dynamic_polish_fits_the_limited_run_at_its_limit():
    """The polish (warm start, no swarm) recovers the truth from the limited run only when it clips at
    the run's limit: measured sigma0 120.02 V/mm, sigma1 0.5996 V s/mm, a3_dyn 0.00653 V at 0.25 V;
    at 10 V (the run's u_limit dropped) sigma0 1640 V/mm and a 4.75 mm RMS error."""
    base = TRUTH_THESIS.with_(friction=dataclasses.replace(TRUTH_THESIS.friction, sigma0=None, sigma1=None,
                                                           a3_dyn=None))
    start = base.with_(friction=dataclasses.replace(base.friction, sigma0=100.0, sigma1=0.5, a3_dyn=0.005))
    limited = _dynamic_run(LIMIT_V)
    fits = {lim: fit_dynamic(dataclasses.replace(limited, u_limit=lim), StageBase(base, warm_start=start, replicate=True),
                             rng=np.random.default_rng(0)) for lim in (LIMIT_V, None)}
    fit = fits[LIMIT_V]
    np.testing.assert_allclose([fit.sigma0, fit.sigma1, fit.a3_dyn], THETA_TRUE, rtol=0.02)
    assert abs(fits[None].sigma0 / THETA_TRUE[0] - 1) > 0.5


def _limited_step_run(u_limit: float | None) -> Run:
    """A P step of 4 mm (kp 0.5 V/mm: a 2 V kick) logged on a drive limited to LIMIT_V."""
    n = 1500
    t = np.arange(n) * T
    r = np.where(t >= 0.1, 4.0, 0.0)
    loop = simulate_closed_loop(TRUTH_THESIS, sample_time=T, reference=r, controller_type="p", kp=0.5,
                                settings=LoopSettings(encoder_resolution=2e-5, dac_bits=0, u_saturation=LIMIT_V))
    return Run(file="step.csv", kind="step", t=t, u=loop.u, x=loop.x_meas, r=r,
               controller=ControllerSpec("p", kp=0.5), u_limit=u_limit)


def test_closed_loop_replay_saturates_at_the_runs_limit():
    limited = _limited_step_run(LIMIT_V)
    rp = replay_run(limited, TRUTH_THESIS, encoder_resolution=2e-5)
    direct = simulate_closed_loop(TRUTH_THESIS, sample_time=T, reference=limited.r, controller_type="p", kp=0.5,
                                  settings=LoopSettings(encoder_resolution=2e-5, dac_bits=0, u_saturation=LIMIT_V))
    np.testing.assert_array_equal(rp.x_replayed, direct.x_meas)
    np.testing.assert_array_equal(rp.u_replayed, direct.u)
    assert np.max(np.abs(rp.u_replayed)) == pytest.approx(LIMIT_V, abs=1e-12)
    np.testing.assert_allclose(rp.x_replayed, limited.x, atol=1e-9)  # the log, as it was done
    unlimited = replay_run(dataclasses.replace(limited, u_limit=None), TRUTH_THESIS, encoder_resolution=2e-5)
    assert np.max(np.abs(unlimited.u_replayed)) == pytest.approx(2.0, abs=0.01)  # kp * 4 mm at 10 V
    assert np.max(np.abs(unlimited.x_replayed - limited.x)) > 0.5  # mm
    # what the bootstrap re-simulates: simulate_run on a default (10 V) rig takes the run's limit
    sim = simulate_run(limited, TRUTH_THESIS, rig=LoopSettings(encoder_resolution=2e-5))
    assert sim.mode == MODE_CLOSED_LOOP and np.max(np.abs(sim.u)) <= LIMIT_V + 1e-12
    assert np.max(np.abs(sim.x - limited.x)) < 1e-3  # mm (the default rig's 16-bit DAC, not the log's)


# --- (b) a constant known load on the linear twin ---------------------------------------------

LOAD_V = 0.05


@pytest.fixture(scope="module")
def load_campaigns(tmp_path_factory):
    """{"plain": the twin's step and tracking runs without a load, "declared": the same runs made
    against 0.05 V with the load declared, "ignored": those runs without the declaration}."""
    truth, cfg = preset("thesis-x")
    cfg = dataclasses.replace(cfg, process_noise=0.0, step_duration=2.0, tracking_duration=6.0,
                              tracking_compensation_from=3.0)
    loaded = truth.with_(motor=dataclasses.replace(truth.motor, offset=truth.motor.offset + LOAD_V))
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(1, "rig_compensator"))

    def runs(plant):
        out = []
        for make, name in ((ex.step_run, "step"), (ex.tracking_run, "tracking")):
            entry, cols = make(plant, cfg, run_stream(1, name), rig)
            out.append(({**entry, "file": entry["file"] + ".csv"}, cols))
        return out

    root = tmp_path_factory.mktemp("known_load")
    top = {"name": "load", "axis": "X", "encoder_resolution": cfg.encoder_resolution}
    loaded_runs = runs(loaded)
    folders = {"plain": write_campaign(root / "plain", top, runs(truth)),
               "declared": write_campaign(root / "declared",
                                          {**top, "known_load": {"type": "constant", "value": LOAD_V}}, loaded_runs),
               "ignored": write_campaign(root / "ignored", top, loaded_runs)}
    return truth, {k: load_campaign(v) for k, v in folders.items()}


def _fits(campaign, truth) -> dict[str, float]:
    result = validate_campaign(campaign, truth, settings=ValidateSettings(kinds=("step", "tracking")))
    return {r.kind: r.fit_percent for r in result.runs}


def test_known_load_replay_applies_the_load(load_campaigns):
    """The replay drives the plant with command - u_load: a direct simulation with d = 0.05 V."""
    truth, campaigns = load_campaigns
    run = campaigns["declared"].runs_of("step")[0]
    np.testing.assert_allclose(run.u_load, LOAD_V)
    rp = replay_run(run, truth, encoder_resolution=2e-5)
    n = run.n_samples
    direct = simulate_closed_loop(truth, sample_time=rp.sample_time, reference=run.r, controller_type="p",
                                  kp=run.controller.kp, compensation=np.ones(n, dtype=bool),
                                  u_comp_given=run.u_comp, settings=LoopSettings(encoder_resolution=2e-5, dac_bits=0),
                                  x0=rp.x0, v0=rp.v0, disturbance=np.full(n, LOAD_V))
    np.testing.assert_array_equal(rp.x_replayed, direct.x_meas)
    np.testing.assert_allclose(rp.u_replayed, direct.u - LOAD_V, rtol=0, atol=1e-15)  # effective, like run.u


def test_known_load_fits_as_well_as_no_load_and_ignoring_it_is_worse(load_campaigns):
    truth, campaigns = load_campaigns
    plain, declared, ignored = (_fits(campaigns[k], truth) for k in ("plain", "declared", "ignored"))
    # measured: step 99.998 / 99.787 / 96.505 %, tracking (fit of e) 99.330 / 99.373 / 70.205 %
    for kind in ("step", "tracking"):
        assert declared[kind] >= plain[kind] - 0.5, (kind, plain, declared)
    assert ignored["step"] < declared["step"] - 2.0
    assert ignored["tracking"] < declared["tracking"] - 20.0
