"""The report in the campaign's units (issue 14, "Real rigs"): every axis label, legend entry, caption
and page text that names a unit says deg, mdeg, deg/s and N·m for a rotary campaign (x in deg, u in
N m), and exactly what it always said for a linear one (mm, µm, mm/s, V).

Two result folders: a small rotary-twin fit (`mill_ident.twin.rotary`, four speeds per direction and
one rigid run, no intervals: the rigid and static figures), and the small validated thesis-x twin
result of `campaign_factory` (conftest's `small_result`) with its params.json declaring a rotary
axis in deg and N m, the same numbers labelled (every figure kind: ripple, dynamic, presliding,
step, tracking, and the bristle replicates added to its fit.h5). The drawn numbers are the same in
both labellings: µm and mdeg are both 1e3 of the canonical x unit.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import tomllib
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np
import pytest
from matplotlib.text import Text

from conftest import SMALL_RESULT_GROUP
from mill_ident.campaign import load_campaign
from mill_ident.identify.pipeline import FitConfig, fit
from mill_ident.report import build_figures, load_report_data, render_html, write_report
from mill_ident.report.pdf import text_pages
from mill_ident.schema import names, write_fit
from mill_ident.twin.rotary import ROTARY_FIT_CONFIG, ROTARY_TRUTH, RotaryConfig, make_rotary_campaign
from mill_ident.units import DEFAULT_UNITS, CampaignUnits

pytestmark = pytest.mark.xdist_group(SMALL_RESULT_GROUP)  # its linear result is conftest's small_result

GENERATED = datetime(2026, 1, 15, 9, 30, tzinfo=timezone.utc)
ROTARY = CampaignUnits.parse("deg", "N m")
#: params.json ``units`` of a rotary axis in deg and N m (`CampaignUnits.to_dict`).
ROTARY_UNITS_BLOCK = ROTARY.to_dict()
#: The cheapest rotary campaign that still runs the rigid and static stages: 4 speeds each way, 4 s rigid.
SMALL_ROTARY = RotaryConfig(static_speeds=(1.0, 5.0, 20.0, 60.0), rigid_duration=4.0)
#: A unit of the linear model named where a rotary report must name its own: mm, µm, mm/s, mm², V, mV, V²
#: as words, and the linear axis's name.
LINEAR_UNIT = re.compile(r"(?<![\w·])(mm|µm|mV|V)(?![\w])|mm/s|[Ff]eed[- ]axis|FEED-AXIS")


def _texts(figure) -> list[str]:
    """Every non-empty text artist of a matplotlib Figure: labels, titles, legend entries, annotations."""
    return [t.get_text() for t in figure.findobj(Text) if t.get_text()]


def _legend(ax) -> list[str]:
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend is not None else []


def _page_text(page: str, drop: tuple[str, ...] = ("stages",)) -> str:
    """The visible text of the HTML page's body up to the provenance (settings keys are not units),
    without the sections ``drop``: a params.json relabelled by hand keeps the stages' messages (and
    the warnings box's copies of them) in the units its fit wrote them in."""
    body = page.split("<body", 1)[1].split('<section id="provenance">')[0]
    for section in drop:
        body = re.sub(rf'<section id="{section}"[^>]*>.*?</section>', "", body, flags=re.S)
    body = re.sub(r'src="data:[^"]*"', "", body)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", body)).split())


def _linear_units_named(texts: list[str]) -> list[str]:
    return [t for t in texts if LINEAR_UNIT.search(t)]


# --- folders -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rotary_folder(tmp_path_factory) -> Path:
    """A rotary-twin campaign fitted with its preset's config and no interval step (params.json, fit.h5)."""
    root = tmp_path_factory.mktemp("rotary-report")
    campaign = make_rotary_campaign(ROTARY_TRUTH, root / "joint", seed=0, config=SMALL_ROTARY)
    text = ROTARY_FIT_CONFIG + '[intervals]\nmethod = "none"\n'
    result = fit(load_campaign(campaign), FitConfig.from_mapping(tomllib.loads(text), source="fit.toml"))
    out = root / "fit"
    write_fit(result, out)
    return out


@pytest.fixture(scope="module")
def rotary_report(rotary_folder):
    return write_report(rotary_folder, generated=GENERATED)


@pytest.fixture(scope="module")
def linear_folder(small_result) -> Path:
    """The small thesis-x twin, fitted cheaply and validated (every figure kind but the replicates):
    conftest's `small_result`, read-only."""
    return small_result.result_dir


