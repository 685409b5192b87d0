"""Every bad input is a CampaignError that names the file, the line/sample or column, and
what was expected; soft problems are warnings. A few also through `mill-ident inspect`."""

from __future__ import annotations

import os
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import csv_lines, entry_for, make_campaign, run_columns, write_csv_run, write_manifest
from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.errors import CampaignError
from mill_ident.units import MIN_DURATION_S_BY_KIND


def _lines(kind: str = "rigid", n: int = 600, seed: int = 0, **extra: np.ndarray) -> list[str]:
    columns = run_columns(kind, n=n, seed=seed)
    columns.update(extra)
    return csv_lines(columns)


def _error(folder: Path) -> CampaignError:
    with pytest.raises(CampaignError) as info:
        load_campaign(folder)
    return info.value


def _has(message: str, *parts: str) -> None:
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


# --- the folder and its manifest ----------------------------------------------------------


def test_missing_folder(tmp_path):
    _has(str(_error(tmp_path / "nope")), "nope", "no such campaign folder")


def test_missing_campaign_toml(tmp_path):
    (tmp_path / "run.csv").write_text("t,u,x\n")
    _has(str(_error(tmp_path)), str(tmp_path), "no campaign.toml")


def test_toml_syntax_error_names_the_line(tmp_path):
    (tmp_path / "campaign.toml").write_text('name = "x"\n\n[[runs]]\nfile = "a.csv\nkind = "rigid"\n')
    exc = _error(tmp_path)
    _has(str(exc), "campaign.toml", "TOML syntax error", "line 4")
    assert exc.file == "campaign.toml"


def test_no_runs(tmp_path):
    (tmp_path / "campaign.toml").write_text('name = "x"\n')
    _has(str(_error(tmp_path)), "campaign.toml", "no [[runs]]")


def test_unknown_kind_lists_the_allowed_ones(tmp_path):
    write_manifest(tmp_path, [{"file": "a.csv", "kind": "ripl"}])
    _has(str(_error(tmp_path)), "campaign.toml", "entry 1 (file 'a.csv')", "unknown kind 'ripl'",
         "did you mean 'ripple'", "ripple, rigid, static, dynamic, presliding, step, tracking")


@pytest.mark.parametrize("controller, parts", [
    ({"type": "lqr", "kp": 1.0}, ["type 'lqr' is not one of p, pi, pd, pid, pv"]),
    ({"type": "pd", "kp": 1.0, "ki": 2.0}, ["type 'pd' takes kp, kd", "unknown gain(s) 'ki'"]),
    ({"type": "pi", "ki": 2.0}, ["type 'pi' needs kp (V/mm)"]),
    ({"type": "p", "kp": "fast"}, ["gain kp must be a finite number (V/mm), got 'fast'"]),
    ("p", ["controller must be a table"]),
])
def test_bad_controller(tmp_path, controller, parts):
    write_manifest(tmp_path, [entry_for("step", "s.csv", controller=controller)])
    _has(str(_error(tmp_path)), "campaign.toml", "entry 1 (file 's.csv')", *parts)


@pytest.mark.parametrize("kind", ["presliding", "step", "tracking"])
def test_closed_loop_kind_without_controller(tmp_path, kind):
    entry = entry_for(kind, "c.csv")
    del entry["controller"]
    write_manifest(tmp_path, [entry])
    _has(str(_error(tmp_path)), "c.csv", f"a '{kind}' run needs 'controller'")


@pytest.mark.parametrize("entry, parts", [
    ({"speed": "fast"}, ["'speed' must be a finite number, got 'fast'"]),
    ({"compensation": 1}, ["'compensation' must be true or false"]),
    ({"columns": {"X": "pos"}}, ["'columns' names unknown native column(s) 'X'", "t, u, x, r, u_comp"]),
    ({"scale": {"x": 0.0}}, ["scale.x must be a finite non-zero number"]),
    ({"sample_time": -1.0}, ["'sample_time' must be > 0"]),
])
def test_bad_entry_values(tmp_path, entry, parts):
    write_manifest(tmp_path, [entry_for("rigid", "a.csv", **entry)])
    _has(str(_error(tmp_path)), "campaign.toml", "entry 1", *parts)


