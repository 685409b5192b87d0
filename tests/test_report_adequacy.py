"""The report's adequacy section (issue 22) and its order, on a small validated result with an adequacy block.

conftest's `small_result` (a small twin campaign, fitted cheaply and validated) is copied once and
given what `mill-ident validate` will write for the adequacy tests (the proposed layout of
`mill_ident.report.adequacy`): an ``adequacy`` block in validate.json, residual correlations in two
run groups of validate.h5 (one without its autocorrelation) and a measured frequency response in one
(without its phase uncertainty). One report of it is written for the module (`report`); the variants
without the block or the arrays only render the page.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import SMALL_RESULT_GROUP
from mill_ident.errors import StageError
from mill_ident.schema import names
from mill_ident.report import load_report_data, render_html, write_report
from mill_ident.report.tables import changed_settings, default_fit_settings, provenance_tables

pytestmark = pytest.mark.xdist_group(SMALL_RESULT_GROUP)  # its fit is conftest's small_result

#: The delay the frequency-response finding names, and the sample time of the twin (s).
DELAY_SAMPLES, SAMPLE_TIME_S = 1.0, 0.001
K_MM_S2_V = 342.0
LAGS = np.arange(-20, 21)


def findings(runs: dict[str, str]) -> list[dict]:
    """The adequacy findings, deliberately not failed-first: the report orders them."""
    return [
        {"test": "residuals", "run": runs["rigid"], "statistic": 0.8, "threshold": 3.2, "passed": True,
         "message": "The residual of the rigid run is independent of its command.", "quantities": []},
        {"test": "frf", "run": runs["step"], "statistic": 14.0, "threshold": 3.0, "passed": False,
         "message": "The drive applies the command 1.0 sample (1.0 ms) late.",
         "quantities": [{"name": "delay", "value": DELAY_SAMPLES, "unit": "samples"},
                        {"name": "delay", "value": 1.0, "unit": "ms"}]},
        {"test": "stroke", "run": None, "statistic": None, "threshold": None, "passed": None,
         "message": "Too few static runs to test the stroke <b>(6, need 8)</b>.", "quantities": []},
        {"test": "residuals", "run": runs["tracking"], "statistic": 9.5, "threshold": 3.2, "passed": False,
         "message": "The residual of the tracking run follows its reference at lags 1 to 3.",
         "quantities": [{"name": "largest correlation", "value": 0.31, "unit": "1"}]},
    ]


def residual_arrays(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    xcorr = 0.03 * rng.standard_normal(LAGS.size)
    xcorr[LAGS == 2] = 0.31  # outside its bound
    acorr = np.where(LAGS == 0, 1.0, 0.02 * rng.standard_normal(LAGS.size))
    return {"resid_lags": LAGS.astype(float), "resid_xcorr": xcorr, "resid_xcorr_bound": np.array([0.1]),
            "resid_acorr": acorr, "resid_acorr_bound": 0.08 + 0.001 * np.abs(LAGS)}


def frf_arrays() -> dict[str, np.ndarray]:
    """G = K / s^2 with a zero-order hold's half-sample lag; the measured one a sample later still."""
    f = np.logspace(0.0, 2.0, 60)
    s = 2j * np.pi * f
    model = K_MM_S2_V / s ** 2 * np.exp(-s * SAMPLE_TIME_S / 2)
    measured = model * np.exp(-s * DELAY_SAMPLES * SAMPLE_TIME_S)
    return {"frf_f_hz": f, "frf_measured_re": measured.real, "frf_measured_im": measured.imag,
            "frf_model_re": model.real, "frf_model_im": model.imag, "frf_coherence": np.full(f.size, 0.95),
            "frf_magnitude_std_rel": np.full(f.size, 0.02)}  # no frf_phase_std_rad: stated in the section


def run_groups(folder: Path) -> dict[str, tuple[str, str]]:
    """kind -> (file, validate.h5 group) of the validated runs."""
    return {r["kind"]: (r["file"], r["group"]) for r in json.loads((folder / "validate.json").read_text())["runs"]}


def _drop_adequacy_arrays(h5: h5py.File) -> None:
    for group in h5.values():
        for name in names.VALIDATE_RESIDUAL_DATASETS + names.VALIDATE_FRF_DATASETS:
            if name in group:
                del group[name]


