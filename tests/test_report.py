"""The report: content of the HTML page and the PDF, skipped stages, missing artifacts, escaping, CLI.

One report of the real fit (with the default bootstrap) + validate outputs of the shipped campaign
(conftest's `shipped_outputs`, shared with the golden and browser tests) is written once for the
module, by `mill-ident report DIR --html --pdf` in a fresh process (`report`: the CLI test and the
content tests read the same report); the flags tests read conftest's `flagged_report`, which the
browser tests read too; variants copy the folder and change one thing.
"""

from __future__ import annotations

import base64
import html
import json
import pickle
import re
import shutil
import subprocess
import sys
from datetime import datetime, timezone
from html.parser import HTMLParser
from pathlib import Path
from typing import Any, NamedTuple

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from conftest import SHIPPED_OUTPUTS_GROUP
from mill_ident.cli import main
from mill_ident.errors import StageError
from mill_ident.report import build_figures, load_report_data, render_html, write_report
from mill_ident.report.figures import NEW_FIGURE_LABEL, SPECS


pytestmark = pytest.mark.xdist_group(SHIPPED_OUTPUTS_GROUP)  # its result folder is conftest's shipped_outputs

GENERATED = datetime(2026, 1, 15, 9, 30, tzinfo=timezone.utc)
#: Every figure of dissertation chapter 2 the brief lists, by the figure numbers each report figure reproduces.
CHAPTER_2_FIGURES = [(13, 14, 15), (16,), (17,), (18,), (23,), (24,), (25,), (27,), (26, 28), (29,), (30,), (31,)]
XSS = "<script>alert(1)</script>"


@pytest.fixture(scope="module")
def folder(tmp_path_factory, bootstrapped_result_folder) -> Path:
    """A copy of the real fit (with its bootstrap) + validate outputs of the shipped campaign."""
    out = tmp_path_factory.mktemp("result") / "thesis-x"
    shutil.copytree(bootstrapped_result_folder, out)
    return out


#: What the fresh process of `cli_report` runs: `mill-ident report` with the real `write_report`
#: wrapped only to keep the `ReportResult` it returns (pickled), then whether pyplot was imported.
CLI_REPORT_CODE = """\
import pickle
import sys

import mill_ident.report
from mill_ident.cli import main

real = mill_ident.report.write_report


def keep(*args, **kwargs):
    result = real(*args, **kwargs)
    with open({result!r}, "wb") as fh:
        pickle.dump(result, fh)
    return result


mill_ident.report.write_report = keep
try:
    main(["report", {folder!r}, "--html", {html!r}, "--pdf", {pdf!r}])
except SystemExit as exc:
    print("exit", exc.code, "pyplot", "matplotlib.pyplot" in sys.modules)
"""


class CliReport(NamedTuple):
    """One run of `CLI_REPORT_CODE`: the --html and --pdf it was given, the finished process, and the
    `ReportResult` its `write_report` returned (None when it returned none)."""

    html_path: Path
    pdf_path: Path
    run: subprocess.CompletedProcess
    result: Any


@pytest.fixture(scope="module")
def cli_report(folder, tmp_path_factory) -> CliReport:
    """`mill-ident report FOLDER --html OUT/report.html --pdf OUT/report.pdf`, run once in a fresh
    process (the pyplot check needs one)."""
    out = tmp_path_factory.mktemp("cli-report")
    html_path, pdf_path, kept = out / "out" / "report.html", out / "out" / "report.pdf", out / "result.pickle"
    code = CLI_REPORT_CODE.format(result=str(kept), folder=str(folder), html=str(html_path), pdf=str(pdf_path))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    return CliReport(html_path, pdf_path, run, pickle.loads(kept.read_bytes()) if kept.exists() else None)


@pytest.fixture(scope="module")
def report(cli_report):
    """The report of `folder`, as `mill-ident report` wrote it (`cli_report`)."""
    assert cli_report.result is not None, cli_report.run.stdout + cli_report.run.stderr
    return cli_report.result


@pytest.fixture(scope="module")
def page(report) -> str:
    return report.html_path.read_text(encoding="utf-8")


class _Tables(HTMLParser):
    """Every <table id=...> as a list of rows of cell texts; every <img> src; every <figcaption> text."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.images: list[str] = []
        self.captions: list[str] = []
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._caption: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(a.get("src", ""))
        elif tag == "figcaption":
            self._caption = []

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None
        elif tag in ("td", "th") and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "figcaption" and self._caption is not None:
            self.captions.append(" ".join("".join(self._caption).split()))
            self._caption = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._caption is not None:
            self._caption.append(data)


def parse(page: str) -> _Tables:
    p = _Tables()
    p.feed(page)
    return p


def rows_by_first_cell(table: list[list[str]]) -> dict[str, list[str]]:
    """Rows by their first cell, a flagged parameter's warning icon taken off its name."""
    return {row[0].removesuffix(" ⚠"): row for row in table if row}


