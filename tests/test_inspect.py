"""`inspect_campaign` and `mill-ident inspect`: the numbers per run, the warnings, exit codes."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import csv_lines, entry_for, make_campaign, run_columns
from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.campaign.inspect import InspectReport, inspect_campaign, smoothed_speed


@pytest.fixture()
def small(tmp_path):
    return make_campaign(tmp_path / "small", ("rigid", "step", "dynamic"))


def _cli(*args):
    from mill_ident.cli import main

    return CliRunner().invoke(main, ["inspect", *map(str, args)])


def test_rows_hold_the_run_numbers(small):
    report = inspect_campaign(load_campaign(small))
    assert isinstance(report, InspectReport) and report.usable
    rigid, step, dynamic = report.rows
    assert (rigid.file, rigid.kind, rigid.samples, rigid.format) == ("rigid_0.csv", "rigid", 600, "CSV")
    assert rigid.sample_time_ms == pytest.approx(1.0, rel=1e-9)
    assert rigid.duration_s == pytest.approx(0.599, rel=1e-9)
    # x = 60 t + 2 µm ripple, on a 20 nm grid: travel 35.94 mm, speed 60 mm/s within 0.1.
    assert rigid.travel_mm == pytest.approx(35.94, abs=0.005)
    assert rigid.speed_min_mm_s == pytest.approx(60.0, abs=0.1)
    assert rigid.speed_max_mm_s == pytest.approx(60.0, abs=0.1)
    # step: x = -4 + 4 cos(2 pi 5 t'), peak speed 4 * 2 pi * 5 = 125.7 mm/s (5 ms average: -1.0%).
    assert step.travel_mm == pytest.approx(8.0, abs=1e-3)
    assert step.speed_max_mm_s == pytest.approx(40 * math.pi, rel=0.015)
    assert step.speed_min_mm_s == pytest.approx(-40 * math.pi, rel=0.015)
    assert dynamic.u_min_V == pytest.approx(-0.3, abs=1e-3) and dynamic.u_max_V == pytest.approx(0.3, abs=1e-3)
    assert all(row.warnings == () for row in report.rows) and report.warnings == ()


def test_table_has_units_in_headers_and_one_line_per_run(small):
    table = inspect_campaign(load_campaign(small)).to_table()
    lines = table.splitlines()
    assert lines[0].startswith("campaign 'test-campaign', axis X, encoder 0.02 µm/count: 3 runs in ")
    header = re.split(r"\s{2,}", lines[2].strip())
    assert header == ["file", "kind", "samples", "T (ms)", "duration (s)", "travel (mm)", "speed (mm/s)", "u (V)",
                      "warnings"]
    rows = [re.split(r"\s{2,}", line.strip()) for line in lines[4:7]]
    assert rows[0] == ["rigid_0.csv", "rigid", "600", "1", "0.599", "35.94", "60 .. 60", "0.245 .. 0.354", "0"]
    assert [r[0] for r in rows] == ["rigid_0.csv", "step_1.csv", "dynamic_2.csv"]
    assert lines[-1] == "no warnings"


def test_warnings_are_listed_with_their_file(tmp_path):
    saturated = run_columns("rigid", n=600)
    saturated["u"][:60] = 10.0
    runs = [(entry_for("rigid", "sat.csv"), saturated), (entry_for("dynamic", "dyn.csv"), run_columns("dynamic"))]
    folder = write_campaign(tmp_path / "w", {"name": "w"}, runs)
    report = inspect_campaign(load_campaign(folder))
    assert report.rows[0].warnings == ("u saturated (|u| >= 9.99 V) on 60 of 600 samples (10.0%)",)
    assert report.rows[1].warnings == ()
    table = report.to_table()
    assert "warnings (1):\n  - sat.csv: u saturated (|u| >= 9.99 V) on 60 of 600 samples (10.0%)\n" in table
    sat_line = next(line for line in table.splitlines() if line.startswith("sat.csv"))
    assert sat_line.split()[-1] == "1"


def test_to_dict_is_json_and_matches_the_rows(small):
    report = inspect_campaign(load_campaign(small))
    data = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert data["name"] == "test-campaign" and data["axis"] == "X" and data["usable"] is True
    assert data["encoder_resolution_mm"] == 2e-5
    assert [r["file"] for r in data["runs"]] == ["rigid_0.csv", "step_1.csv", "dynamic_2.csv"]
    assert data["runs"][0]["samples"] == 600
    assert data["runs"][0]["speed_max_mm_s"] == pytest.approx(report.rows[0].speed_max_mm_s, rel=0, abs=0)
    assert set(data["runs"][0]) == {"file", "kind", "label", "format", "samples", "sample_time_ms", "duration_s",
                                    "travel_mm", "speed_min_mm_s", "speed_max_mm_s", "u_min_V", "u_max_V",
                                    "warnings"}


def test_smoothed_speed_of_a_ramp_is_exact(tmp_path):
    n = 1000
    t = np.arange(n) * 1e-3
    runs = [(entry_for("rigid", "r.csv"), {"t": t, "u": np.full(n, 0.5), "x": 12.5 * t})]
    run = load_campaign(write_campaign(tmp_path / "c", {"name": "c"}, runs)).runs[0]
    speed = smoothed_speed(run)
    assert speed.size == n - 1 - 4  # 5-sample window at 1 ms, 'valid' part only
    np.testing.assert_allclose(speed, 12.5, rtol=1e-8)


def test_cli_prints_the_table_and_exits_0(small):
    result = _cli(small)
    assert result.exit_code == 0, result.output
    assert result.stdout == inspect_campaign(load_campaign(small)).to_table()
    assert result.stderr == ""


def test_cli_json(small):
    result = _cli(small, "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == json.loads(json.dumps(inspect_campaign(load_campaign(small)).to_dict()))


def test_cli_shows_the_frf_kind_and_its_excitation(tmp_path, small):
    """An frf run: its kind in the table and a line per frf run with its excitation; the JSON's
    ``excitations``, absent from a campaign without frf runs."""
    folder = make_campaign(tmp_path / "frf", ("step", "frf"))
    table = _cli(folder)
    assert table.exit_code == 0, table.output
    row = next(line for line in table.stdout.splitlines() if line.startswith("frf_1.csv"))
    assert re.split(r"\s{2,}", row.strip())[:3] == ["frf_1.csv", "frf", "2100"]
    assert "\nfrf excitation (1 run):\n  - frf_1.csv: multisine on the reference, 4-200 Hz, period 0.25 s\n" in table.stdout
    doc = json.loads(_cli(folder, "--json").stdout)
    assert doc["excitations"] == [{"file": "frf_1.csv", "excitation": {
        "signal": "multisine", "added_to": "reference", "f_min_hz": 4.0, "f_max_hz": 200.0, "period_s": 0.25}}]
    assert "excitations" not in json.loads(_cli(small, "--json").stdout)
    assert "frf excitation" not in _cli(small).stdout


def test_cli_exit_2_on_an_unusable_campaign(small):
    lines = csv_lines(run_columns("rigid", n=600))
    lines[5] = "0.004,oops,0.24"
    (small / "rigid_0.csv").write_text("\n".join(lines) + "\n")
    result = _cli(small, "--json")
    assert result.exit_code == 2
    assert result.stdout == ""
    assert result.stderr == "error: rigid_0.csv, line 6, column 'u': expected a number, got 'oops'\n"
    assert "Traceback" not in result.output


def test_cli_warnings_do_not_fail(tmp_path):
    columns = run_columns("rigid", n=600)
    columns["x"] = columns["x"] / 1000.0
    folder = write_campaign(tmp_path / "m", {"name": "m"}, [(entry_for("rigid", "m.csv"), columns)])
    result = _cli(folder)
    assert result.exit_code == 0, result.output
    assert "m.csv: x travels only 0.0359 mm: is x in metres?" in result.stdout


def test_presliding_run_is_shown_with_its_micron_travel(tmp_path):
    # bursts of 2 then 20 µm about x0 = 5 mm, x following at 98 %: travel 2 x 19.6 µm
    folder = make_campaign(tmp_path / "p", ("presliding", "step"))
    report = inspect_campaign(load_campaign(folder))
    presliding = report.rows[0]
    assert (presliding.file, presliding.kind, presliding.samples) == ("presliding_0.csv", "presliding", 2100)
    assert presliding.travel_mm == pytest.approx(0.0392, abs=2e-5)
    # peak speed 0.98 * 20 µm * 2 pi 2 Hz = 0.246 mm/s (5 ms average: -0.1 %)
    assert presliding.speed_max_mm_s == pytest.approx(0.246, abs=0.003)
    assert presliding.warnings == () and report.warnings == ()
    result = _cli(folder)
    assert result.exit_code == 0, result.output
    line = next(line for line in result.stdout.splitlines() if line.startswith("presliding_0.csv"))
    assert re.split(r"\s{2,}", line.strip())[:6] == ["presliding_0.csv", "presliding", "2100", "1", "2.099",
                                                     "0.0392"]