def without_adequacy(base: Path, out: Path) -> Path:
    """A copy of the result folder ``base`` as validate wrote it before the adequacy tests existed:
    no ``adequacy`` block, no residual or frequency-response arrays."""
    shutil.copytree(base, out)
    document = json.loads((out / "validate.json").read_text())
    document.pop("adequacy", None)
    (out / "validate.json").write_text(json.dumps(document), encoding="utf-8")
    with h5py.File(out / "validate.h5", "a") as h5:
        _drop_adequacy_arrays(h5)
    return out


def with_adequacy(base: Path, out: Path) -> Path:
    """A copy of the result folder ``base`` with the adequacy block and the arrays of the module docstring."""
    shutil.copytree(base, out)
    groups = run_groups(out)
    document = json.loads((out / "validate.json").read_text())
    document["adequacy"] = {"verdict": "inadequate",
                            "findings": findings({kind: file for kind, (file, _) in groups.items()})}
    (out / "validate.json").write_text(json.dumps(document), encoding="utf-8")
    with h5py.File(out / "validate.h5", "a") as h5:
        _drop_adequacy_arrays(h5)  # the fixture's own arrays replace what validate wrote
        for name, values in residual_arrays(1).items():
            h5[groups["rigid"][1]].create_dataset(name, data=values)
        for name, values in residual_arrays(2).items():
            if not name.startswith("resid_acorr"):
                h5[groups["tracking"][1]].create_dataset(name, data=values)
        for name, values in frf_arrays().items():
            h5[groups["step"][1]].create_dataset(name, data=values)
    return out


@pytest.fixture(scope="module")
def folder(small_result, tmp_path_factory) -> Path:
    return with_adequacy(small_result.result_dir, tmp_path_factory.mktemp("adequacy") / "result")


@pytest.fixture(scope="module")
def report(folder):
    return write_report(folder)


@pytest.fixture(scope="module")
def page(report) -> str:
    return report.html_path.read_text(encoding="utf-8")


def section(page: str, sid: str) -> str:
    return re.search(rf'<section id="{sid}">(.*?)</section>', page, re.S).group(1)


def text(markup: str) -> str:
    """What the markup reads as: tags dropped, entities decoded, white space collapsed."""
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", markup)).split())


def test_summary_states_the_verdict_and_the_failed_findings(page):
    summary = text(section(page, "summary"))
    assert ("Model adequacy: inadequate. 2 of 3 findings say the model does not hold: The drive applies the "
            "command 1.0 sample (1.0 ms) late; The residual of the tracking run follows its reference at lags 1 "
            "to 3. See the findings.") in summary
    assert 'class="verdict verdict-inadequate"' in section(page, "summary")


