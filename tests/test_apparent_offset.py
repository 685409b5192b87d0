"""The offset the rigid stage could not see (identify/static.py, "apparent offset"; issue 10).

When every rigid run moves one way, the rigid stage fixes the offset to 0 and f_c absorbs it.
Steady runs at +-v then see u(+v) = g + offset and -u(-v) = g + a3 - offset: a constant load
larger than a3/2 makes the negative side lighter, which a3 >= 0 cannot express. The static
stage then takes out the smallest offset that explains the map (a3 = 0) and puts it on the motor.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from campaign_factory import SMALL_TWIN
import mill_ident
from mill_ident.errors import StageError
from mill_ident.identify.bootstrap import asymmetry_flags
from mill_ident.identify.result import StageBase
from mill_ident.identify.static import fit_static
from mill_ident.model.params import MotorParams, Params
from test_static import RIPPLE, THESIS, static_runs

OFFSET_V = 0.01
#: offset - a3/2 of the truth: what steady runs at +-v determine, and the smallest offset with a3 >= 0
SMALLEST_OFFSET_V = OFFSET_V - THESIS.friction.a3 / 2


@pytest.fixture(scope="module")
def loaded_runs():
    """Static runs of the thesis truth with a 0.01 V constant load (offset)."""
    return static_runs(THESIS.with_(motor=dataclasses.replace(THESIS.motor, offset=OFFSET_V)), seed=3)


@pytest.fixture(scope="module")
def shifted(loaded_runs):
    return fit_static(loaded_runs, StageBase(Params(ripple=RIPPLE), offset_direction=-1), rng=0)


@pytest.fixture(scope="module")
def clipped(loaded_runs):
    return fit_static(loaded_runs, Params(ripple=RIPPLE), rng=0)


def test_the_smallest_offset_is_taken_out_of_the_map(shifted):
    fr = THESIS.friction
    assert shifted.apparent_offset_V == pytest.approx(SMALLEST_OFFSET_V, abs=3e-4)
    assert shifted.friction.a3 == 0.0
    # a0 + offset (the positive side's Coulomb level) is what the map determines
    assert shifted.friction.a0 == pytest.approx(fr.a0 + OFFSET_V - SMALLEST_OFFSET_V, abs=3e-4)
    assert shifted.friction.a1 == pytest.approx(fr.a1, rel=0.02)
    info = shifted.diagnostics["apparent_offset"]
    assert info["apparent_a3_V"] == pytest.approx(fr.a3 - 2 * OFFSET_V, abs=6e-4)
    assert 0 < info["offset_std_V"] < 3e-4
    assert shifted.uncertainty["a3"] is None  # only offset - a3/2 is determined
    # the stage states the motor parameter it determined, by its qualified name (names.stage_key)
    assert shifted.uncertainty["motor.offset"] == info["offset_std_V"]
    assert "apparent offset" in shifted.message


def test_the_shifted_map_plus_offset_reproduces_the_loaded_axis(shifted):
    v = np.concatenate([-np.geomspace(0.5, 25.0, 50), np.geomspace(0.5, 25.0, 50)])
    truth = THESIS.friction.steady_state(v) + OFFSET_V
    model = shifted.friction.steady_state(v) + shifted.apparent_offset_V
    assert np.max(np.abs(model - truth)) < 2e-3 * np.max(np.abs(truth))
    # the map points are friction, the offset taken out of them, as a rigid stage's offset would be
    speed = np.array([p.speed_mm_s for p in shifted.map_points])
    points = np.array([p.friction_V for p in shifted.map_points])
    assert np.max(np.abs(points - shifted.steady_state(speed))) < 2e-3
    assert np.max(np.abs(points + shifted.apparent_offset_V - (THESIS.friction.steady_state(speed) + OFFSET_V))) < 2e-3


def test_without_the_shift_a3_is_clipped_and_the_map_misfits(shifted, clipped):
    assert clipped.apparent_offset_V == 0.0 and clipped.diagnostics["apparent_offset"] is None
    assert clipped.friction.a3 < 1e-12
    assert clipped.diagnostics["residual_rms_V"] > 10 * shifted.diagnostics["residual_rms_V"]


def test_apply_puts_the_offset_on_the_motor_and_takes_it_from_f_c(shifted):
    rigid = THESIS.with_(motor=MotorParams(K=342.0, c_v=0.005, f_c=0.15, offset=0.0), friction=None)
    params = shifted.apply(rigid)
    assert params.motor.offset == shifted.apparent_offset_V
    # negative rigid runs: f_c reported = f_c - offset, so f_c = reported + offset
    assert params.motor.f_c == pytest.approx(0.15 + shifted.apparent_offset_V, rel=1e-12)
    assert params.friction == shifted.friction


def test_no_shift_where_the_map_shows_no_offset():
    runs = static_runs(THESIS, seed=4)
    free = fit_static(runs, StageBase(Params(ripple=RIPPLE), offset_direction=-1), rng=0)
    plain = fit_static(runs, Params(ripple=RIPPLE), rng=0)
    assert free.apparent_offset_V == 0.0
    assert free.params == plain.params and free.friction.a3 > 0


def test_bad_direction_is_refused(loaded_runs):
    with pytest.raises(StageError, match="offset_direction must be -1, 0 or 1"):
        fit_static(loaded_runs, StageBase(Params(ripple=RIPPLE), offset_direction=2), rng=0)


def test_the_offset_and_the_asymmetry_are_flagged():
    flags = asymmetry_flags({"friction.a3_dyn": (0.0, 1e-3)}, offset_identified=False, apparent_offset_V=0.0067)
    assert set(flags) == {"motor.offset", "friction.a3", "friction.a3_dyn", "friction.sigma1"}
    assert "0.0067 V is the smallest" in flags["motor.offset"]
    assert "a rigid run in both directions" in flags["friction.sigma1"]
    assert asymmetry_flags({}, offset_identified=False, apparent_offset_V=0.0) == {}


@pytest.fixture(scope="module")
def loaded_twin(tmp_path_factory):
    """A small twin campaign of the thesis truth with a 0.01 V load its one-way rigid run cannot see."""
    from mill_ident.campaign import load_campaign
    from mill_ident.twin import make_campaign, preset

    truth, cfg = preset("thesis-x")
    truth = truth.with_(motor=dataclasses.replace(truth.motor, offset=OFFSET_V))
    short = {k: v for k, v in SMALL_TWIN.items() if k != "static_speeds"}  # the whole map: a0, a1, v0 well set
    folder = make_campaign(truth, tmp_path_factory.mktemp("loaded") / "loaded", seed=2,
                           config=dataclasses.replace(cfg, **short))
    return load_campaign(folder), truth


def _tracking(campaign, params) -> float:
    from mill_ident.validate import validate_campaign

    return next(r.fit_percent for r in validate_campaign(campaign, params).runs if r.kind == "tracking")


@pytest.fixture(scope="module")
def truth_tracking(loaded_twin) -> float:
    """The tracking replay's fit % of `loaded_twin` with its truth: what both fits are held to."""
    campaign, truth = loaded_twin
    return _tracking(campaign, truth)


