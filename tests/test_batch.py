"""`mill-ident batch`: many campaigns, failures recorded, resumable after a kill, local = Dask.

Three small twin campaigns (every kind of run, so every stage runs) and one corrupt campaign
are made once per module; one batch over them (without reports: a report costs about twice a
cheap fit and no test of the bookkeeping reads one) is shared by the tests that only read it, and
one batch of a single campaign through the CLI's defaults shows the reports a batch writes.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import CHEAP_FIT_TOML, SMALL_TWIN
from mill_ident import __version__
from mill_ident.atomic import sha256_file
from mill_ident.batch import STAMP_NAME, discover_campaigns, load_batch_config, read_stamp, run_batch
from mill_ident.batch.job import CampaignJob, available_cores, run_job
from mill_ident.batch.resume import why_not_reusable
from mill_ident.batch.runner import settings_record
from mill_ident.cli import main
from mill_ident.errors import MillIdentError
from mill_ident.model.params import Params
from mill_ident.schema import read_fit, read_validation

#: batch mechanics, not intervals: campaign_factory's cheap swarm without the bootstrap
CHEAP_FIT = CHEAP_FIT_TOML
#: Good campaigns: folder -> (seed, date). Dates not in name order, so date order shows.
GOOD = {"c1": (11, "2026-03-02"), "c2": (12, "2026-01-15"), "c3": (13, "2026-02-10")}
BAD = "c0-bad"
HOSTILE_NAME = "axis <script>alert(1)</script>"
RESULT_FILES = ("params.json", "fit.h5", "validate.json", "validate.h5")
REPORT_FILES = ("report.html", "report.pdf")


@dataclasses.dataclass(frozen=True)
class Campaigns:
    root: Path
    config_file: Path
    truth: Params


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory) -> Campaigns:
    from mill_ident.twin import make_campaign, preset

    truth, cfg = preset("thesis-x")
    base = tmp_path_factory.mktemp("batch")
    root = base / "campaigns"
    for name, (seed, day) in GOOD.items():
        label = HOSTILE_NAME if name == "c1" else f"thesis-x {name}"
        folder = make_campaign(truth, root / name, seed=seed, config=dataclasses.replace(cfg, name=label,
                                                                                           **SMALL_TWIN))
        toml = folder / "campaign.toml"
        toml.write_text(f"date = {day}\n" + toml.read_text(encoding="utf-8"), encoding="utf-8")
    (root / BAD).mkdir()
    (root / BAD / "campaign.toml").write_text('name = "broken\n[[runs]]\nfile = "x.csv"\n', encoding="utf-8")
    config_file = base / "cheap.toml"
    config_file.write_text(CHEAP_FIT, encoding="utf-8")
    return Campaigns(root=root, config_file=config_file, truth=truth)


@dataclasses.dataclass(frozen=True)
class FirstBatch:
    out: Path
    exit_code: int
    stdout: str
    stderr: str
    summary_csv: str
    summary_html: str


def _cli_batch(source: Path, out: Path, campaigns: Campaigns, *options: str) -> FirstBatch:
    result = CliRunner().invoke(main, ["batch", str(source), "--out", str(out), *options,
                                       "--config", str(campaigns.config_file), "--quiet"])
    return FirstBatch(out=out, exit_code=result.exit_code, stdout=result.stdout, stderr=result.stderr,
                      summary_csv=(out / "summary.csv").read_text(encoding="utf-8"),
                      summary_html=(out / "summary.html").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def first(campaigns, tmp_path_factory) -> FirstBatch:
    """The batch over the four campaigns, through the CLI, two jobs, without reports."""
    return _cli_batch(campaigns.root, tmp_path_factory.mktemp("first") / "out", campaigns, "--jobs", "2",
                      "--no-report")


@pytest.fixture(scope="module")
def reported(campaigns, tmp_path_factory) -> FirstBatch:
    """The batch of c1 (the hostile name) alone, through a manifest, as the CLI runs it by default:
    with report.html and report.pdf."""
    base = tmp_path_factory.mktemp("reported")
    manifest = base / "batch.toml"
    manifest.write_text(f'campaigns = ["{campaigns.root / "c1"}"]\n', encoding="utf-8")
    return _cli_batch(manifest, base / "out", campaigns)


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def _check_result(folder: Path) -> dict:
    """A complete result: its stamp says ok and lists files that exist with their sha256."""
    stamp = read_stamp(folder)
    assert stamp is not None and stamp["status"] == "ok", folder
    assert stamp["outputs_sha256"], folder
    for rel, digest in stamp["outputs_sha256"].items():
        assert sha256_file(folder / rel) == digest, f"{folder / rel} differs from its stamp"
    read_fit(folder)
    read_validation(folder)
    return stamp


def _settings(campaigns: Campaigns, *, report: bool = False) -> dict:
    """`run_batch`'s settings of `first` (no reports) unless ``report``."""
    config, validate_settings = load_batch_config(campaigns.config_file)
    return dict(config=config, validate_settings=validate_settings, report=report)