def chapter_2(labels) -> list[str]:
    """The dissertation labels among a report's figure labels (the new figures left out)."""
    return [label for label in labels if label != NEW_FIGURE_LABEL]


# --- the page -----------------------------------------------------------------------------------
def test_html_is_self_contained(report, page):
    parsed = parse(page)
    assert len(parsed.images) == len(report.figures)
    assert len(chapter_2(report.figures)) == len(CHAPTER_2_FIGURES)
    for src in parsed.images:
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    lowered = page.lower()
    assert "<script" not in lowered and "<link" not in lowered
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", lowered)
    assert "url(" not in lowered  # no fonts or images pulled in by the CSS
    assert "content-security-policy" in lowered


def test_captions_name_every_chapter_2_figure_in_order(report, page):
    captions = parse(page).captions
    labels = ["Figs. 13–15" if n == (13, 14, 15) else "Figs. 26 and 28" if n == (26, 28) else f"Fig. {n[0]}"
              for n in CHAPTER_2_FIGURES]
    assert [s.numbers for s in SPECS if s.numbers] == CHAPTER_2_FIGURES
    assert [(s.key, s.section, s.optional) for s in SPECS if not s.numbers] == [
        ("presliding", "2.5", True), ("bristle_distribution", "2.5", True),
        ("residual_correlation", "adequacy", True), ("bode", "adequacy", True)]
    assert len(captions) == len(report.figures)
    for k, (caption, label) in enumerate(zip(captions, report.figures), start=1):
        where = "beyond the dissertation" if label == NEW_FIGURE_LABEL else f"{label} of the dissertation"
        assert caption.startswith(f"Figure {k} ({where}): "), caption
    assert chapter_2(report.figures) == labels
    assert report.left_out == ()


def test_parameter_table_values_units_and_uncertainty(folder, page):
    """Every parameter of params.json, by its plain name, with the unit, meaning and equation of the
    registry and the standard deviation and interval params.json gives it."""
    from mill_ident.model.registry import HARMONIC_FIELDS, PARAMETERS

    params = json.loads((folder / "params.json").read_text())
    unc = params["uncertainty"]
    table = rows_by_first_cell(parse(page).tables["table-parameters"])
    # parameter | value | ± std | interval | unit | meaning | equation
    heading = f"{100 * params['intervals']['level']:g} % interval" if params["intervals"] else "interval"
    assert table["parameter"] == ["parameter", "value", "± std", heading, "unit", "meaning", "equation"]
    for spec in PARAMETERS:
        if spec.name not in params[spec.section]:  # a richer static map's term model.md's map has not
            assert spec.name not in table, spec.name
            continue
        row = table[spec.name]
        assert float(row[1]) == pytest.approx(params[spec.section][spec.name], rel=1e-4, abs=1e-12)
        assert row[4:] == [spec.unit, spec.meaning, spec.equation]
        std = unc.get(spec.section, {}).get(spec.name)
        if std is None:
            assert row[2] == "", spec.name
        else:
            assert float(row[2]) == pytest.approx(std, rel=0.05), spec.name
        assert interval_cell(row[3]) == approx_interval(params["intervals"].get(spec.section, {}).get(spec.name))
    assert table["K"][4] == "mm/(s² V)" and table["sigma0"][4] == "V/mm" and table["period"][4] == "mm"
    assert table["vb"][2] == "" and table["offset"][2] == ""  # chosen / fixed: no standard deviation
    assert table["vb"][3] == ""  # chosen: no interval
    stds = {h["order"]: h for h in unc["ripple"]["harmonics"]}
    for h in params["ripple"]["harmonics"]:
        n = h["order"]
        for spec in HARMONIC_FIELDS[1:]:
            row = table[f"{spec.name}_{n}"]
            assert float(row[1]) == pytest.approx(h[spec.name], rel=1e-3, abs=1e-12) and row[4] == spec.unit
            assert float(row[2]) == pytest.approx(stds[n][spec.name], rel=0.05)


def interval_cell(text: str) -> tuple[float, float] | None:
    """``[low, high]`` of a table cell as numbers; None for an empty cell."""
    if not text:
        return None
    found = re.fullmatch(r"\[(\S+), (\S+)\]", text)
    assert found, text
    return float(found.group(1)), float(found.group(2))


def approx_interval(pair):
    """A params.json interval as the table shows it (4 significant digits at least)."""
    return None if pair is None else (pytest.approx(pair[0], rel=5e-4, abs=1e-12),
                                      pytest.approx(pair[1], rel=5e-4, abs=1e-12))


