"""Runs the user leaves out (issue 14 "Real rigs": every run of a kind is used, or the tool says why not).

A small twin campaign of the thesis-x truth, ripple and rigid runs only, with ``ripple_load2.h5``
``enabled = false`` in campaign.toml, is fitted once through the CLI with ``--runs ripple_load0.h5
--runs rigid.csv --strict`` (which also leaves out ``ripple_load1.h5``). Both left-out runs must
reach params.json ``excluded`` (and back through the strict reader), the CLI summary, the report's
campaign table and the batch summary's columns, and must not count as warnings for ``--strict``.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from campaign_factory import CHEAP_FIT_TOML, SMALL_TWIN
from mill_ident.campaign import write_campaign
from mill_ident.cli import main
from mill_ident.cli.fit import excluded_lines
from mill_ident.schema.fit import FitDocument, read_fit

RUNS_REASON = "not selected by --runs ripple_load0.h5 rigid.csv"
ENABLED_REASON = "enabled = false in campaign.toml"
EXCLUDED = (("ripple_load1.h5", RUNS_REASON), ("ripple_load2.h5", ENABLED_REASON))


@dataclasses.dataclass(frozen=True)
class Fitted:
    campaign: Path
    out: Path
    fit_exit: int
    fit_output: str
    report_exit: int
    report_output: str


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> Fitted:
    """One cheap CLI fit (ripple and rigid stages, about 1 s of fitting), its validation and report."""
    from mill_ident.twin import campaign_runs, preset

    base = tmp_path_factory.mktemp("excluded")
    truth, cfg = preset("thesis-x")
    manifest, runs, _ = campaign_runs(truth, seed=1, config=dataclasses.replace(cfg, **SMALL_TWIN))
    kept = [({**entry, "enabled": False} if entry["file"] == "ripple_load2.h5" else entry, columns)
            for entry, columns in runs if entry["kind"] in ("ripple", "rigid")]
    assert [e["file"] for e, _ in kept] == ["ripple_load0.h5", "ripple_load1.h5", "ripple_load2.h5", "rigid.csv"]
    campaign = write_campaign(base / "campaign", manifest, kept)
    config = base / "cheap.toml"
    config.write_text(CHEAP_FIT_TOML, encoding="utf-8")
    out = base / "result"
    runner = CliRunner()
    fit = runner.invoke(main, ["fit", str(campaign), "--out", str(out), "--config", str(config), "--quiet",
                               "--strict", "--runs", "ripple_load0.h5", "--runs", "rigid.csv"])
    validate = runner.invoke(main, ["validate", str(campaign), "--params", str(out / "params.json"),
                                    "--out", str(out)])
    assert validate.exit_code == 0, validate.output
    report = runner.invoke(main, ["report", str(out)])  # after validate, which removes an earlier report
    return Fitted(campaign, out, fit.exit_code, fit.output, report.exit_code, report.output)


def test_params_json_lists_the_excluded_runs_exactly(fitted):
    raw = json.loads((fitted.out / "params.json").read_text(encoding="utf-8"))
    assert raw["excluded"] == [{"file": "ripple_load1.h5", "reason": RUNS_REASON},
                               {"file": "ripple_load2.h5", "reason": ENABLED_REASON}]
    assert list(raw)[-1] == "excluded" and "warnings" not in raw  # optional key, after the required ones
    # the fit really used only the selected runs
    assert [row["file"] for row in raw["campaign_summary"]] == ["ripple_load0.h5", "rigid.csv"]


def test_the_strict_reader_reads_them_back(fitted):
    document = read_fit(fitted.out)
    assert document.excluded == EXCLUDED
    assert document.warnings == ()
    again = FitDocument.from_dict(json.loads(json.dumps(document.to_dict())))
    assert again.excluded == EXCLUDED
    without = {k: v for k, v in document.to_dict().items() if k != "excluded"}
    assert FitDocument.from_dict(without).excluded == ()
    assert "excluded" not in dataclasses.replace(document, excluded=()).to_dict()


def test_cli_summary_says_each_run_not_used_and_strict_ignores_them(fitted):
    assert fitted.fit_exit == 0, fitted.fit_output  # --strict: exclusions are information, not warnings
    assert ("\n\nrun ripple_load1.h5 not used: not selected by --runs ripple_load0.h5 rigid.csv\n"
            "run ripple_load2.h5 not used: enabled = false in campaign.toml\n") in fitted.fit_output
    assert "warnings (" not in fitted.fit_output and "--strict:" not in fitted.fit_output
    assert "stage ripple   ok" in fitted.fit_output and "stage rigid    ok" in fitted.fit_output
    assert excluded_lines(dataclasses.replace(read_fit(fitted.out), excluded=())) == []


def test_report_names_them_under_the_campaign_table(fitted):
    assert fitted.report_exit == 0, fitted.report_output
    html = (fitted.out / "report.html").read_text(encoding="utf-8")
    note = ('<p class="tnote">not used: ripple_load1.h5 — not selected by --runs ripple_load0.h5 rigid.csv; '
            'not used: ripple_load2.h5 — enabled = false in campaign.toml</p>')
    assert html.count(note) == 1
    table_end = html.index("</table>", html.index('<table id="table-campaign"'))
    assert 0 < html.index(note) - table_end < 40  # directly under the campaign table


def test_an_excluded_runs_name_reaches_the_report_with_its_bidi_controls_neutralised(fitted):
    """The report's one display copy of the document (`report.load.display_copy`) makes the excluded
    runs' names safe, as it does every other file name."""
    from mill_ident.report.load import display_copy

    document = dataclasses.replace(read_fit(fitted.out), excluded=(("dyn\u202e2.csv", "enabled = false"),))
    assert display_copy(document).excluded == (("dyn[U+202E]2.csv", "enabled = false"),)


def test_batch_summary_columns_count_them(fitted):
    from mill_ident.batch.summary import COLUMNS, result_values

    values = result_values(fitted.out)
    assert values["n_excluded"] == 2 and values["n_warnings"] == 0
    assert values["excluded"] == (f"ripple_load1.h5: {RUNS_REASON} | ripple_load2.h5: {ENABLED_REASON}")
    assert COLUMNS.index("n_excluded") == COLUMNS.index("warnings") + 1


@pytest.mark.parametrize("excluded, key, what", [
    ([{"file": "a.csv", "reason": 3}], "excluded[0].reason", "must be a string, got 3"),
    ([{"file": "a.csv"}], "excluded[0].reason", "is missing"),
    ([{"file": "a.csv", "reason": "x", "why": "y"}], "excluded[0].why", "is not a known key; expected one of "
                                                                         "file, reason"),
    (["a.csv"], "excluded[0]", "must be an object {file, reason}, got str"),
    ({"file": "a.csv"}, "excluded", "must be a list, got dict"),
    ([], "excluded", "must list at least one run (the key is left out when no run is)"),
])
def test_a_malformed_entry_is_an_error_naming_params_json_and_the_key(fitted, tmp_path, excluded, key, what):
    folder = tmp_path / "edited"
    folder.mkdir()
    shutil.copy(fitted.out / "fit.h5", folder / "fit.h5")
    raw = json.loads((fitted.out / "params.json").read_text(encoding="utf-8"))
    raw["excluded"] = excluded
    (folder / "params.json").write_text(json.dumps(raw), encoding="utf-8")
    result = CliRunner().invoke(main, ["report", str(folder)])
    assert result.exit_code == 2, result.output
    assert result.output.strip() == f"error: {folder / 'params.json'}: '{key}' {what}"
