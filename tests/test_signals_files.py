"""Input as it comes (issue 14, item 5): one two-column file per signal, whitespace-separated text,
``window``, ``enabled`` and ``--runs``; bad input is one error line, exit 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import run_columns, write_manifest
from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.campaign.text_signals import align_signals, read_signal
from mill_ident.cli import main
from mill_ident.errors import CampaignError

T15 = 0.015  # s: the rig's logger


def _signal_text(t, v, *, sep=" ", header=("# logged by the rig", "time value")) -> str:
    return "\n".join(list(header) + [f"{a:.10g}{sep}{b:.10g}" for a, b in zip(t, v)]) + "\n"


def _static_signals(folder: Path, *, n: int = 400, shift_u_s: float = 0.0, u_dt: float = T15) -> Path:
    """A rotary static run at 10 deg/s logged at 15 ms: pos.t (whitespace), tau.csv (comma) on their own clocks."""
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(n) * T15
    (folder / "pos.t").write_text(_signal_text(t, 5.0 + 10.0 * t))
    m = int(round((t[-1]) / u_dt)) + 1
    tu = np.arange(m) * u_dt + shift_u_s
    (folder / "tau.csv").write_text(_signal_text(tu, 1.3 + 0.01 * tu, sep=", ", header=("t,tau",)))
    write_manifest(folder, [{"kind": "static", "signals": {"x": "pos.t", "u": "tau.csv"}, "speed": 10.0}],
                   units={"x": "deg", "u": "N m"}, axis_type="rotary", u_limit=15.0)
    return folder


def test_signals_are_aligned_on_the_x_files_time_base(tmp_path):
    """u logged at 10 ms is interpolated onto x's 15 ms times; x's file is the run's file and label."""
    folder = _static_signals(tmp_path / "c", u_dt=0.010)
    run = load_campaign(folder).runs[0]
    np.testing.assert_allclose(run.t, np.arange(400) * T15, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.x, 5.0 + 10.0 * run.t, rtol=1e-10)
    # linear in t: the interpolation is exact; past u's last time (5.98 s) its end value is held
    np.testing.assert_allclose(run.u[:-1], 1.3 + 0.01 * run.t[:-1], rtol=1e-9)
    assert run.u[-1] == pytest.approx(1.3 + 0.01 * 5.98, rel=1e-12)
    assert run.file == "pos.t" and run.label == "pos" and run.source_format == "text signals"
    assert run.speed == 10.0 and run.warnings == ()
    hashes = load_campaign(folder).input_hashes()
    assert set(hashes) == {"campaign.toml", "pos.t", "tau.csv"}


def test_a_signal_file_covering_another_time_span_is_an_error_naming_it(tmp_path):
    folder = _static_signals(tmp_path / "c", shift_u_s=0.5)
    with pytest.raises(CampaignError) as info:
        load_campaign(folder)
    message = str(info.value)
    assert message.startswith("tau.csv: signal u covers t = 0.5 .. 6.485 s, but the x signal (pos.t) covers "
                              "0 .. 5.985 s"), message
    # within one sample interval is the same span
    load_campaign(_static_signals(tmp_path / "ok", shift_u_s=0.009))
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--quiet"])
    assert result.exit_code == 2 and result.output.count("error:") == 1 and "tau.csv: signal u covers" in result.output
    assert not out.exists()


def test_non_monotonic_time_names_the_file_and_line(tmp_path):
    folder = _static_signals(tmp_path / "c")
    lines = (folder / "pos.t").read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    (folder / "pos.t").write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignError, match=r"^pos\.t, line 12: time must be strictly increasing: t = 0\.12 s after "
                                            r"0\.135 s"):
        load_campaign(folder)


