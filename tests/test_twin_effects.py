"""The twin's unmodelled effects (issue 22, `mill_ident.twin.effects`): the kernel against its
plain twin, each effect against its definition, effects off bit for bit as before, the CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from mill_ident.cli import main
from mill_ident.errors import MillIdentError, StageError
from mill_ident.model import reference as ref
from mill_ident.model import reference_effects as ref_fx
from mill_ident.model.effects_loop import closed_loop_with_effects, mode_matrices
from mill_ident.model.simulate import LoopSettings, plant_arrays, simulate_closed_loop
from mill_ident.twin.config import TwinConfig
from mill_ident.twin.effects import UnmodelledEffects, effects_of_truth
from mill_ident.twin.rig import drift_disturbance, pid_gains, run_loop
from mill_ident.twin.truth_file import config_dict
from mill_ident.units import SUBSTEPS_DEFAULT
from truths import TRUTH_THESIS

T = 1e-3
TRUTH = TRUTH_THESIS
GAINS = pid_gains(TRUTH.motor.K, 60.0)


def _reference_plant(params) -> ref.Plant:
    pa = plant_arrays(params)
    return ref.Plant.from_arrays(pa.plant, pa.orders, pa.ha, pa.hb, pa.hq)


def _jog(n: int = 1500, speed: float = 20.0) -> np.ndarray:
    """A PID jog reference (mm): rest, then 200 mm/s^2 up to ``speed``."""
    t = np.arange(n) * T
    tau = np.clip(t - 0.1, 0, None)
    ta = speed / 200.0
    return 0.5 * 200.0 * np.minimum(tau, ta) ** 2 + speed * np.clip(tau - ta, 0, None)


# --- the kernel against its plain twin, and effects off -----------------------------------------

def test_effects_kernel_matches_the_reference_with_every_effect_on():
    n = 700
    r = _jog(n)
    rng = np.random.default_rng(3)
    dist = 0.002 * rng.standard_normal(n)
    noise = 1e-5 * rng.standard_normal(n)
    comp = np.arange(n) >= 300
    common = dict(sample_time=T, reference=r, u_open=0.05 * np.sin(np.arange(n) * 0.05), compensation=comp,
                  disturbance=dist, measurement_noise=noise, x0=-30.0)
    got = closed_loop_with_effects(TRUTH, controller_type="pid", **GAINS, compensator=TRUTH,
                                   settings=LoopSettings(encoder_resolution=2e-5), drive_delay_samples=2,
                                   mode_frequency_hz=38.0, mode_damping=0.04, mode_participation=0.05,
                                   coulomb_variation=0.35, coulomb_wavelength_mm=40.0, coulomb_center_mm=5.0,
                                   **common)
    out = ref_fx.closed_loop_with_effects(_reference_plant(TRUTH), substeps=SUBSTEPS_DEFAULT, controller="pid",
                                          **GAINS, compensator=_reference_plant(TRUTH), encoder_resolution=2e-5,
                                          dac_lsb=LoopSettings().dac_lsb, delay=2, mode=(38.0, 0.04, 0.05),
                                          coulomb=(0.35, 40.0, 5.0), **common)
    # rounding only: an encoder count (2e-5 mm) or a DAC step flipping would show as far more
    np.testing.assert_allclose(got.x, out["x"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.x_scale, out["x_scale"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.x_meas, out["x_meas"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.u, out["u"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.u_applied, out["u_applied"], rtol=0, atol=1e-9)
    assert np.max(np.abs(got.x_scale - got.x)) > 1e-4  # the mode acts (q > 0.1 µm)


def test_effects_kernel_with_every_effect_off_is_the_closed_loop_kernel_bit_for_bit():
    n = 800
    rng = np.random.default_rng(5)
    common = dict(sample_time=T, reference=_jog(n), controller_type="pid", **GAINS, x0=1.0,
                  settings=LoopSettings(encoder_resolution=2e-5), disturbance=0.002 * rng.standard_normal(n),
                  compensation=np.ones(n, dtype=bool), compensator=TRUTH)
    old = simulate_closed_loop(TRUTH, **common)
    new = closed_loop_with_effects(TRUTH, **common)
    for name in ("x_meas", "u", "u_comp", "x", "v"):
        np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=name)
    np.testing.assert_array_equal(new.u_applied, new.u)
    np.testing.assert_array_equal(new.x_scale, new.x)


def test_run_loop_without_effects_calls_the_model_loop_and_draws_as_before():
    cfg = TwinConfig()
    r = _jog(600)
    logged = run_loop(TRUTH, cfg, np.random.default_rng(9), reference=r, controller={"type": "pid", **GAINS})
    rng = np.random.default_rng(9)
    dist = cfg.process_noise * rng.standard_normal(r.size)
    direct = simulate_closed_loop(TRUTH, sample_time=T, reference=r, controller_type="pid", **GAINS,
                                  settings=LoopSettings(encoder_resolution=cfg.encoder_resolution),
                                  disturbance=dist)
    assert type(logged).__name__ == "ClosedLoopResult"
    np.testing.assert_array_equal(logged.x_meas, direct.x_meas)
    np.testing.assert_array_equal(logged.u, direct.u)


# --- each effect against its definition ------------------------------------------------------

def test_the_delay_is_an_exact_shift_of_the_applied_command():
    """Open loop: the run with delay n is the run without on u shifted by n (u[0] held before)."""
    n, delay = 900, 3
    u = 1.2 * np.sin(2 * math.pi * 2.0 * np.arange(n) * T) + 0.1
    common = dict(sample_time=T, reference=np.zeros(n), settings=LoopSettings(dac_bits=0), x0=2.0)
    late = closed_loop_with_effects(TRUTH, u_open=u, drive_delay_samples=delay, **common)
    shifted = np.r_[np.full(delay, u[0]), u[:-delay]]
    free = closed_loop_with_effects(TRUTH, u_open=shifted, **common)
    np.testing.assert_array_equal(late.u, u)  # the log keeps the command sent
    np.testing.assert_array_equal(late.u_applied, shifted)
    np.testing.assert_array_equal(late.x, free.x)
    assert np.max(np.abs(late.x - closed_loop_with_effects(TRUTH, u_open=u, **common).x)) > 1e-3


def test_mode_matrices_are_the_exact_step_of_the_mode():
    """Ad, Bd against the matrix exponential of the reference; p = 0 is no mode."""
    ad, bd = mode_matrices(38.0, 0.04, 0.05, 5e-4)
    step = ref_fx.mode_step(38.0, 0.04, 0.05, 5e-4)
    np.testing.assert_allclose(ad, step[:2, :2], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(bd, step[:2, 2], rtol=1e-10, atol=1e-18)
    ad0, bd0 = mode_matrices(0.0, 0.04, 0.0, 5e-4)
    np.testing.assert_array_equal(ad0, np.eye(2))
    np.testing.assert_array_equal(bd0, np.zeros(2))


@pytest.mark.parametrize("frequency_hz", [10.0, 30.0, 38.0, 60.0])
def test_the_scale_reading_follows_the_analytic_mode(frequency_hz):
    """Open loop, the axis shaken at f (u = 2 sin(2 pi f t) V, sliding through its reversals):
    x -> q is linear, so at f (least squares over whole periods, once the mode's transient has
    died) x_scale / x = 1 - p s^2 / (s^2 + 2 zeta w s + w^2), s = j 2 pi f, within 0.5 % of |H|
    and 0.005 rad (the ZOH of each sub-step's mean acceleration: (w h)^2 errors)."""
    fm, zeta, p = 38.0, 0.04, 0.05
    n = 4000
    t = np.arange(n) * T
    w_drive = 2 * math.pi * frequency_hz
    u = 2.0 * np.sin(w_drive * t)
    res = closed_loop_with_effects(TRUTH, sample_time=T, reference=np.zeros(n), u_open=u,
                                   v0=-TRUTH.motor.K * 2.0 / w_drive, settings=LoopSettings(dac_bits=0),
                                   mode_frequency_hz=fm, mode_damping=zeta, mode_participation=p)
    keep = slice(2000, n)  # 2 s: whole periods of every f here
    basis = np.column_stack([np.sin(w_drive * t), np.cos(w_drive * t), np.ones(n), t])[keep]

    def phasor(signal):
        coef, *_ = np.linalg.lstsq(basis, signal[keep], rcond=None)
        return coef[0] + 1j * coef[1]  # sin + j cos: the same convention for both

    ratio = 1 + phasor(res.x_scale - res.x) / phasor(res.x)
    s = 1j * w_drive
    w = 2 * math.pi * fm
    expected = 1 - p * s * s / (s * s + 2 * zeta * w * s + w * w)
    assert abs(ratio) == pytest.approx(abs(expected), rel=5e-3)
    assert np.angle(ratio / expected) == pytest.approx(0.0, abs=5e-3)


def test_the_dry_friction_varies_along_the_stroke_by_the_stated_factor():
    """PID jog at constant speed through the two extremes of 1 + c sin(2 pi (x - xc)/lambda): the
    mean command (the steady force) there is a2 v + (a0 + a1 e^-(v/v0)^2) (1 +- c) within 0.5 %
    of the dry part."""
    c, wavelength, center, speed = 0.35, 200.0, 10.0, 20.0
    n = 16000
    r = _jog(n, speed)
    res = closed_loop_with_effects(TRUTH.with_(ripple=None), sample_time=T, reference=r, controller_type="pid",
                                   **GAINS, settings=LoopSettings(dac_bits=0), x0=0.0, coulomb_variation=c,
                                   coulomb_wavelength_mm=wavelength, coulomb_center_mm=center)
    fr = TRUTH.friction
    dry = fr.a0 + fr.a1 * math.exp(-(speed / fr.v0) ** 2)
    steady = dry + fr.a2 * speed + TRUTH.motor.offset  # v > 0: no asymmetry term (eq. 37)
    for sign, crest in ((1.0, center + wavelength / 4), (-1.0, center + 3 * wavelength / 4)):
        near = np.abs(res.x - crest) < 5.0  # +-5 mm: the factor within 0.3 % of its extreme
        assert near.sum() > 400
        expected = steady + sign * c * dry
        assert np.mean(res.u[near]) == pytest.approx(expected, abs=5e-3 * dry), sign


def test_the_drift_is_added_to_the_disturbance_with_a_phase_drawn_after_the_noise():
    cfg = TwinConfig(effects=UnmodelledEffects(drift_V=0.05, drift_period_s=2.0))
    n = 1500
    r = _jog(n)
    logged = run_loop(TRUTH, cfg, np.random.default_rng(11), reference=r, controller={"type": "pid", **GAINS})
    rng = np.random.default_rng(11)
    noise = cfg.process_noise * rng.standard_normal(n)
    phase = rng.uniform(0.0, 2 * math.pi)  # the run's next draw after its noise
    drift = 0.05 * np.sin(2 * math.pi * np.arange(n) * T / 2.0 + phase)
    np.testing.assert_allclose(drift_disturbance(0.05, 2.0, n, T, np.random.default_rng(1)),
                               0.05 * np.sin(2 * math.pi * np.arange(n) * T / 2.0
                                             + np.random.default_rng(1).uniform(0.0, 2 * math.pi)), atol=1e-15)
    direct = simulate_closed_loop(TRUTH, sample_time=T, reference=r, controller_type="pid", **GAINS,
                                  settings=LoopSettings(encoder_resolution=cfg.encoder_resolution),
                                  disturbance=noise + drift)
    np.testing.assert_array_equal(logged.x_meas, direct.x_meas)
    assert np.max(np.abs(logged.x_meas - run_loop(TRUTH, TwinConfig(), np.random.default_rng(11), reference=r,
                                                   controller={"type": "pid", **GAINS}).x_meas)) > 1e-5


# --- the truth file and the CLI ----------------------------------------------------------------

def test_the_truth_file_records_the_effects_and_reads_them_back(tmp_path):
    effects = UnmodelledEffects(drive_delay_samples=1, mode_frequency_hz=38.0, mode_participation=0.02,
                                coulomb_variation=0.35, drift_V=0.01)
    doc = {"twin": {"config": json.loads(json.dumps(config_dict(TwinConfig(effects=effects))))}}
    assert effects_of_truth(doc) == effects
    assert "effects" not in config_dict(TwinConfig())  # off: the truth file of before
    assert effects_of_truth({"twin": {"config": config_dict(TwinConfig())}}) == UnmodelledEffects()
    with pytest.raises(MillIdentError, match=r"unknown key\(s\) \['delay'\]"):
        UnmodelledEffects.from_dict({"delay": 1})


@pytest.fixture()
def captured(monkeypatch):
    """`mill-ident simulate` with the campaign writer replaced: records the config it was given."""
    import mill_ident.cli.simulate as cli_simulate

    seen = {}

    def fake_make_campaign(truth, out_dir, *, seed, config):
        seen["config"] = config
        out_dir.mkdir()
    monkeypatch.setattr(cli_simulate, "make_campaign", fake_make_campaign)
    return seen


def test_simulate_options_set_the_effects(tmp_path, captured):
    result = CliRunner().invoke(main, ["simulate", "--out", str(tmp_path / "c"), "--drive-delay", "2",
                                       "--mode", "38,0.04,0.05", "--coulomb-variation", "0.35,200",
                                       "--drift", "0.01"])
    assert result.exit_code == 0, result.output
    assert captured["config"].effects == UnmodelledEffects(
        drive_delay_samples=2, mode_frequency_hz=38.0, mode_damping=0.04, mode_participation=0.05,
        coulomb_variation=0.35, coulomb_wavelength_mm=200.0, drift_V=0.01)
    result = CliRunner().invoke(main, ["simulate", "--out", str(tmp_path / "d")])
    assert result.exit_code == 0, result.output
    assert captured["config"].effects == UnmodelledEffects()


@pytest.mark.parametrize("args, message", [
    (["--mode", "38,0.04"], "'--mode': '38,0.04': expected HZ,DAMPING,PARTICIPATION (3 numbers"),
    (["--mode", "38,0.04,0.95"], "mode_participation must be a number in [0, 0.9], got 0.95"),
    (["--mode", "0,0.04,0.05"], "a structural mode needs mode_frequency_hz > 0"),
    (["--mode", "38,x,0.05"], "'x' is not a number"),
    (["--coulomb-variation", "0.35,-1"], "coulomb_wavelength_mm must be > 0, got -1.0"),
    (["--coulomb-variation", "1.2"], "coulomb_variation must be a number in [0, 0.9], got 1.2"),
    (["--drift", "nan"], "'nan' is not a finite number"),
    (["--drift", "0.1,60,3"], "expected V[,PERIOD_S] (1 to 2 numbers"),
    (["--drive-delay", "-1"], "'--drive-delay': -1 is not in the range 0<=x<=100"),
    (["--preset", "rotary", "--drift", "0.1"], "the rotary twin does not simulate unmodelled effects"),
])
def test_simulate_refuses_bad_effects_with_exit_2_naming_them(tmp_path, captured, args, message):
    result = CliRunner().invoke(main, ["simulate", "--out", str(tmp_path / "c"), *args])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "config" not in captured and not (tmp_path / "c").exists()
