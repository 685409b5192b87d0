"""The interval step (identify/bootstrap.py, identify/intervals.py): parametric bootstrap of the campaign.

The expensive part, a 20-replicate bootstrap (the default) of the shipped campaign's fit, is the README's
own `mill-ident fit` (conftest's `shipped_outputs`, made once for the golden and report tests too: this
module joins their xdist group); the tests here read it back as a user would (params.json, fit.h5) and
every other test runs single replicates.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numba
import numpy as np
import pytest

from conftest import DATASET, SHIPPED_OUTPUTS_GROUP
from mill_ident.errors import MillIdentError, StageError
from mill_ident.identify.bootstrap import (BootstrapPlan, NoiseLevel, campaign_rig, compute_intervals,
                                           estimate_noise_level, plan_bootstrap, replicate_campaign, replicate_seed,
                                           run_params)
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.intervals import bootstrap_interval, normal_interval
from mill_ident.identify.known import KnownParameters
from mill_ident.identify.pipeline import FitConfig, point_fit
from mill_ident.model.registry import PARAMETERS
from mill_ident.schema import names
from mill_ident.schema.fit import FitDocument
from mill_ident.twin import TwinConfig

REPLICATES = 20
#: The parameters issue 10 holds to the coverage target.
TARGETS = (("motor", "K"), ("friction", "a0"), ("friction", "a1"), ("friction", "sigma0"), ("friction", "sigma1"))


pytestmark = pytest.mark.xdist_group(SHIPPED_OUTPUTS_GROUP)


@dataclasses.dataclass(frozen=True)
class Shipped:
    """The README's `mill-ident fit --seed 0` of the shipped campaign (the default 20-replicate
    bootstrap on every core), read back: its document, its fit.h5 replicates (qualified name ->
    array) and params.json's record of the interval step (``provenance.optimiser.intervals``)."""

    folder: Path
    document: FitDocument
    replicates: dict
    record: dict


@pytest.fixture(scope="module")
def shipped(default_fit, shipped_outputs):
    """(the in-process point fit `default_fit`, the README fit's bootstrap `Shipped`)."""
    from mill_ident.schema import read_fit, read_fit_artifacts

    artifacts = read_fit_artifacts(shipped_outputs)
    prefix = names.interval_replicates("section", "name")[:-len("section.name")]
    replicates = {key[len(prefix):]: np.asarray(value) for key, value in artifacts.items() if key.startswith(prefix)}
    raw = json.loads((shipped_outputs / names.PARAMS_FILE).read_text(encoding="utf-8"))
    return default_fit, Shipped(shipped_outputs, read_fit(shipped_outputs), replicates,
                                raw["provenance"]["optimiser"]["intervals"])


# --- the interval arithmetic ------------------------------------------------------------------

def test_the_basic_interval_mirrors_the_replicates_bias_about_the_point():
    # replicates made at theta = 10 come out 1 too high on average: the estimator overshoots,
    # so the truth behind the point estimate lies below it
    reps = 11.0 + np.array([-0.2, -0.1, 0.0, 0.1, 0.2, -0.15, 0.15, 0.05, -0.05, 0.0])
    low, high = bootstrap_interval(10.0, reps, method="basic")
    assert high == 10.0  # the interval is kept to contain the point estimate
    assert low == pytest.approx(2 * 10.0 - np.quantile(reps, 0.975))
    low_t, high_t = bootstrap_interval(10.0, reps)  # basic-t: centre 2*10 - 11 = 9
    assert low_t == pytest.approx(9.0 - 2.262 * np.std(reps, ddof=1), rel=1e-3)
    assert high_t == 10.0
    assert bootstrap_interval(10.0, reps, method="percentile") == (10.0, pytest.approx(np.quantile(reps, 0.975)))


def test_a_symmetric_unbiased_bootstrap_gives_point_plus_minus_t_sd():
    reps = 5.0 + np.linspace(-1.0, 1.0, 9)
    low, high = bootstrap_interval(5.0, reps)
    half = 2.306 * np.std(reps, ddof=1)  # Student t, 8 degrees of freedom
    assert (low, high) == (pytest.approx(5.0 - half, rel=1e-3), pytest.approx(5.0 + half, rel=1e-3))
    assert bootstrap_interval(5.0, reps, method="normal") == (pytest.approx(low), pytest.approx(high))


