"""Issue 15, the output side: result folders whole or untouched, outputs never touching inputs,
usage errors as one line, names that render.

Every refusal asserts exit 2, exactly one ``error:`` line naming the file or folder, no
traceback, and the folders involved byte-identical to before (the hash of the whole tree,
hidden files included). One small twin campaign is fitted once (conftest's `small_result`, shared
with test_signals and test_report_units); the CLI's `fit` reuses that result through a stand-in for
`identify`, so no test refits.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import re
import os
import shutil
import subprocess
import warnings
from pathlib import Path

import pytest
from click.testing import CliRunner

from campaign_factory import SmallResult, tree_hash
from conftest import SMALL_RESULT_GROUP
from mill_ident import atomic
from mill_ident.cli import main
from mill_ident.display import TITLE_CHARS

#: A campaign name of every hostile kind: CJK, an emoji DejaVu has, one no font has, RTL override.
HOSTILE = "軸の同定 테스트 😀🧪 \u202eevil\u202c ok"


def one_error(result, *names: str) -> str:
    """The single ``error:`` line of a refused command, which names each of ``names``."""
    assert result.exit_code == 2, (result.exit_code, result.output)
    text = result.stderr
    errors = [line for line in text.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, text
    assert "Traceback" not in result.output and "Usage:" not in result.output, result.output
    for name in names:
        assert str(name) in errors[0], (name, errors[0])
    return errors[0]


pytestmark = pytest.mark.xdist_group(SMALL_RESULT_GROUP)  # its fit is conftest's small_result


@pytest.fixture(scope="module")
def fitted(small_result) -> SmallResult:
    """The small validated twin result (read-only: `folder` copies it)."""
    return small_result


@pytest.fixture
def folder(fitted, tmp_path) -> Path:
    """A copy of the fitted and validated result folder."""
    out = tmp_path / "result"
    shutil.copytree(fitted.result_dir, out)
    return out


@pytest.fixture
def cached_fit(fitted, monkeypatch):
    """`mill-ident fit` in-process returns the module's fit (renamed 'refit') instead of fitting."""
    import mill_ident.cli.fit as fit_cli

    renamed = dataclasses.replace(fitted.fit_result, params=fitted.fit_result.params.with_(campaign="refit"))
    monkeypatch.setattr(fit_cli, "fit", lambda *args, **kwargs: renamed)
    return renamed


def fit_args(fitted, out, *extra):
    return ["fit", str(fitted.campaign), "--out", str(out), "--no-intervals", "--quiet", *map(str, extra)]


# --- outputs never touch inputs -------------------------------------------------------------------

def test_fit_out_set_to_the_campaign_folder_is_refused(fitted, cached_fit):
    before = tree_hash(fitted.campaign)
    line = one_error(CliRunner().invoke(main, fit_args(fitted, fitted.campaign)), fitted.campaign)
    assert "campaign folder" in line
    assert tree_hash(fitted.campaign) == before


def test_fit_out_holding_a_run_file_is_refused(fitted, cached_fit, tmp_path):
    """A run kept in a sub-folder: --out set to that sub-folder would put params.json among run files."""
    camp = tmp_path / "c"
    shutil.copytree(fitted.campaign, camp)
    (camp / "runs").mkdir()
    (camp / "rigid.csv").rename(camp / "runs" / "rigid.csv")
    toml = camp / "campaign.toml"
    toml.write_text(toml.read_text(encoding="utf-8").replace('"rigid.csv"', '"runs/rigid.csv"'), encoding="utf-8")
    before = tree_hash(camp)
    args = ["fit", str(camp), "--out", str(camp / "runs"), "--no-intervals", "--quiet"]
    line = one_error(CliRunner().invoke(main, args), camp / "runs")
    assert "rigid.csv" in line
    assert tree_hash(camp) == before


def test_validate_out_set_to_the_campaign_folder_is_refused(fitted, folder):
    before = tree_hash(fitted.campaign)
    result = CliRunner().invoke(main, ["validate", str(fitted.campaign), "--params", str(folder / "params.json"),
                                       "--out", str(fitted.campaign)])
    one_error(result, fitted.campaign)
    assert tree_hash(fitted.campaign) == before
    from mill_ident.campaign import load_campaign

    load_campaign(fitted.campaign)  # still loads