def test_read_signal_skips_comments_and_headers_and_refuses_three_columns(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("# rig log\nt\ttorque\n0\t1.5\n0.015\t1.25\n\n0.03\t1.0\n")
    sig = read_signal(path, "a.txt")
    np.testing.assert_array_equal(sig.t, [0.0, 0.015, 0.03])
    np.testing.assert_array_equal(sig.values, [1.5, 1.25, 1.0])
    assert list(sig.lines) == [3, 4, 6]
    path.write_text("0 1 2\n0.1 1 2\n")
    with pytest.raises(CampaignError, match=r"a\.txt, line 1: expected two numbers \(time in s, value\)"):
        read_signal(path, "a.txt")
    # three signals, the middle one at half the rate: values interpolated linearly
    a = read_signal(_write(tmp_path / "x.t", [0, 1, 2, 3], [0, 1, 2, 3]), "x.t")
    b = read_signal(_write(tmp_path / "u.t", [0, 2, 3.5], [0, 4, 7]), "u.t")
    t, values = align_signals({"x": a, "u": b})
    np.testing.assert_allclose(values["u"], [0, 2, 4, 6])


def _write(path: Path, t, v) -> Path:
    path.write_text(_signal_text(t, v, header=()))
    return path


@pytest.mark.parametrize("entry, message", [
    ({"kind": "static", "signals": {"x": "pos.t", "u": "tau.csv"}, "file": "pos.t"},
     "give either 'file' (one file with every column) or 'signals'"),
    ({"kind": "static", "signals": {"x": "pos.t"}}, "signals needs u (the command) as well as x"),
    ({"kind": "static", "signals": {"x": "pos.t", "u": "tau.csv", "torque": "tau.csv"}},
     "signals: unknown signal 'torque'"),
    ({"kind": "static", "signals": {"x": "pos.t", "u": "tau.csv"}, "columns": {"x": "q"}},
     "'columns' and 'group' name columns of one run file"),
])
def test_bad_signals_entries(tmp_path, entry, message):
    folder = _static_signals(tmp_path / "c")
    write_manifest(folder, [entry])
    with pytest.raises(CampaignError, match="campaign.toml: "):
        load_campaign(folder)
    with pytest.raises(CampaignError) as info:
        load_campaign(folder)
    assert message in str(info.value)


def test_whitespace_text_run_file(tmp_path):
    """A .txt run file: '#' comments, a header row, tab/space separated rows (writer and reader agree)."""
    columns = run_columns("rigid", n=600)
    folder = write_campaign(tmp_path / "c", {"name": "txt"}, [({"file": "r.txt", "kind": "rigid"}, columns)])
    text = (folder / "r.txt").read_text().replace(" ", "\t", 3)
    (folder / "r.txt").write_text("# exported by the rig\n" + text)
    run = load_campaign(folder).runs[0]
    assert run.source_format == "text"
    np.testing.assert_allclose(run.u, columns["u"], rtol=1e-9)
    lines = (folder / "r.txt").read_text().splitlines()
    lines[20] = lines[20].rsplit(" ", 1)[0] + " abc"
    (folder / "r.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignError, match=r"^r\.txt, line 21, column 'x': expected a number, got 'abc'"):
        load_campaign(folder)


def test_writer_writes_signal_runs_the_reader_reads(tmp_path):
    t = np.arange(300) * T15
    entry = {"kind": "static", "signals": {"x": "q.t", "u": "tau.t"}, "speed": -20.0}
    folder = write_campaign(tmp_path / "c", {"name": "s", "units": {"x": "deg", "u": "N m"}, "axis_type": "rotary"},
                            [(entry, {"t": t, "x": -20.0 * t, "u": -1.5 + 0 * t})])
    assert (folder / "q.t").read_text().startswith("# t_s value\n0 -0\n")
    run = load_campaign(folder).runs[0]
    np.testing.assert_allclose(run.x, -20.0 * t, rtol=1e-9)
    assert np.all(run.u == -1.5)


def test_window_crops_without_shifting_time(tmp_path):
    folder = _static_signals(tmp_path / "c")
    doc_entry = {"kind": "static", "signals": {"x": "pos.t", "u": "tau.csv"}, "speed": 10.0, "window": [1.0, 4.0]}
    write_manifest(folder, [doc_entry], units={"x": "deg", "u": "N m"}, axis_type="rotary")
    run = load_campaign(folder).runs[0]
    assert run.t[0] == pytest.approx(1.005) and run.t[-1] == pytest.approx(3.99) and run.n_samples == 200
    assert run.window == (1.0, 4.0)
    write_manifest(folder, [{**doc_entry, "window": [7.0, 9.0]}], units={"x": "deg", "u": "N m"}, axis_type="rotary")
    with pytest.raises(CampaignError, match=r"pos\.t: window = \[7, 9\] s lies outside the run \(t from 0 s to "
                                            r"5\.985 s\)"):
        load_campaign(folder)
    write_manifest(folder, [{**doc_entry, "window": [4.0, 1.0]}])
    with pytest.raises(CampaignError, match=r"'window' must be \[t0, t1\] in s with t0 < t1"):
        load_campaign(folder)
    # cropped below the kind's minimum duration: the physical check names seconds
    write_manifest(folder, [{**doc_entry, "window": [1.0, 1.3]}], units={"x": "deg", "u": "N m"}, axis_type="rotary")
    with pytest.raises(CampaignError, match=r"20 samples over 0\.3 s \(at 15 ms\); a 'static' run needs at least "
                                            r"0\.5 s"):
        load_campaign(folder)


def _three_runs(tmp_path: Path) -> Path:
    runs = [({"file": f"{name}.csv", "kind": "rigid", "label": label, **extra}, run_columns("rigid", seed=i))
            for i, (name, label, extra) in enumerate((("fast_a", "A", {}), ("fast_b", "B", {"enabled": False}),
                                                      ("slow_c", "C", {})))]
    return write_campaign(tmp_path / "c", {"name": "three"}, runs)


def test_enabled_false_and_runs_glob_select_runs_and_say_so(tmp_path):
    folder = _three_runs(tmp_path)
    campaign = load_campaign(folder)
    assert [r.file for r in campaign.runs] == ["fast_a.csv", "slow_c.csv"]
    assert campaign.excluded == (("fast_b.csv", "enabled = false in campaign.toml"),)
    picked = load_campaign(folder, select=["fast_*"])
    assert [r.file for r in picked.runs] == ["fast_a.csv"]
    assert picked.excluded[1] == ("slow_c.csv", "not selected by --runs fast_*")
    assert [r.file for r in load_campaign(folder, select="C").runs] == ["slow_c.csv"]  # by label
    result = CliRunner().invoke(main, ["inspect", str(folder), "--runs", "slow*"])
    assert result.exit_code == 0
    assert "runs left out (2):\n  - fast_a.csv: not selected by --runs slow*\n  - fast_b.csv: enabled = false" \
        in result.output
    report = json.loads(CliRunner().invoke(main, ["inspect", str(folder), "--json"]).output)
    assert report["excluded"] == [{"file": "fast_b.csv", "reason": "enabled = false in campaign.toml"}]
    bad = CliRunner().invoke(main, ["inspect", str(folder), "--runs", "nothing*"])
    assert bad.exit_code == 2
    assert bad.output.strip() == ("error: campaign.toml: --runs nothing* selects none of the 3 run(s) (matched "
                                  "against file paths, file names and labels)")
