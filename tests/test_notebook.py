"""What a notebook user meets (issue 27): the settings error idiom, short reprs and summaries,
standard deviations and intervals by "section.name", the function `mill_ident.fit` beside the
subpackage `mill_ident.identify`, and the campaign's known parameters without numba."""

from __future__ import annotations

import pickle
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import mill_ident as mi
from mill_ident.errors import InvalidSetting, MillIdentError, SettingTypeError, SettingValueError, UnknownName
from mill_ident.identify.bootstrap import BootstrapResult, IntervalsResult
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.pipeline import FitConfig, FitResult, StageOutcome
from mill_ident.identify.pso import SwarmSettings
from mill_ident.identify.result import StageResult
from mill_ident.model.params import FrictionParams, MotorParams, Params
from mill_ident.validate import ValidateSettings

REPO = Path(__file__).resolve().parents[1]


# --- one settings error idiom -----------------------------------------------------------------

#: settings class, one wrong type, one wrong value, and the messages they give.
SETTINGS_CASES = [
    (FitConfig, {"seed": "a"}, "FitConfig: seed must be an integer, got 'a'",
     {"seed": -1}, "FitConfig: seed must be >= 0, got -1"),
    (FitConfig, {"rigid": 3}, "FitConfig: rigid must be a RigidSettings, got int",
     {"seed": 2 ** 63}, f"FitConfig: seed must be <= {2 ** 63 - 1}, got {2 ** 63}"),
    (SwarmSettings, {"n_particles": "a"}, "SwarmSettings: n_particles must be an integer, got 'a'",
     {"n_particles": 0}, "SwarmSettings: n_particles must be >= 2, got 0"),
    (SwarmSettings, {"w": "fast"}, "SwarmSettings: w must be a finite number, got 'fast'",
     {"w": float("nan")}, "SwarmSettings: w must be a finite number, got nan"),
    (IntervalSettings, {"ripple": 1}, "IntervalSettings: ripple must be true or false, got 1",
     {"replicates": 2}, "IntervalSettings: replicates must be >= 5, got 2"),
    (IntervalSettings, {"method": 3}, "IntervalSettings: method must be one of 'bootstrap', 'delta', 'none', got 3",
     {"method": "jackknife"}, "IntervalSettings: method must be one of 'bootstrap', 'delta', 'none', got 'jackknife'"),
    (ValidateSettings, {"dac_bits": 1.5}, "ValidateSettings: dac_bits must be an integer, got 1.5",
     {"hysteresis_fraction": 1.0}, "ValidateSettings: hysteresis_fraction must be < 1, got 1.0"),
    (ValidateSettings, {"kinds": ("step", 3)}, "ValidateSettings: kinds must be a tuple of run kinds, got ('step', 3)",
     {"kinds": ("steps",)}, "ValidateSettings: kinds must be a non-empty subset of "),
]


@pytest.mark.parametrize("cls, bad_type, type_message, bad_value, value_message", SETTINGS_CASES)
def test_a_wrong_type_is_a_type_error_and_a_wrong_value_a_value_error(cls, bad_type, type_message, bad_value,
                                                                        value_message):
    with pytest.raises(SettingTypeError) as wrong_type:
        cls(**bad_type)
    assert str(wrong_type.value) == type_message
    assert isinstance(wrong_type.value, TypeError) and isinstance(wrong_type.value, MillIdentError)
    with pytest.raises(SettingValueError) as wrong_value:
        cls(**bad_value)
    assert str(wrong_value.value).startswith(value_message)
    assert not isinstance(wrong_value.value, TypeError) and isinstance(wrong_value.value, ValueError)
    assert wrong_value.value.owner == cls.__name__ and wrong_value.value.setting == next(iter(bad_value))