def test_an_interval_is_clipped_at_the_physical_floor():
    assert bootstrap_interval(0.01, [0.0, 0.02, 0.05, 0.01, 0.03], lower_limit=0.0)[0] == 0.0
    assert normal_interval(0.01, 0.1, lower_limit=0.0) == (0.0, pytest.approx(0.01 + 1.959964 * 0.1))


def test_too_few_replicates_or_an_unknown_method_is_refused():
    with pytest.raises(ValueError, match="at least 2 finite replicates"):
        bootstrap_interval(1.0, [1.0, np.nan])
    with pytest.raises(ValueError, match="unknown interval method 'bca'"):
        bootstrap_interval(1.0, [1.0, 2.0, 3.0], method="bca")


# --- the config table ---------------------------------------------------------------------------

@pytest.mark.parametrize("table, message", [
    ({"replicates": 3}, "fit.toml: [intervals] replicates must be >= 5, got 3"),
    ({"method": "profile"}, "fit.toml: [intervals] method must be one of 'bootstrap', 'delta', 'none', got 'profile'"),
    ({"workers": 0}, "fit.toml: [intervals] workers must be >= 1, got 0"),
    ({"ripple": "yes"}, "fit.toml: [intervals] ripple must be of type bool, got 'yes'"),
    ({"warm_start": 1}, "fit.toml: [intervals] warm_start must be of type bool, got 1"),
    ({"replicate": 20}, "fit.toml: [intervals] unknown setting 'replicate'"),
    ({"noise_band_hz": -1.0}, "fit.toml: [intervals] noise_band_hz must be > 0, got -1.0"),
    ({"noise_spectrum": "pink"}, "fit.toml: [intervals] noise_spectrum must be one of 'shaped', 'white', got 'pink'"),
])
def test_a_bad_intervals_table_is_an_error_naming_the_file_and_key(table, message):
    with pytest.raises(MillIdentError) as info:
        FitConfig.from_mapping({"intervals": table}, source="fit.toml")
    assert str(info.value).startswith(message)


def test_the_intervals_table_is_read_and_recorded_in_the_settings():
    config = FitConfig.from_mapping({"intervals": {"replicates": 40, "workers": 1, "ripple": True}}, source="fit.toml")
    assert (config.intervals.method, config.intervals.replicates, config.intervals.workers) == ("bootstrap", 40, 1)
    assert config.intervals.ripple is True
    assert config.to_dict()["intervals"] == {"method": "bootstrap", "replicates": 40, "workers": 1, "ripple": True,
                                             "warm_start": False, "fixed_noise": True, "noise_band_hz": 20.0,
                                             "noise_spectrum": "shaped"}


def test_no_intervals_on_the_command_line_turns_the_step_off_and_intervals_back_on():
    from mill_ident.cli.fit import with_intervals

    base = FitConfig()
    assert with_intervals(base, None) is base
    assert with_intervals(base, False).intervals.method == "none"
    assert with_intervals(with_intervals(base, False), True).intervals.method == "bootstrap"
    delta = dataclasses.replace(base, intervals=IntervalSettings(method="delta"))
    assert with_intervals(delta, True).intervals.method == "delta"


# --- the noise and the replicates ---------------------------------------------------------------

def test_the_noise_level_of_the_shipped_campaign_is_the_twins(shipped):
    _, boot = shipped
    noise = boot.record["noise"]
    assert noise["noise_std_V"] == pytest.approx(TwinConfig().process_noise, rel=0.05)
    assert len(noise["per_run"]) == 25  # 20 static runs and 5 ripple jogs
    # the ripple jogs' loads are the twin's (-1.2 ... 1.2 V)
    loads = [noise["loads_V"][f"ripple_load{i}.h5"] for i in range(5)]
    assert loads == pytest.approx([-1.2, -0.6, 0.0, 0.6, 1.2], abs=0.01)


def test_without_a_closed_loop_run_the_noise_level_is_refused_and_the_intervals_fall_back(default_fit):
    open_loop = dataclasses.replace(default_fit.campaign, runs=default_fit.campaign.runs_of("rigid"))
    with pytest.raises(StageError, match="the campaign has none"):
        estimate_noise_level(open_loop, default_fit.params, rig=plan_rig(default_fit.campaign))
    result = compute_intervals(open_loop, default_fit.result, IntervalSettings(replicates=5), refit=point_fit)
    assert result.bootstrap is None
    assert "the bootstrap did not run" in result.block["method"]
    assert result.fallback == result.diagnostics["fallback"] == (
        "the bootstrap needs the process-noise level, measured on a closed-loop run; the campaign has none")
    assert result.block["motor"]["K"][0] < default_fit.params.motor.K < result.block["motor"]["K"][1]


