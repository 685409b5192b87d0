"""Nothing silent (issue 14): every warning class reaches the CLI summary, params.json, the report's
warnings box, the batch summary columns, and makes ``--strict`` exit 1.

The real fit is the EMPS benchmark (one rigid run, a few seconds). Real causes where they are cheap:
a `dynamic` run that no stage can use (dropped_run), a drive limit the EMPS command exceeds
(campaign_check), a rigid stage whose IDIM-IV fails (fallback), a tight relative-std threshold
(stage_note). The remaining classes (on_bound, poorly_determined, stage_failed, sanity) are put
into the rigid stage's result as a stage reports them, and travel the same path.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from campaign_factory import csv_lines, run_columns
from mill_ident.cli import main
from mill_ident.identify.result import SkippedRun, StageResult
from mill_ident.identify.warnings import (WARNING_CLASSES, FitWarning, collect_stage_warnings, merge,
                                          read_warnings, stage_warnings)

REPO = Path(__file__).resolve().parents[1]
EMPS = REPO / "datasets" / "EMPS"


def _emps(tmp_path: Path, *, top: str = "", extra_runs: str = "") -> Path:
    """A copy of datasets/EMPS with ``top`` put before its first [[runs]] and ``extra_runs`` appended."""
    folder = tmp_path / "emps"
    shutil.copytree(EMPS, folder, ignore=shutil.ignore_patterns("DATA_EMPS_PULSES.mat", "PROVENANCE.md"))
    text = (folder / "campaign.toml").read_text()
    head, runs = text.split("[[runs]]", 1)
    (folder / "campaign.toml").write_text(head + top + "\n[[runs]]" + runs + extra_runs)
    return folder


def _fit(folder: Path, out: Path, *args: str):
    return CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--no-intervals", "--quiet", *args])


def _stage(stage: str, **fields) -> StageResult:
    """A `StageResult` of ``stage`` with the typed fields ``fields`` (success True by default)."""
    return StageResult(stage=stage, success=fields.pop("success", True), message=fields.pop("message", ""), nit=0,
                       nfev=0, params=fields.pop("params", {}), uncertainty={}, **fields)


class _RunStub:
    def __init__(self, file, kind="static", label=None):
        self.file, self.kind, self.label = file, kind, label or Path(file).stem


# --- the builder and the collector, class by class ------------------------------------------------
def test_each_stage_report_becomes_its_warning_class():
    own = stage_warnings("static", success=False, message="no convergence", params={"a1": 0.0, "v0": 2.0},
                         skipped_runs=(SkippedRun("s1.csv", "no steady window of 0.5 s"),),
                         fallbacks=("IV was asked for, LS was used: IDIM-IV failed (x)",),
                         bounds={"a1": (0.0, 1.0)}, at_bounds=("a1",),
                         poorly_determined={"v0": "the runs never go below 5 mm/s"}, notes=("speed off by 12 %",))
    assert [w.cls for w in own] == ["stage_failed", "dropped_run", "fallback", "on_bound", "poorly_determined",
                                    "stage_note"]
    by_cls = {w.cls: w for w in own}
    assert by_cls["stage_failed"] == FitWarning("stage_failed", "the result is not usable: no convergence", "static")
    assert by_cls["dropped_run"] == FitWarning("dropped_run", "not used: no steady window of 0.5 s", "static", "s1.csv")
    assert by_cls["on_bound"] == FitWarning("on_bound", "ended at 0 on the edge of its search box [0, 1]: the optimum "
                                                        "may lie beyond it, or the runs show no effect of it",
                                            "static", subject="friction.a1")
    assert by_cls["fallback"].message == "IV was asked for, LS was used: IDIM-IV failed (x)"
    assert by_cls["poorly_determined"].subject == "friction.v0"
    assert by_cls["stage_note"] == FitWarning("stage_note", "speed off by 12 %", "static")
    # gathered: the stage's own, nothing added when every run given was used or named
    stage = _stage("static", warnings=own, runs_used=("s2.csv", "s3.csv"),
                   skipped_runs=(SkippedRun("s1.csv", "no steady window of 0.5 s"),))
    assert collect_stage_warnings("static", stage, [_RunStub("s1.csv"), _RunStub("s2.csv"), _RunStub("s3.csv")]) == own


def test_the_rigid_fallback_sentence_names_both_estimators_and_why():
    from mill_ident.identify.rigid import _fallbacks
    from mill_ident.identify.rigid_settings import RigidSettings

    iv = RigidSettings(estimator="iv")
    assert _fallbacks(iv, "ls", ["IDIM-IV failed (x)"]) == ("IV was asked for, LS was used: IDIM-IV failed (x)",)
    assert _fallbacks(iv, "ls", []) == ("IV was asked for, LS was used: iv failed",)
    assert _fallbacks(iv, "iv", ["anything"]) == ()


def test_a_run_the_stage_neither_used_nor_named_is_a_dropped_run():
    """The dynamic stage lists the runs it used; one of three dynamic runs missing there is said,
    after the stage's own failure and dropped runs and before its other warnings."""
    runs = [_RunStub("d1.csv", "dynamic"), _RunStub("d2.csv", "dynamic"), _RunStub("d3.csv", "dynamic")]
    (w,) = collect_stage_warnings("dynamic", _stage("dynamic", runs_used=("d1.csv", "d3.csv")), runs)
    assert w == FitWarning("dropped_run", "a 'dynamic' run the stage did not use (it does not say why)", "dynamic",
                           "d2.csv")
    assert collect_stage_warnings("dynamic", _stage("dynamic", runs_used=("d1.csv", "d2.csv", "d3.csv")), runs) == ()
    # a stage that names its runs by label (the ripple stage) counts them as used
    assert collect_stage_warnings("ripple", _stage("ripple", runs_used=("d1", "d2", "d3")), runs) == ()
    own = stage_warnings("dynamic", success=False, message="x", skipped_runs=(SkippedRun("d3.csv", "too short"),),
                         notes=("a note",))
    got = collect_stage_warnings("dynamic", _stage("dynamic", warnings=own, runs_used=("d1.csv",),
                                                   skipped_runs=(SkippedRun("d3.csv", "too short"),)), runs)
    assert [(w.cls, w.run) for w in got] == [("stage_failed", ""), ("dropped_run", "d3.csv"), ("dropped_run", "d2.csv"),
                                             ("stage_note", "")]