def test_campaign_stages_validation_and_provenance_tables(folder, page):
    params = json.loads((folder / "params.json").read_text())
    runs = params["campaign_summary"]
    tables = parse(page).tables
    campaign = tables["table-campaign"]
    assert campaign[0][:4] == ["run file", "kind", "samples", "T (ms)"]
    assert [row[0] for row in campaign[1:]] == [r["file"] for r in runs]
    by_file = rows_by_first_cell(campaign)
    for r in runs:
        assert by_file[r["file"]][1] == r["kind"] and by_file[r["file"]][2] == str(r["samples"])
        assert by_file[r["file"]][-1] == "; ".join(r["warnings"])
    stages = rows_by_first_cell(tables["table-stages"])
    assert [stages[s][2] for s in ("ripple", "rigid", "static", "dynamic")] == ["ran"] * 4
    validate = json.loads((folder / "validate.json").read_text())
    assert stages["validation"][2] == "ran"
    assert stages["validation"][3].startswith(f"{len(validate['runs'])} run(s) replayed")
    validation = rows_by_first_cell(tables["table-validation"])
    for run in validate["runs"]:
        row = validation[run["file"]]
        assert row[1] == run["kind"] and float(row[2]) == pytest.approx(run["fit_percent"], rel=1e-3)
        assert row[3] == run["fit_signal"] and float(row[4]) == pytest.approx(run["rmse_mm"], rel=1e-3)
    step = next(r for r in validate["runs"] if r["kind"] == "step")["step"]
    step_table = rows_by_first_cell(tables["table-step_0"])
    assert float(step_table["frequency (Hz)"][1]) == pytest.approx(step["measured"]["frequency_hz"], rel=1e-3)
    assert float(step_table["frequency (Hz)"][2]) == pytest.approx(step["replayed"]["frequency_hz"], rel=1e-3)
    prov = rows_by_first_cell(tables["table-provenance"])
    assert prov["seed"][1] == str(params["provenance"]["seed"])
    hashes = rows_by_first_cell(tables["table-hashes"])
    assert {row[0] for row in tables["table-hashes"][1:]} >= {r["file"] for r in runs}
    assert all(re.fullmatch(r"[0-9a-f]{64}", hashes[r["file"]][1]) for r in runs)
    counts = {}
    for r in runs:
        counts[r["kind"]] = counts.get(r["kind"], 0) + 1
    kinds = ", ".join(f"{n} {k}" for k, n in counts.items())
    assert f"{len(runs)} runs ({kinds})" in page


def test_figures_are_drawn_from_the_artifacts(folder):
    """Numbers in the figures are the datasets' numbers; axes carry units."""
    data = load_report_data(folder)
    figures, left = build_figures(data)
    assert not left
    by_key = {f.key: f.figure for f in figures}
    with h5py.File(folder / "fit.h5") as h5:
        speed, friction = h5["static/speed_mm_s"][()], h5["static/friction_V"][()]
        history = h5["static/pso_history"][()]
        nominal = h5["ripple/nominal_u_V"][()]
    ax = by_key["static_map"].axes[0]
    points = next(line for line in ax.get_lines() if line.get_marker() == "o")
    np.testing.assert_array_equal(points.get_xdata(), speed)
    np.testing.assert_array_equal(points.get_ydata(), friction)
    np.testing.assert_array_equal(by_key["static_convergence"].axes[0].get_lines()[0].get_ydata(), history)
    # Fig. 17: the fitted line is a_n u + b_n of params.json at every drawn u
    h2 = next(h for h in data.fit.params.ripple.harmonics if h.order == 2)
    ax2 = by_key["ripple_amplitude"].axes[1]
    line = next(line for line in ax2.get_lines() if line.get_linestyle() == "-" and len(line.get_xdata()) == 50)
    np.testing.assert_allclose(line.get_ydata(), h2.a * np.asarray(line.get_xdata()) + h2.b, rtol=1e-12)
    assert min(line.get_xdata()) <= nominal.min() and max(line.get_xdata()) >= nominal.max()
    # Fig. 18: the ripple stage's measured ripple and model of each run, as written
    with h5py.File(folder / "fit.h5") as h5:
        for i, ax in enumerate(by_key["ripple_model"].axes):
            measured, model = ax.get_lines()[:2]
            np.testing.assert_array_equal(measured.get_ydata(), h5[f"ripple/{i}/ripple_measured_V"][()])
            np.testing.assert_array_equal(model.get_ydata(), h5[f"ripple/{i}/ripple_model_V"][()])
            # what the report shows is what the stage fitted: measured ripple + trend = control
            np.testing.assert_allclose(h5[f"ripple/{i}/model_V"][()] - h5[f"ripple/{i}/ripple_model_V"][()],
                                       h5[f"ripple/{i}/u_V"][()] - h5[f"ripple/{i}/ripple_measured_V"][()],
                                       atol=1e-12)
    # Figs. 30 and 31: the tracking error r - x (µm) and the feedback part u - u_comp of validate.h5
    with h5py.File(folder / "validate.h5") as h5:
        g = h5[data.runs_of("tracking")[0].group]
        np.testing.assert_allclose(g["e_measured_mm"][()], g["r_mm"][()] - g["x_measured_mm"][()], rtol=1e-12)
        np.testing.assert_allclose(g["u_feedback_replayed_V"][()], g["u_replayed_V"][()] - g["u_comp_replayed_V"][()],
                                   rtol=1e-12)
        e_um = 1e3 * g["e_measured_mm"][()]
        u_feedback = g["u_feedback_measured_V"][()]
    np.testing.assert_array_equal(by_key["tracking_error"].axes[0].get_lines()[0].get_ydata(), e_um)
    np.testing.assert_array_equal(by_key["tracking_control"].axes[0].get_lines()[0].get_ydata(), u_feedback)
    unit = re.compile(r"\((mm|V|mm/s|mm/s²|µm|s|V²|mm²|cycles/mm|V/mm|V s/mm|1|count|mm/V|deg|samples|Hz)\)$")
    for fig in figures:
        for ax in fig.figure.axes:
            if not ax.get_visible():
                continue
            assert unit.search(ax.get_ylabel()), (fig.key, ax.get_ylabel())
            assert unit.search(ax.get_xlabel()) or ax.get_xlabel() in ("iteration", ""), (fig.key, ax.get_xlabel())
        bottom = fig.figure.axes[-1] if fig.key != "ripple_amplitude" else fig.figure.axes[0]
        assert bottom.get_xlabel(), fig.key