@pytest.mark.parametrize("option,name", [("--html", "params.json"), ("--pdf", "fit.h5"),
                                         ("--html", "validate.json"), ("--pdf", "validate.h5")])
def test_report_output_naming_an_input_is_refused(folder, option, name):
    before = tree_hash(folder)
    result = CliRunner().invoke(main, ["report", str(folder), option, str(folder / name)])
    line = one_error(result, folder / name)
    assert name in line and option in line
    assert tree_hash(folder) == before


def test_report_output_through_a_symlink_to_an_input_is_refused(folder, tmp_path):
    link = tmp_path / "page.html"
    link.symlink_to(folder / "params.json")
    before = tree_hash(folder)
    one_error(CliRunner().invoke(main, ["report", str(folder), "--html", str(link)]), link)
    assert tree_hash(folder) == before


def test_report_html_and_pdf_may_not_collide(folder, tmp_path):
    target = tmp_path / "same.file"
    before = tree_hash(folder)
    line = one_error(CliRunner().invoke(main, ["report", str(folder), "--html", str(target), "--pdf",
                                               str(target)]), target)
    assert "--html and --pdf" in line
    assert tree_hash(folder) == before and not target.exists()


# --- usage errors: one line --------------------------------------------------------------------------

@pytest.mark.parametrize("args,named", [
    (["fit", "CAMPAIGN", "--out", "OUT", "--seed=-1"], "--seed"),
    (["batch", "CAMPAIGN", "--out", "OUT", "--seed=-1"], "--seed"),
    (["validate", "CAMPAIGN", "--params", "PARAMS", "--out", "OUT", "--fail-under", "nan"], "--fail-under"),
    (["validate", "CAMPAIGN", "--params", "PARAMS", "--out", "OUT", "--fail-under", "inf"], "--fail-under"),
    (["batch", "CAMPAIGN", "--out", "OUT", "--fail-under", "nan"], "--fail-under"),
    (["fit", "CAMPAIGN", "--out", "PARAMS"], "PARAMS"),  # --out naming an existing file
    (["fit", "CAMPAIGN", "--out", "OUT", "--no-such-option"], "--no-such-option"),
    (["fitt"], "fitt"),
])
def test_usage_errors_are_one_error_line(fitted, folder, tmp_path, args, named):
    places = {"CAMPAIGN": str(fitted.campaign), "OUT": str(tmp_path / "new"), "PARAMS": str(folder / "params.json")}
    args = [places.get(a, a) for a in args]
    before = tree_hash(folder)
    one_error(CliRunner().invoke(main, args), places.get(named, named))
    assert tree_hash(folder) == before and not (tmp_path / "new").exists()


# --- writability before the work, full disks -------------------------------------------------------

@pytest.fixture
def read_only(folder):
    """``folder`` made read-only: ``chattr +i`` as root (who ignores permission bits), else chmod."""
    if os.geteuid() == 0:
        if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
            pytest.skip("chattr +i is not available here")
        yield folder
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    else:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)


def test_read_only_out_is_refused_before_the_work(fitted, read_only, monkeypatch):
    import mill_ident.cli.fit as fit_cli

    def never(*args, **kwargs):
        raise AssertionError("the fit ran although --out cannot be written")

    monkeypatch.setattr(fit_cli, "fit", never)
    before = tree_hash(read_only)
    line = one_error(CliRunner().invoke(main, fit_args(fitted, read_only)), read_only)
    assert ".tmp" not in line and "cannot write" in line
    assert tree_hash(read_only) == before


