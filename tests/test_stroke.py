"""The stroke test (validate/stroke.py): the steady friction along the stroke (issue 22, item 3).

Cheap checks only; the false-alarm and size calibration over seeds, with fitted parameters, is
experiments/stroke_calibration.py.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial import legendre

from mill_ident.campaign import load_campaign
from mill_ident.errors import StageError
from mill_ident.model.params import FrictionParams, load_params
from mill_ident.validate.stroke import (TEST_DRY, TEST_FORCE, StrokeRun, StrokeSettings, legendre_means, partial_f,
                                        refit, relative_half_range, stroke_friction)

REPO = Path(__file__).resolve().parents[1]
DATASET = REPO / "datasets" / "thesis-x"
GOLDEN = REPO / "tests" / "golden" / "thesis-x" / "params.json"


@pytest.fixture(scope="module")
def twin_static_35(tmp_path_factory):
    """(static runs, truth) of the thesis-x twin, seed 3, dry friction scaled by 1 + 0.35 sin(2 pi x / 400 mm)
    along the stroke: the 20 static runs only (the same streams as `make_campaign`), about 2 s."""
    from mill_ident.campaign import write_campaign
    from mill_ident.twin import experiments as ex
    from mill_ident.twin import preset
    from mill_ident.twin.effects import UnmodelledEffects
    from mill_ident.twin.linear import run_stream
    from mill_ident.twin.rig import perturbed_compensator

    truth, cfg = preset("thesis-x")
    cfg = dataclasses.replace(cfg, effects=UnmodelledEffects(coulomb_variation=0.35))
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(3, "rig_compensator"))
    runs = []
    for i, speed in enumerate(cfg.static_speeds):
        entry, columns = ex.static_run(truth, cfg, run_stream(3, "static", i), rig, speed)
        runs.append(({**entry, "file": entry["file"] + ".csv"}, columns))
    folder = tmp_path_factory.mktemp("stroke") / "twin35"
    write_campaign(folder, {"name": "twin35", "axis": "X", "encoder_resolution": cfg.encoder_resolution}, runs)
    return load_campaign(folder), truth


@pytest.fixture(scope="module")
def shipped():
    """(campaign, golden params) of datasets/thesis-x."""
    return load_campaign(DATASET), load_params(GOLDEN)


def with_dry_variation(runs, friction: FrictionParams, variation: float, wavelength_mm: float = 400.0,
                       center_mm: float = 0.0):
    """The static runs' u with the dry friction scaled by 1 + variation sin(2 pi (x - center) / wavelength)
    (what the closed loop adds at constant speed: the effect is slow against its bandwidth)."""
    out = []
    for run in runs:
        if run.kind == "static":
            g = float(friction.stribeck(np.array([run.speed]))[0])
            scale = variation * np.sin(2 * np.pi * (run.x - center_mm) / wavelength_mm)
            run = dataclasses.replace(run, u=run.u + np.sign(run.speed) * g * scale)
        out.append(run)
    return out


def true_half_range_percent(variation, span_mm, wavelength_mm=400.0, center_mm=0.0):
    """Half-range (%) of 1 + variation sin(...) about its mid-level over the span (the test's measure)."""
    x = np.linspace(span_mm[0], span_mm[1], 2001)
    return 100.0 * relative_half_range(variation * np.sin(2 * np.pi * (x - center_mm) / wavelength_mm))


def test_shipped_campaign_passes(shipped):
    campaign, params = shipped
    result = stroke_friction(campaign, params)
    assert result.ran and len(result.runs) == 20 and result.skipped == ()
    # at most (4, 2) (2 S / 4 = 93 mm >= 2.5 ripple periods; 20 - 5 - 4 - 2 = 9 dof left); the BIC
    # takes the fewest terms on a map without a trend
    assert result.degrees == (1, 1)
    assert StrokeSettings().dry_degree == 4 and StrokeSettings().force_degree == 2
    # the static windows cover -107..79 mm (whole ripple periods of each steady window)
    assert result.span_mm[0] == pytest.approx(-106.6, abs=0.5) and result.span_mm[1] == pytest.approx(78.6, abs=0.5)
    dry, force = result.findings()
    assert (dry.test, force.test) == (TEST_DRY, TEST_FORCE)
    assert dry.passed is True and force.passed is True, (dry.message, force.message)
    assert dry.statistic < dry.threshold and force.statistic < force.threshold
    assert result.dry.half_range < 2.0  # % of g: noise, well under a variation a user would care about
    assert dry.message.startswith("the dry friction does not change measurably along the stroke (-107..79 mm, "
                                  "20 static runs; F = ")
    assert dry.threshold == pytest.approx(17.82, abs=0.01) and force.threshold == pytest.approx(17.82, abs=0.01)
    assert result.residual_std_V < 1e-4  # V: the static map's residuals at the golden params
    units = {q.name: q.unit for q in dry.quantities}
    assert units["dry_friction_change"] == "%" and units["lowest_at"] == "mm" and units["residual_std"] == "V"


@pytest.mark.parametrize("variation", [0.20, 0.35])
def test_dry_variation_found_with_its_size(shipped, variation):
    """The dry friction scaled by ±20 / ±35 % along the stroke: found, size within 25 %, lowest near
    the stroke's low end (the wave is lowest at -100 mm, the span starts at -107 mm)."""
    campaign, params = shipped
    runs = with_dry_variation(campaign.runs, params.friction, variation)
    result = stroke_friction(runs, params)
    dry, force = result.findings()
    assert dry.passed is False, dry.message
    true = true_half_range_percent(variation, result.span_mm)
    assert result.dry.half_range == pytest.approx(true, rel=0.25)
    assert -107.0 <= result.dry.x_lowest_mm <= -85.0
    assert result.dry.x_highest_mm == pytest.approx(result.span_mm[1], abs=10.0)
    assert dry.message.startswith(f"the dry friction (Coulomb level) changes by ±{result.dry.half_range:.0f} % "
                                  f"over the stroke (-107..79 mm), lowest at")
    assert force.passed is True, force.message  # no position force was added


def test_twin_with_varying_friction_found_with_the_true_params(twin_static_35):
    """The twin's own varying friction (its kernel scales the dry friction at the motor's x), tested
    with the truth: found, the size within 25 % (here within 10 %: the refit trades a little of the
    Stribeck curve for the wave, -7.5 %), lowest where the wave is."""
    campaign, truth = twin_static_35
    result = stroke_friction(campaign, truth)
    dry, force = result.findings()
    assert dry.passed is False and force.passed is True, (dry.message, force.message)
    assert result.dry.half_range == pytest.approx(true_half_range_percent(0.35, result.span_mm), rel=0.10)
    lowest = -100.0 if result.span_mm[0] <= -100.0 else result.span_mm[0]  # sin(2 pi x / 400) is lowest at -100 mm
    assert result.dry.x_lowest_mm == pytest.approx(lowest, abs=10.0)


def test_position_force_found_apart_from_dry_friction(shipped):
    """A force that depends on position only (a cable's pull, 0.01 V per 100 mm): the force finding,
    not the dry friction's."""
    campaign, params = shipped
    runs = [dataclasses.replace(r, u=r.u + 0.01 * r.x / 100.0) if r.kind == "static" else r for r in campaign.runs]
    result = stroke_friction(runs, params)
    dry, force = result.findings()
    assert force.passed is False and dry.passed is True, (force.message, dry.message)
    span = result.span_mm[1] - result.span_mm[0]
    assert result.force.half_range == pytest.approx(0.01 * span / 200.0, rel=0.1)  # V
    assert result.force.x_highest_mm == pytest.approx(result.span_mm[1], abs=1.0)


def test_too_few_static_runs_is_not_run(shipped):
    campaign, params = shipped
    runs = [r for r in campaign.runs if r.kind != "static" or r.file in ("static_m25.h5", "static_p25.h5",
                                                                         "static_m5.h5")]
    result = stroke_friction(runs, params)
    assert not result.ran
    for finding in result.findings():
        assert finding.passed is None and math.isnan(finding.statistic)
        assert finding.message == ("too few static runs to test the friction along the stroke: 3 usable "
                                   "(1 positive, 2 negative), needs 8 with both directions")


def test_too_little_stroke_is_not_run(shipped):
    """A basis that may not draw features shorter than 12 ripple periods (383 mm): on a 185 mm span
    not even a straight line (2 S / 1 = 370 mm)."""
    campaign, params = shipped
    result = stroke_friction(campaign, params, StrokeSettings(min_wavelength_periods=12.0))
    assert not result.ran and result.degrees == (0, 0)
    assert all(f.passed is None for f in result.findings())
    assert result.reason == ("too little stroke or too few runs to fit a position trend: the static runs "
                             "cover -107..79 mm with 20 runs")


def test_bad_input_is_named(shipped):
    campaign, params = shipped
    with pytest.raises(StageError, match="settings must be a StrokeSettings"):
        stroke_friction(campaign, params, settings={"alpha": 0.01})
    with pytest.raises(StageError, match="params must be a Params"):
        stroke_friction(campaign, {"friction": None})


def test_legendre_means_against_a_naive_mean():
    rng = np.random.default_rng(0)
    positions = [rng.uniform(-50, 30, 40), rng.uniform(10, 90, 25)]
    got = legendre_means(positions, (-50.0, 90.0), 3)
    for i, xs in enumerate(positions):
        xi = 2 * (xs - -50.0) / 140.0 - 1
        naive = [np.mean(0.5 * (3 * xi ** 2 - 1) if k == 2 else xi if k == 1 else 0.5 * (5 * xi ** 3 - 3 * xi))
                 for k in (1, 2, 3)]
        np.testing.assert_allclose(got[i], naive, rtol=1e-12, atol=1e-15)


def test_refit_recovers_a_known_variation_and_map():
    """Run means made exactly from a known map scaled by 1 + c(x) plus a force p(x), the refit started
    from a map 10 % off: c, p and the map come back to 1e-6, and the F-tests see both families."""
    truth = FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066)
    start = dataclasses.replace(truth, a0=0.176, a1=0.171, v0=2.2, a2=0.0055, a3=0.006)
    speeds = np.array([-25, -20, -16, -12, -8, -5, -3, -2, -1, -0.5, 0.5, 1, 2, 3, 5, 8, 12, 16, 20, 25.0])
    centers = np.linspace(-90, 70, speeds.size)[np.random.default_rng(1).permutation(speeds.size)]
    positions = [c + np.linspace(-np.clip(abs(v), 2, 40), np.clip(abs(v), 2, 40), 50) for c, v in zip(centers, speeds)]
    span = (min(p.min() for p in positions), max(p.max() for p in positions))
    c_true, p_true = np.array([0.2, -0.05, 0.03]), np.array([0.004, 0.002, 0.0])
    basis = legendre_means(positions, span, 3)
    noise = 1e-5 * np.random.default_rng(2).standard_normal(speeds.size)
    means = (truth.steady_state(speeds) * 1.0 + np.sign(speeds) * truth.stribeck(speeds) * (basis @ c_true)
             + basis @ p_true + noise)
    runs = [StrokeRun("r%d" % i, float(v), float(p[0]), float(p[-1]), float(m - start.steady_state(np.array([v]))[0]),
                      0.0, p.size) for i, (v, p, m) in enumerate(zip(speeds, positions, means))]
    design, friction, coef = refit(runs, positions, start, span, (3, 3))
    np.testing.assert_allclose(coef[:3], c_true, atol=2e-4)
    np.testing.assert_allclose(coef[3:], p_true, atol=2e-5)
    for name in ("a0", "a1", "v0", "a2", "a3"):
        assert getattr(friction, name) == pytest.approx(getattr(truth, name), rel=2e-3), name
    for family in ("dry", "force"):
        f, threshold, p_value, dof = partial_f(design, family, 0.001)
        assert dof == (3, 9) and f > 100 * threshold and p_value < 1e-9
    # without the families in the data, neither test fires at this seed
    null_means = truth.steady_state(speeds) + noise
    null_runs = [dataclasses.replace(r, residual_V=float(m - start.steady_state(np.array([r.speed_mm_s]))[0]))
                 for r, m in zip(runs, null_means)]
    design, _, _ = refit(null_runs, positions, start, span, (3, 3))
    for family in ("dry", "force"):
        f, threshold, _, _ = partial_f(design, family, 0.001)
        assert f < threshold


def test_an_offset_put_on_the_motor_does_not_change_the_size(shipped):
    """The static stage puts an apparent offset on the motor when the map's negative side looks lighter
    (a0 lowered, a3 = 0): the static runs cannot split it from a0 and a3, so the test (offset_known
    False) takes it back into the map; the size is that of the golden params to 1 %."""
    campaign, params = shipped
    runs = with_dry_variation(campaign.runs, params.friction, 0.35)
    moved = 0.02  # V
    shifted = params.with_(motor=dataclasses.replace(params.motor, offset=moved),
                           friction=dataclasses.replace(params.friction, a0=params.friction.a0 - moved, a3=0.0))
    fixed = StrokeSettings(select_degrees=False)  # the same degrees (4, 2) for all three
    reference = stroke_friction(runs, params, fixed).dry.half_range
    assert stroke_friction(runs, shifted, fixed).dry.half_range == pytest.approx(reference, rel=0.01)
    # subtracted as known, it changes the dry level g the variation is measured against (here by 3 %)
    as_known = stroke_friction(runs, shifted, fixed, offset_known=True).dry.half_range
    assert abs(as_known / reference - 1.0) > 0.02