# --- the PDF ------------------------------------------------------------------------------------
def text_pages_of(report, text: str) -> list[str]:
    """The pdftotext pages of ``report``'s PDF that are laid-out text (not figures), in order."""
    pages = text.split("\f")[:len(report.pdf.kinds)]
    return [page for page, kind in zip(pages, report.pdf.kinds) if kind == "text"]


def test_pdf_pages_render_and_none_is_blank(folder, report, tmp_path):
    """Every page inked; the order a reader wants (issue 22): page 1 the summary and the contents, the
    figures from page 2 in order, the adequacy section after them, then the tables, the provenance last."""
    from PIL import Image

    subprocess.run(["pdftoppm", "-r", "24", "-png", str(report.pdf_path), str(tmp_path / "page")], check=True,
                   timeout=120, capture_output=True)
    pages = sorted(tmp_path.glob("page-*.png"))
    assert report.pdf.figure_pages == len(report.figures)
    assert len(chapter_2(report.figures)) == len(CHAPTER_2_FIGURES)
    assert report.pdf.text_pages >= 2
    assert len(pages) == report.pdf.text_pages + len(report.figures) == len(report.pdf.kinds)
    for page in pages:
        grey = np.asarray(Image.open(page).convert("L"), dtype=float)
        inked = np.mean(grey < 200)
        assert inked > 0.004, f"{page.name} looks blank ({inked:.2%} inked)"
    text = subprocess.run(["pdftotext", "-layout", str(report.pdf_path), "-"], check=True, capture_output=True,
                          text=True, timeout=120).stdout
    per_page = text.split("\f")[:len(pages)]
    campaign = json.loads((folder / "params.json").read_text())["campaign"]
    assert campaign in per_page[0] and "1 Summary" in per_page[0] and "Contents" in per_page[0]
    assert report.pdf.first_figure_page == 2 and report.pdf.kinds[0] == "text"
    # the figures: chapter 2's from page 2 on, then the adequacy section's text and its own figures
    kinds = "".join("f" if kind == "figure" else "t" for kind in report.pdf.kinds)
    blocks = re.findall(r"f+", kinds)
    assert sum(map(len, blocks)) == len(report.figures) and len(blocks) <= 2
    if len(blocks) == 2:
        gap = range(kinds.index(blocks[0]) + len(blocks[0]), kinds.rindex(blocks[1]))
        assert all("Model adequacy" in per_page[i] for i in gap) and len(gap) >= 1
    body = "\n".join(text_pages_of(report, text))
    k_value = json.loads((folder / "params.json").read_text())["motor"]["K"]
    assert f"{k_value:.5g}" in body and "mm/(s² V)" in body and "Provenance" in body
    order = ["1 Summary", "6 Model adequacy: does the model hold?", "7 Campaign", "8 Identification stages",
             "9 Identified parameters", "10 Validation metrics", "Appendix A Provenance"]
    lines = [line.strip() for line in body.splitlines()]
    headings = [lines.index(h) for h in order]  # the headings (a contents line also names its page)
    assert headings == sorted(headings), headings
    for run in json.loads((folder / "validate.json").read_text())["runs"]:
        assert re.search(rf"{re.escape(run['file'])}\s+{run['kind']}\s+{run['fit_percent']:.4g}\s", body)
    figure_pages = [k for k, kind in enumerate(report.pdf.kinds) if kind == "figure"]
    for k, index in enumerate(figure_pages, start=1):
        assert f"Figure {k} (" in per_page[index], k
        assert f"page {index + 1} of {len(pages)}" in per_page[index]
    # the contents on page 1 gives each figure's page
    for k, index in enumerate(figure_pages, start=1):
        assert re.search(rf"Figure {k}\s.*\spage {index + 1}\n", per_page[0]), k


