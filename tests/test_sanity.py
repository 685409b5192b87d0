"""Physics sanity (issue 15, item 5): results that cannot be physical are flagged, refused by --strict.

The functions of `mill_ident.identify.sanity` are checked on hand-made inputs with known
answers; one fit end to end (the shipped rigid run with a Coulomb term of the wrong sign
forced into u) checks that the warning reaches params.json and that ``fit --strict`` exits 1.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.campaign.model import Run
from mill_ident.cli import main
from mill_ident.identify.pipeline import STAGES, fit_warnings
from mill_ident.identify.sanity import (BOUND_TOLERANCE, EXCITATION_COUNTS, bound_warnings, dac_step_V,
                                        run_warnings, sanity_warnings, sign_warnings)
from mill_ident.model.params import FrictionParams, MotorParams, Params, load_params
from mill_ident.units import DEFAULT_UNITS, CampaignUnits

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "golden" / "thesis-x" / "params.json"
ENCODER_MM = 2e-5


def _run(u, x, file="r.csv", kind="rigid"):
    t = np.arange(len(x)) * 1e-3
    return Run(file=file, kind=kind, t=t, u=np.asarray(u, float), x=np.asarray(x, float))


def test_dac_step_is_20_V_over_2_to_the_16():
    assert dac_step_V() == pytest.approx(20.0 / 65536)


def test_the_golden_fit_raises_no_sanity_warning():
    params = load_params(GOLDEN)
    assert sign_warnings(params) == []
    doc = json.loads(GOLDEN.read_text(encoding="utf-8"))
    section = {"rigid": "motor", "static": "friction", "dynamic": "friction", "ripple": "ripple"}
    for stage, diag in doc["diagnostics"].items():
        bounds = {name: tuple(box) for name, box in diag.get("bounds", {}).items()}
        result = SimpleNamespace(bounds=bounds, at_bounds=tuple(diag.get("at_bounds", ())), params=doc[section[stage]])
        assert bound_warnings(stage, result) == []


@pytest.mark.parametrize("section, name, value", [("motor", "f_c", -2.97), ("motor", "c_v", -1e-3),
                                                  ("friction", "a0", -0.1), ("friction", "a2", -0.004)])
def test_a_negative_coulomb_or_viscous_term_is_flagged(section, name, value):
    motor = MotorParams(K=389.0, c_v=0.005, f_c=0.17)
    friction = FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066)
    params = Params(motor=motor, friction=friction)
    if section == "motor":
        params = params.with_(motor=replace(motor, **{name: value}))
    else:
        params = params.with_(friction=replace(friction, **{name: value}))
    warnings = sign_warnings(params)
    assert [(w.cls, w.subject) for w in warnings] == [("sanity", f"{section}.{name}")]
    assert f"{value:.6g}" in warnings[0].message and "negative" in warnings[0].message


def test_zero_friction_is_not_flagged():
    params = Params(motor=MotorParams(K=389.0, c_v=0.0, f_c=0.0))
    assert sign_warnings(params) == []


def _dynamic(sigma0, at_bounds=()):
    return SimpleNamespace(params={"sigma0": sigma0, "sigma1": 0.6, "a3_dyn": 0.1},
                           bounds={"sigma0": (1.0, 2000.0), "sigma1": (0.0, 5.0), "a3_dyn": (0.0, 0.35)},
                           at_bounds=tuple(at_bounds))


def test_sigma0_on_its_lower_bound_is_flagged():
    # u all zeros on the dynamic run: sigma0 = 1.000, the lower bound, was unflagged
    warnings = bound_warnings("dynamic", _dynamic(1.0 + 0.5 * BOUND_TOLERANCE * 1999.0))
    assert [(w.cls, w.stage, w.subject) for w in warnings] == [("sanity", "dynamic", "friction.sigma0")]
    assert "lower edge" in warnings[0].message and "[1, 2000]" in warnings[0].message


def test_a_bound_the_stage_reported_itself_is_not_repeated_and_the_inside_is_quiet():
    assert bound_warnings("dynamic", _dynamic(1.0, at_bounds=["sigma0"])) == []
    assert bound_warnings("dynamic", _dynamic(1.0 + 2 * BOUND_TOLERANCE * 1999.0)) == []
    assert bound_warnings("dynamic", _dynamic(120.0)) == []


def test_upper_bound_is_flagged_too():
    result = _dynamic(2000.0)
    (warning,) = bound_warnings("dynamic", result)
    assert "upper edge" in warning.message


def test_constant_u_while_the_axis_moves_is_flagged():
    x = np.round(np.linspace(0.0, 50.0, 500) / ENCODER_MM) * ENCODER_MM
    warnings = run_warnings([_run(np.zeros(500), x, file="rigid.csv")], ENCODER_MM)
    assert [(w.cls, w.run) for w in warnings] == [("sanity", "rigid.csv")]
    assert "u is constant" in warnings[0].message and "50 mm" in warnings[0].message
    # a u that varies by more than a DAC step is fine
    u = 0.3 + 2 * dac_step_V() * np.sin(np.arange(500))
    assert run_warnings([_run(u, x)], ENCODER_MM) == []


def test_constant_u_at_rest_is_not_a_constant_u_warning():
    # the axis does not move: u = 0 is right; only the excitation check speaks (x spans 0 counts)
    warnings = run_warnings([_run(np.zeros(500), np.full(500, 3.0))], ENCODER_MM)
    assert [w.message.split(" ")[0] for w in warnings] == ["x"]


def test_an_excitation_below_a_few_encoder_counts_is_flagged():
    x = 5.0 + ENCODER_MM * np.round(1.4 * np.sin(np.linspace(0, 20, 500)))  # -1, 0, 1 counts: spans 2
    warnings = run_warnings([_run(np.sin(np.arange(500)), x, file="dyn.csv", kind="dynamic")], ENCODER_MM)
    assert [(w.cls, w.run) for w in warnings] == [("sanity", "dyn.csv")]
    assert "x spans 4e-05 mm, 2 encoder counts of 2e-05 mm" in warnings[0].message
    x_big = 5.0 + ENCODER_MM * np.round(EXCITATION_COUNTS * np.sin(np.linspace(0, 20, 500)))
    assert run_warnings([_run(np.sin(np.arange(500)), x_big, kind="dynamic")], ENCODER_MM) == []


def test_sanity_warnings_gathers_every_check():
    x = np.round(np.linspace(0.0, 50.0, 500) / ENCODER_MM) * ENCODER_MM
    campaign = SimpleNamespace(runs=(_run(np.zeros(500), x, file="rigid.csv"),), encoder_resolution=ENCODER_MM,
                               units=DEFAULT_UNITS, limit_of=lambda run: 10.0)
    fit = SimpleNamespace(params=Params(motor=MotorParams(K=389.0, c_v=0.005, f_c=-2.97)),
                          stages={"dynamic": SimpleNamespace(result=_dynamic(1.0))})
    got = [(w.run, w.subject) for w in sanity_warnings(campaign, fit)]
    assert got == [("rigid.csv", ""), ("", "motor.f_c"), ("", "friction.sigma0")]


def test_a_rotary_campaigns_warnings_name_its_units_and_its_drive_limit():
    """A joint in deg and N·m with a 15 N·m drive: the messages say deg and N·m, and "constant" means
    below one step of a DAC over ±15 N·m (a u that varies by 1.2 steps of a ±10 V DAC still is)."""
    x = np.round(np.linspace(0.0, 50.0, 500) / ENCODER_MM) * ENCODER_MM
    u = 0.6 * dac_step_V() * np.sign(np.sin(np.arange(500)))  # peak to peak 1.2 steps of 20 V / 2^16
    rotary = CampaignUnits.parse("deg", "N m", "rotary")
    campaign = SimpleNamespace(runs=(_run(u, x, file="rigid.txt"),), encoder_resolution=ENCODER_MM, units=rotary,
                               limit_of=lambda run: 15.0, warnings=())
    fit = SimpleNamespace(params=Params(motor=MotorParams(K=1145.9, c_v=-0.005, f_c=1.9)), intervals=None,
                          stages={name: SimpleNamespace(result=None, reason="") for name in STAGES})
    constant, negative = fit_warnings(campaign, fit, {})  # sanity's words, relabelled once by the pipeline
    assert constant.message.startswith("u is constant (") and f"one DAC step of {30 / 65536:.3g} N·m" in constant.message
    assert "while x moves 50 deg" in constant.message
    assert negative.message.startswith("c_v = -0.005 N·m s/deg is negative")
    assert run_warnings(campaign.runs, ENCODER_MM) == []  # over ±10 V the same u is not constant


@pytest.fixture(scope="module")
def wrong_coulomb_campaign(tmp_path_factory):
    """The shipped rigid run with u - 0.4 sign(v): the rigid fit gives f_c = 0.167 - 0.4 < 0."""
    shipped = load_campaign(REPO / "datasets" / "thesis-x")
    run = shipped.runs_of("rigid")[0]
    v = np.gradient(run.x, run.t)
    folder = tmp_path_factory.mktemp("sanity") / "wrong-coulomb"
    write_campaign(folder, {"name": "wrong-coulomb", "encoder_resolution": shipped.encoder_resolution},
                   [({"file": "rigid.csv", "kind": "rigid"}, {"t": run.t, "u": run.u - 0.4 * np.sign(v), "x": run.x})])
    return folder


def test_a_negative_coulomb_fit_is_flagged_in_params_json_and_refused_by_strict(wrong_coulomb_campaign, tmp_path):
    args = ["fit", str(wrong_coulomb_campaign), "--quiet", "--no-intervals", "--out", str(tmp_path / "a"), "--strict"]
    strict = CliRunner().invoke(main, args)
    assert strict.exit_code == 1, strict.stderr
    assert "motor.f_c" in strict.output
    # the result is written all the same, the warning in it
    document = json.loads((tmp_path / "a" / "params.json").read_text(encoding="utf-8"))
    # u - 0.4 sign(v) moves the Coulomb level by -0.4 V (eq. 22): exactly for least squares; IDIM-IV,
    # whose instruments are simulated at the estimate, moves it by -0.393 V on the shipped run
    from mill_ident.identify.rigid import fit_rigid

    unmodified = fit_rigid(load_campaign(REPO / "datasets" / "thesis-x").runs_of("rigid")).params["f_c"]
    assert document["motor"]["f_c"] == pytest.approx(unmodified - 0.4, abs=0.015)
    assert document["motor"]["f_c"] < 0
    sanity = [w for w in document["warnings"] if w["class"] == "sanity"]
    assert [w["subject"] for w in sanity] == ["motor.f_c"]


def test_u_all_zeros_on_the_rigid_run_is_flagged_and_so_is_a_negative_f_c():
    """Issue 15: u all zeros on the rigid run while the axis moves gave a negative f_c, unflagged.
    Now the run (u constant while x moves) is a sanity warning, and so is the result whenever the
    nonsense it is forced into is unphysical (f_c < 0).

    The value of f_c is not what is tested: with u zero, what the regression sees of the command is
    the ripple compensation alone, and f_c comes out as noise around 0: -0.251 V +- 0.180 V, here and
    on another machine (issue 28; the earlier threshold, f_c < -1 V, was "about -5 V" of an earlier
    rigid stage). Its sign is not something the data determine, so the test asks for the rule: the
    f_c warning exactly when f_c < 0. The same holds for c_v, noise around 0 as well: under another
    BLAS kernel (OPENBLAS_CORETYPE=Sandybridge) it came out negative and was flagged, rightly.
    """
    from mill_ident.identify.interval_settings import IntervalSettings
    from mill_ident.identify.pipeline import FitConfig, fit

    shipped = load_campaign(REPO / "datasets" / "thesis-x")
    runs = tuple(replace(r, u=np.zeros_like(r.u)) if r.kind == "rigid" else r
                 for r in shipped.runs if r.kind in ("ripple", "rigid"))
    result = fit(replace(shipped, runs=runs), FitConfig(intervals=IntervalSettings(method="none")))
    motor, std = result.params.motor, result.stages["rigid"].result.uncertainty
    assert abs(motor.f_c) < 3 * std["f_c"]  # noise: the data do not say f_c, nor its sign
    sanity = [(w.run, w.subject) for w in result.warnings if w.cls == "sanity"]
    negative = [("", f"motor.{name}") for name in ("c_v", "f_c") if getattr(motor, name) < 0]
    assert sorted(sanity) == sorted([("rigid.csv", "")] + negative)