def plan_rig(campaign):
    return campaign_rig(campaign)


def test_a_bootstrap_without_the_stage_runner_is_refused_before_any_work(default_fit):
    with pytest.raises(TypeError, match=r"^compute_intervals: the 'bootstrap' method needs refit, the stage "
                                        r"runner \(identify.pipeline.point_fit\)$"):
        compute_intervals(default_fit.campaign, default_fit.result, IntervalSettings(replicates=5))


def test_a_replicate_calls_the_stage_runner_it_is_given(default_fit):
    """The replicate hands its campaign, its config (seeded, no interval step) and the plan's reuse and
    warm start to ``refit`` and reads the parameters of what it returns."""
    point, calls = default_fit.result, []
    K = next(p for p in PARAMETERS if p.qualified == "motor.K")

    def refit(campaign, config, *, reuse, start, replicate):
        calls.append((campaign, config, reuse, start, replicate))
        if config.seed == replicate_seed(point.config.seed, 2):
            raise StageError("the replicate's rigid runs do not move")
        return dataclasses.replace(point, params=point.params.with_(motor=dataclasses.replace(
            point.params.motor, K=100.0 + len(calls))))

    reuse = {"ripple": point.stages["ripple"].result}
    plan = BootstrapPlan(campaign=default_fit.campaign, point=point, refit=refit,
                         noise=NoiseLevel(noise_std_V=0.0, per_run={}, loads_V={}, source="none"),
                         rig=campaign_rig(default_fit.campaign), stages=("rigid",), reuse=reuse, kinds=(),
                         specs=(K,), warm_start=True)
    assert plan.replicate(1) == {"motor.K": 101.0}
    assert plan.replicate(2) == "the replicate's rigid runs do not move"
    (campaign, config, got_reuse, start, replicate), _ = calls
    assert campaign.runs == default_fit.campaign.runs  # kinds=(): no run re-simulated
    assert config.seed == replicate_seed(point.config.seed, 1) and config.intervals.method == "none"
    assert got_reuse is reuse and start is point.params and replicate is True


def test_the_offset_rule_reads_the_fits_known_parameters(default_fit):
    """An a3 interval on 0 with an offset the rigid stage could not identify is flagged, unless the
    fit's ``known`` (not the campaign's, which has none) holds the offset."""
    point = default_fit.result
    rigid, static = point.stages["rigid"], point.stages["static"]
    assert default_fit.campaign.known.empty and static.result.apparent_offset_V == 0.0
    stages = {**point.stages,
              "rigid": dataclasses.replace(rigid, result=dataclasses.replace(rigid.result, offset_identifiable=False)),
              "static": dataclasses.replace(static, result=dataclasses.replace(
                  static.result, intervals={**static.result.intervals, "a3": (0.0, 0.007)}))}
    unknown = dataclasses.replace(point, stages=stages)
    flags = compute_intervals(default_fit.campaign, unknown, IntervalSettings(method="none")).poorly_determined
    assert sorted(flags) == ["friction.a3", "friction.a3_dyn", "friction.sigma1"]
    held = dataclasses.replace(unknown, known=KnownParameters({"offset": 0.0}, {}))
    assert compute_intervals(default_fit.campaign, held, IntervalSettings(method="none")).poorly_determined == {}


def test_a_replicate_campaign_keeps_the_manifest_and_remakes_only_the_fitted_runs(default_fit):
    campaign, params = default_fit.campaign, default_fit.params
    noise = estimate_noise_level(dataclasses.replace(campaign, runs=campaign.runs_of("static")[:2]), params,
                                 rig=plan_rig(campaign))
    kinds = ("rigid", "static")
    one = replicate_campaign(campaign, params, noise, rig=plan_rig(campaign), kinds=kinds, seed=0, index=1)
    again = replicate_campaign(campaign, params, noise, rig=plan_rig(campaign), kinds=kinds, seed=0, index=1)
    other = replicate_campaign(campaign, params, noise, rig=plan_rig(campaign), kinds=kinds, seed=0, index=2)
    assert [r.file for r in one.runs] == [r.file for r in campaign.runs] and one.name == campaign.name
    for logged, made, same, differs in zip(campaign.runs, one.runs, again.runs, other.runs):
        if made.kind in kinds:
            assert np.array_equal(made.x, same.x) and not np.array_equal(made.x, differs.x)
            assert not np.array_equal(made.x, logged.x)
            # the replicate's run is the logged one made again: the same motion within the noise
            assert np.max(np.abs(made.x - logged.x)) < 0.05 * np.ptp(logged.x)
        else:
            assert made is logged
    rigid_logged, rigid_made = campaign.runs_of("rigid")[0], one.runs_of("rigid")[0]
    assert np.array_equal(rigid_made.u, rigid_logged.u)  # open loop: the logged command is kept
    assert np.all(np.abs(rigid_made.x / campaign.encoder_resolution
                         - np.round(rigid_made.x / campaign.encoder_resolution)) < 1e-6)