@pytest.mark.parametrize("mapping, cls, message", [
    ({"dynamic": {"swarm": {"n_particles": 0}}}, SettingValueError,
     "fit.toml: [dynamic.swarm] n_particles must be >= 2, got 0"),
    ({"dynamic": {"swarm": {"n_particles": "a"}}}, SettingTypeError,
     "fit.toml: [dynamic.swarm] n_particles must be of type int, got 'a'"),
    ({"intervals": {"method": "jackknife"}}, SettingValueError,
     "fit.toml: [intervals] method must be one of 'bootstrap', 'delta', 'none', got 'jackknife'"),
    ({"seed": 1.5}, SettingTypeError, "fit.toml: seed must be an integer, got 1.5"),
    ({"seed": -3}, SettingValueError, "fit.toml: seed must be >= 0, got -3"),
    ({"rigid": 3}, SettingTypeError, "fit.toml: [rigid] must be a table"),
])
def test_from_mapping_words_the_error_with_the_file_and_keeps_its_class(mapping, cls, message):
    with pytest.raises(cls) as caught:
        FitConfig.from_mapping(mapping, source="fit.toml")
    assert type(caught.value) is cls and str(caught.value) == message
    again = pickle.loads(pickle.dumps(caught.value))  # a batch worker's error crosses a process pool
    assert type(again) is cls and str(again) == message


def test_a_setting_error_is_one_family():
    assert issubclass(SettingTypeError, InvalidSetting) and issubclass(SettingValueError, InvalidSetting)
    assert issubclass(InvalidSetting, MillIdentError) and issubclass(MillIdentError, ValueError)


# --- the function and the subpackage -------------------------------------------------------------

def test_fit_is_the_function_and_identify_the_subpackage():
    import mill_ident.identify.pipeline as pipeline

    assert mi.fit is pipeline.fit and callable(mi.fit)
    assert mi.identify.__name__ == "mill_ident.identify" and not callable(mi.identify)
    assert not hasattr(pipeline, "identify")