def test_bad_encoder_resolution(tmp_path):
    write_manifest(tmp_path, [entry_for("rigid", "a.csv")], encoder_resolution=-1.0)
    _has(str(_error(tmp_path)), "campaign.toml", "'encoder_resolution' must be a positive number")


def test_unsupported_extension(tmp_path):
    write_manifest(tmp_path, [entry_for("rigid", "a.xlsx")])
    _has(str(_error(tmp_path)), "a.xlsx", "unsupported file type '.xlsx'", ".csv, .h5, .hdf5, .mat, .tdms, .parquet")


# --- paths -------------------------------------------------------------------------------


def test_missing_run_file_suggests_a_near_name(tmp_path):
    folder = write_csv_run(tmp_path, "ripple_load0.csv", _lines())
    write_manifest(folder, [entry_for("rigid", "ripple_laod0.csv")])
    exc = _error(folder)
    _has(str(exc), "ripple_laod0.csv", "run file not found", "did you mean 'ripple_load0.csv'")
    assert exc.file == "ripple_laod0.csv"


@pytest.mark.parametrize("file, part", [
    ("/etc/passwd.csv", "got absolute '/etc/passwd.csv'"),
    ("C:/data/run.csv", "got absolute"),
    ("../outside.csv", "uses '..'"),
    ("sub/../../outside.csv", "uses '..'"),
])
def test_path_outside_the_folder(tmp_path, file, part):
    folder = tmp_path / "c"
    write_manifest(folder, [entry_for("rigid", file)])
    _has(str(_error(folder)), "campaign.toml", f"file '{file}'", part)


def test_symlink_escaping_the_folder(tmp_path):
    outside = write_csv_run(tmp_path / "elsewhere", "real.csv", _lines())
    folder = tmp_path / "c"
    folder.mkdir()
    os.symlink(outside / "real.csv", folder / "link.csv")
    write_manifest(folder, [entry_for("rigid", "link.csv")])
    _has(str(_error(folder)), "link.csv", "leaves the campaign folder through a symlink")


def test_symlink_inside_the_folder_is_fine(tmp_path):
    folder = write_csv_run(tmp_path / "c", "real.csv", _lines())
    os.symlink(folder / "real.csv", folder / "link.csv")
    write_manifest(folder, [entry_for("rigid", "link.csv")])
    assert load_campaign(folder).runs[0].n_samples == 600


# --- columns and cells -------------------------------------------------------------------


def test_missing_column_names_the_columns_found(tmp_path):
    lines = _lines()
    lines[0] = "t,u,pos"
    exc = _error(write_csv_run(tmp_path, "a.csv", lines))
    _has(str(exc), "a.csv", "column 'x'", "missing column", "found: 't', 'u', 'pos'")
    assert exc.column == "'x'"


def test_missing_mapped_column(tmp_path):
    exc = _error(write_csv_run(tmp_path, "a.csv", _lines(), columns={"x": "qm"}))
    _has(str(exc), "a.csv", "column 'qm' (x)", "missing column", "found: 't', 'u', 'x'")


def test_semicolon_csv_gets_a_hint(tmp_path):
    lines = [line.replace(",", ";") for line in _lines()]
    _has(str(_error(write_csv_run(tmp_path, "a.csv", lines))), "a.csv", "missing column", "';' or tab separated")


@pytest.mark.parametrize("kind", ["presliding", "step", "tracking"])
def test_closed_loop_kind_without_r(tmp_path, kind):
    columns = run_columns(kind)
    del columns["r"]
    exc = _error(write_csv_run(tmp_path, "c.csv", csv_lines(columns), kind=kind))
    _has(str(exc), "c.csv", "column 'r'", f"a '{kind}' run needs r")