def test_warning_round_trip_and_bad_entries():
    w = FitWarning("on_bound", "ended at 0", stage="dynamic", subject="friction.sigma1")
    assert FitWarning.from_dict(w.to_dict()) == w
    assert w.line() == "[on_bound] dynamic: friction.sigma1: ended at 0"
    assert read_warnings({"warnings": [w.to_dict()]}) == (w,)
    assert read_warnings({}) == ()
    with pytest.raises(ValueError, match=r"warnings\[0\]: unknown key\(s\) extra"):
        read_warnings({"warnings": [{**w.to_dict(), "extra": 1}]})
    with pytest.raises(ValueError, match="unknown warning class 'oops'"):
        FitWarning("oops", "x")
    assert merge([w, w], [w]) == (w,)


# --- real fits: CLI, params.json, report, --strict ------------------------------------------------
@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("clean")
    folder = _emps(tmp)
    result = _fit(folder, tmp / "out", "--strict")
    return folder, tmp / "out", result


def test_a_clean_fit_has_no_warnings_and_strict_passes(clean):
    _, out, result = clean
    assert result.exit_code == 0, result.output
    assert "warnings (" not in result.output
    assert "warnings" not in json.loads((out / "params.json").read_text())  # the key only when there is one


def _cause_everything(monkeypatch, tmp_path: Path) -> Path:
    """EMPS with a real cause for dropped_run, campaign_check, fallback and stage_note, and the rigid
    result carrying on_bound, poorly_determined, stage_failed and a sanity warning."""
    rigid = importlib.import_module("mill_ident.identify.rigid")

    dyn = tmp_path / "dyn.csv"
    dyn.write_text("\n".join(csv_lines(run_columns("dynamic"))) + "\n")
    folder = _emps(tmp_path, top="u_limit = 4.0\n",
                   extra_runs='\n[[runs]]\nfile = "dyn.csv"\nkind = "dynamic"\n')
    shutil.move(dyn, folder / "dyn.csv")
    monkeypatch.setattr(rigid, "_refine_iv", lambda *a, **k: (None, None, {"message": "instruments diverged"}))
    real = rigid.fit_rigid  # the pipeline imports the stage where it runs it

    def fit_rigid(*args, **kwargs):
        result = dataclasses.replace(real(*args, **kwargs), success=False, message="forced: not usable",
                                     at_bounds=("offset",), bounds={"offset": (0.0, 1.0)},
                                     poorly_determined={"f_c": "one direction only"})
        own = stage_warnings("rigid", success=result.success, message=result.message, params=result.params,
                             fallbacks=[w.message for w in result.warnings if w.cls == "fallback"],
                             bounds=result.bounds, at_bounds=result.at_bounds,
                             poorly_determined=result.poorly_determined, notes=result.notes)
        return dataclasses.replace(result, warnings=own + (FitWarning("sanity", "K implies a moving mass of -1 kg",
                                                                      stage="sanity", subject="motor.K"),))

    monkeypatch.setattr(rigid, "fit_rigid", fit_rigid)
    return folder