def test_campaign_known_parameters_need_no_numba():
    """Reading a campaign with a known parameter imports identify/known.py, not a stage."""
    code = ("import sys; from mill_ident.campaign import load_campaign; c = load_campaign(sys.argv[1]); "
            "print(type(c.known).__name__, c.known.empty, 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(REPO / "datasets" / "thesis-x")], capture_output=True,
                         text=True, check=True, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert out.stdout.split() == ["KnownParameters", "True", "False"]


def test_building_a_fit_config_needs_no_numba():
    """`FitConfig` imports only the numba-free settings modules; the stages and the bootstrap are
    imported where they run."""
    code = ("import sys; import mill_ident as mi; mi.FitConfig(); "
            "c = mi.FitConfig.from_mapping({'seed': 3, 'dynamic': {'swarm': {'n_particles': 8}}, "
            "'intervals': {'method': 'delta'}, 'fixed': {'K': 340.0}}); "
            "print(c.seed, c.dynamic.swarm.n_particles, c.intervals.method, c.known.fixed['K'], "
            "'numba' in sys.modules, mi.IntervalSettings.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO,
                         env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert out.stdout.split() == ["3", "8", "delta", "340.0", "False", "mill_ident.identify.interval_settings"]


# --- reprs and summaries ---------------------------------------------------------------------------

def test_the_campaign_repr_is_one_short_line_and_its_summary_counts_runs():
    campaign = mi.load_campaign(REPO / "datasets" / "thesis-x")
    assert repr(campaign) == ("<Campaign 'thesis-x': 31 runs (5 ripple, 1 rigid, 20 static, 1 dynamic, "
                              "1 presliding, 1 step, 1 tracking, 1 frf); x mm, u V>")
    lines = campaign.summary().splitlines()
    assert lines[1] == "  linear axis 'X'; x mm, u V"
    assert lines[2] == "  ripple       5 runs,   154695 samples,    154.7 s"
    assert lines[-1] == "  0 warnings"


def _stage(stage: str, params, uncertainty, intervals=None) -> StageOutcome:
    result = StageResult(stage=stage, success=True, message="ok", nit=1, nfev=1, params=params,
                         uncertainty=uncertainty, intervals=intervals or {})
    return StageOutcome(stage, "ok", "", result, 1.5)


def _fit_result(intervals: IntervalsResult | None = None) -> FitResult:
    params = Params(campaign="c", motor=MotorParams(K=340.0, c_v=0.005, f_c=0.16, offset=0.0),
                    friction=FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066, sigma0=120.0,
                                             sigma1=0.6))
    stages = {"ripple": StageOutcome("ripple", "skipped", "the campaign has no 'ripple' runs"),
              "rigid": _stage("rigid", {"K": 340.0}, {"K": 0.5, "offset": None, "f_c": 0.001}),
              "static": _stage("static", {"a0": 0.16}, {"a0": 0.0002, "motor.offset": 0.003}),
              "dynamic": _stage("dynamic", {"sigma0": 120.0}, {"sigma0": 0.25, "sigma1": None},
                                {"sigma0": (119.5, 120.5), "sigma1": (0.5, 0.7)})}
    return FitResult(params=params, stages=stages, campaign_name="c", intervals=intervals)


def test_fit_uncertainty_is_keyed_by_section_and_name():
    fit = _fit_result()
    assert dict(fit.uncertainty) == {"motor.K": 0.5, "motor.f_c": 0.001, "friction.a0": 0.0002,
                                     "motor.offset": 0.003, "friction.sigma0": 0.25}
    with pytest.raises(UnknownName, match=r"no standard deviation for 'friction.sigma'; did you mean "
                                          r"'friction.sigma0'\?") as caught:
        fit.uncertainty["friction.sigma"]
    assert isinstance(caught.value, KeyError) and isinstance(caught.value, MillIdentError)


def test_fit_interval_is_the_stages_without_an_interval_step_and_the_steps_with_one():
    fit = _fit_result()
    assert fit.interval("friction.sigma0") == (119.5, 120.5)
    with pytest.raises(KeyError, match=r"no 0.95 interval for 'friction.sigma2'; did you mean 'friction.sigma"):
        fit.interval("friction.sigma2")
    replicates = {"friction.sigma1": np.array([0.55, 0.65, np.nan, 0.6]), "motor.K": np.array([1.0, 2.0])}
    step = IntervalsResult(block={"level": 0.95, "method": "bootstrap", "friction": {"sigma1": [0.52, 0.68]}},
                           bootstrap=BootstrapResult(replicates=replicates, failed={}, noise=None, stages=("dynamic",),
                                                     requested=4))
    fit = replace(fit, intervals=step)
    assert fit.interval("friction.sigma1") == (0.52, 0.68)
    with pytest.raises(UnknownName, match="known: friction.sigma1"):
        fit.interval("friction.sigma0")  # the interval step supersedes the stages' intervals
    assert fit.uncertainty["friction.sigma1"] == pytest.approx(0.05)  # the replicates' (the stage gave none)
    assert fit.uncertainty["motor.K"] == 0.5  # the stage's own stays


def test_fit_repr_is_one_line_and_summary_lists_the_parameters():
    fit = _fit_result()
    assert repr(fit) == "<FitResult 'c': ripple skipped, rigid ok, static ok, dynamic ok; 0 warnings>"
    lines = fit.summary().splitlines()
    assert lines[0] == "fit of 'c' (seed 0)"
    assert lines[1] == "  ripple   skipped    0.00 s  the campaign has no 'ripple' runs"
    assert lines[5] == "  motor.K                           340 ± 0.5"
    assert lines[6] == "  motor.c_v                       0.005"  # no standard deviation, no interval
    assert "  friction.sigma0                   120 ± 0.25  [119.5, 120.5]" in lines
    assert "  friction.sigma1                   0.6  [0.5, 0.7]" in lines
    assert lines[-1] == "  0 warnings"