def test_the_static_runs_of_a_replicate_carry_the_static_asymmetry(default_fit):
    params = default_fit.params
    assert run_params(params, "static").friction.a3_dyn == params.friction.a3
    assert run_params(params, "presliding") is params and run_params(params, "dynamic") is params


def test_the_replicates_do_not_depend_on_worker_or_thread_count(shipped):
    """Replicate 1 made alone, here, on every numba thread, equals the README fit's (another
    process, its replicates on a pool of every core)."""
    fitted, boot = shipped
    plan = plan_bootstrap(fitted.campaign, fitted.result, IntervalSettings(replicates=REPLICATES, workers=1),
                          refit=point_fit)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        alone = plan.replicate(1)  # in this thread, on every numba thread, outside any pool
    finally:
        numba.set_num_threads(before)
    table = boot.replicates
    assert not isinstance(alone, str), alone
    for key, value in alone.items():
        if key in table:
            assert value == table[key][1], key  # bit for bit as on the 2-worker pool
    assert table["friction.sigma0"][1] != table["friction.sigma0"][2]


# --- the intervals on the shipped campaign ----------------------------------------------------------

def test_every_replicate_succeeded_and_is_recorded(shipped):
    _, boot = shipped
    assert (boot.record["replicates_requested"], boot.record["replicates_used"]) == (REPLICATES, REPLICATES)
    assert boot.record["failed"] == {}
    assert boot.record["stages"] == ["rigid", "static", "dynamic"]
    for section, name in TARGETS:
        assert boot.replicates[f"{section}.{name}"].shape == (REPLICATES,)
        assert np.all(np.isfinite(boot.replicates[f"{section}.{name}"]))


def test_the_target_intervals_contain_the_truth_as_often_as_their_level_says(shipped):
    """One realisation cannot show coverage (experiments/interval_coverage.py counts it over seeds);
    it can show that misses are as rare as 0.95 intervals make them. With the five targets' intervals
    covering at 0.95 each, two or more misses happen on 2.3 % of realisations (binomial): that is
    this test's false-alarm rate. (On the shipped realisation of the twin's per-run streams, K's
    interval [342.249, 342.528] misses the truth 342.24 by 6 % of its half-width; the rest cover.)"""
    fitted, boot = shipped
    misses = []
    for section, name in TARGETS:
        low, high = boot.document.interval(section, name)
        truth = getattr(getattr(fitted.truth, section), name)
        if not low <= truth <= high:
            misses.append((f"{section}.{name}", low, high, truth))
    assert len(misses) <= 1, misses


def test_every_interval_contains_its_point_estimate_and_every_fitted_parameter_has_one(shipped):
    _, boot = shipped
    block = boot.document.intervals
    assert block["level"] == 0.95
    assert block["method"].startswith(f"parametric bootstrap, {REPLICATES} replicates")
    from mill_ident.model.registry import PARAMETERS

    for spec in PARAMETERS:
        value = getattr(getattr(boot.document.params, spec.section), spec.name)
        if spec.stage == "chosen" or value is None or (spec.name == "offset" and value == 0.0):
            assert spec.name not in block.get(spec.section, {}), spec.qualified
            continue
        low, high = block[spec.section][spec.name]
        assert low <= value <= high and low < high, spec.qualified


def test_params_json_intervals_are_the_basic_bootstrap_of_the_fit_h5_replicates(shipped):
    """What the README fit wrote agrees with itself: each target's interval in params.json is the
    basic-t interval (0.95, floor 0) of its point estimate in params.json and its 20 replicates
    in fit.h5, as a reader of the two files can recompute it."""
    _, boot = shipped
    assert boot.document.intervals["method"].startswith(f"parametric bootstrap, {REPLICATES} replicates")
    for section, name in TARGETS:
        point = getattr(getattr(boot.document.params, section), name)
        expected = bootstrap_interval(point, boot.replicates[f"{section}.{name}"], level=0.95, lower_limit=0.0)
        assert boot.document.interval(section, name) == pytest.approx(expected, rel=1e-12), f"{section}.{name}"