@pytest.fixture(scope="module")
def declared_rotary(linear_folder, tmp_path_factory) -> Path:
    """`linear_folder` with params.json declaring a rotary axis in deg and N m (the same numbers),
    and five replicates of sigma0 and sigma1 in fit.h5 (the bristle distribution figure)."""
    out = tmp_path_factory.mktemp("declared") / "rotary"
    shutil.copytree(linear_folder, out, ignore=shutil.ignore_patterns("report.*"))
    params = json.loads((out / names.PARAMS_FILE).read_text(encoding="utf-8"))
    params["units"] = ROTARY_UNITS_BLOCK
    (out / names.PARAMS_FILE).write_text(json.dumps(params, indent=2), encoding="utf-8")
    friction = params["friction"]
    with h5py.File(out / names.FIT_ARTIFACTS_FILE, "a") as h5:
        for name in ("sigma0", "sigma1"):
            h5[names.interval_replicates("friction", name)] = friction[name] * np.array([0.9, 0.95, 1.0, 1.05, 1.1])
    return out


# --- the unit helpers ----------------------------------------------------------------------------------
def test_squares_and_thousandths_of_the_units():
    assert DEFAULT_UNITS.label("V²") == "V²" and DEFAULT_UNITS.label("mm²") == "mm²"
    assert ROTARY.label("V²") == "(N·m)²" and ROTARY.label("mm²") == "deg²"
    assert DEFAULT_UNITS.label("mV") == "mV" and ROTARY.label("mV") == "mN·m"
    assert ROTARY.label("residual 2 mV, cost 3 V² at 1 V") == "residual 2 mN·m, cost 3 (N·m)² at 1 N·m"
    assert ROTARY.label("µm") == "mdeg"  # what the plots' factor 1e3 turns deg into


# --- a rotary-twin fit ----------------------------------------------------------------------------------
def test_rotary_twin_figures_are_labelled_in_deg_and_newton_metres(rotary_folder):
    data = load_report_data(rotary_folder)
    assert data.fit.units == ROTARY
    figures, left = build_figures(data)
    by_key = {f.key: f for f in figures}
    assert set(by_key) == {"rigid", "static_convergence", "static_map"}
    assert {m.key for m in left} >= {"ripple_control", "dynamic_response", "step", "tracking_error"}
    rigid = by_key["rigid"].figure.axes
    assert [ax.get_ylabel() for ax in rigid] == ["velocity v (deg/s)", "error (deg/s)"]
    assert rigid[1].get_xlabel() == "time t (s)"
    static_map = by_key["static_map"].figure.axes[0]
    assert (static_map.get_xlabel(), static_map.get_ylabel()) == ("velocity v (deg/s)", "friction F (N·m)")
    assert _legend(static_map) == ["identified F_ss(v), eq. 37", "measured (mean control)"]
    assert by_key["static_convergence"].figure.axes[0].get_ylabel() == "cost g_static ((N·m)²)"
    assert f"Identified K = {data.fit.params.motor.K:.2f} deg/(s² N·m)." in by_key["rigid"].caption
    for f in figures:
        assert _linear_units_named(_texts(f.figure) + [f.caption, f.title]) == [], f.key


def test_rotary_twin_page_and_pdf_name_the_rotary_units(rotary_folder, rotary_report):
    text = _page_text(rotary_report.html_path.read_text(encoding="utf-8"), drop=())  # the stages' messages too
    assert "Rotary-axis identification report" in text
    assert "Identification of the rotary axis (x in deg, u in N·m) from campaign" in text
    assert "every disturbance in N·m, position in deg, velocity in deg/s." in text
    assert "deg/(s² N·m)" in text and "v max (deg/s)" in text
    assert LINEAR_UNIT.findall(text) == []
    data = load_report_data(rotary_folder)
    figures, left = build_figures(data)
    lines = [line.text for page in text_pages(data, figures, left, generated=GENERATED) for _, line in page]
    assert lines[0] == "ROTARY-AXIS IDENTIFICATION REPORT · DISSERTATION CHAPTER 2"
    provenance = lines.index("Appendix A Provenance")  # last: the appendix (issue 22)
    assert [line for line in lines[:provenance] if LINEAR_UNIT.search(line)] == []
    assert "8 Identification stages" in lines and any("N·m" in line for line in lines[:provenance])
    assert rotary_report.pdf.figure_pages == 3