@pytest.mark.parametrize("failing", ["params.json", "fit.h5"])
def test_full_disk_while_fit_writes_leaves_the_old_result(fitted, folder, cached_fit, monkeypatch, failing):
    """ENOSPC while one of the pair is written: one line naming that file, the old pair and the old
    validation intact, no temp file."""
    real = atomic._write_all

    def full(fh, data):
        if Path(fh.name).name == failing:
            raise atomic.no_space_error(fh.name)
        real(fh, data)

    monkeypatch.setattr(atomic, "_write_all", full)
    before = tree_hash(folder)
    line = one_error(CliRunner().invoke(main, fit_args(fitted, folder)), folder / failing)
    assert os.strerror(errno.ENOSPC) in line and "mill-ident-txn" not in line
    assert tree_hash(folder) == before


def test_full_disk_in_a_new_folder_leaves_no_folder(fitted, cached_fit, monkeypatch, tmp_path):
    monkeypatch.setattr(atomic, "_write_all", lambda fh, data: (_ for _ in ()).throw(atomic.no_space_error(fh.name)))
    out = tmp_path / "a" / "b"
    one_error(CliRunner().invoke(main, fit_args(fitted, out)), out / "fit.h5")
    assert not (tmp_path / "a").exists()


def test_a_crash_during_the_commit_rolls_back(folder):
    """An exception while the old files are moved aside (here: the second rename fails) puts them back."""
    before = tree_hash(folder)
    txn = atomic.ResultTransaction()
    txn.write_text(folder / "params.json", "{}")
    txn.write_text(folder / "fit.h5", "x")
    original = os.rename
    calls = []

    def flaky(src, dst):
        calls.append(src)
        if len(calls) == 2:
            raise OSError(errno.EIO, "I/O error", str(src))
        original(src, dst)

    os.rename = flaky
    try:
        with pytest.raises(OSError):
            txn.commit()
    finally:
        os.rename = original
    txn.rollback()
    assert tree_hash(folder) == before


# --- results never mix ----------------------------------------------------------------------------------

def test_fit_into_a_validated_folder_removes_the_stale_validation(fitted, folder, cached_fit):
    (folder / "report.html").write_text("old report", encoding="utf-8")
    result = CliRunner().invoke(main, fit_args(fitted, folder))
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in folder.iterdir()) == ["fit.h5", "params.json"]
    assert "removed the stale report.html, validate.h5, validate.json" in result.output
    assert json.loads((folder / "params.json").read_text(encoding="utf-8"))["campaign"] == "refit"


def test_validate_json_records_the_params_sha256_and_batch_refuses_a_mismatch(folder):
    from mill_ident.batch.summary import result_values
    from mill_ident.errors import MillIdentError

    recorded = json.loads((folder / "validate.json").read_text(encoding="utf-8"))["provenance"]["params_sha256"]
    assert recorded == atomic.sha256_file(folder / "params.json")
    assert result_values(folder)["replay_fit_min_percent"] is not None
    params = json.loads((folder / "params.json").read_text(encoding="utf-8"))
    params["campaign"] = "edited"
    (folder / "params.json").write_text(json.dumps(params), encoding="utf-8")
    with pytest.raises(MillIdentError, match="replayed other parameters"):
        result_values(folder)


# --- text that renders, names shortened --------------------------------------------------------------

def test_bidi_and_length_of_names_in_titles(monkeypatch):
    from mill_ident import display
    from mill_ident.display import display_name, neutralise_bidi

    assert neutralise_bidi("a\u202eb\u2066c\u200fd\u061c") == "a[U+202E]b[U+2066]c[U+200F]d[U+061C]"
    # the name is cut before any per-character work, so a 2 MB name costs what an 80-character one does
    seen: list[int] = []
    monkeypatch.setattr(display, "neutralise_bidi", lambda text: seen.append(len(text)) or neutralise_bidi(text))
    shown = display_name("x" * 2_000_000)
    assert seen == [80]
    assert len(shown) == 80 and shown.endswith("…")


def test_inspect_table_neutralises_bidi(fitted, tmp_path):
    camp = tmp_path / "c"
    shutil.copytree(fitted.campaign, camp)
    toml = camp / "campaign.toml"
    text = toml.read_text(encoding="utf-8")
    first_file = next(line for line in text.splitlines() if line.startswith("file = "))
    toml.write_text(text.replace(first_file, first_file + '\nlabel = "run \u202eevil"', 1), encoding="utf-8")
    result = CliRunner().invoke(main, ["inspect", str(camp)])
    assert "\u202e" not in result.output