def test_files_are_readable_by_others(report):
    for path in (report.html_path, report.pdf_path):
        assert path.stat().st_mode & 0o777 == 0o644


def test_presliding_figure_is_drawn_from_the_artifacts(folder):
    """One row per burst of the shipped campaign's presliding run: u, x about the hold point and the
    hysteresis loop, each line the dynamic stage's dataset over the burst, as written."""
    data = load_report_data(folder)
    figures, _ = build_figures(data)
    (figure,) = [f for f in figures if f.key == "presliding"]
    params = json.loads((folder / "params.json").read_text())
    (run,) = [r for r in params["results"]["dynamic"]["runs"] if r["kind"] == "presliding"]
    x0 = run["hold_point_mm"]
    with h5py.File(folder / "fit.h5") as h5:
        g = {name: h5[f"dynamic/presliding/0/{name}"][()] for name in h5["dynamic/presliding/0"]}
    starts, lengths = g["burst_start_index"], g["burst_length"]
    assert len(starts) == len(run["burst_chi2"]) == 7  # model.md's protocol: 0.5 ... 50 µm
    axes = figure.figure.axes
    assert len(axes) == 3 * len(starts)
    for k, (start, length, burst_chi2) in enumerate(zip(starts, lengths, run["burst_chi2"])):
        part = slice(int(start), int(start + length))
        ax_u, ax_x, ax_h = axes[3 * k: 3 * k + 3]
        measured, simulated = ax_u.get_lines()
        np.testing.assert_array_equal(measured.get_xdata(), g["t_s"][part])
        np.testing.assert_array_equal(measured.get_ydata(), g["u_measured_V"][part])
        np.testing.assert_array_equal(simulated.get_ydata(), g["u_simulated_V"][part])
        reference, x_measured, x_simulated = ax_x.get_lines()
        np.testing.assert_allclose(reference.get_ydata(), 1e3 * (g["r_mm"][part] - x0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x_measured.get_ydata(), 1e3 * (g["x_measured_mm"][part] - x0), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(x_simulated.get_ydata(), 1e3 * (g["x_simulated_mm"][part] - x0), rtol=1e-12,
                                   atol=1e-12)
        loop_measured, loop_model = ax_h.get_lines()
        np.testing.assert_array_equal(loop_measured.get_ydata(), g["friction_measured_V"][part])
        np.testing.assert_allclose(loop_model.get_xdata(), 1e3 * g["deflection_model_mm"][part], rtol=1e-12)
        np.testing.assert_array_equal(loop_model.get_ydata(), g["friction_model_V"][part])
        assert ax_u.get_title(loc="left") == (f"burst {k + 1}: {1e3 * g['burst_amplitude_mm'][k]:.3g} µm, "
                                              f"χ² {burst_chi2:.3g}")
        # the bursts grow from inside pre-sliding to gross sliding: the measured loop widens
        assert np.ptp(x_measured.get_ydata()) == pytest.approx(2e3 * g["burst_amplitude_mm"][k], rel=0.2)
    assert figure.title == "Presliding run per burst: measured vs simulated, and the hysteresis loop"
    assert figure.numbers == () and figure.reference == "beyond the dissertation"
    assert figure.caption.startswith(f"Run {run['file']}: the axis held at x0 = {x0:.4f} mm")
    assert f"sigma0 = {params['friction']['sigma0']:.4g} V/mm" in figure.caption


def test_without_presliding_artifacts_the_figure_is_simply_absent(folder, tmp_path):
    copy = _copy(folder, tmp_path)
    with h5py.File(copy / "fit.h5", "a") as h5:
        del h5["dynamic/presliding"]
    figures, left = build_figures(load_report_data(copy))
    assert "presliding" not in {f.key for f in figures} and left == []
    assert len(chapter_2(f.label for f in figures)) == len(CHAPTER_2_FIGURES)


def test_bristle_distribution_is_the_bootstrap_replicates_as_written(folder, tmp_path):
    """Histograms of the replicates of sigma0 and sigma1 with the estimate and the interval of
    params.json marked, and the replicates jointly; absent when fit.h5 keeps no replicates."""
    data = load_report_data(folder)
    figures, _ = build_figures(data)
    (figure,) = [f for f in figures if f.key == "bristle_distribution"]
    params = json.loads((folder / "params.json").read_text())
    with h5py.File(folder / "fit.h5") as h5:
        replicates = {name: h5[f"intervals/replicates/friction.{name}"][()] for name in ("sigma0", "sigma1")}
    assert replicates["sigma0"].size >= 5
    axes = figure.figure.axes
    assert len(axes) == 3
    for ax, name in zip(axes, ("sigma0", "sigma1")):
        heights = [patch.get_height() for patch in ax.patches if patch.get_height() > 0 and patch.get_width() > 0
                   and patch.get_label() != "95 % interval"]
        assert sum(heights) == np.isfinite(replicates[name]).sum()
        vertical = {round(float(line.get_xdata()[0]), 12): line.get_linestyle() for line in ax.get_lines()}
        low, high = params["intervals"]["friction"][name]
        assert vertical == {round(low, 12): "--", round(high, 12): "--",
                            round(params["friction"][name], 12): "-"}, name
    scatter = axes[2].get_lines()[0]
    np.testing.assert_array_equal(scatter.get_xdata(), replicates["sigma0"])
    np.testing.assert_array_equal(scatter.get_ydata(), replicates["sigma1"])
    assert f"{replicates['sigma0'].size} of {replicates['sigma0'].size}" in figure.caption
    copy = _copy(folder, tmp_path)
    with h5py.File(copy / "fit.h5", "a") as h5:
        del h5["intervals/replicates"]
    figures, left = build_figures(load_report_data(copy))
    assert "bristle_distribution" not in {f.key for f in figures} and left == []


# --- flags and intervals -------------------------------------------------------------------------
def warning_items(page: str) -> list[str]:
    """The entries of the warnings box at the top of the page, as text ([] when there is no box)."""
    box = re.search(r'<section id="warnings" class="warnings"[^>]*>(.*?)</section>', page, re.S)
    if box is None:
        return []
    return [" ".join(html.unescape(re.sub(r"<[^>]+>", "", item)).split())
            for item in re.findall(r"<li>(.*?)</li>", box.group(1), re.S)]


@pytest.fixture(scope="module")
def flagged_page(flagged_report) -> str:
    """The page of conftest's `flagged_report`: the real outputs with stated intervals and two poorly
    determined parameters (and markup in the names, which the browser tests need)."""
    return flagged_report.html_path.read_text(encoding="utf-8")


def test_the_report_goes_into_the_folder_by_default(flagged_report):
    folder = flagged_report.html_path.parent
    assert (folder / "params.json").is_file()
    assert (flagged_report.html_path, flagged_report.pdf_path) == (folder / "report.html", folder / "report.pdf")


def test_warnings_box_at_the_top_lists_every_flag(flagged_page):
    from conftest import FLAGGED_REASONS

    page = flagged_page
    assert warning_items(page) == [f"{name}: poorly determined: {reason}" for name, reason in FLAGGED_REASONS.items()]
    assert page.index('id="warnings"') < page.index('<section id="summary">')  # before everything else
    assert 'role="alert"' in page


def test_a_flagged_parameter_carries_the_warning_beside_it(flagged_page):
    """The icon beside the name (its reason as the tooltip), the reason in a row right under it;
    an unflagged parameter has neither."""
    from conftest import FLAGGED_REASONS

    page = flagged_page
    for qualified, reason in FLAGGED_REASONS.items():
        name = qualified.split(".")[1]
        row = re.search(rf'<tr class="flagged" data-flag="{name}"><td class="">{name} <span class="flag-icon" '
                        rf'role="img" aria-label="warning" title="poorly determined: {re.escape(reason)}">⚠</span>'
                        rf'</td>.*?</tr>\s*<tr class="flag-note"><td colspan="7">(.*?)</td></tr>', page, re.S)
        assert row, name
        note = " ".join(re.sub(r"<[^>]+>", "", row.group(1)).split())
        assert note == f"⚠ {name} poorly determined: {reason}"
    assert page.count('<tr class="flagged"') == len(FLAGGED_REASONS)
    assert page.count('<tr class="flag-note">') == len(FLAGGED_REASONS)
    table = rows_by_first_cell(parse(page).tables["table-parameters"])
    assert table["sigma0"][0] == "sigma0 ⚠" and table["K"][0] == "K"
    glance = re.search(r"<dt>bristles</dt><dd>(.*?)</dd>", page).group(1)
    assert re.fullmatch(r"σ0 = \S+ V/mm ⚠, σ1 = \S+ V s/mm ⚠", glance), glance


def test_interval_column_shows_every_stated_interval(flagged_bootstrapped_folder, flagged_page):
    from conftest import FLAGGED_INTERVAL_FACTORS

    page = flagged_page
    params = json.loads((flagged_bootstrapped_folder / "params.json").read_text())
    table = rows_by_first_cell(parse(page).tables["table-parameters"])
    assert table["parameter"][3] == "95 % interval"
    shown = {name: interval_cell(row[3]) for name, row in table.items() if name != "parameter" and len(row) > 3}
    expected = {name: params["intervals"][section][name]
                for section, factors in FLAGGED_INTERVAL_FACTORS.items() for name in factors}
    assert {name for name, pair in shown.items() if pair is not None} == set(expected)
    for name, pair in expected.items():
        assert shown[name] == approx_interval(pair), name
    assert "(method: bootstrap)" in page


def test_pdf_has_the_warnings_the_flags_and_the_intervals(flagged_bootstrapped_folder, flagged_report):
    from conftest import FLAGGED_REASONS

    report = flagged_report
    text = subprocess.run(["pdftotext", "-layout", str(report.pdf_path), "-"], check=True, capture_output=True,
                          text=True, timeout=120).stdout
    first = " ".join(text.split("\f")[0].split())
    assert first.index("⚠ Warnings (2)") < first.index("1 Summary")
    body = " ".join("\n".join(text_pages_of(report, text)).split())
    params = json.loads((flagged_bootstrapped_folder / "params.json").read_text())
    for qualified, reason in FLAGGED_REASONS.items():
        name = qualified.split(".")[1]
        assert f"{qualified}: poorly determined: {reason}" in first
        assert f"⚠ {name} poorly determined: {reason}" in body
        low, high = params["intervals"]["friction"][name]
        assert re.search(rf"{name} ⚠ +\S+ +\S+ +\[{low:.4g}, ", body), name
    k_low, k_high = params["intervals"]["motor"]["K"]
    assert re.search(rf"K +\S+ +\S+ +\[{k_low:.5g}, {k_high:.5g}\] +mm/\(s² V\)", body)


def test_no_warnings_box_when_there_is_nothing_to_warn_of(folder, tmp_path):
    """All stages ran, no flags, no campaign warnings: no box; a failed stage brings it back."""
    copy = _copy(folder, tmp_path)
    _edit_json(copy / "params.json", lambda p: p.update(poorly_determined={}))
    page = render_html(load_report_data(copy), [], [], generated=GENERATED)
    assert 'id="warnings"' not in page and warning_items(page) == []
    _edit_json(copy / "params.json", lambda p: p["stages"]["static"].update(success=False, message="no convergence"))
    page = render_html(load_report_data(copy), [], [], generated=GENERATED)
    assert warning_items(page) == ["stage static: failed, its result is not usable: no convergence"]


# --- skipped stages, missing artifacts ----------------------------------------------------------
def _copy(folder: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(folder, out, ignore=shutil.ignore_patterns("report.*"))
    return out


def _edit_json(path: Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_skipped_stage_and_missing_validation_leave_figures_out_with_the_reason(folder, tmp_path):
    copy = _copy(folder, tmp_path)

    def skip_dynamic(p):
        p["stages"]["dynamic"] = {"status": "skipped", "reason": "the campaign has no 'dynamic' run"}
        p["results"].pop("dynamic")
        for key in ("sigma0", "sigma1", "a3_dyn"):
            p["friction"].pop(key)
            p["intervals"].get("friction", {}).pop(key, None)
            p["poorly_determined"].pop(f"friction.{key}", None)

    _edit_json(copy / "params.json", skip_dynamic)
    with h5py.File(copy / "fit.h5", "a") as h5:
        del h5["dynamic"]
    (copy / "validate.json").unlink()
    (copy / "validate.h5").unlink()
    data = load_report_data(copy)
    figures, left = build_figures(data)
    assert [f.key for f in figures] == ["ripple_control", "ripple_spectrum", "ripple_amplitude", "ripple_model",
                                        "rigid", "static_convergence", "static_map"]
    reasons = {m.key: m.reason for m in left}
    assert reasons["dynamic_convergence"] == "stage 'dynamic' was skipped: the campaign has no 'dynamic' run"
    assert reasons["dynamic_response"] == reasons["dynamic_convergence"]
    for key in ("step", "tracking_error", "tracking_control"):
        assert "no validate.json" in reasons[key]
    page = render_html(data, figures, left, generated=GENERATED)
    assert page.count("<img ") == 7
    assert ("Fig. 27 (PSO convergence, dynamic parameters) left out: stage &#39;dynamic&#39; was skipped: the "
            "campaign has no &#39;dynamic&#39; run.") in page
    assert "Fig. 29 (Closed-loop step response) left out: no validate.json in the folder" in page
    stages = rows_by_first_cell(parse(page).tables["table-stages"])
    assert stages["dynamic"][2:] == ["skipped", "the campaign has no 'dynamic' run"]
    assert stages["validation"][2:] == ["not run", "no validate.json in the folder"]
    assert "sigma0" not in rows_by_first_cell(parse(page).tables["table-parameters"])
    assert warning_items(page) == ["stage dynamic: skipped: the campaign has no 'dynamic' run"]


def test_rigid_figure_falls_back_to_the_regression_without_a_velocity_simulation(folder, tmp_path):
    """rigid.py leaves out the simulated velocity when a closed-loop run cannot be replayed."""
    copy = _copy(folder, tmp_path)
    with h5py.File(copy / "fit.h5", "a") as h5:
        del h5["rigid/v_simulated_mm_s"], h5["rigid/v_error_mm_s"]
        a_measured = h5["rigid/a_measured_mm_s2"][()]
    figures, _ = build_figures(load_report_data(copy))
    rigid = next(f for f in figures if f.key == "rigid")
    assert rigid.numbers == (23,) and "acceleration" in rigid.title
    np.testing.assert_array_equal(rigid.figure.axes[0].get_lines()[0].get_ydata(), a_measured)
    with h5py.File(copy / "fit.h5", "a") as h5:
        del h5["rigid/a_measured_mm_s2"]
    with pytest.raises(StageError, match=r"fit\.h5: dataset 'rigid/a_measured_mm_s2' is missing \(needed by "
                                         r"stage 'rigid', which ran\)"):
        build_figures(load_report_data(copy))


def test_validation_without_a_step_run_says_why(folder, tmp_path):
    copy = _copy(folder, tmp_path)

    def drop_step(v):
        step = next(r for r in v["runs"] if r["kind"] == "step")
        v["runs"].remove(step)
        v["skipped"] = [{"file": step["file"], "kind": "step", "reason": "no controller in the manifest"}]

    _edit_json(copy / "validate.json", drop_step)
    figures, left = build_figures(load_report_data(copy))
    assert [m.key for m in left] == ["step"]
    assert "was not validated: no controller in the manifest" in left[0].reason
    assert {f.key for f in figures} >= {"tracking_error", "tracking_control"}


@pytest.mark.parametrize("file, dataset", [("fit.h5", "static/pso_history"), ("fit.h5", "ripple/3/ripple_model_V"),
                                           ("validate.h5", "{tracking}/e_replayed_mm")])
def test_missing_artifact_is_a_clear_error_and_nothing_is_written(folder, tmp_path, file, dataset):
    copy = _copy(folder, tmp_path)
    dataset = dataset.format(tracking=load_report_data(copy).runs_of("tracking")[0].group)
    with h5py.File(copy / file, "a") as h5:
        del h5[dataset]
    with pytest.raises(StageError) as info:
        write_report(copy, generated=GENERATED)
    message = str(info.value)
    assert file in message and f"'{dataset}' is missing" in message
    assert not (copy / "report.html").exists() and not (copy / "report.pdf").exists()
    assert not list(copy.glob(".report.*"))  # no temporary file left behind


def test_missing_artifact_file_for_a_stage_that_ran(folder, tmp_path):
    copy = _copy(folder, tmp_path)
    (copy / "fit.h5").unlink()
    with pytest.raises(StageError, match=r"fit\.h5: file is missing; stage\(s\) ripple, rigid, static, dynamic ran"):
        write_report(copy)
    assert not list(copy.glob("*report*"))


def test_names_from_the_folder_are_escaped(folder, tmp_path):
    copy = _copy(folder, tmp_path)

    def poison(p):
        p["campaign"] = XSS
        p["campaign_summary"][0]["file"] = XSS
        p["campaign_summary"][0]["warnings"] = [f"odd {XSS}"]
        p["stages"]["ripple"]["message"] = XSS

    group = load_report_data(copy).validated_runs[0].group
    _edit_json(copy / "params.json", poison)
    _edit_json(copy / "validate.json", lambda v: v["runs"][0].update(file=XSS, group=group))
    data = load_report_data(copy)
    page = render_html(data, [], [], generated=GENERATED)
    assert XSS not in page and "<script" not in page.lower()
    escaped = "&lt;script&gt;alert(1)&lt;/script&gt;"
    assert page.count(escaped) >= 6  # title, h1, summary, campaign row and warning, stage message, validation row
    assert f"<h1 id=\"campaign-name\">{escaped}</h1>" in page


# --- CLI -----------------------------------------------------------------------------------------
def test_cli_writes_both_files_without_pyplot(folder, cli_report, report):
    """`mill-ident report DIR --html --pdf` exits 0 and writes both; figures are built on
    matplotlib.figure.Figure with Agg, so pyplot is never imported (checked in a fresh process:
    `cli_report`, whose report the content tests above read)."""
    run, html, pdf = cli_report.run, cli_report.html_path, cli_report.pdf_path
    assert run.stdout.strip().endswith("exit 0 pyplot False"), run.stdout + run.stderr
    assert (report.html_path, report.pdf_path) == (html, pdf) and html.parent != folder
    assert f"wrote {html} and {pdf} ({len(report.figures)} figures" in run.stdout
    assert html.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    assert not (folder / "report.html").exists() and not (folder / "report.pdf").exists()


def test_cli_folder_without_params_json_is_exit_2(tmp_path):
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 2
    assert result.stderr.startswith("error: ") and "no params.json" in result.stderr
    assert not list(tmp_path.iterdir())