# --- every figure kind, declared rotary -------------------------------------------------------------------
def test_every_figure_of_a_rotary_declaration_names_deg_and_newton_metres(linear_folder, declared_rotary):
    linear, _ = build_figures(load_report_data(linear_folder))
    rotary, left = build_figures(load_report_data(declared_rotary))
    assert left == []
    by_key = {f.key: f for f in rotary}
    assert {"ripple_control", "ripple_spectrum", "ripple_amplitude", "ripple_model", "rigid", "static_map",
            "dynamic_response", "presliding", "bristle_distribution", "step", "tracking_error",
            "tracking_control"} <= set(by_key)
    for f in rotary:
        assert _linear_units_named(_texts(f.figure) + [f.caption]) == [], f.key
    page = _page_text(render_html(load_report_data(declared_rotary), rotary, [], pngs=[b""] * len(rotary)),
                      drop=("stages", "warnings"))
    assert LINEAR_UNIT.findall(page) == []
    assert "RMSE (deg)" in page and "rms before (deg)" in page and re.search(r"P = \d+\.\d{3} deg\.", page)
    ax = by_key["ripple_control"].figure.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("position x (deg)", "u (N·m)")
    assert re.fullmatch(r"mean u_nom -?\d+\.\d{4} N·m", _legend(ax)[1])
    assert by_key["ripple_spectrum"].figure.axes[0].get_xlabel() == "spatial frequency (cycles/deg)"
    assert re.fullmatch(r"model \(residual rms \d+\.\d\d mN·m\)", _legend(by_key["ripple_model"].figure.axes[0])[1])
    assert [ax.get_ylabel() for ax in by_key["dynamic_response"].figure.axes] == ["control u (N·m)",
                                                                                "position x (deg)"]
    u_ax, x_ax, h_ax = by_key["presliding"].figure.axes[-3:]
    assert (x_ax.get_ylabel(), h_ax.get_xlabel(), h_ax.get_ylabel()) == ("x - x0 (mdeg)",
                                                                         "deflection x - x0 (mdeg)", "friction F (N·m)")
    assert re.match(r"burst 1: [\d.]+ mdeg", by_key["presliding"].figure.axes[0].get_title(loc="left"))
    assert re.search(r"x0 = -?\d+\.\d{4} deg by its position controller", by_key["presliding"].caption)
    assert re.search(r"sigma0 = \S+ N·m/deg .*sigma1 = \S+ N·m s/deg", by_key["presliding"].caption)
    sigma0, sigma1, joint = by_key["bristle_distribution"].figure.axes
    assert (sigma0.get_xlabel(), sigma1.get_xlabel()) == ("sigma0 (N·m/deg)", "sigma1 (N·m s/deg)")
    assert joint.get_ylabel() == "sigma1 (N·m s/deg)"
    assert by_key["step"].figure.axes[0].get_ylabel() == "position x (deg)"
    assert re.search(r"kp = \S+ N·m/deg\)", by_key["step"].caption)
    assert by_key["tracking_error"].figure.axes[0].get_ylabel() == "tracking error r - x (mdeg)"
    assert re.search(r"RMS error measured \d+\.\d\d mdeg off", by_key["tracking_error"].caption)
    assert by_key["tracking_control"].figure.axes[0].get_ylabel() == "control u - u_comp (N·m)"
    assert re.search(r"measured \S+ N·m off, \S+ N·m on", by_key["tracking_control"].caption)
    # the same numbers in both labellings: 1e3 x the canonical unit is µm on one axis, mdeg on the other
    lin = {f.key: f for f in linear}
    for key in ("tracking_error", "presliding", "step", "static_map"):
        for a, b in zip(lin[key].figure.axes, by_key[key].figure.axes):
            for la, lb in zip(a.get_lines(), b.get_lines()):
                np.testing.assert_array_equal(la.get_ydata(), lb.get_ydata())


def test_a_linear_campaign_keeps_its_labels(linear_folder):
    data = load_report_data(linear_folder)
    figures, _ = build_figures(data)
    by_key = {f.key: f for f in figures}
    ax = by_key["ripple_control"].figure.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("position x (mm)", "u (V)")
    assert re.fullmatch(r"model \(residual rms \d+\.\d\d mV\)", _legend(by_key["ripple_model"].figure.axes[0])[1])
    assert by_key["static_convergence"].figure.axes[0].get_ylabel() == "cost g_static (V²)"
    assert by_key["static_map"].figure.axes[0].get_xlabel() == "velocity v (mm/s)"
    assert by_key["tracking_error"].figure.axes[0].get_ylabel() == "tracking error r - x (µm)"
    assert by_key["presliding"].figure.axes[-1].get_xlabel() == "deflection x - x0 (µm)"
    assert f"Identified K = {data.fit.params.motor.K:.2f} mm/(s² V)." in by_key["rigid"].caption
    assert re.search(r"kp = \S+ V/mm\)", by_key["step"].caption)
    page = render_html(data, figures, [], pngs=[b""] * len(figures))
    assert "Feed-axis identification report · dissertation chapter 2" in page
    assert "control and every disturbance in V, position in mm, velocity\n  in mm/s." in page
    lines = [line.text for page in text_pages(data, figures, []) for _, line in page]
    assert lines[0] == "FEED-AXIS IDENTIFICATION REPORT · DISSERTATION CHAPTER 2"