def test_non_numeric_cell_names_line_and_column(tmp_path):
    lines = _lines()
    cells = lines[17].split(",")
    cells[2] = "12.5mm"
    lines[17] = ",".join(cells)
    exc = _error(write_csv_run(tmp_path, "a.csv", lines))
    _has(str(exc), "a.csv, line 18, column 'x'", "expected a number, got '12.5mm'")
    assert exc.row == 18


def test_non_numeric_cell_in_a_mapped_column(tmp_path):
    lines = _lines()
    lines[0] = "t,u,qm"
    lines[300] = lines[300].rsplit(",", 1)[0] + ",#N/A"
    _has(str(_error(write_csv_run(tmp_path, "a.csv", lines, columns={"x": "qm"}))),
         "a.csv, line 301, column 'qm' (x)", "'#N/A' is not a finite number")


@pytest.mark.parametrize("cell, part", [("nan", "'nan' is not a finite number"),
                                        ("inf", "'inf' is not a finite number"),
                                        ("-Infinity", "'-Infinity' is not a finite number"),
                                        ("", "empty cell")])
def test_nan_inf_or_empty_cell(tmp_path, cell, part):
    lines = _lines()
    cells = lines[41].split(",")
    cells[1] = cell
    lines[41] = ",".join(cells)
    exc = _error(write_csv_run(tmp_path, "a.csv", lines))
    _has(str(exc), "a.csv, line 42, column 'u'", part)


def test_blank_line_in_the_middle(tmp_path):
    lines = _lines()
    lines[99] = ""
    _has(str(_error(write_csv_run(tmp_path, "a.csv", lines))), "a.csv, line 100", "0 of the header's 3 fields")


def test_truncated_last_row(tmp_path):
    lines = _lines()
    lines[-1] = lines[-1].split(",")[0] + ",0.3"
    exc = _error(write_csv_run(tmp_path, "a.csv", lines, final_newline=False))
    _has(str(exc), "a.csv, line 601, column 'x'", "2 of the header's 3 fields", "truncated last row")


def test_row_with_too_many_fields(tmp_path):
    lines = _lines()
    lines[9] += ",7"
    exc = _error(write_csv_run(tmp_path, "a.csv", lines))
    _has(str(exc), "a.csv, line 10", "4 fields, but the header (line 1) has 3")


def test_duplicate_header_column(tmp_path):
    lines = _lines()
    lines[0] = "t,x,x"
    _has(str(_error(write_csv_run(tmp_path, "a.csv", lines))), "a.csv, line 1", "names column 'x' 2 times")


def test_nan_in_a_binary_format_names_the_sample(tmp_path):
    columns = run_columns("rigid", n=600)
    columns["x"][123] = np.nan
    with h5py.File(tmp_path / "a.h5", "w") as fh:
        for name, values in columns.items():
            fh[name] = values
    write_manifest(tmp_path, [entry_for("rigid", "a.h5")])
    exc = _error(tmp_path)
    _has(str(exc), "a.h5, sample 124 (1-based), column 'x'", "NaN: expected a finite number")
    assert exc.row == 124


def test_text_dataset_in_hdf5(tmp_path):
    columns = run_columns("rigid", n=600)
    with h5py.File(tmp_path / "a.h5", "w") as fh:
        fh["t"], fh["x"] = columns["t"], columns["x"]
        fh["u"] = np.array([b"volt"] * 600)
    write_manifest(tmp_path, [entry_for("rigid", "a.h5")])
    _has(str(_error(tmp_path)), "a.h5, column 'u'", "expected numbers, got text")


def test_matrix_where_a_vector_belongs(tmp_path):
    columns = run_columns("rigid", n=600)
    with h5py.File(tmp_path / "a.h5", "w") as fh:
        fh["t"], fh["u"] = columns["t"], columns["u"]
        fh["x"] = np.column_stack([columns["x"]] * 3)
    write_manifest(tmp_path, [entry_for("rigid", "a.h5")])
    _has(str(_error(tmp_path)), "a.h5, column 'x'", "has shape (600, 3): expected a vector")


