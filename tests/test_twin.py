"""The digital twin's physics: what a rig's logs of chapter 2's experiments must show."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mill_ident.twin import STREAMS, campaign_runs, preset, run_stream
from mill_ident.twin.rig import perturbed_compensator, pid_gains


@pytest.fixture(scope="module")
def thesis_runs():
    truth, cfg = preset("thesis-x")
    manifest, runs, rig = campaign_runs(truth, seed=3, config=cfg)
    return truth, cfg, {e["file"]: (e, c) for e, c in runs}, rig


def test_campaign_has_every_experiment_of_chapter_2(thesis_runs):
    truth, cfg, runs, _ = thesis_runs
    kinds = [e["kind"] for e, _ in runs.values()]
    assert kinds.count("ripple") >= 4
    assert kinds.count("static") == 20
    assert kinds.count("rigid") == kinds.count("dynamic") == kinds.count("step") == kinds.count("tracking") == 1
    assert kinds.count("presliding") == 1 and runs["presliding.h5"][0]["kind"] == "presliding"
    assert kinds[-1] == "frf" and kinds.count("frf") == 1  # appended last (issue 22), its own stream 8
    speeds = sorted(e["speed"] for e, _ in runs.values() if e["kind"] == "static")
    assert min(speeds) == -25.0 and max(speeds) == 25.0
    assert {-0.5, 0.5, -1.0, 1.0} <= set(speeds)
    dyn = runs["dynamic.csv"][1]
    assert dyn["t"].size == 20000 and math.isclose(dyn["t"][1] - dyn["t"][0], 1e-3)


def test_ripple_jogs_cover_three_periods_in_steady_state(thesis_runs):
    truth, cfg, runs, _ = thesis_runs
    for entry, cols in runs.values():
        if entry["kind"] != "ripple":
            continue
        steady = cols["t"] > cfg.ripple_settle
        travel = np.ptp(cols["x"][steady])
        assert travel >= 3 * truth.ripple.period
        speed = np.polyfit(cols["t"][steady], cols["x"][steady], 1)[0]
        assert speed == pytest.approx(4.0, rel=1e-3)


def test_encoder_and_dac_quantisation(thesis_runs):
    _, cfg, runs, _ = thesis_runs
    cols = runs["step.csv"][1]
    counts = cols["x"] / cfg.encoder_resolution
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6
    lsb = 20.0 / 2 ** 16
    steps = cols["u"] / lsb
    assert np.max(np.abs(steps - np.round(steps))) < 1e-6
    assert np.max(np.abs(cols["u"])) <= 10.0


def test_dynamic_run_sticks_and_slips(thesis_runs):
    _, cfg, runs, _ = thesis_runs
    cols = runs["dynamic.csv"][1]
    # velocity over 10 ms windows from the encoder: below 0.1 mm/s counts as stuck (slips
    # reach tens of mm/s; pre-sliding creeps at a few hundredths)
    x = cols["x"]
    v = (x[10:] - x[:-10]) / (10 * cfg.sample_time)
    stuck = np.mean(np.abs(v) < 0.1)
    assert 0.15 < stuck < 0.85, stuck
    assert np.max(np.abs(v)) > 5.0
    # and it does slip: travel of several tenths of a millimetre at least
    assert np.ptp(x) > 0.5


def test_step_oscillates_at_sqrt_K_kp(thesis_runs):
    truth, cfg, runs, _ = thesis_runs
    entry, cols = runs["step.csv"]
    t, x, r = cols["t"], cols["x"], cols["r"]
    after = t > 1.0
    y = x[after] - r[after]
    crossings = np.flatnonzero(np.diff(np.signbit(y)))
    # linear interpolation of each zero crossing; half a period between crossings
    tc = t[after][crossings] - y[crossings] * (t[1] - t[0]) / (y[crossings + 1] - y[crossings])
    half_periods = np.diff(tc)
    omega_measured = math.pi / np.mean(half_periods)
    omega_ideal = math.sqrt(truth.motor.K * cfg.step_kp)
    assert omega_measured == pytest.approx(omega_ideal, rel=0.02)
    assert len(crossings) > 20  # many cycles: the envelope test needs them


def test_tracking_error_falls_once_compensation_starts(thesis_runs):
    _, cfg, runs, _ = thesis_runs
    entry, cols = runs["tracking.h5"]
    e = cols["r"] - cols["x"]
    t = cols["t"]
    before = (t > 2.0) & (t < cfg.tracking_compensation_from)
    after = t > cfg.tracking_compensation_from + 2.0
    rms_before = np.sqrt(np.mean(e[before] ** 2))
    rms_after = np.sqrt(np.mean(e[after] ** 2))
    assert rms_before >= 2.0 * rms_after, (rms_before, rms_after)
    assert np.all(cols["u_comp"][t < cfg.tracking_compensation_from] == 0.0)
    assert np.any(cols["u_comp"][after] != 0.0)


def test_same_seed_same_logs_other_seed_other_logs():
    truth, cfg = preset("thesis-x")
    from dataclasses import replace

    small = replace(cfg, ripple_loads=(0.0,), static_speeds=(-5.0, 5.0), tracking_duration=4.0,
                    tracking_compensation_from=2.0, step_duration=2.0)
    _, a, _ = campaign_runs(truth, seed=5, config=small)
    _, b, _ = campaign_runs(truth, seed=5, config=small)
    _, c, _ = campaign_runs(truth, seed=6, config=small)
    for (ea, ca), (eb, cb), (_, cc) in zip(a, b, c):
        assert ea == eb
        for key in ca:
            np.testing.assert_array_equal(ca[key], cb[key])
        assert not np.array_equal(ca["x"], cc["x"])


def _small(**changes):
    from dataclasses import replace

    truth, cfg = preset("thesis-x")
    settings = dict(ripple_loads=(0.0,), ripple_periods=0.5, static_speeds=(-5.0, 5.0), tracking_duration=4.0,
                    tracking_compensation_from=2.0, step_duration=2.0, dynamic_duration=3.0,
                    presliding_amplitudes=(0.001, 0.01))
    return truth, replace(cfg, **{**settings, **changes})


def _logs(truth, cfg, seed=5):
    _, runs, _ = campaign_runs(truth, seed=seed, config=cfg)
    return {e["file"]: c for e, c in runs}


def _same(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_each_run_draws_from_its_own_stream():
    truth, cfg = _small()
    base = _logs(truth, cfg)
    # the presliding run's protocol touches no other run's log
    other = _logs(truth, _small(presliding_amplitudes=(0.002,), presliding_hold=0.2)[1])
    assert not _same(base["presliding.h5"], other["presliding.h5"])
    assert all(_same(base[f], other[f]) for f in base if f != "presliding.h5")
    # a longer first static run (-1 mm/s lasts longer than -5) leaves the second's noise alone
    slow = _logs(truth, _small(static_speeds=(-1.0, 5.0))[1])
    assert _same(base["static_p5.h5"], slow["static_p5.h5"])
    assert all(_same(base[f], slow[f]) for f in base if not f.startswith("static"))
    # one more ripple jog: the first one is unchanged, and the two differ (own x0, own noise)
    two = _logs(truth, _small(ripple_loads=(0.0, 0.0))[1])
    assert _same(base["ripple_load0.h5"], two["ripple_load0.h5"])
    assert two["ripple_load0.h5"]["x"][0] != two["ripple_load1.h5"]["x"][0]


def test_every_run_draws_grandchild_k_i_of_the_seed():
    """Experiment k in campaign order (rig compensator 0, ripple 1, rigid 2, static 3, dynamic 4,
    presliding 5, step 6, tracking 7, frf 8), run i of it: grandchild (k, i) of SeedSequence(seed)."""
    def grandchild(k, i):  # spawn() counts the children it gave: a fresh SeedSequence each time
        return np.random.default_rng(np.random.SeedSequence(9).spawn(9)[k].spawn(i + 1)[i])

    order = ("rig_compensator", "ripple", "rigid", "static", "dynamic", "presliding", "step", "tracking", "frf")
    assert STREAMS == {name: k for k, name in enumerate(order)}
    for name, k in STREAMS.items():
        assert run_stream(9, name).random() == grandchild(k, 0).random()
    assert run_stream(9, "static", 2).random() == grandchild(3, 2).random()
    draws = {run_stream(9, name, i).random() for name in ("ripple", "static") for i in range(3)}
    assert len(draws) == 6


def test_rig_compensator_is_close_to_but_not_the_truth():
    truth, _ = preset("thesis-x")
    rig = perturbed_compensator(truth, 0.02, np.random.default_rng(0))
    assert rig.motor.K != truth.motor.K
    assert rig.motor.K == pytest.approx(truth.motor.K, rel=0.1)
    assert rig.ripple.period == pytest.approx(truth.ripple.period, rel=2e-3)
    assert rig.friction.a0 == pytest.approx(truth.friction.a0, rel=0.1)


def test_pid_gains_place_a_triple_pole():
    K, w = 342.24, 60.0
    g = pid_gains(K, w)
    roots = np.roots([1.0, K * g["kd"], K * g["kp"], K * g["ki"]])
    np.testing.assert_allclose(roots, [-w, -w, -w], rtol=1e-3, atol=0.05 * w)