def test_every_class_reaches_cli_params_report_and_strict(monkeypatch, tmp_path):
    from mill_ident.report.html import render_html
    from mill_ident.report.load import load_report_data

    folder = _cause_everything(monkeypatch, tmp_path)
    (tmp_path / "fit.toml").write_text("[rigid]\nwarn_relative_std = 1e-12\n")
    result = _fit(folder, tmp_path / "out", "--strict", "--config", str(tmp_path / "fit.toml"))
    assert result.exit_code == 1, result.output
    assert "--strict: " in result.output
    lines = [line.strip() for line in result.output.splitlines() if line.strip().startswith("- [")]
    classes = {re.match(r"- \[(\w+)\]", line).group(1) for line in lines}
    assert classes == set(WARNING_CLASSES), (classes, result.output)
    assert "- [dropped_run] dynamic: dyn.csv: not used: the dynamic stage did not run" in result.output
    assert "- [fallback] rigid: IV was asked for, LS was used: IDIM-IV failed (instruments diverged)" in result.output
    assert re.search(r"- \[campaign_check\] campaign: DATA_EMPS\.mat: u saturated \(\|u\| >= 3\.996 V\)", result.output)
    assert "u reaches 4.326 V, beyond the ±4 V drive range" in result.output
    # params.json holds the same list
    params = json.loads((tmp_path / "out" / "params.json").read_text())
    written = [FitWarning.from_dict(e).line() for e in params["warnings"]]
    assert [f"- {w}" for w in written] == lines
    # the report's warnings box, at the top, names each (poorly determined, failed stage and
    # campaign check in their own words)
    page = render_html(load_report_data(tmp_path / "out"), [], [])
    box = re.search(r'<section id="warnings" class="warnings"[^>]*>(.*?)</section>', page, re.S).group(1)
    text = " ".join(re.sub(r"<[^>]+>", " ", box).split()).replace(" :", ":")
    for needle in ("run dyn.csv: dropped run: not used", "stage rigid: fallback: IV was asked for",
                   "on the edge of its search box [0, 1]", "motor.f_c: poorly determined: one direction",
                   "stage rigid: failed, its result is not usable: forced: not usable",
                   "motor.K: sanity: K implies a moving mass", "stage rigid: stage note: K is poorly determined",
                   "campaign check: 2 warnings on the runs"):
        assert needle in text, (needle, text)
    assert re.search(r"motor\.offset: on bound: ended at -?\d[\d.e-]* on the edge", text)
    assert page.index('id="warnings"') < page.index('<section id="summary">')