def test_columns_of_different_lengths(tmp_path):
    columns = run_columns("rigid", n=600)
    with h5py.File(tmp_path / "a.h5", "w") as fh:
        fh["t"], fh["u"], fh["x"] = columns["t"], columns["u"][:599], columns["x"]
    write_manifest(tmp_path, [entry_for("rigid", "a.h5")])
    _has(str(_error(tmp_path)), "a.h5", "different lengths", "'u' 599")


def test_missing_hdf5_group_lists_the_groups(tmp_path):
    with h5py.File(tmp_path / "a.h5", "w") as fh:
        fh.create_group("axisX")
    write_manifest(tmp_path, [entry_for("rigid", "a.h5", group="axisY")])
    _has(str(_error(tmp_path)), "a.h5", "no group 'axisY'", "axisX")


def test_tdms_with_two_groups_and_no_group_key(tmp_path):
    from nptdms import ChannelObject, TdmsWriter

    with TdmsWriter(str(tmp_path / "a.tdms")) as writer:
        writer.write_segment([ChannelObject("g1", "u", np.zeros(3)), ChannelObject("g2", "u", np.zeros(3))])
    write_manifest(tmp_path, [entry_for("rigid", "a.tdms")])
    _has(str(_error(tmp_path)), "a.tdms", "2 groups (g1, g2)", "group = ")


def test_tdms_without_time_or_sample_time(tmp_path):
    from nptdms import ChannelObject, TdmsWriter

    columns = run_columns("rigid", n=600)
    with TdmsWriter(str(tmp_path / "a.tdms")) as writer:
        writer.write_segment([ChannelObject("g", "u", columns["u"]), ChannelObject("g", "x", columns["x"])])
    write_manifest(tmp_path, [entry_for("rigid", "a.tdms")])
    _has(str(_error(tmp_path)), "a.tdms, column 't'", "no sample_time", "found: 'u', 'x'")


# --- time ----------------------------------------------------------------------------------


def _with_time(t: np.ndarray, n: int = 600) -> list[str]:
    columns = run_columns("rigid", n=n)
    columns["t"] = t
    return csv_lines(columns)


def test_duplicate_time(tmp_path):
    t = np.arange(600) * 1e-3
    t[250] = t[249]
    exc = _error(write_csv_run(tmp_path, "a.csv", _with_time(t)))
    _has(str(exc), "a.csv, line 252, column 't'", "strictly increasing", "t = 0.249 s repeats")


def test_time_steps_back(tmp_path):
    t = np.arange(600) * 1e-3
    t[400:] -= 0.05
    exc = _error(write_csv_run(tmp_path, "a.csv", _with_time(t)))
    _has(str(exc), "a.csv, line 402, column 't'", "steps back by 0.049 s")


def test_gap_in_sampling(tmp_path):
    t = np.arange(600) * 1e-3
    t[300:] += 0.01
    exc = _error(write_csv_run(tmp_path, "a.csv", _with_time(t)))
    _has(str(exc), "a.csv, line 302, column 't'", "irregular sampling", "gap of 11 ms", "median interval is 1 ms")


def test_burst_in_sampling(tmp_path):
    t = np.arange(600) * 1e-3
    t[300] -= 0.0006
    _has(str(_error(write_csv_run(tmp_path, "a.csv", _with_time(t)))), "a.csv, line 302", "short interval of 0.4 ms")


def test_time_checked_after_scale(tmp_path):
    lines = _with_time(np.arange(600) * 1.0)  # ms
    lines[0] = "t_ms,u,x"
    folder = write_csv_run(tmp_path, "a.csv", lines, columns={"t": "t_ms"}, scale={"t": 0.001})
    assert load_campaign(folder).runs[0].sample_time == pytest.approx(1e-3)


# --- files ---------------------------------------------------------------------------------


def test_empty_file(tmp_path):
    (tmp_path / "a.csv").write_bytes(b"")
    write_manifest(tmp_path, [entry_for("rigid", "a.csv")])
    _has(str(_error(tmp_path)), "a.csv", "empty file")


def test_header_only(tmp_path):
    _has(str(_error(write_csv_run(tmp_path, "a.csv", ["t,u,x"]))), "a.csv", "no data rows")