def test_the_delta_and_none_methods_need_no_replicates(default_fit):
    delta = compute_intervals(default_fit.campaign, default_fit.result, IntervalSettings(method="delta"))
    assert delta.bootstrap is None and delta.block["method"].startswith("normal")
    std = default_fit.result.stages["rigid"].result.uncertainty["K"]
    assert delta.block["motor"]["K"] == pytest.approx([default_fit.params.motor.K - 1.959964 * std,
                                                       default_fit.params.motor.K + 1.959964 * std])
    none = compute_intervals(default_fit.campaign, default_fit.result, IntervalSettings(method="none"))
    stated = {k for r in default_fit.result.results().values() for k in r.intervals}
    assert {k for section in ("motor", "ripple", "friction") for k in none.block.get(section, {})} == stated


def test_the_shipped_campaign_fits_from_the_cli_without_intervals(tmp_path):
    from click.testing import CliRunner

    from mill_ident.cli import main

    from campaign_factory import CHEAP_DYNAMIC_TOML

    out = tmp_path / "out"
    config = tmp_path / "cheap.toml"  # the flag is under test, not the dynamic stage
    config.write_text(CHEAP_DYNAMIC_TOML, encoding="utf-8")
    result = CliRunner().invoke(main, ["fit", str(DATASET), "--out", str(out), "--no-intervals", "--quiet",
                                       "--config", str(config)])
    assert result.exit_code == 0, result.output
    stored = json.loads((out / names.PARAMS_FILE).read_text())
    assert stored["provenance"]["settings"]["intervals"]["method"] == "none"
    assert "intervals" not in stored["provenance"]["optimiser"] or \
        "replicates_used" not in stored["provenance"]["optimiser"]["intervals"]


def test_an_asymmetry_the_dynamic_runs_do_not_determine_flags_a3_dyn_and_sigma1():
    """a3 and a3_dyn are one physical term (model.md): disjoint intervals mean the dynamic runs missed it."""
    from mill_ident.identify.bootstrap import asymmetry_flags

    agree = {"friction.a3": (0.0061, 0.0071), "friction.a3_dyn": (0.0063, 0.0070), "friction.sigma1": (0.59, 0.61)}
    assert asymmetry_flags(agree) == {}
    assert asymmetry_flags({"friction.a3": (0.0061, 0.0071)}) == {}  # no dynamic stage: nothing to compare
    # the noisy twin axis of experiments/README.md: a3_dyn collapsed to 0, sigma1 +12 %
    noisy = {"friction.a3": (0.0060, 0.0072), "friction.a3_dyn": (0.0, 0.00056), "friction.sigma1": (0.657, 0.690)}
    flags = asymmetry_flags(noisy)
    assert sorted(flags) == ["friction.a3_dyn", "friction.sigma1"]
    assert "[0, 0.00056] V" in flags["friction.a3_dyn"] and "[0.006, 0.0072] V" in flags["friction.a3_dyn"]
    assert all("slips about as far in the negative direction" in why for why in flags.values())
    touching = {"friction.a3": (0.0060, 0.0072), "friction.a3_dyn": (0.0050, 0.0060)}
    assert asymmetry_flags(touching) == {}


def test_an_unidentified_offset_with_a3_on_zero_flags_the_asymmetry_and_sigma1():
    """The noisy + 0.01 V offset twin axis (experiments/README.md): a3 pushed onto 0, a3_dyn and sigma1 follow."""
    from mill_ident.identify.bootstrap import asymmetry_flags

    noisy = {"friction.a3": (0.0, 0.0068), "friction.a3_dyn": (0.0, 0.00056), "friction.sigma1": (0.657, 0.690)}
    flags = asymmetry_flags(noisy, offset_identified=False)
    assert sorted(flags) == ["friction.a3", "friction.a3_dyn", "friction.sigma1"]
    assert all("offset - a3/2" in why and "rigid run in both directions" in why for why in flags.values())
    # the same intervals with the offset known (identified, fixed or with a prior): a3 = 0 may be the truth
    assert asymmetry_flags(noisy, offset_identified=True) == {}
    # a3 clear of 0: nothing to say whatever the offset
    shipped = {"friction.a3": (0.00657, 0.00663), "friction.a3_dyn": (0.00628, 0.00703)}
    assert asymmetry_flags(shipped, offset_identified=False) == {}