def test_hostile_two_megabyte_name_report(folder):
    """A 2 MB name of CJK, emoji and an RTL override (params.json edited, so validate.json no longer
    matches it): the report is made in bounded time with exactly one warning line (the stale
    validation) and no other stderr, the titles show 80 characters, the whole name stays in
    params.json, and the PDF's text is extractable with the CJK characters where the font exists.
    The name is in the page's text and every PDF page's footer, never in a figure's own drawing:
    fit.h5's presliding artifacts (the slowest figure, an optional one) are taken out."""
    import h5py

    from mill_ident.report import fonts

    with h5py.File(folder / "fit.h5", "a") as h5:
        del h5["dynamic/presliding"]
    params = json.loads((folder / "params.json").read_text(encoding="utf-8"))
    name = HOSTILE + "x" * (2 * 2 ** 20 - len(HOSTILE))
    params["campaign"] = name
    (folder / "params.json").write_text(json.dumps(params), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = CliRunner().invoke(main, ["report", str(folder)])
    assert not [str(w.message) for w in caught if "Glyph" in str(w.message) or "findfont" in str(w.message)]
    assert result.exit_code == 0, result.output
    assert [line for line in result.stderr.splitlines()] == [
        line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(result.stderr.splitlines()) == 1 and "replayed other parameters" in result.stderr
    html = (folder / "report.html").read_text(encoding="utf-8")
    assert "\u202e" not in html and "[U+202E]" in html and "軸の同定" in html
    # what keeps the report's cost bounded: titles carry the name cut to TITLE_CHARS, never the whole of it
    title = re.search(r"<title>(.*?)</title>", html, flags=re.S).group(1)
    assert len(title) < TITLE_CHARS + 200, len(title)
    assert len(html) < 2 ** 20 + 5 * 2 ** 20  # the name is not repeated: the page is its usual size
    assert json.loads((folder / "params.json").read_text(encoding="utf-8"))["campaign"] == name
    assert "2,097,152 characters" in html
    if shutil.which("pdftotext"):
        text = subprocess.run(["pdftotext", str(folder / "report.pdf"), "-"], capture_output=True,
                              text=True).stdout
        assert "\u202e" not in text and "[U+202E]" in text and "[U+1F9EA]" in text
        if fonts.cjk_family():
            assert "軸の同定" in text
        else:
            assert "[U+8EF8]" in text
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]


def test_a_real_write_failure_in_a_subprocess_names_the_file(fitted, folder):
    """The kernel refuses writes past RLIMIT_FSIZE with EFBIG as a full disk refuses them with ENOSPC:
    `validate` then says which file, exits 2 without a traceback, and the folder is as it was."""
    import resource
    import signal
    import sys

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    before = tree_hash(folder)
    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "NUMBA_NUM_THREADS": "1",
           "PYTHONPATH": str(repo) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-m", "mill_ident.cli", "validate", str(fitted.campaign), "--params",
                           str(folder / "params.json"), "--out", str(folder)], preexec_fn=limit, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and str(folder / "validate.h5") in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr and os.strerror(errno.EFBIG) in errors[0]
    assert tree_hash(folder) == before


@pytest.mark.parametrize("command", ["fit", "validate", "batch"])
def test_text_that_is_not_utf8_names_the_file_and_byte(fitted, folder, tmp_path, command):
    bad = tmp_path / ("params.json" if command == "validate" else "settings.toml")
    bad.write_bytes(b'{"schema": "\xff"}' if command == "validate" else b"seed = 1\n# \xfe\n")
    out = tmp_path / "out"
    args = {"fit": ["fit", str(fitted.campaign), "--out", str(out), "--config", str(bad)],
            "validate": ["validate", str(fitted.campaign), "--params", str(bad), "--out", str(out)],
            "batch": ["batch", str(fitted.campaign.parent), "--out", str(out), "--config", str(bad)]}[command]
    line = one_error(CliRunner().invoke(main, args), bad)
    assert "UTF-8" in line and "byte" in line
    assert not out.exists()