def test_not_utf8(tmp_path):
    (tmp_path / "a.csv").write_bytes(b"t,u,x\n\xff\xfe\x00\x01,2,3\n")
    write_manifest(tmp_path, [entry_for("rigid", "a.csv")])
    _has(str(_error(tmp_path)), "a.csv", "not UTF-8")


@pytest.mark.parametrize("file, fmt", [("a.h5", "HDF5"), ("a.hdf5", "HDF5"), ("a.mat", "MATLAB v5"),
                                       ("a.tdms", "TDMS"), ("a.parquet", "Parquet")])
def test_corrupt_binary_file(tmp_path, file, fmt):
    (tmp_path / file).write_bytes(np.random.default_rng(0).bytes(4096))
    write_manifest(tmp_path, [entry_for("rigid", file)])
    _has(str(_error(tmp_path)), file, f"cannot read as {fmt}")


def test_truncated_hdf5(tmp_path):
    make_campaign(tmp_path / "c", ("rigid",), ext=".h5")
    path = tmp_path / "c" / "rigid_0.h5"
    path.write_bytes(path.read_bytes()[:3000])
    _has(str(_error(tmp_path / "c")), "rigid_0.h5", "cannot read as HDF5")


def test_corrupt_mat_v73(tmp_path):
    header = b"MATLAB 7.3 MAT-file".ljust(512, b" ")
    (tmp_path / "a.mat").write_bytes(header + b"\x89HDF\r\n\x1a\n" + b"\x00" * 100)
    write_manifest(tmp_path, [entry_for("rigid", "a.mat")])
    _has(str(_error(tmp_path)), "a.mat", "cannot read as MATLAB v7.3")


# --- stage needs -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(MIN_DURATION_S_BY_KIND))
def test_run_shorter_than_its_stage_needs(tmp_path, kind):
    need_s = MIN_DURATION_S_BY_KIND[kind]
    n = int(round(need_s / 1e-3))  # samples at 1 ms that cover exactly need_s
    lines = csv_lines(run_columns(kind, n=n - 1))
    exc = _error(write_csv_run(tmp_path, "a.csv", lines, kind=kind))
    _has(str(exc), "a.csv", f"{n - 1} samples over {(n - 1) * 1e-3:.4g} s (at 1 ms); a '{kind}' run needs at "
                            f"least {need_s:g} s")
    write_csv_run(tmp_path / "ok", "a.csv", csv_lines(run_columns(kind, n=n)), kind=kind)  # exactly enough


def test_minimum_length_is_in_seconds_not_samples(tmp_path):
    """A 15 ms logger needs the same 0.5 s of a static run as a 1 ms one: 34 samples cover 0.51 s."""
    columns = run_columns("static", n=34, sample_time=0.015)
    assert load_campaign(write_csv_run(tmp_path, "a.csv", csv_lines(columns), kind="static")).runs[0].n_samples == 34
    exc = _error(write_csv_run(tmp_path / "short", "a.csv", csv_lines(run_columns("static", n=33, sample_time=0.015)),
                               kind="static"))
    _has(str(exc), "a.csv", "33 samples over 0.495 s (at 15 ms); a 'static' run needs at least 0.5 s")


def _presliding(amplitude_mm: float = 0.02, follow: float = 0.98) -> dict[str, np.ndarray]:
    """A presliding run: holds at x0 = 5 mm around 3 cycles at 2 Hz of r (t 0.5 to 2 s), x
    following at ``follow`` on a 20 nm encoder."""
    t = np.arange(2100) * 1e-3
    burst = np.where((t >= 0.5) & (t < 2.0), amplitude_mm * np.sin(2 * np.pi * 2.0 * (t - 0.5)), 0.0)
    x = 5.0 + np.round(follow * burst / 2e-5) * 2e-5
    return {"t": t, "u": 0.1 + 100.0 * (x - 5.0), "x": x, "r": 5.0 + burst}