def test_a_known_offset_is_used_and_nothing_is_left_to_flag(loaded_twin, truth_tracking):
    """The same axis with the offset given ([fixed] offset = 0.01): the rigid stage takes it out of f_c,
    the static stage needs no apparent offset, and the dynamic stage finds sigma1. Measured: sigma1
    +0.4 % and the tracking replay +0.00 fit points from the truth's (with the apparent offset
    instead: +10.6 % and -0.23)."""
    import tomllib

    from mill_ident.identify.pipeline import FitConfig

    campaign, truth = loaded_twin
    config = FitConfig.from_mapping(tomllib.loads('[intervals]\nmethod = "none"\n[fixed]\noffset = 0.01\n'))
    fit = mill_ident.fit(campaign, config)
    assert fit.params.motor.offset == OFFSET_V
    assert fit.params.motor.f_c == pytest.approx(truth.motor.f_c, abs=0.003)
    assert fit.stages["static"].result.diagnostics["apparent_offset"] is None
    assert "motor.offset" not in fit.intervals.poorly_determined
    assert fit.params.friction.sigma1 == pytest.approx(truth.friction.sigma1, rel=0.03)
    assert abs(_tracking(campaign, fit.params) - truth_tracking) < 0.2


def test_a_loaded_twin_axis_fits_and_replays_as_its_truth(loaded_twin, truth_tracking):
    """The pipeline end to end on a small twin campaign with a 0.01 V load its rigid run cannot see:
    the offset reaches the motor, is flagged, and the closed-loop tracking replay comes within 1
    fit point of the truth's (measured: 0.23 below; without the shift 3.4 below)."""
    import tomllib

    from mill_ident.identify.pipeline import FitConfig

    campaign, _ = loaded_twin
    fit = mill_ident.fit(campaign, FitConfig.from_mapping(tomllib.loads('[intervals]\nmethod = "none"\n')))
    assert fit.params.motor.offset == pytest.approx(SMALLEST_OFFSET_V, abs=1e-3)
    assert fit.params.friction.a3 == 0.0
    assert {"motor.offset", "friction.a3", "friction.sigma1"} <= set(fit.intervals.poorly_determined)
    assert any(w.subject == "motor.offset" and w.cls == "poorly_determined" for w in fit.warnings)
    # the offset's standard deviation reaches params.json, and a delta interval is made from it
    from mill_ident.identify.bootstrap import compute_intervals
    from mill_ident.identify.interval_settings import IntervalSettings
    from mill_ident.schema.fit import FitDocument

    offset_std = fit.stages["static"].result.uncertainty["motor.offset"]
    assert 0 < offset_std < 1e-3
    assert FitDocument.from_result(fit).uncertainty["motor"]["offset"] == offset_std
    low, high = compute_intervals(campaign, fit, IntervalSettings(method="delta")).block["motor"]["offset"]
    assert (low + high) / 2 == pytest.approx(fit.params.motor.offset) and high - low == pytest.approx(
        2 * 1.959964 * offset_std, rel=1e-5)

    assert abs(_tracking(campaign, fit.params) - truth_tracking) < 1.0