# --- one batch, one failure ---------------------------------------------------------------

def test_three_results_and_one_recorded_failure(first, campaigns):
    assert first.exit_code == 1, first.stdout + first.stderr
    for name in GOOD:
        folder = first.out / name
        stamp = _check_result(folder)
        assert set(RESULT_FILES) <= set(stamp["outputs_sha256"])
        assert not set(REPORT_FILES) & set(stamp["outputs_sha256"]) and not (folder / "report.html").exists()
        assert stamp["settings"] == settings_record(**_settings(campaigns))
        assert stamp["tool_version"] == __version__
        assert stamp["input_hashes"]["campaign.toml"] == sha256_file(campaigns.root / name / "campaign.toml")
        # two jobs on this machine's cores: each job's kernels get cores // 2 threads
        assert stamp["numba_threads"] == max(1, available_cores() // 2)
    bad = read_stamp(first.out / BAD)
    assert bad["status"] == "failed"
    assert bad["error"]["stage"] == "load" and bad["error"]["type"] == "CampaignError"
    assert "TOML syntax error" in bad["error"]["message"] and "campaign.toml" in bad["error"]["message"]
    assert bad["error"]["traceback"] is None  # bad input: a message, not a traceback
    assert sorted(p.name for p in (first.out / BAD).iterdir()) == [STAMP_NAME]
    assert f"failed {BAD} (load): campaign.toml: TOML syntax error" in first.stderr
    assert "Traceback" not in first.stdout + first.stderr
    assert not list(first.out.glob(".*batch-*")), "temporary folders left behind"


def test_a_batch_writes_each_campaigns_report_by_default(reported, campaigns):
    assert reported.exit_code == 0, reported.stdout + reported.stderr
    stamp = _check_result(reported.out / "c1")  # the stamp vouches for every output by its sha256
    assert set(RESULT_FILES + REPORT_FILES) <= set(stamp["outputs_sha256"])
    assert stamp["settings"] == settings_record(**_settings(campaigns, report=True))
    assert 'href="c1/report.html"' in reported.summary_html and (reported.out / "c1" / "report.html").is_file()
    assert reported.summary_html.count("report.html") == 1  # ok rows with a report only
    assert "Traceback" not in reported.stdout + reported.stderr
    assert not list(reported.out.glob(".*batch-*")), "temporary folders left behind"


def test_summary_rows_units_and_date_order(first, campaigns):
    rows = _rows(first.summary_csv)
    # every good campaign has a date: date order (c2 Jan, c3 Feb, c1 Mar), the undated failure last
    assert [r["campaign"] for r in rows] == ["c2", "c3", "c1", BAD]
    by_name = {r["campaign"]: r for r in rows}
    assert by_name[BAD]["status"] == "failed" and by_name[BAD]["failed_stage"] == "load"
    assert "TOML syntax error" in by_name[BAD]["error"]
    assert by_name[BAD]["K_mm_s2_V"] == ""
    for name, (_, day) in GOOD.items():
        row = by_name[name]
        assert row["status"] == "ok" and row["error"] == "" and row["date"] == day
        # K from the rigid least squares and P from the ripple spectrum, against the twin's truth
        assert float(row["K_mm_s2_V"]) == pytest.approx(campaigns.truth.motor.K, rel=5e-3)
        assert float(row["period_mm"]) == pytest.approx(campaigns.truth.ripple.period, rel=1e-3)
        assert float(row["a0_V"]) + float(row["a1_V"]) == pytest.approx(
            campaigns.truth.friction.a0 + campaigns.truth.friction.a1, rel=0.25)
        for column in ("sigma0_V_mm", "time_s", "replay_fit_min_percent", "replay_fit_step_percent",
                       "replay_fit_tracking_percent"):
            assert row[column] != "", (name, column)
        assert float(row["time_s"]) > 0
        assert row["n_harmonics"] == str(len(campaigns.truth.ripple.harmonics))
    assert by_name["c1"]["name"] == HOSTILE_NAME


def test_summary_html_is_escaped_and_self_contained(first):
    html = first.summary_html
    assert "<script>alert" not in html
    assert "axis &lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert html.count("data:image/png;base64,") == 1  # the drift plots, embedded
    # a --no-report batch: no report, so no link (the reporting batch's test shows the link)
    assert "report.html" not in html and not (first.out / "c2" / "report.html").exists()
    assert "campaign date" in html


def test_summary_intervals_and_flags_are_each_campaigns_own(first):
    """The ``<name>_lo``/``_hi`` and ``poorly_determined`` columns say what each params.json says."""
    from mill_ident.batch.summary import INTERVAL_COLUMNS, PARAMETERS

    rows = {r["campaign"]: r for r in _rows(first.summary_csv)}
    header = next(csv.reader(io.StringIO(first.summary_csv)))
    assert "poorly_determined" in header and {"K_lo", "K_hi", "sigma1_lo", "sigma1_hi"} <= set(header)
    assert "vb_lo" not in header  # chosen, not fitted
    assert rows[BAD]["poorly_determined"] == "" and rows[BAD]["K_lo"] == ""
    for name in GOOD:
        params = json.loads((first.out / name / "params.json").read_text(encoding="utf-8"))
        row = rows[name]
        flagged = [spec.qualified for spec in PARAMETERS if spec.qualified in params["poorly_determined"]]
        assert row["poorly_determined"] == ";".join(flagged), name
        for spec, (lo, hi) in zip(PARAMETERS, INTERVAL_COLUMNS):
            pair = params["intervals"].get(spec.section, {}).get(spec.name)
            if pair is None:
                assert row[lo] == row[hi] == "", (name, spec.name)
            else:
                assert [float(row[lo]), float(row[hi])] == pair, (name, spec.name)


def test_summary_of_flagged_results(flagged_result_folder, default_result_folder, tmp_path):
    """A campaign with poorly determined parameters and intervals beside one with neither: the CSV
    columns, the HTML flag cells and the drift plot's marks."""
    from conftest import FLAGGED_INTERVAL_FACTORS, FLAGGED_REASONS
    from mill_ident.batch.summary import SummaryRow, drift_figure, result_values, write_csv, write_html

    plain = tmp_path / "plain"
    shutil.copytree(default_result_folder, plain)
    doc = json.loads((plain / "params.json").read_text(encoding="utf-8"))
    doc.update(intervals={}, poorly_determined={})
    (plain / "params.json").write_text(json.dumps(doc), encoding="utf-8")
    rows = []
    for name, folder in (("flagged", flagged_result_folder), ("plain", plain)):
        rows.append(SummaryRow({**result_values(folder), "campaign": name, "status": "ok"}))
    write_csv(tmp_path / "summary.csv", rows)
    write_html(tmp_path / "summary.html", rows, by_date=False, fail_under=None, version="test", generated="now")
    by_name = {r["campaign"]: r for r in _rows((tmp_path / "summary.csv").read_text(encoding="utf-8"))}
    flagged, unflagged = by_name["flagged"], by_name["plain"]
    assert flagged["poorly_determined"] == ";".join(FLAGGED_REASONS) == "friction.sigma0;friction.sigma1"
    assert unflagged["poorly_determined"] == ""
    params = json.loads((flagged_result_folder / "params.json").read_text(encoding="utf-8"))
    for section, factors in FLAGGED_INTERVAL_FACTORS.items():
        for name in factors:
            assert [float(flagged[f"{name}_lo"]), float(flagged[f"{name}_hi"])] == params["intervals"][section][name]
            assert unflagged[f"{name}_lo"] == unflagged[f"{name}_hi"] == ""
    assert flagged["a1_lo"] == ""  # no interval stated for it
    page = (tmp_path / "summary.html").read_text(encoding="utf-8")
    assert '<td class="text flag">⚠ friction.sigma0;friction.sigma1</td>' in page
    assert page.count('<td class="flagged" title="poorly determined">') == 2  # sigma0 and sigma1 of "flagged"
    assert "1 with poorly determined parameters" in page
    fig = drift_figure(rows, by_date=False)
    sigma0_axis = fig.axes[4]
    marks = [line for line in sigma0_axis.get_lines() if line.get_label() == "poorly determined"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [0]
    assert marks[0].get_ydata()[0] == pytest.approx(params["friction"]["sigma0"])
    # the error bar of the flagged campaign spans its interval, the other's one standard deviation
    bars = next(c for c in sigma0_axis.collections if len(c.get_segments()) == 2).get_segments()
    low, high = params["intervals"]["friction"]["sigma0"]
    np.testing.assert_allclose(bars[0][:, 1], [low, high], rtol=1e-12)
    std = params["uncertainty"]["friction"]["sigma0"]
    np.testing.assert_allclose(bars[1][:, 1], [params["friction"]["sigma0"] - std, params["friction"]["sigma0"] + std],
                               rtol=1e-12)


# --- resuming -----------------------------------------------------------------------------

def _snapshot(out: Path) -> dict[str, tuple[int, bytes]]:
    """mtime (ns) and content of every stamp, and mtime of every result file."""
    snap = {}
    for folder in sorted(p for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for path in sorted(folder.iterdir()):
            snap[f"{folder.name}/{path.name}"] = (path.stat().st_mtime_ns,
                                                  path.read_bytes() if path.name == STAMP_NAME else b"")
    return snap


def test_rerun_does_no_work(first, campaigns):
    before = _snapshot(first.out)
    result = run_batch(campaigns.root, first.out, jobs=2, progress=False, **_settings(campaigns))
    assert result.n_run == 0 and result.n_reused == 4
    assert all(o.reused for o in result.outcomes)
    assert _snapshot(first.out) == before  # no stamp rewritten, no output touched
    # the recorded failure is reused too (bad input, folder unchanged), so the batch still fails
    assert result.any_failed and result.exit_code == 1
    assert [o.name for o in result.failed] == [BAD]
    assert "TOML syntax error" in result.failed[0].error
    rows = {r["campaign"]: r for r in _rows(result.summary_csv.read_text(encoding="utf-8"))}
    old = {r["campaign"]: r for r in _rows(first.summary_csv)}
    assert all(rows[n]["reused"] == "yes" for n in rows)
    assert all(rows[n]["K_mm_s2_V"] == old[n]["K_mm_s2_V"] for n in GOOD)


def test_an_unreadable_result_is_reported_in_its_row_with_the_message(first, campaigns, tmp_path):
    """A result whose stamp still vouches for it but whose params.json the schema refuses: the
    summary row says 'unreadable' and why (file and key), the batch exits 1, nothing is redone."""
    out = tmp_path / "out"
    shutil.copytree(first.out, out)
    params_file = out / "c3" / "params.json"
    doc = json.loads(params_file.read_text(encoding="utf-8"))
    del doc["provenance"]
    params_file.write_text(json.dumps(doc), encoding="utf-8")
    stamp_file = out / "c3" / STAMP_NAME
    stamp = json.loads(stamp_file.read_text(encoding="utf-8"))
    stamp["outputs_sha256"]["params.json"] = sha256_file(params_file)
    stamp_file.write_text(json.dumps(stamp), encoding="utf-8")
    result = run_batch(campaigns.root, out, jobs=1, progress=False, **_settings(campaigns))
    assert result.n_run == 0 and result.unreadable == ("c3",) and result.exit_code == 1
    rows = {r["campaign"]: r for r in _rows(result.summary_csv.read_text(encoding="utf-8"))}
    assert rows["c3"]["status"] == "unreadable"
    assert rows["c3"]["error"] == f"{params_file}: 'provenance' is missing"
    assert rows["c3"]["K_mm_s2_V"] == "" and rows["c2"]["K_mm_s2_V"] != ""
    assert 'href="c3/report.html"' not in result.summary_html.read_text(encoding="utf-8")


def test_fail_under_flags_campaigns_without_redoing_them(first, campaigns):
    result = run_batch(campaigns.root, first.out, jobs=2, progress=False, fail_under=101.0,
                       **_settings(campaigns))
    assert result.n_run == 0
    assert sorted(result.below_threshold) == sorted(GOOD)  # a fit % never exceeds 100
    rows = {r["campaign"]: r for r in _rows(result.summary_csv.read_text(encoding="utf-8"))}
    assert [rows[n]["fit_check"] for n in sorted(GOOD)] == ["fail"] * 3 and rows[BAD]["fit_check"] == ""
    lowest = min(float(rows[n]["replay_fit_min_percent"]) for n in GOOD)
    result = run_batch(campaigns.root, first.out, jobs=2, progress=False, fail_under=lowest,
                       **_settings(campaigns))
    assert result.below_threshold == ()


def test_a_result_is_redone_when_an_input_output_setting_or_version_changes(first, campaigns, tmp_path):
    settings = settings_record(**_settings(campaigns))
    result, source = tmp_path / "c3", tmp_path / "c3-campaign"
    shutil.copytree(first.out / "c3", result)
    shutil.copytree(campaigns.root / "c3", source)
    stamp = read_stamp(result)
    assert why_not_reusable(stamp, result, source, settings=settings, tool_version=__version__) == ""
    assert why_not_reusable(stamp, result, source, settings={**settings, "report": True},
                            tool_version=__version__) == "settings changed"
    assert "this is 9.9" in why_not_reusable(stamp, result, source, settings=settings, tool_version="9.9")
    run_file = next(f for f in stamp["input_hashes"] if f.endswith(".csv"))
    with open(source / run_file, "a", encoding="utf-8") as fh:
        fh.write("\n")
    assert why_not_reusable(stamp, result, source, settings=settings,
                            tool_version=__version__) == f"input {run_file} changed"
    shutil.copy2(campaigns.root / "c3" / run_file, source / run_file)
    (result / "validate.json").write_text("{}", encoding="utf-8")
    assert why_not_reusable(stamp, result, source, settings=settings,
                            tool_version=__version__) == "output validate.json changed"
    (result / "fit.h5").unlink()
    assert "missing" in why_not_reusable(stamp, result, source, settings=settings, tool_version=__version__)
    # a recorded failure stands only while its campaign folder is unchanged
    bad_source = tmp_path / "bad"
    shutil.copytree(campaigns.root / BAD, bad_source)
    bad_stamp = read_stamp(first.out / BAD)
    assert why_not_reusable(bad_stamp, first.out / BAD, bad_source, settings=settings,
                            tool_version=__version__) == ""
    (bad_source / "campaign.toml").write_text('name = "fixed"\n', encoding="utf-8")
    assert "changed since it failed" in why_not_reusable(bad_stamp, first.out / BAD, bad_source,
                                                         settings=settings, tool_version=__version__)


def _leftovers(out: Path) -> list[Path]:
    return sorted(out.glob(".*.batch-*"))


def _wait_gone(pgid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


def test_a_killed_batch_resumes_and_completes(campaigns, tmp_path):
    manifest = tmp_path / "batch.toml"
    # a manifest: paths relative to it, a comment, two good campaigns
    rel = os.path.relpath(campaigns.root, tmp_path)
    manifest.write_text(f'# the January and February sessions\ncampaigns = ["{rel}/c2", "{rel}/c3"]\n',
                        encoding="utf-8")
    out = tmp_path / "out"
    args = ["batch", str(manifest), "--out", str(out), "--jobs", "1", "--no-report", "--quiet",
            "--config", str(campaigns.config_file)]
    proc = subprocess.Popen([sys.executable, "-c", "from mill_ident.cli import main; main()", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while not list(out.glob(f"*/{STAMP_NAME}")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no campaign finished in time"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)  # the batch process only: its worker must notice and end
        proc.wait(timeout=10)
        assert _wait_gone(proc.pid, 20), "a worker outlived the killed batch"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.communicate()
    stamped = [p.parent.name for p in out.glob(f"*/{STAMP_NAME}")]
    assert stamped == ["c2"]  # one job at a time, in name order
    assert [p.name.split(".batch-")[0] for p in _leftovers(out)] == [".c3"]  # c3 was half-way
    first_stamp = (out / "c2" / STAMP_NAME).read_bytes()

    result = run_batch(manifest, out, jobs=1, progress=False, **_settings(campaigns, report=False))
    assert not result.any_failed and result.exit_code == 0
    assert {o.name: o.reused for o in result.outcomes} == {"c2": True, "c3": False}, \
        [(o.name, o.redo_reason) for o in result.outcomes]
    assert [p.name.split(".batch-")[0] for p in result.removed_leftovers] == [".c3"]
    assert _leftovers(out) == []
    assert (out / "c2" / STAMP_NAME).read_bytes() == first_stamp
    for name in ("c2", "c3"):
        stamp = _check_result(out / name)
        assert "report.html" not in stamp["outputs_sha256"]
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "c2", "c3", "summary.csv", "summary.html"]


# --- Dask -----------------------------------------------------------------------------------

def _without_runtime(params: dict) -> dict:
    """params.json less what measures the run rather than the result: provenance.runtime, and
    the wall times a stage reports among its diagnostics (the dynamic stage's wall_time_s)."""
    params = json.loads(json.dumps(params))
    del params["provenance"]["runtime"]
    for diagnostics in params["diagnostics"].values():
        for key in [k for k in diagnostics if k.endswith("wall_time_s")]:
            del diagnostics[key]
    return params


def test_dask_executor_gives_the_local_params(first, campaigns, tmp_path):
    manifest = tmp_path / "batch.toml"
    manifest.write_text(f'campaigns = ["{campaigns.root / "c1"}", "{campaigns.root / "c2"}"]\n', encoding="utf-8")
    out = tmp_path / "out"
    result = run_batch(manifest, out, jobs=2, executor="dask", progress=False,
                       **_settings(campaigns, report=False))
    assert not result.any_failed and result.n_run == 2
    for name in ("c1", "c2"):
        stamp = _check_result(out / name)
        assert stamp["executor"] == "dask"
        dask_params = json.loads((out / name / "params.json").read_text(encoding="utf-8"))
        local_params = json.loads((first.out / name / "params.json").read_text(encoding="utf-8"))
        assert _without_runtime(dask_params) == _without_runtime(local_params)


def test_dask_missing_is_one_clear_error(campaigns, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` now fails
    with pytest.raises(MillIdentError, match=r"pip install 'mill-ident\[dask\]'"):
        run_batch(campaigns.root, tmp_path / "out", executor="dask", progress=False)
    assert not (tmp_path / "out").exists()  # refused before any work


# --- what a batch refuses -----------------------------------------------------------------

def test_unusable_root_exits_2(tmp_path):
    runner = CliRunner()
    missing = runner.invoke(main, ["batch", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert missing.exit_code == 2 and "no such folder or batch manifest" in missing.stderr
    (tmp_path / "empty").mkdir()
    empty = runner.invoke(main, ["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o")])
    assert empty.exit_code == 2 and "no campaign folders here" in empty.stderr
    bad = tmp_path / "list.toml"
    bad.write_text("campaigns = [\n", encoding="utf-8")
    syntax = runner.invoke(main, ["batch", str(bad), "--out", str(tmp_path / "o")])
    assert syntax.exit_code == 2 and "TOML syntax error" in syntax.stderr
    scheduler = runner.invoke(main, ["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o"),
                                     "--scheduler", "tcp://127.0.0.1:1"])
    assert scheduler.exit_code == 2
    assert "Traceback" not in missing.output + empty.output + syntax.output + scheduler.output


def test_manifest_and_folder_discovery(tmp_path):
    for name in ("b", "a", ".hidden", "not-a-campaign"):
        (tmp_path / "root" / name).mkdir(parents=True)
    for name in ("b", "a", ".hidden"):
        (tmp_path / "root" / name / "campaign.toml").write_text("", encoding="utf-8")
    assert [s.name for s in discover_campaigns(tmp_path / "root")] == ["a", "b"]
    with pytest.raises(MillIdentError, match="is itself a campaign folder"):
        discover_campaigns(tmp_path / "root" / "a")
    (tmp_path / "other" / "a").mkdir(parents=True)
    manifest = tmp_path / "m.toml"
    manifest.write_text('campaigns = ["root/b", "root/a/campaign.toml", "missing"]\n', encoding="utf-8")
    sources = discover_campaigns(manifest)
    assert [(s.name, s.path) for s in sources] == [("a", (tmp_path / "root" / "a").resolve()),
                                                   ("b", (tmp_path / "root" / "b").resolve()),
                                                   ("missing", (tmp_path / "missing").resolve())]
    manifest.write_text('campaigns = ["root/a", "other/a"]\n', encoding="utf-8")
    with pytest.raises(MillIdentError, match="share the folder name 'a'"):
        discover_campaigns(manifest)
    manifest.write_text('campaign = ["root/a"]\n', encoding="utf-8")
    with pytest.raises(MillIdentError, match="unknown key"):
        discover_campaigns(manifest)
    with pytest.raises(MillIdentError, match="would replace the campaign folder"):
        run_batch(tmp_path / "root", tmp_path / "root", progress=False)


def test_batch_config_file_has_a_validate_table(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('seed = 3\n[dynamic.swarm]\nmax_iter = 5\n[validate]\nkinds = ["step"]\nsubsteps = 4\n',
                    encoding="utf-8")
    config, validate_settings = load_batch_config(path, seed=9)
    assert (config.seed, config.dynamic.swarm.max_iter) == (9, 5)
    assert validate_settings.kinds == ("step",) and validate_settings.substeps == 4
    path.write_text('[validate]\nkind = ["step"]\n', encoding="utf-8")
    with pytest.raises(MillIdentError, match="unknown setting 'kind'"):
        load_batch_config(path)


class CrashingConfig:
    """A fit configuration whose first use ends the worker process, as a crash in native code would."""

    def __getattr__(self, name):
        if name.startswith("__"):  # pickling looks these up
            raise AttributeError(name)
        os._exit(70)


def test_a_dead_worker_fails_only_its_own_campaign(campaigns, tmp_path):
    from mill_ident.batch import LocalExecutor
    from mill_ident.batch.executor import WORKER_DIED

    config, validate_settings = load_batch_config(campaigns.config_file)
    crash = CampaignJob(name="crash", source=str(campaigns.root / "c3"), work_dir=str(tmp_path / "w1"),
                        config=CrashingConfig(), validate_settings=validate_settings, numba_threads=1)
    innocent = CampaignJob(name="innocent", source=str(tmp_path / "nowhere"), work_dir=str(tmp_path / "w2"),
                           config=config, validate_settings=validate_settings, numba_threads=1)
    # one worker: the crash breaks the pool while the innocent job waits, so both are retried alone
    outcomes = {o.name: o for o in LocalExecutor(1, 1).run([crash, innocent])}
    assert set(outcomes) == {"crash", "innocent"}
    assert outcomes["crash"].stage == "worker" and outcomes["crash"].error_message == WORKER_DIED
    assert outcomes["innocent"].stage == "load" and "no such campaign folder" in outcomes["innocent"].error_message


def test_unexpected_error_keeps_its_traceback_in_the_outcome(campaigns, tmp_path):
    import numba

    work = tmp_path / ".c3.batch-tmp-x"
    work.mkdir()
    config, validate_settings = load_batch_config(campaigns.config_file)
    job = CampaignJob(name="c3", source=str(campaigns.root / "c3"), work_dir=str(work), config=None,
                      validate_settings=validate_settings, numba_threads=numba.get_num_threads())
    outcome = run_job(job)  # config=None: a defect, not bad input
    assert outcome.status == "failed" and outcome.stage == "fit"
    assert outcome.error_message.startswith("unexpected AttributeError")
    assert "Traceback" in outcome.traceback
    assert not work.exists()
    missing = run_job(dataclasses.replace(job, source=str(tmp_path / "nowhere"), config=config))
    assert missing.stage == "load" and "no such campaign folder" in missing.error_message
    assert missing.traceback is None