def test_presliding_reference_within_one_count(tmp_path):
    # bursts of 0.9 count (18 nm at most) about x0 = 5 mm, encoder 20 nm per count
    folder = write_csv_run(tmp_path, "p.csv", csv_lines(_presliding(1.8e-5)), kind="presliding")
    text = (folder / "campaign.toml").read_text()
    (folder / "campaign.toml").write_text("encoder_resolution = 2e-05\n" + text)
    exc = _error(folder)
    _has(str(exc), "p.csv, column 'r'", "the reference r never leaves the encoder's last count",
         "max |r - x0| = 1.8e-05 mm", "x0 = 5 mm",
         "one count = 2e-05 mm (encoder_resolution in campaign.toml)")
    assert exc.column == "'r'"


def test_presliding_position_within_one_count_counted_from_x(tmp_path):
    # r swings 20 µm but x only toggles between two counts of a 1 µm encoder (no encoder_resolution given)
    columns = _presliding()
    columns["x"] = 5.0 + np.where(columns["r"] > 5.0, 1e-3, 0.0)
    exc = _error(write_csv_run(tmp_path, "p.csv", csv_lines(columns), kind="presliding"))
    _has(str(exc), "p.csv, column 'x'", "the position x never leaves the encoder's last count",
         "max |x - x0| = 0.001 mm", "one count = 0.001 mm (the smallest step of x")


def test_presliding_position_that_never_moves(tmp_path):
    columns = _presliding()
    columns["x"] = np.full(columns["x"].shape, 5.0)
    _has(str(_error(write_csv_run(tmp_path, "p.csv", csv_lines(columns), kind="presliding"))),
         "p.csv", "x never changes")


def test_presliding_run_of_a_few_counts_is_fine(tmp_path):
    # two counts of r and x: small, but beyond the encoder's last count
    folder = write_csv_run(tmp_path, "p.csv", csv_lines(_presliding(4e-5, follow=1.0)), kind="presliding")
    (run,) = load_campaign(folder).runs
    assert run.kind == "presliding" and np.max(np.abs(run.x - 5.0)) == pytest.approx(4e-5)


@pytest.mark.parametrize("value", [-1.0, 99.0])
def test_compensation_from_outside_the_run(tmp_path, value):
    lines = csv_lines(run_columns("tracking"))
    exc = _error(write_csv_run(tmp_path, "a.csv", lines, kind="tracking", compensation_from=value))
    _has(str(exc), "a.csv", f"compensation_from = {value:g} s is outside the run", "t from 0 s to 2.099 s")


# --- warnings ------------------------------------------------------------------------------


def _warnings(folder: Path) -> tuple[str, ...]:
    campaign = load_campaign(folder)
    assert campaign.warnings == tuple(f"{campaign.runs[0].file}: {w}" for w in campaign.runs[0].warnings)
    return campaign.runs[0].warnings


def test_jitter_is_a_warning(tmp_path):
    t = np.arange(600) * 1e-3 + np.random.default_rng(1).uniform(-2e-5, 2e-5, 600)
    (warning,) = _warnings(write_csv_run(tmp_path, "a.csv", _with_time(t)))
    assert re.search(r"sampling jitter up to [0-9.]+% of the 1 ms median interval \(worst at line \d+\)", warning)


def test_saturation_is_a_warning(tmp_path):
    columns = run_columns("rigid", n=600)
    columns["u"][100:130] = 10.0
    columns["u"][200] = -9.995
    (warning,) = _warnings(write_csv_run(tmp_path, "a.csv", csv_lines(columns)))
    assert warning == "u saturated (|u| >= 9.99 V) on 31 of 600 samples (5.2%)"


def test_metres_and_millivolts_are_warnings(tmp_path):
    columns = run_columns("rigid", n=600)
    columns["x"] = columns["x"] / 1000.0
    columns["u"] = columns["u"] * 1000.0
    warnings = _warnings(write_csv_run(tmp_path, "a.csv", csv_lines(columns)))
    assert any("x travels only 0.0359 mm: is x in metres? (scale = {x = 1000.0}" in w for w in warnings), warnings
    assert any("beyond the ±10 V drive range: is u in mV? (scale = {u = 0.001}" in w for w in warnings), warnings


