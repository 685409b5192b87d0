"""`mill-ident contour`: outputs, the strict contour.json reader, and bad input (one error line, exit 2, nothing written)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from mill_ident.cli import main
from mill_ident.contour import axes
from mill_ident.errors import ParamsError
from mill_ident.schema import names
from mill_ident.schema.contour import ContourDocument, read_contour, read_contour_signals


@pytest.fixture(scope="module")
def axis_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("axes")
    out = {}
    for name in ("X", "Y"):
        p = folder / f"{name.lower()}.json"
        p.write_text(json.dumps(axes.twin_axis(name).to_dict()))
        out[name] = p
    return out


def _invoke(args):
    return CliRunner().invoke(main, ["contour", *map(str, args)])


@pytest.fixture(scope="module")
def circle_run(axis_files, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "circle"
    result = _invoke(["--x", axis_files["X"], "--y", axis_files["Y"], "--path", "circle", "--case", "nominal,step",
                      "--out", out])
    assert result.exit_code == 0, result.output + result.stderr
    return out, result


def test_circle_run_writes_json_h5_and_figures(circle_run, axis_files):
    out, result = circle_run
    doc = read_contour(out)
    assert [c.id for c in doc.cases] == ["circle-eq85-nominal-pid", "circle-eq85-nominal-dsmcc",
                                         "circle-eq85-step-pid", "circle-eq85-step-dsmcc"]
    by = {(c.case, c.controller): c for c in doc.cases}
    nominal_pid, nominal_dsmcc = by["nominal", "pid"], by["nominal", "dsmcc"]
    assert nominal_pid.feed_mm_s == pytest.approx(12 * np.pi, rel=1e-9)
    assert nominal_pid.dissertation["max"] == 7.95
    assert nominal_dsmcc.contour_error_um["max"] <= nominal_pid.contour_error_um["max"] / 3
    assert by["step", "pid"].contour_error_um["std"] >= 3 * nominal_pid.contour_error_um["std"]
    assert all(c.saturated_samples == 0 and c.samples == 1001 for c in doc.cases)
    assert doc.axes["X"]["K_mm_s2_V"] == 200.2 and doc.axes["Y"]["K_mm_s2_V"] == 341.7
    assert set(doc.provenance["input_hashes"]) == {"x:x.json", "y:y.json"}
    signals = read_contour_signals(out)
    s = signals["circle-eq85-nominal-dsmcc"]
    assert set(s) == set(names.CONTOUR_DATASETS)
    window = s[names.CONTOUR_T] >= 0
    assert np.max(np.abs(s[names.CONTOUR_ERROR][window])) == pytest.approx(nominal_dsmcc.contour_error_um["max"])
    assert s[names.CONTOUR_U].shape == s[names.CONTOUR_X].shape == (len(s[names.CONTOUR_T]), 2)
    figures = sorted(p.name for p in (out / names.CONTOUR_FIGURES_DIR).iterdir())
    assert figures == sorted(f"circle-eq85-{c}-{k}.png" for c in ("nominal", "step") for k in ("path", "error", "control"))
    assert "7.95" in result.output and "[ok]" in result.output


def test_same_seed_same_document(circle_run, axis_files, tmp_path):
    out, _ = circle_run
    again = tmp_path / "again"
    result = _invoke(["--x", axis_files["X"], "--y", axis_files["Y"], "--path", "circle", "--case", "nominal,step",
                      "--no-figures", "--out", again])
    assert result.exit_code == 0, result.stderr
    a, b = (json.loads((d / names.CONTOUR_FILE).read_text()) for d in (out, again))
    for d in (a, b):
        d["provenance"].pop("runtime")
    assert a == b


def test_csv_path_and_compensation(axis_files, tmp_path):
    theta = np.linspace(0, 2 * np.pi, 13)[:-1]
    knots = np.c_[6 * np.cos(theta), 3 * np.sin(theta)]
    csv = tmp_path / "ellipse.csv"
    csv.write_text("x_mm,y_mm\n" + "\n".join(f"{x:.6f},{y:.6f}" for x, y in knots) + f"\n{knots[0, 0]:.6f},{knots[0, 1]:.6f}\n")
    out = tmp_path / "ellipse"
    result = _invoke(["--x", axis_files["X"], "--y", axis_files["Y"], "--path", csv, "--feed", 15,
                      "--controllers", "dsmcc", "--compensation", "--no-figures", "--out", out])
    assert result.exit_code == 0, result.stderr
    doc = read_contour(out)
    (case,) = doc.cases
    assert case.id == "ellipse-15mm_s-nominal-dsmcc" and case.dissertation is None
    assert 25 < case.path_length_mm < 32  # ellipse of semi-axes 6, 3 mm: 29.1 mm
    assert 0 < case.contour_error_um["max"] < 2.0
    assert doc.settings["compensation"] is True
    assert "path:ellipse.csv" in doc.provenance["input_hashes"]


def _bad(args, tmp_path, match):
    out = tmp_path / "out"
    result = _invoke([*args, "--out", out])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert match in lines[0], lines[0]
    assert not out.exists()
    return lines[0]


def test_too_few_knots(axis_files, tmp_path):
    csv = tmp_path / "three.csv"
    csv.write_text("x_mm,y_mm\n0,0\n1,0\n1,1\n")
    _bad(["--x", axis_files["X"], "--y", axis_files["Y"], "--path", csv], tmp_path, "three.csv")


def test_repeated_knots(axis_files, tmp_path):
    csv = tmp_path / "repeat.csv"
    csv.write_text("x_mm,y_mm\n0,0\n5,0\n5,0\n5,5\n0,5\n")
    line = _bad(["--x", axis_files["X"], "--y", axis_files["Y"], "--path", csv], tmp_path, "repeat.csv")
    assert "row" in line


def test_feed_that_saturates_the_drive(axis_files, tmp_path):
    line = _bad(["--x", axis_files["X"], "--y", axis_files["Y"], "--path", "guitar", "--feed", 200], tmp_path,
                "beyond the drive")
    assert "200 mm/s" in line


def test_params_without_motor(axis_files, tmp_path):
    doc = axes.twin_axis("X").to_dict()
    del doc["motor"]
    p = tmp_path / "nomotor.json"
    p.write_text(json.dumps(doc))
    _bad(["--x", p, "--y", axis_files["Y"], "--path", "circle"], tmp_path, "'motor' section is missing")


@pytest.mark.parametrize("args, match", [
    (["--path", "banjo"], "unknown path 'banjo'"),
    (["--path", "circle", "--case", "earthquake"], "unknown case 'earthquake'"),
    (["--path", "circle", "--controllers", "pid,lqr"], "unknown controller 'lqr'"),
    (["--path", "guitar", "--feed", "-5"], "feed must be"),
    (["--path", "missing.csv"], "missing.csv: knot file not found"),
])
def test_unknown_path_case_controller_feed(axis_files, tmp_path, args, match):
    _bad(["--x", axis_files["X"], "--y", axis_files["Y"], *args], tmp_path, match)


def test_unknown_suite_and_missing_axes(tmp_path):
    _bad(["--suite", "thesis"], tmp_path, "unknown suite 'thesis'")
    _bad(["--path", "circle"], tmp_path, "--x and --y")


def test_reader_is_strict(circle_run, tmp_path):
    out, _ = circle_run
    data = json.loads((out / names.CONTOUR_FILE).read_text())
    ContourDocument.from_dict(data)  # as written: fine
    bad = json.loads(json.dumps(data))
    bad["cases"][1]["controller"] = "lqr"
    with pytest.raises(ParamsError, match=r"cases\[1\]\.controller"):
        ContourDocument.from_dict(bad)
    bad = json.loads(json.dumps(data))
    del bad["cases"][0]["contour_error_um"]["std"]
    with pytest.raises(ParamsError, match=r"cases\[0\]\.contour_error_um\.std' is missing"):
        ContourDocument.from_dict(bad)
    bad = json.loads(json.dumps(data))
    bad["extra"] = 1
    with pytest.raises(ParamsError, match="'extra' is not a known key"):
        ContourDocument.from_dict(bad)
    with pytest.raises(ParamsError, match="no contour.json"):
        read_contour(tmp_path)


@pytest.mark.slow
def test_dissertation_suite_cli(tmp_path):
    result = _invoke(["--suite", "dissertation", "--no-figures", "--out", tmp_path / "suite"])
    assert result.exit_code == 0, result.stderr
    assert result.output.count("[ok]") == 8 and "MISS" not in result.output
    doc = read_contour(tmp_path / "suite")
    assert len(doc.cases) == 14 and doc.provenance["suite"] == "dissertation"
    assert {c.path for c in doc.cases} == {"guitar", "dogbone", "circle"}


# --- the report's contour section -------------------------------------------------------------------

def test_report_contour_section_pieces(circle_run):
    from mill_ident.report.contour import add_contour_section, contour_html, contour_pdf_pages, contour_table, load_contour

    out, _ = circle_run
    rep = load_contour(out)
    headers, rows = contour_table(rep)
    assert len(rows) == 4 and rows[0][:4] == ("circle", "37.70", "nominal", "pid") and rows[0][7] == "7.95"
    section = contour_html(rep)
    assert section.count("<tr>") == 5 and section.count("data:image/png;base64,") == 2  # nominal, step
    page = add_contour_section('<html><body><section id="provenance">p</section></body></html>', rep)
    assert page.index('id="contour"') < page.index('id="provenance"')
    assert add_contour_section("<html></html>", None) == "<html></html>"
    assert len(contour_pdf_pages(rep)) == 3 and contour_pdf_pages(None) == []
    assert load_contour(out.parent) is None


@pytest.mark.slow
def test_report_shows_the_contour_section(default_result_folder, axis_files, tmp_path):
    import shutil

    import h5py

    from mill_ident.report import write_report

    # the fit without validate.* and the presliding artifacts: fewer chapter-2 figures (the slowest
    # ones) before the contour pages, which are what this test is about
    folder = tmp_path / "result"
    shutil.copytree(default_result_folder, folder, ignore=shutil.ignore_patterns("validate.*"))
    with h5py.File(folder / "fit.h5", "a") as h5:
        del h5["dynamic/presliding"]
    result = _invoke(["--x", folder / "params.json", "--y", axis_files["Y"], "--path", "circle", "--no-figures",
                      "--out", folder])
    assert result.exit_code == 0, result.stderr
    with_contour = write_report(folder)
    page = with_contour.html_path.read_text(encoding="utf-8")
    assert 'id="contour"' in page and "Contour lab" in page
    # after chapter 2's figure pages, the contour table page and the circle's figure
    assert with_contour.pdf.figure_pages == len(with_contour.figures) + 2