def test_findings_table_failed_first_with_statistics_and_quantities(folder, page):
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", re.search(r'<table id="table-findings".*?</table>', page, re.S).group(0),
                      re.S)
    cells = [[text(c) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", row, re.S)] for row in rows]
    assert cells[0] == ["result", "test", "run", "statistic", "threshold", "finding", "quantities"]
    groups = run_groups(folder)
    assert [row[:3] for row in cells[1:]] == [
        ["failed", "frequency response", groups["step"][0]], ["failed", "residual test", groups["tracking"][0]],
        ["passed", "residual test", groups["rigid"][0]], ["not run", "effects along the stroke", "campaign"]]
    delay = cells[1]
    assert [float(delay[3]), float(delay[4])] == [14.0, 3.0]
    assert delay[5] == "The drive applies the command 1.0 sample (1.0 ms) late."
    assert delay[6] == "delay = 1 samples; delay = 1 ms"
    assert cells[4][3:5] == ["—", "—"]
    assert "Too few static runs to test the stroke &lt;b&gt;(6, need 8)&lt;/b&gt;." in page  # text, never markup
    assert page.count('<td class=" result-failed">') == 2 and page.count('<td class=" result-not-run">') == 1


def test_residual_and_bode_figures_are_the_arrays_as_written(report, folder):
    data = load_report_data(folder)
    from mill_ident.report import build_figures

    figures, _ = build_figures(data)
    by_key = {f.key: f for f in figures}
    assert [f.key for f in figures][-2:] == ["residual_correlation", "bode"]
    assert {"residual_correlation", "bode"} <= {f.key for f in figures}
    rigid_x, rigid_a, tracking_x, tracking_a = by_key["residual_correlation"].figure.axes
    expected = residual_arrays(1)
    np.testing.assert_array_equal(rigid_x.get_lines()[0].get_xdata(), LAGS)
    np.testing.assert_array_equal(rigid_x.get_lines()[0].get_ydata(), expected["resid_xcorr"])
    np.testing.assert_array_equal(rigid_x.get_lines()[1].get_ydata(), np.full(LAGS.size, 0.1))  # the scalar bound
    np.testing.assert_array_equal(rigid_a.get_lines()[0].get_ydata(), expected["resid_acorr"])
    np.testing.assert_array_equal(rigid_a.get_lines()[1].get_ydata(), expected["resid_acorr_bound"])
    outside = rigid_x.get_lines()[3]  # the values outside the bound, marked
    np.testing.assert_array_equal(outside.get_xdata(), [2.0])
    # lag 0 of an autocorrelation (1 there) is not marked as outside its bound; lag 2 of the cross-correlation is
    assert [line.get_label() for line in rigid_a.get_lines()].count("outside the bound") == 0
    assert [line.get_label() for line in rigid_x.get_lines()].count("outside the bound") == 1
    assert [t.get_text() for t in tracking_a.texts] == ["no autocorrelation in validate.h5"]
    magnitude, phase, coherence = by_key["bode"].figure.axes
    arrays = frf_arrays()
    measured = arrays["frf_measured_re"] + 1j * arrays["frf_measured_im"]
    model = arrays["frf_model_re"] + 1j * arrays["frf_model_im"]
    np.testing.assert_array_equal(magnitude.get_lines()[0].get_ydata(), np.abs(measured))
    np.testing.assert_allclose(magnitude.get_lines()[1].get_ydata(), np.abs(model), rtol=1e-12)
    # the extra sample of delay: the measured phase falls 360 f T degrees below the model's
    gap = phase.get_lines()[1].get_ydata() - phase.get_lines()[0].get_ydata()
    np.testing.assert_allclose(gap, 360.0 * arrays["frf_f_hz"] * DELAY_SAMPLES * SAMPLE_TIME_S, atol=1e-9)
    assert -181.0 < phase.get_lines()[0].get_ydata()[0] < -180.0  # a double integrator's, 1.5 samples late at 1 Hz
    np.testing.assert_array_equal(coherence.get_lines()[0].get_ydata(), arrays["frf_coherence"])
    assert (magnitude.get_ylabel(), phase.get_ylabel(), coherence.get_xlabel()) == (
        "|G| (mm/V)", "phase (deg)", "frequency f (Hz)")
    assert "Coherence is at least 0.9 from 1 Hz to 100 Hz." in by_key["bode"].caption
    assert report.figures[-2:] == ("new figure", "new figure")


def test_the_section_says_what_is_absent(page, folder):
    adequacy = text(section(page, "adequacy"))
    groups = run_groups(folder)
    without = ", ".join(file for kind, (file, _) in groups.items() if kind not in ("rigid", "tracking"))
    assert len(groups) == 5 and (f"Residual correlation not drawn for {without}: no 'resid_lags' with "
                                 f"'resid_xcorr' or 'resid_acorr' in its validate.h5 group.") in adequacy
    assert (f"Residual correlation of {groups['tracking'][0]}: validate.h5 has no 'resid_acorr' and "
            f"'resid_acorr_bound'; drawn without them.") in adequacy
    assert (f"Bode plot of {groups['step'][0]}: validate.h5 has no 'frf_phase_std_rad'; drawn without the "
            f"phase's uncertainty band.") in adequacy
    assert "did not run" not in adequacy  # the residual and frequency-response tests ran
    assert section(page, "adequacy").count("<figure") == 2


def test_order_of_the_page_and_the_pdf(report, page):
    ids = re.findall(r'<section id="([^"]+)"', page)
    assert ids == ["warnings", "summary", "sec-2-3", "sec-2-4", "sec-2-5", "sec-2-6", "adequacy", "campaign", "stages",
                   "parameters", "validation", "provenance"]
    pdf = subprocess.run(["pdftotext", "-layout", str(report.pdf_path), "-"], check=True, capture_output=True,
                         text=True, timeout=120).stdout.split("\f")
    kinds = report.pdf.kinds
    front = report.pdf.first_figure_page - 1  # the summary and the contents (here with four warnings above them)
    assert front == kinds.index("figure") >= 1 and "Contents" in "".join(pdf[:front])
    assert "1 Summary" in pdf[0]
    adequacy_page = next(i for i, p in enumerate(pdf) if "6 Model adequacy: does the model hold?\n" in p
                         and "Findings of the adequacy tests" in p)
    assert kinds[adequacy_page] == "text" and kinds[adequacy_page + 1: adequacy_page + 3] == ("figure", "figure")
    residual_page = " ".join(pdf[adequacy_page + 1].split())
    assert "Figure 14 (beyond the dissertation): Residual correlations per run" in residual_page
    flat = " ".join(pdf[adequacy_page].split())
    assert "Model adequacy: inadequate." in " ".join(pdf[0].split())
    assert flat.index("failed · frequency response · step.csv · statistic 14 against threshold 3: The drive applies "
                      "the command 1.0 sample (1.0 ms) late. (delay = 1 samples; delay = 1 ms)") \
        < flat.index("failed · residual test · tracking.h5") < flat.index("passed · residual test · rigid.csv") \
        < flat.index("not run · effects along the stroke · campaign: Too few static runs")
    def heading_page(heading: str) -> int:  # a heading stands alone on its line (a contents line names a page)
        return next(i for i, p in enumerate(pdf) if re.search(rf"^{re.escape(heading)}$", p, re.M))

    tables = [heading_page(h) for h in ("7 Campaign", "8 Identification stages", "9 Identified parameters",
                                        "10 Validation metrics", "Appendix A Provenance")]
    assert adequacy_page < tables[0] and tables == sorted(tables)
    assert set(kinds[tables[0]:]) == {"text"}  # the tables, then the provenance last


def test_provenance_shows_only_the_settings_changed_from_the_defaults(folder, page):
    """The small result's fit config (campaign_factory.CHEAP_FIT_TOML) changes ten settings: exactly those."""
    from mill_ident.identify.pipeline import FitConfig

    assert default_fit_settings() == json.loads(json.dumps(FitConfig().to_dict()))
    rows = [r for r in provenance_tables(load_report_data(folder))[0].rows]
    assert [r[0] for r in rows[:3]] == ["tool", "tool_version", "seed"]
    assert sorted(r[0] for r in rows[3:]) == [
        "dynamic / final_members", "dynamic / members", "dynamic / polish_max_nfev", "dynamic / presliding_iterations",
        "dynamic / presliding_particles", "dynamic / rounds", "dynamic / swarm / max_iter",
        "dynamic / swarm / n_particles", "dynamic / weight_members", "intervals / method"]
    by_name = {r[0]: r for r in rows}
    assert by_name["dynamic / members"][1:] == ("2", "4") and by_name["intervals / method"][1:] == ("none",
                                                                                                   "bootstrap")
    assert "the optimisers' records" in text(section(page, "provenance"))
    assert changed_settings({"a": {"b": 1.0, "c": [1, 2]}, "new": 3}, {"a": {"b": 1, "c": (1, 2)}}) == [
        ("new", 3, None)]


def test_without_the_block_or_the_arrays_the_section_says_which_tests_did_not_run(small_result, tmp_path):
    data = load_report_data(without_adequacy(small_result.result_dir, tmp_path / "old"))
    assert data.adequacy is None
    adequacy = text(section(render_html(data, [], []), "adequacy"))
    assert "validate.json has no 'adequacy' block: the adequacy tests (residual test, frequency response, effects " \
           "along the stroke) did not run, so there is no verdict." in adequacy
    assert "Residual correlation plots: not drawn." in adequacy and "the residual test did not run." in adequacy
    assert "Bode plot: not drawn." in adequacy and "the frequency-response test did not run." in adequacy
    assert 'id="verdict"' not in render_html(data, [], [])


@pytest.mark.parametrize("change,key", [
    (lambda a: a.update(verdict="fine"), "'adequacy.verdict'"),
    (lambda a: a["findings"][1].pop("message"), "'adequacy.findings[1].message'"),
    (lambda a: a["findings"][1].update(passed="no"), "'adequacy.findings[1].passed'"),
    (lambda a: a["findings"][1]["quantities"][0].update(value="1"), "'adequacy.findings[1].quantities[0].value'"),
])
def test_a_malformed_block_names_the_file_and_the_key(folder, tmp_path, change, key):
    """The schema checks the block (schema.validation); the report makes nothing of a malformed one."""
    bad = tmp_path / "result"
    shutil.copytree(folder, bad, ignore=shutil.ignore_patterns("report.*"))
    document = json.loads((bad / "validate.json").read_text())
    change(document["adequacy"])
    (bad / "validate.json").write_text(json.dumps(document), encoding="utf-8")
    with pytest.raises(StageError, match=re.escape(key)) as caught:
        write_report(bad)
    assert str(caught.value).startswith(f"{bad / 'validate.json'}: ")
    assert not (bad / "report.html").exists() and not (bad / "report.pdf").exists()