def test_metres_on_a_static_run_from_its_speed(tmp_path):
    columns = run_columns("static", n=600)
    columns["x"] = columns["x"] / 1000.0
    columns["r"] = columns["r"] / 1000.0
    warnings = _warnings(write_csv_run(tmp_path, "a.csv", csv_lines(columns), kind="static"))
    assert any("is x in metres?" in w for w in warnings), warnings
    assert any("commanded speed 5 mm/s but x moves at 0.005 mm/s" in w for w in warnings), warnings


def test_r_in_other_units_than_x(tmp_path):
    columns = run_columns("step")
    columns["r"] = columns["r"] / 1000.0
    warnings = _warnings(write_csv_run(tmp_path, "a.csv", csv_lines(columns), kind="step"))
    assert any("are r and x in the same units?" in w for w in warnings), warnings


def test_r_on_an_open_loop_run(tmp_path):
    columns = run_columns("dynamic")
    columns["r"] = columns["x"]
    (warning,) = _warnings(write_csv_run(tmp_path, "a.csv", csv_lines(columns), kind="dynamic"))
    assert warning == "an r column on an open-loop 'dynamic' run: kept, not used"


def test_time_in_ms_is_a_warning(tmp_path):
    columns = run_columns("rigid", n=600)
    columns["t"] = columns["t"] * 1000.0
    warnings = _warnings(write_csv_run(tmp_path, "a.csv", csv_lines(columns)))
    assert any("median sample interval 1 s: is t in ms?" in w for w in warnings), warnings


def test_misspelt_key_is_an_error(tmp_path):
    exc = _error(write_csv_run(tmp_path, "a.csv", _lines(), compensaton=True))
    _has(str(exc), "campaign.toml", "[[runs]] entry 1 (file 'a.csv')", "unknown key 'compensaton'",
         "did you mean 'compensation'?")


def test_clean_run_has_no_warnings(tmp_path):
    assert _warnings(write_csv_run(tmp_path, "a.csv", _lines())) == ()


# --- through the CLI ---------------------------------------------------------------------------


def _cli(folder: Path):
    from mill_ident.cli import main

    return CliRunner().invoke(main, ["inspect", str(folder)])


@pytest.mark.parametrize("breakage, parts", [
    ("no_toml", ["no campaign.toml"]),
    ("bad_cell", ["a.csv, line 18, column 'x'", "got 'abc'"]),
    ("gap", ["a.csv, line 302, column 't'", "irregular sampling"]),
    ("truncated", ["a.csv, line 601", "truncated last row"]),
    ("short", ["a.csv: 100 samples over 0.1 s (at 1 ms); a 'rigid' run needs at least 0.5 s"]),
])
def test_cli_reports_bad_input_in_one_line(tmp_path, breakage, parts):
    lines = _lines()
    final_newline = True
    if breakage == "bad_cell":
        lines[17] = lines[17].rsplit(",", 1)[0] + ",abc"
    elif breakage == "gap":
        lines = _with_time(np.r_[np.arange(300), np.arange(300, 600) + 10] * 1e-3)
    elif breakage == "truncated":
        lines[-1] = lines[-1].split(",")[0]
        final_newline = False
    elif breakage == "short":
        lines = lines[:101]
    folder = write_csv_run(tmp_path / "c", "a.csv", lines, final_newline=final_newline)
    if breakage == "no_toml":
        (folder / "campaign.toml").unlink()
    result = _cli(folder)
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    err = result.stderr
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in result.output
    _has(err, *parts)


def test_cli_missing_folder_exits_2(tmp_path):
    result = _cli(tmp_path / "absent")
    assert result.exit_code == 2 and result.stderr.startswith("error: ") and "Traceback" not in result.output


def test_writer_output_passes_the_checks_it_claims(tmp_path):
    runs = [(entry_for("rigid", "r.csv"), run_columns("rigid", n=600))]
    folder = write_campaign(tmp_path / "w", {"name": "w"}, runs)
    assert _cli(folder).exit_code == 0
