"""The disturbance's spectral shape (identify/noise_shape.py) and its fit in the bootstrap.

The arithmetic of the octave bands is checked on white and shaped noise of known spectrum; the
fit (`bootstrap.estimate_noise_level`) on static runs of the shipped campaign re-made with a
disturbance of known shape: the shape must come back, and a white one must come back white.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mill_ident.identify import noise_shape
from mill_ident.identify.bootstrap import NoiseLevel, campaign_rig, estimate_noise_level, replicate_campaign

T = 0.001
N = 2 ** 15


def test_octave_edges_halve_from_nyquist_and_keep_enough_bins_in_every_band():
    bin_hz = noise_shape.bin_width_hz(T, N)
    edges = noise_shape.octave_edges(0.5 / T, bin_hz)
    assert edges[0] == 0.0 and edges[-1] == 500.0
    assert np.allclose(edges[2:] / edges[1:-1], 2.0)
    assert np.all(np.diff(edges) >= noise_shape.MIN_BINS * bin_hz)
    assert edges[1] / 2 < noise_shape.MIN_BINS * bin_hz  # no further split was possible
    with pytest.raises(ValueError, match="positive Nyquist"):
        noise_shape.octave_edges(0.0, bin_hz)
    with pytest.raises(ValueError, match="at least 128 samples"):
        noise_shape.welch_segment(100)


def test_unit_gains_leave_white_noise_unchanged():
    xi = np.random.default_rng(0).standard_normal(N - 7)
    edges = noise_shape.octave_edges(500.0, noise_shape.bin_width_hz(T, xi.size))
    ones = np.ones(len(edges) - 1)
    assert np.allclose(noise_shape.shape_noise(xi, T, edges, ones), xi, atol=1e-12)
    gains, rms = noise_shape.normalise(edges, ones, T, xi.size)
    assert rms == pytest.approx(1.0) and np.allclose(gains, 1.0)


def test_white_noise_has_the_power_of_each_band_in_proportion_to_its_width():
    xi = 0.3 * np.random.default_rng(1).standard_normal(N)
    edges = noise_shape.octave_edges(500.0, noise_shape.bin_width_hz(T, N))
    powers = noise_shape.band_powers(xi, T, edges)
    assert powers.sum() == pytest.approx(0.09, rel=0.03)
    share, expected = powers / powers.sum(), np.diff(edges) / 500.0
    wide = np.diff(edges) >= 64 * noise_shape.bin_width_hz(T, N)
    assert share[wide] == pytest.approx(expected[wide], rel=0.1)
    # a band of a few bins (7 half-overlapping segments) scatters: chi-square of ~20-80 degrees of freedom
    assert share == pytest.approx(expected, rel=0.6)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(0.5, 2.0), min_size=9, max_size=9), st.integers(0, 2 ** 16))
def test_shaped_noise_keeps_its_variance_and_has_the_band_powers_of_its_gains(raw, seed):
    xi = np.random.default_rng(seed).standard_normal(N)
    edges = noise_shape.octave_edges(500.0, noise_shape.bin_width_hz(T, N))
    gains, _ = noise_shape.normalise(edges, np.resize(np.asarray(raw), len(edges) - 1), T, N)
    shaped = noise_shape.shape_noise(xi, T, edges, gains)
    assert np.var(shaped) == pytest.approx(1.0, rel=0.1)
    ratio = noise_shape.band_powers(shaped, T, edges) / noise_shape.band_powers(xi, T, edges)
    # Welch's window leaks power across an edge where the gain steps (16x in power here at most):
    # only bands of many bins are exact
    wide = np.diff(edges) >= 64 * noise_shape.bin_width_hz(T, N)
    assert np.sqrt(ratio[wide]) == pytest.approx(gains[wide], rel=0.1)


def test_coherence_is_one_for_a_filtered_drive_and_near_zero_for_an_unrelated_response():
    rng = np.random.default_rng(2)
    drive = rng.standard_normal(N)
    edges = noise_shape.octave_edges(500.0, noise_shape.bin_width_hz(T, N))
    filtered = np.convolve(drive, [0.5, 0.3, 0.2], mode="same")
    assert noise_shape.band_coherence(drive, filtered, T, edges) == pytest.approx(1.0, abs=0.02)
    unrelated = noise_shape.band_coherence(drive, rng.standard_normal(N), T, edges)
    # the chance coherence of 7 half-overlapping segments is about 0.15, well under the threshold
    assert np.all(unrelated < 0.3) and noise_shape.MIN_COHERENCE >= 0.5


def test_bands_the_loop_does_not_pass_take_the_nearest_fitted_gain():
    gains = np.array([4.0, 3.0, 9.0, 9.0, 2.0, 9.0])
    known = np.array([True, True, False, False, True, False])
    assert list(noise_shape.fill_from_neighbours(gains, known)) == [4.0, 3.0, 3.0, 2.0, 2.0, 2.0]
    assert list(noise_shape.fill_from_neighbours(gains, np.zeros(6, bool))) == [1.0] * 6


def test_a_gain_of_zero_everywhere_is_refused():
    with pytest.raises(ValueError, match="must not all be 0"):
        noise_shape.normalise(np.array([0.0, 250.0, 500.0]), np.zeros(2), T, 1000)


# --- the fit, on static runs re-made with a known disturbance ---------------------------------------

@pytest.fixture(scope="module")
def static_runs(default_fit):
    """Four static runs of the shipped campaign, and its fit's parameters and rig."""
    campaign = default_fit.campaign
    runs = campaign.runs_of("static")
    chosen = tuple(runs[i] for i in (0, 5, 10, 15))
    return dataclasses.replace(campaign, runs=chosen), default_fit.params, campaign_rig(campaign)


