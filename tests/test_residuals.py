"""The residual test (validate/residuals.py): its size on coloured noise, its power, the shipped campaign.

The twin's false-alarm and power tables over seeds are experiments/residual_calibration.py's;
here only seeded synthetic draws (a few seconds) and one replay of the shipped campaign.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal as sps
from scipy import stats

import mill_ident as mi
from mill_ident.errors import StageError
from mill_ident.validate.replay import Replay
from mill_ident.validate.residuals import TEST_NAME, residual_test, residual_tests

ROOT = Path(__file__).resolve().parents[1]
N_SAMPLES = 1500
DRAWS = 200


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """BLAS on one thread, as validate runs the tests (`validate_campaign`): beside the suite's other
    worker, a two-thread OpenBLAS on these small least-squares problems ran the size tests 10x slower."""
    from mill_ident.model.threads import single_thread_blas

    with single_thread_blas():
        yield
ALPHA = 0.05


def synthetic_replay(residual: np.ndarray, exogenous: np.ndarray, *, closed_loop: bool = False) -> Replay:
    """A replay whose residual x_measured - x_replayed is ``residual`` and whose exogenous signal
    (u open loop, r closed loop) is ``exogenous``."""
    n = residual.size
    t = np.arange(n) * 1e-3
    zeros = np.zeros(n)
    return Replay(t=t, x_measured=residual + 5.0, x_replayed=np.full(n, 5.0), u_measured=exogenous,
                  u_replayed=exogenous, r=exogenous if closed_loop else None, u_comp_replayed=None,
                  u_comp_measured=None, mode="closed_loop" if closed_loop else "open_loop",
                  compensation_source="none", sample_time=1e-3, x0=5.0, v0=float(zeros[0]))


def ar2_noise(rng: np.random.Generator, n: int) -> np.ndarray:
    """Coloured residual: white noise through 1 / (1 - 1.6 q^-1 + 0.8 q^-2) (poles 0.89 at +-26 deg)."""
    return sps.lfilter([1.0], [1.0, -1.6, 0.8], rng.standard_normal(n))


def sinusoid(n: int, cycles: float = 12.0) -> np.ndarray:
    return np.sin(2 * np.pi * cycles * np.arange(n) / n)


def broadband(rng: np.random.Generator, n: int) -> np.ndarray:
    """An exogenous signal of its own colour: white noise through a low-pass, independent of the residual."""
    b, a = sps.butter(2, 0.2)
    return sps.lfilter(b, a, rng.standard_normal(n))


def binomial_bounds(draws: int, p: float, tail: float = 1e-4) -> tuple[int, int]:
    """Counts outside which a Binomial(draws, p) falls with probability < tail on each side."""
    return int(stats.binom.ppf(tail, draws, p)), int(stats.binom.isf(tail, draws, p))


@pytest.mark.parametrize("kind", ["sinusoid", "broadband"])
def test_size_on_coloured_noise(kind):
    """A residual of AR(2) noise independent of the exogenous signal: T^2 exceeds its threshold at the
    nominal rate (5 %) over 200 seeded draws, within the binomial bounds of that rate (1e-4 each
    side); the explained-share floor then keeps every such draw from firing."""
    rng = np.random.default_rng(22)
    significant = fired = 0
    for _ in range(DRAWS):
        s = sinusoid(N_SAMPLES) if kind == "sinusoid" else broadband(rng, N_SAMPLES)
        test = residual_test(synthetic_replay(ar2_noise(rng, N_SAMPLES), s), run="x.csv", significance=ALPHA)
        assert test.passed is not None, test.reason
        significant += test.significant
        fired += test.passed is False
    low, high = binomial_bounds(DRAWS, ALPHA)
    assert low <= significant <= high, f"{significant} of {DRAWS} significant, expected {low}..{high} at {ALPHA}"
    assert fired == 0


def test_sinusoid_spans_two_directions_broadband_all_lags():
    rng = np.random.default_rng(1)
    e = ar2_noise(rng, N_SAMPLES)
    assert residual_test(synthetic_replay(e, sinusoid(N_SAMPLES))).rank == 2
    assert residual_test(synthetic_replay(e, rng.standard_normal(N_SAMPLES))).rank == 21
    assert 15 <= residual_test(synthetic_replay(e, broadband(rng, N_SAMPLES))).rank <= 21  # smooth: fewer


def test_power_on_a_filtered_copy_of_the_exogenous_signal():
    """A residual holding the exogenous signal delayed 2 samples through a first-order lag (at 0.4
    of the noise's standard deviation): fires on each of 10 draws, naming lag 2 among the lags."""
    rng = np.random.default_rng(5)
    n = 6000
    for _ in range(10):
        s = broadband(rng, n)
        noise = ar2_noise(rng, n)
        leak = sps.lfilter([0.0, 0.0, 1.0], [1.0, -0.5], s)
        e = noise + 0.4 * np.std(noise) / np.std(leak) * leak
        test = residual_test(synthetic_replay(e, s, closed_loop=True), run="frf.h5", significance=0.01)
        assert test.passed is False, test
        assert 2 in test.significant_lags()
        (finding,) = test.findings()
        assert finding.test == TEST_NAME and finding.run == "frf.h5" and finding.passed is False
        assert finding.statistic > finding.threshold >= 0.05  # the explained share and its threshold
        assert "correlated with the reference" in finding.message and "frf.h5" in finding.message


def test_sinusoidal_model_error_is_not_absorbed_by_the_whitener():
    """A residual that holds a sinusoid at the exogenous signal's frequency (amplitude 1.0 of the
    noise's sd, phase 1 rad): the autoregression is fitted with the exogenous block in, so it does not
    model the sinusoid away, and the test fires on each of 10 draws."""
    rng = np.random.default_rng(9)
    n = 6000
    s = sinusoid(n, cycles=40.0)
    k = np.arange(n)
    for _ in range(10):
        noise = ar2_noise(rng, n)
        e = noise + 1.0 * np.std(noise) * np.sin(2 * np.pi * 40.0 * k / n + 1.0)
        assert residual_test(synthetic_replay(e, s), significance=0.01).passed is False


def test_a_free_sensitivity_explains_a_parameter_error():
    """The residual is a parameter error's trace (a scaled copy of a sensitivity) plus noise: with the
    sensitivity as a free nuisance the test passes; with a standard deviation far below the error
    (bounded) it fires; with one above it passes."""
    rng = np.random.default_rng(3)
    n = 6000
    s = broadband(rng, n)
    sensitivity = sps.lfilter([0.0, 0.5], [1.0, -0.9], s)  # mm per unit of theta
    noise = ar2_noise(rng, n) * 0.01
    e = noise + 0.02 * sensitivity  # theta off by 0.02
    replay = synthetic_replay(e, s)
    assert residual_test(replay, significance=0.01).passed is False
    free = residual_test(replay, sensitivities={"K": sensitivity}, significance=0.01)
    assert free.passed is True and free.nuisance == ("K",)
    assert residual_test(replay, sensitivities={"K": sensitivity}, parameter_sd={"K": 1e-4},
                         significance=0.01).passed is False
    bounded = residual_test(replay, sensitivities={"K": sensitivity}, parameter_sd={"K": 0.02},
                            significance=0.01)
    assert bounded.passed is True and bounded.bounded == ("K",)


def test_runs_it_cannot_judge_say_why():
    rng = np.random.default_rng(0)
    e = ar2_noise(rng, N_SAMPLES)
    constant = residual_test(synthetic_replay(e, np.full(N_SAMPLES, 0.7)), run="rigid.csv")
    assert constant.passed is None and "constant" in constant.reason
    (finding,) = constant.findings()
    assert finding.passed is None and math.isnan(finding.statistic) and "rigid.csv" in finding.message
    step = np.where(np.arange(10000) < 500, 0.0, -4.0)  # as the shipped step run: at 0.5 s of 10 s
    one_event = residual_test(synthetic_replay(ar2_noise(rng, 10000), step, closed_loop=True), run="step.csv")
    assert one_event.passed is None and "one event" in one_event.reason
    short = residual_test(synthetic_replay(e[:100], sinusoid(100)))
    assert short.passed is None and "samples" in short.reason


def test_bad_arguments_raise():
    rng = np.random.default_rng(0)
    replay = synthetic_replay(ar2_noise(rng, N_SAMPLES), sinusoid(N_SAMPLES))
    with pytest.raises(StageError, match="significance"):
        residual_test(replay, run="a.csv", significance=1.5)
    with pytest.raises(StageError, match="sensitivity 'K'.*1500 samples"):
        residual_test(replay, sensitivities={"K": np.ones(10)})


def test_shipped_campaign_passes():
    """The shipped campaign replayed on its golden parameters: no residual test fires; the step run is
    one event (not judged); the tests of the whole campaign (sensitivity replays included) are cheap."""
    campaign = mi.load_campaign(ROOT / "datasets" / "thesis-x")
    document = mi.read_fit(ROOT / "tests" / "golden" / "thesis-x" / "params.json")
    validation = mi.validate_campaign(campaign, document.params)
    tests = residual_tests(validation, campaign, document.params)
    by_kind = {t.kind: t for t in tests}
    assert set(by_kind) == {"rigid", "dynamic", "step", "tracking", "frf"}
    assert all(t.passed is not False for t in tests), [t.message() for t in tests]
    assert by_kind["step"].passed is None and "one event" in by_kind["step"].reason
    assert by_kind["dynamic"].passed is True and by_kind["dynamic"].rank >= 1
    assert by_kind["frf"].passed is True
    assert all(t.significance == pytest.approx(0.01 / 5) for t in tests)
    # validate made the same tests, at the same size, into its verdict
    made = {run.kind: run.adequacy.residuals for run in validation.runs}
    assert set(made) == set(by_kind)
    for kind, test in by_kind.items():
        assert made[kind].significance == test.significance
        assert made[kind].statistic == pytest.approx(test.statistic, nan_ok=True), kind
    assert by_kind["rigid"].explained_fraction < 0.05
    tested = by_kind["dynamic"]
    assert tested.cross_correlation.shape == tested.lags_samples.shape == (21,)
    assert tested.autocorrelation_residual[0] == pytest.approx(1.0)
    assert np.all(np.abs(tested.cross_correlation) <= 1.0)