@pytest.mark.parametrize("cls", sorted(WARNING_CLASSES))
def test_strict_exits_1_on_each_class_alone(cls, clean, monkeypatch, tmp_path):
    """The fit of `clean` with exactly one warning of ``cls``: printed, written, and exit 1 under --strict
    (0 without it)."""
    cli_fit = importlib.import_module("mill_ident.cli.fit")
    from mill_ident.identify.pipeline import fit as real_fit

    folder, _, _ = clean
    warning = FitWarning(cls, f"a {cls} warning", stage="rigid")
    monkeypatch.setattr(cli_fit, "fit", lambda *a, **k: dataclasses.replace(real_fit(*a, **k),
                                                                                 warnings=(warning,)))
    strict = _fit(folder, tmp_path / "a", "--strict")
    assert strict.exit_code == 1 and f"- [{cls}] rigid: a {cls} warning" in strict.output
    relaxed = _fit(folder, tmp_path / "b")
    assert relaxed.exit_code == 0 and f"- [{cls}] rigid: a {cls} warning" in relaxed.output
    assert json.loads((tmp_path / "b" / "params.json").read_text())["warnings"] == [warning.to_dict()]


def test_batch_summary_columns_and_strict(tmp_path):
    """summary.csv counts and lists each campaign's warnings and names its units; batch --strict exits 1
    when a campaign has any (a drive limit the EMPS command exceeds), 0 without --strict."""
    import csv
    import io

    folder = _emps(tmp_path, top="u_limit = 4.0\n")
    root = tmp_path / "root"
    root.mkdir()
    shutil.move(folder, root / "emps")
    (tmp_path / "batch.toml").write_text('[intervals]\nmethod = "none"\n')
    args = ["batch", str(root), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-report", "--quiet",
            "--config", str(tmp_path / "batch.toml")]
    relaxed = CliRunner().invoke(main, args)
    assert relaxed.exit_code == 0, relaxed.output
    rows = list(csv.DictReader(io.StringIO((tmp_path / "out" / "summary.csv").read_text())))
    assert rows[0]["n_warnings"] == "2" and rows[0]["units"] == "linear mm V"
    assert rows[0]["warnings"].split(" | ")[0].startswith(
        "[campaign_check] campaign: DATA_EMPS.mat: u saturated (|u| >= 3.996 V)")
    strict = CliRunner().invoke(main, args + ["--strict"])  # reused result, same warnings
    assert strict.exit_code == 1, strict.output
    assert "warnings emps: 2" in strict.output


def test_a_bootstrap_that_cannot_run_is_a_fallback_warning(clean, monkeypatch, tmp_path):
    """Asked for the bootstrap, given the stages' normal intervals: said in the CLI and params.json,
    and --strict exits 1 (it once said so only in the intervals' method text)."""
    from mill_ident.errors import StageError

    bootstrap = importlib.import_module("mill_ident.identify.bootstrap")

    def refuse(*args, **kwargs):
        raise StageError("DATA_EMPS.mat: the noise level cannot be measured")

    monkeypatch.setattr(bootstrap, "bootstrap", refuse)
    folder, _, _ = clean
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(tmp_path / "out"), "--quiet", "--strict"])
    assert result.exit_code == 1, result.output
    line = ("- [fallback] intervals: the bootstrap did not run, the intervals are the stages' normal ones: "
            "DATA_EMPS.mat: the noise level cannot be measured")
    assert line in result.output
    params = json.loads((tmp_path / "out" / "params.json").read_text())
    assert [e["class"] for e in params["warnings"]] == ["fallback"]
    assert params["intervals"]["method"].startswith("normal (point ± 1.96 standard deviations); the bootstrap did not")