def _made_with(static_runs, noise):
    campaign, params, rig = static_runs
    return replicate_campaign(campaign, params, noise, rig=rig, kinds=("static",), seed=3, index=0)


#: The estimator's sampling distribution for a white disturbance of 0.002 V on these four runs,
#: measured over the replicate's seeds 0-49 (issue 28; the loop of the test below over ``seed``):
#: noise_std_V mean 0.001974 V, standard deviation 7.0e-5 V (3.5 %); white_std_V mean 0.001968 V,
#: sd 5.6e-5 V; band gains, lowest band first, mean 1.070, 0.991, 1.000, 0.999 (then the same),
#: sd 0.069, 0.046, 0.014, 0.0017 (the lowest bands hold the fewest spectral bins). Seed 3 gives
#: 0.002098 V here (1.8 sd above the mean). Each tolerance is the measured bias from the truth plus
#: 4 sd, so that any seed, and any machine's last bits, pass with a chance of failing near 1e-4.
WHITE_LEVEL_TOLERANCE_V = 0.000026 + 4 * 0.000070
WHITE_PART_TOLERANCE_V = 0.000032 + 4 * 0.000056
#: per band, lowest first; every band above the third: 0.0012 + 4 * 0.0017
WHITE_GAIN_TOLERANCES = (0.070 + 4 * 0.069, 0.009 + 4 * 0.046, 0.0001 + 4 * 0.014)
WHITE_GAIN_TOLERANCE_HIGH_BANDS = 0.0012 + 4 * 0.0017


def test_a_white_disturbance_is_found_white_and_at_its_level(static_runs):
    campaign, params, rig = static_runs
    made = _made_with(static_runs, NoiseLevel(0.002, {}, {}, "test"))
    found = estimate_noise_level(made, params, rig=rig)
    assert found.noise_std_V == pytest.approx(0.002, abs=WHITE_LEVEL_TOLERANCE_V)
    assert found.white_std_V == pytest.approx(0.002, abs=WHITE_PART_TOLERANCE_V)
    gains = np.asarray(found.band_gains)
    assert gains.size == 7
    tolerances = np.r_[WHITE_GAIN_TOLERANCES, [WHITE_GAIN_TOLERANCE_HIGH_BANDS] * (gains.size - 3)]
    assert np.all(np.abs(gains - 1.0) <= tolerances), (gains, tolerances)
    assert found.to_dict()["spectrum"] == "shaped" and "octave bands" in found.source


def test_a_low_frequency_disturbance_is_found_with_its_shape(static_runs):
    campaign, params, rig = static_runs
    edges = estimate_noise_level(campaign, params, rig=rig).band_edges_hz
    true_gains = np.where(np.asarray(edges[1:]) <= 31.25, 4.0, 0.5)
    made = _made_with(static_runs, NoiseLevel(0.002, {}, {}, "test", band_edges_hz=edges,
                                              band_gains=tuple(true_gains)))
    found = estimate_noise_level(made, params, rig=rig)
    white = estimate_noise_level(made, params, rig=rig, spectrum="white")
    assert white.band_gains == () and white.white_std_V is None
    assert found.band_edges_hz == edges
    gains = np.asarray(found.band_gains)
    expected, _ = noise_shape.normalise(np.asarray(edges), true_gains, campaign.runs[0].sample_time,
                                        campaign.runs[0].n_samples)
    # measured: [4.55, 4.34, 0.625, ...] against [4.63, 4.63, 0.579, ...]; the bands above the
    # loop's bandwidth (the encoder's quantisation there) take the level of the last one it passes
    assert gains == pytest.approx(expected, rel=0.2)
    assert gains[:2].min() > 3 * gains[2:].max()
    assert found.noise_std_V == pytest.approx(0.002, rel=0.2)
    # a white disturbance matched below 20 Hz only would put 4x too much power above 50 Hz
    assert white.noise_std_V > 2 * found.noise_std_V * expected[-1]


def test_runs_too_short_for_a_spectrum_keep_the_white_level(static_runs):
    """A campaign whose closed-loop runs are all shorter than a spectrum needs gets the white level,
    and says so; one short run among long ones is left out of the shape only."""
    campaign, params, rig = static_runs
    n = noise_shape.MIN_SAMPLES  # after the 10 % start left out, fewer than MIN_SAMPLES remain

    def cut(run):
        return dataclasses.replace(run, t=run.t[:n], u=run.u[:n], x=run.x[:n], r=run.r[:n])

    short = dataclasses.replace(campaign, runs=tuple(cut(r) for r in campaign.runs))
    found = estimate_noise_level(short, params, rig=rig)
    assert found.band_gains == () and "no run is long enough" in found.source
    assert found.noise_std_V > 0
    mixed = dataclasses.replace(campaign, runs=(cut(campaign.runs[0]),) + campaign.runs[1:])
    found = estimate_noise_level(mixed, params, rig=rig)
    assert len(found.band_gains) > 0 and "median over 3 of those runs" in found.source
    assert set(found.per_run) == {r.file for r in campaign.runs}
