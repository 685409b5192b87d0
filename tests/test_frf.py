"""The measured frequency response and what its difference from the model's means (validate/frf*.py, issue 22).

Each check reads one frf run of the thesis-x twin (twin/experiments.frf_run through
tests/frf_twin.py, written and loaded as a campaign: a 10 mm/s jog under the rig's PID
with a 1 s multisine of 1-200 Hz in r, 10 periods after 1 s of settling, process noise 0.002 V,
encoder 2e-5 mm, 1 ms), with the twin's unmodelled effects (twin/effects.py) where a defect is
wanted, and compares it with the truth's own model (the fit is not under test). The Welch path
reads a non-periodic stand-in run (tests/frf_data.py).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from frf_data import frf_run  # noqa: E402
from frf_twin import twin_frf_run, twin_run  # noqa: E402

from mill_ident.errors import StageError  # noqa: E402
from mill_ident.twin.effects import UnmodelledEffects  # noqa: E402
from mill_ident.twin.presets import preset  # noqa: E402
from mill_ident.validate.frf import measure_frf  # noqa: E402
from mill_ident.validate.frf_compare import (DELAY_TOLERANCE_SAMPLES, Z_CRITICAL, compare_frf,  # noqa: E402
                                             misfit_threshold)
from mill_ident.validate.frf_model import friction_slope_V_s_per_mm, model_frf  # noqa: E402
from mill_ident.validate.frf_point import compare_tracking_point, tracking_frequency_hz  # noqa: E402
from mill_ident.validate.replay import replay_run  # noqa: E402

TRUTH, _ = preset("thesis-x")
T = 1e-3


def passed(comparison) -> dict[str, bool | None]:
    return {f.test: f.passed for f in comparison.findings()}


DELAY = UnmodelledEffects(drive_delay_samples=1)
MODE = UnmodelledEffects(mode_frequency_hz=38.0, mode_damping=0.04, mode_participation=0.02)


@pytest.fixture(scope="module")
def correct():
    """The matching twin, seed 0: measured and compared with the truth."""
    measured = measure_frf(twin_frf_run(0))
    return measured, compare_frf(measured, TRUTH)


# --- the model's own response -------------------------------------------------------------------

def test_the_model_response_is_the_analytic_zoh_of_k_over_s_s_plus_kc():
    """ZOH of K/(s(s + a)): G(z) = (K/a) [(T - q/a) z + (q/a - T e^{-aT})] / ((z - 1)(z - e^{-aT})), q = 1 - e^{-aT}."""
    f = np.array([0.5, 3.0, 38.0, 200.0, 450.0])
    c = friction_slope_V_s_per_mm(TRUTH, 20.0)
    K = TRUTH.motor.K
    a = K * c
    e = math.exp(-a * T)
    q = 1 - e
    z = np.exp(2j * np.pi * f * T)
    expected = (K / a) * ((T - q / a) * z + (q / a - T * e)) / ((z - 1) * (z - e))
    np.testing.assert_allclose(model_frf(TRUTH, f, T, 20.0), expected, rtol=1e-9)


def test_the_friction_slope_is_viscous_plus_the_stribeck_slope():
    """dF_ss/dv = a2 - 2 a1 v / v0^2 exp(-(v/v0)^2) (model.md's map, v > 0); c_v without a friction section."""
    fr = TRUTH.friction
    for v in (2.0, 20.0):
        expected = fr.a2 - 2 * fr.a1 * v / fr.v0 ** 2 * math.exp(-(v / fr.v0) ** 2)
        assert friction_slope_V_s_per_mm(TRUTH, v) == pytest.approx(expected, rel=1e-6, abs=1e-9)
    assert friction_slope_V_s_per_mm(TRUTH.with_(friction=None), 20.0) == TRUTH.motor.c_v
    with pytest.raises(StageError, match="too slow"):
        friction_slope_V_s_per_mm(TRUTH, 0.01)


# --- the measurement ----------------------------------------------------------------------------

def test_the_measured_frf_matches_the_true_frf_within_its_uncertainty(correct):
    """Over the band where both coherences are >= 0.9, |G - G_true|^2 / var(G) ~ F(2, 14) (frf.py):
    P(|G - G_true| <= 2 std) = 1 - (1 + 8/18)^-9 = 96.3 % (nu = 2 (10 - 1) = 18). Required: at
    least 90 % of the ~200 frequencies inside 2 std (4.7 binomial standard deviations under 96.3 %)
    and at most 1 % outside 4 std (expected 0.01 %); measured 98 % and 0 on seed 0. The same
    check against a model with K 2 % off must fail: the uncertainty is small enough to see it
    (measured 22 % inside)."""
    measured, comparison = correct
    band = measured.excited & (measured.coherence >= 0.9)
    assert np.count_nonzero(band) >= 190
    g_true = model_frf(TRUTH, measured.f_hz[band], T, measured.speed_mm_s, positions_mm=measured.crossed_positions_mm())
    std = np.sqrt(measured.variance_mm2_per_V2[band])
    error = np.abs(measured.response_mm_per_V[band] - g_true) / std
    assert 1 - (1 + 8 / measured.noise_dof) ** (-measured.noise_dof / 2) == pytest.approx(0.963, abs=1e-3)
    assert np.mean(error <= 2) >= 0.90
    assert np.mean(error > 4) <= 0.01
    off = model_frf(TRUTH.with_(motor=replace(TRUTH.motor, K=1.02 * TRUTH.motor.K)), measured.f_hz[band], T,
                    measured.speed_mm_s, positions_mm=measured.crossed_positions_mm())
    assert np.mean(np.abs(measured.response_mm_per_V[band] - off) / std <= 2) < 0.35
    assert measured.periodic and measured.n_averages == 10
    assert measured.speed_mm_s == pytest.approx(10.0, rel=1e-3)


def test_the_relative_errors_are_those_of_the_variance(correct):
    """The band's lines measured to 0.42 % (median; 1.8 % at worst from 3 Hz up, seed 0)."""
    measured, _ = correct
    e = measured.excited & (measured.coherence >= 0.9)
    expected = np.sqrt(measured.variance_mm2_per_V2[e] / 2) / np.abs(measured.response_mm_per_V[e])
    np.testing.assert_allclose(measured.magnitude_std_relative[e], expected)
    np.testing.assert_allclose(measured.phase_std_rad[e], expected)
    assert np.median(expected) < 0.006 and np.max(expected[measured.f_hz[e] >= 3]) < 0.025


# --- a correct model passes ---------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_correct_model_passes(seed, correct):
    """On the matching rig every finding passes (over 20 seeds: experiments/frf_false_alarms.py)."""
    comparison = correct[1] if seed == 0 else compare_frf(measure_frf(twin_frf_run(seed)), TRUTH)
    assert passed(comparison) == {"frf.delay": True, "frf.gain": True, "frf.mode": True}
    assert abs(comparison.delay_samples) < 0.01 and abs(comparison.gain - 1) < 0.002
    assert comparison.misfit < comparison.misfit_threshold and comparison.mode is None


def test_the_misfit_threshold_is_the_quantile_of_a_sum_of_f_terms():
    """Satterthwaite's c chi^2(m) against a Monte Carlo of sums of 200 F(2, 14) terms: within 2 %."""
    rng = np.random.default_rng(0)
    sums = stats.f.rvs(2, 14, size=(5000, 200), random_state=rng).sum(axis=1)
    assert misfit_threshold(200, 14, 0.01) == pytest.approx(np.quantile(sums, 0.99), rel=0.02)


# --- what the difference means ------------------------------------------------------------------

def test_a_one_sample_drive_delay_is_found_as_one_sample():
    comparison = compare_frf(measure_frf(twin_frf_run(0, DELAY)), TRUTH)
    assert passed(comparison) == {"frf.delay": False, "frf.gain": True, "frf.mode": True}
    assert comparison.delay_samples == pytest.approx(1.0, abs=0.25)
    delay = next(f for f in comparison.findings() if f.test == "frf.delay")
    assert delay.message == "the drive applies the command 1.0 sample (1.0 ms) late"
    assert delay.statistic > Z_CRITICAL == delay.threshold
    assert delay.statistic == pytest.approx((comparison.delay_samples - DELAY_TOLERANCE_SAMPLES)
                                            / (comparison.delay_std_s / T))
    assert {(q.name, q.unit) for q in delay.quantities} >= {("delay", "samples"), ("delay_time", "ms")}


def test_a_structural_mode_is_found_with_its_frequency_and_damping():
    """38 Hz, zeta 0.04, participation 0.02: frequency within 25 %, damping within a factor 1.5, participation
    within 25 %; gain and delay read from the fit with the mode, so they pass."""
    comparison = compare_frf(measure_frf(twin_frf_run(0, MODE)), TRUTH)
    assert passed(comparison) == {"frf.delay": True, "frf.gain": True, "frf.mode": False}
    mode = comparison.mode
    assert mode.frequency_hz == pytest.approx(38.0, rel=0.25)
    assert 0.04 / 1.5 <= mode.damping <= 0.04 * 1.5
    assert mode.participation == pytest.approx(0.02, rel=0.25)
    finding = next(f for f in comparison.findings() if f.test == "frf.mode")
    assert finding.message.startswith("a resonance at 38 Hz, zeta ~ 0.04, that the rigid model does not have")
    assert finding.statistic > finding.threshold


@pytest.mark.parametrize("error", [0.10, -0.10])
def test_a_gain_error_is_found_as_its_size(error, correct):
    """The model's K is 1/(1 + error) of the truth's: the measured gain is (1 + error) times the model's."""
    measured, _ = correct
    model = TRUTH.with_(motor=replace(TRUTH.motor, K=TRUTH.motor.K / (1 + error)))
    comparison = compare_frf(measured, model)
    assert passed(comparison) == {"frf.delay": True, "frf.gain": False, "frf.mode": True}
    assert comparison.gain - 1 == pytest.approx(error, abs=0.01)
    gain = next(f for f in comparison.findings() if f.test == "frf.gain")
    side = "above" if error > 0 else "below"
    assert gain.message.startswith(f"the gain is {abs(100 * (comparison.gain - 1)):.1f} % {side} the model's: "
                                   f"the data imply K = 342.")


def test_the_welch_path_finds_a_mode_in_a_non_periodic_excitation():
    """Random phases, no period: Hann segments of 1 s; the mode found as in the periodic case."""
    measured = measure_frf(frf_run(0, periodic=False, periods=16, mode=(38.0, 0.04, 0.02)), nperseg=1000)
    assert not measured.periodic and measured.n_averages == 16
    comparison = compare_frf(measured, TRUTH)
    assert passed(comparison) == {"frf.delay": True, "frf.gain": True, "frf.mode": False}
    assert comparison.mode.frequency_hz == pytest.approx(38.0, rel=0.25)


# --- runs that cannot be analysed ---------------------------------------------------------------

def unusable_reason(run, **kwargs) -> str:
    findings = compare_frf(measure_frf(run, **kwargs), TRUTH).findings()
    assert len(findings) == 1 and findings[0].passed is None and findings[0].test == "frf"
    return findings[0].message


def test_runs_that_cannot_be_analysed_are_not_run_with_the_reason(correct):
    run = twin_frf_run(0)
    ramp = replace(run, r=run.r[0] + 10.0 * run.t)
    assert "no excitation" in unusable_reason(ramp)
    assert "too short" in unusable_reason(replace(run, t=run.t[:4000], x=run.x[:4000], u=run.u[:4000],
                                                  r=run.r[:4000]))
    saturated = replace(run, u=np.where(np.arange(run.t.size) == 5000, 10.0, run.u))
    assert "saturated" in unusable_reason(saturated)
    on_command = replace(run, excitation=replace(run.excitation, added_to="command"))
    assert "added to the command" in unusable_reason(on_command)
    quiet = twin_frf_run(0, frf_amplitude=2e-5, frf_periods=4)
    assert "coherence of 0.9 or more" in unusable_reason(quiet)


def test_bad_input_is_an_error_naming_what_was_expected(correct):
    run = twin_frf_run(0)
    with pytest.raises(StageError, match="no r column"):
        measure_frf(replace(run, r=None))
    with pytest.raises(StageError, match="not a whole number of samples"):
        measure_frf(run, period_s=0.0015)
    with pytest.raises(StageError, match="period must be a number > 0"):
        measure_frf(run, period_s=-1.0)
    with pytest.raises(StageError, match="coherence_min"):
        compare_frf(correct[0], TRUTH, coherence_min=1.5)


# --- the tracking run at its one frequency ------------------------------------------------------

@pytest.fixture(scope="module")
def tracking():
    """The matching twin's tracking run, seed 0 (5 mm at 0.4 Hz, compensation from 25 s)."""
    return twin_run(0, "tracking")


def test_the_tracking_run_at_its_frequency_matches_a_correct_model(tracking):
    """Before and after the compensation switch, within the 2 % tolerance (measured 0.0 % and 0.0 %)."""
    assert tracking_frequency_hz(tracking) == pytest.approx(0.4, abs=1e-9)
    points = compare_tracking_point(tracking, replay_run(tracking, TRUTH))
    assert [p.span for p in points] == ["before compensation", "after compensation"]
    for point in points:
        finding = point.finding()
        assert finding.passed is True and finding.test == "frf.tracking"
        assert abs(point.ratio - 1) < 0.005 and point.noise_dof == 2 * (9 - 1)


def test_the_tracking_run_at_its_frequency_sees_a_wrong_k(tracking):
    """The model's K 10 % low: at 0.4 Hz mostly friction, so the ratio moves by only ~3.3 % (0.9 % gain,
    1.8 deg), still beyond the tolerance; a delay of one sample moves it by 0.14 deg and is not seen."""
    model = TRUTH.with_(motor=replace(TRUTH.motor, K=TRUTH.motor.K / 1.1))
    findings = [p.finding() for p in compare_tracking_point(tracking, replay_run(tracking, model))]
    assert [f.passed for f in findings] == [False, False]
    assert "differs from the replay's by more than 2 %" in findings[1].message
    delayed = twin_run(0, "tracking", DELAY)
    assert all(p.finding().passed for p in compare_tracking_point(delayed, replay_run(delayed, TRUTH)))
