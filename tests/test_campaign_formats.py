"""Reading every run-file format, the columns/scale mapping, and writing campaigns back."""

from __future__ import annotations

import hashlib
import math
import shutil
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings, strategies as st

from campaign_factory import (ENCODER_MM, csv_lines, entry_for, make_campaign, run_columns,
                              write_csv_run, write_manifest)
from mill_ident.campaign import ControllerSpec, dumps_toml, load_campaign, write_campaign
from mill_ident.errors import CampaignError
from mill_ident.units import RUN_KINDS

N = 600  # samples of a 'rigid' run in the format tests (minimum 500)


def _reference(seed: int = 0) -> dict[str, np.ndarray]:
    return run_columns("rigid", n=N, seed=seed)


def _assert_native(run, expected: dict[str, np.ndarray], *, rtol: float = 0.0) -> None:
    for name in ("t", "u", "x"):
        values = getattr(run, name)
        assert values.dtype == np.float64 and values.flags.c_contiguous and values.ndim == 1
        np.testing.assert_allclose(values, expected[name], rtol=rtol, atol=0.0)


# --- CSV and HDF5 through the writer -------------------------------------------------------


def test_csv_round_trip_keeps_values_to_10_digits_and_every_manifest_key(tmp_path):
    columns = run_columns("tracking", seed=3)
    columns["u_comp"] = 0.1 * columns["u"]
    entry = entry_for("tracking", "runs/track.csv", label="track A", notes="operator: me, repeat 2")
    folder = write_campaign(tmp_path / "c", {"name": "n1", "axis": "Y", "encoder_resolution": 2e-5,
                                             "description": "lab 3"}, [(entry, columns)])
    campaign = load_campaign(folder)
    run = campaign.runs[0]
    for name in ("t", "u", "x", "r", "u_comp"):
        expected = np.array([float(f"{v:.10g}") for v in columns[name]])
        np.testing.assert_array_equal(getattr(run, name), expected)
    assert run.kind == "tracking" and run.label == "track A" and run.source_format == "CSV"
    assert run.controller == ControllerSpec(type="pd", kp=103.8, kd=0.771)
    assert run.compensation_from == 1.0
    assert run.manifest["notes"] == "operator: me, repeat 2"
    assert set(run.manifest) == set(entry)
    assert campaign.name == "n1" and campaign.axis == "Y" and campaign.encoder_resolution == 2e-5
    assert campaign.manifest["description"] == "lab 3"
    assert run.sha256 == hashlib.sha256((folder / "runs/track.csv").read_bytes()).hexdigest()
    assert campaign.manifest_sha256 == hashlib.sha256((folder / "campaign.toml").read_bytes()).hexdigest()
    assert campaign.input_hashes() == {"campaign.toml": campaign.manifest_sha256, "runs/track.csv": run.sha256}
    assert campaign.warnings == ()
    text = (folder / "runs/track.csv").read_bytes()
    assert text.startswith(b"t,u,x,r,u_comp\n") and b"\r" not in text


def test_h5_round_trip_is_exact_and_label_defaults_to_the_stem(tmp_path):
    columns = _reference(1)
    folder = write_campaign(tmp_path / "c", {"name": "h"}, [({"file": "open.h5", "kind": "rigid"}, columns)])
    run = load_campaign(folder).runs[0]
    _assert_native(run, columns)
    assert run.label == "open" and run.source_format == "HDF5" and run.r is None and run.u_comp is None
    with h5py.File(folder / "open.h5") as fh:
        assert fh["x"].compression == "gzip" and fh["x"].compression_opts == 9 and fh["x"].shuffle


def test_same_input_gives_byte_identical_files(tmp_path):
    runs = [(entry_for("rigid", "a.h5"), _reference(2)), (entry_for("step", "b.csv"), run_columns("step"))]
    manifest = {"name": "same", "encoder_resolution": ENCODER_MM}
    one = write_campaign(tmp_path / "one", manifest, runs)
    two = write_campaign(tmp_path / "two", manifest, runs)
    for name in ("campaign.toml", "a.h5", "b.csv"):
        assert (one / name).read_bytes() == (two / name).read_bytes(), name


def test_every_kind_loads_from_the_factory(tmp_path):
    campaign = make_campaign(tmp_path / "all", RUN_KINDS)
    loaded = load_campaign(campaign)
    assert [r.kind for r in loaded.runs] == list(RUN_KINDS)
    assert loaded.runs_of("step")[0].controller == ControllerSpec("p", kp=0.02)
    assert loaded.runs_of("step")[0].compensation is True
    assert loaded.runs_of("ripple")[0].speed == 4.0 and loaded.runs_of("ripple")[0].load == "none"
    assert loaded.warnings == ()


def test_load_accepts_the_toml_path_itself(tmp_path):
    folder = make_campaign(tmp_path / "c")
    assert load_campaign(folder / "campaign.toml").root == folder.resolve()


def test_50000_row_csv_loads(tmp_path):
    columns = run_columns("tracking", n=50_000)
    folder = write_csv_run(tmp_path / "big", "big.csv", csv_lines(columns), kind="tracking")
    run = load_campaign(folder).runs[0]
    assert run.n_samples == 50_000
    assert run.sample_time == pytest.approx(1e-3, rel=1e-9)


# --- other tools' files ------------------------------------------------------------------


def test_hdf5_under_a_group_with_column_vectors_and_integer_counts(tmp_path):
    ref = _reference(4)
    counts = np.round(ref["x"] / ENCODER_MM).astype(np.int64)
    with h5py.File(tmp_path / "log.hdf5", "w") as fh:
        grp = fh.create_group("axis/X")
        grp["time"] = ref["t"].reshape(-1, 1)
        grp["cmd"] = ref["u"].reshape(1, -1)
        grp["enc"] = counts
        fh["decoy"] = np.zeros(3)
    write_manifest(tmp_path, [{"file": "log.hdf5", "kind": "rigid", "group": "axis/X",
                               "columns": {"t": "time", "u": "cmd", "x": "enc"}, "scale": {"x": ENCODER_MM}}])
    run = load_campaign(tmp_path).runs[0]
    _assert_native(run, {**ref, "x": counts * ENCODER_MM})


def test_mat_v5_with_mapping_and_scale_like_emps(tmp_path):
    ref = _reference(5)
    scipy.io.savemat(tmp_path / "rig.mat", {"tt": ref["t"].reshape(-1, 1), "vir": ref["u"].reshape(-1, 1),
                                            "qm": (ref["x"] / 1000.0).reshape(-1, 1), "gtau": 35.15})
    write_manifest(tmp_path, [{"file": "rig.mat", "kind": "rigid", "columns": {"t": "tt", "u": "vir", "x": "qm"},
                               "scale": {"x": 1000.0}}])
    run = load_campaign(tmp_path).runs[0]
    assert run.source_format == "MATLAB v5"
    _assert_native(run, ref, rtol=1e-15)


def test_mat_v5_struct_field(tmp_path):
    ref = _reference(6)
    scipy.io.savemat(tmp_path / "s.mat", {"log": {"t": ref["t"], "u": ref["u"], "x": ref["x"]}})
    write_manifest(tmp_path, [{"file": "s.mat", "kind": "rigid",
                               "columns": {"t": "log.t", "u": "log.u", "x": "log.x"}}])
    _assert_native(load_campaign(tmp_path).runs[0], ref)


def _write_mat73(path: Path, variables: dict[str, np.ndarray], structs: dict[str, dict] | None = None) -> None:
    """A MATLAB v7.3 file as MATLAB writes it: 512-byte user block with the MAT header,
    arrays stored transposed (an N x 1 MATLAB column is a (1, N) dataset)."""
    with h5py.File(path, "w", userblock_size=512) as fh:
        for name, value in variables.items():
            ds = fh.create_dataset(name, data=np.asarray(value).reshape(-1, 1).T)
            ds.attrs["MATLAB_class"] = np.bytes_("double")
        for sname, fields in (structs or {}).items():
            grp = fh.create_group(sname)
            grp.attrs["MATLAB_class"] = np.bytes_("struct")
            for name, value in fields.items():
                grp.create_dataset(name, data=np.asarray(value).reshape(-1, 1).T)
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Dec  1 10:00:00 2026 HDF5 schema 1.00 ."
    header = text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"
    with open(path, "r+b") as fh:
        fh.write(header.ljust(512, b"\x00"))


def test_mat_v73_hdf5_with_userblock_and_transposed_storage(tmp_path):
    ref = _reference(7)
    _write_mat73(tmp_path / "v73.mat", {"t": ref["t"], "vir": ref["u"]}, structs={"enc": {"pos": ref["x"]}})
    with h5py.File(tmp_path / "v73.mat") as fh:
        assert fh.userblock_size == 512 and fh["vir"].shape == (1, N)
    write_manifest(tmp_path, [{"file": "v73.mat", "kind": "rigid", "columns": {"u": "vir", "x": "enc.pos"}}])
    run = load_campaign(tmp_path).runs[0]
    assert run.source_format == "MATLAB v7.3"
    _assert_native(run, ref)


def _tdms(path: Path, group: str, channels: dict[str, np.ndarray], properties: dict | None = None,
          extra_group: bool = False) -> None:
    from nptdms import ChannelObject, GroupObject, TdmsWriter

    with TdmsWriter(str(path)) as writer:
        objects = [GroupObject(group)]
        objects += [ChannelObject(group, name, data, properties=properties or {}) for name, data in channels.items()]
        if extra_group:
            objects += [GroupObject("other"), ChannelObject("other", "junk", np.zeros(4))]
        writer.write_segment(objects)


def test_tdms_with_a_time_channel_and_a_named_group(tmp_path):
    ref = _reference(8)
    _tdms(tmp_path / "a.tdms", "Axis X", {"Time": ref["t"], "Cmd": ref["u"], "Pos": ref["x"]}, extra_group=True)
    write_manifest(tmp_path, [{"file": "a.tdms", "kind": "rigid", "group": "Axis X",
                               "columns": {"t": "Time", "u": "Cmd", "x": "Pos"}}])
    run = load_campaign(tmp_path).runs[0]
    assert run.source_format == "TDMS"
    _assert_native(run, ref)


def test_tdms_time_from_wf_increment(tmp_path):
    ref = _reference(9)
    _tdms(tmp_path / "w.tdms", "g", {"u": ref["u"], "x": ref["x"]},
          properties={"wf_increment": 0.001, "wf_start_offset": 0.0})
    write_manifest(tmp_path, [{"file": "w.tdms", "kind": "rigid"}])
    run = load_campaign(tmp_path).runs[0]
    np.testing.assert_allclose(run.t, np.arange(N) * 0.001, rtol=0, atol=1e-15)
    _assert_native(run, {**ref, "t": run.t})


def test_tdms_time_from_sample_time(tmp_path):
    ref = _reference(10)
    _tdms(tmp_path / "s.tdms", "g", {"u": ref["u"], "x": ref["x"]})
    write_manifest(tmp_path, [{"file": "s.tdms", "kind": "rigid", "sample_time": 0.001}])
    run = load_campaign(tmp_path).runs[0]
    np.testing.assert_allclose(run.t, np.arange(N) * 0.001, rtol=0, atol=1e-15)
    assert run.sample_time == pytest.approx(1e-3, rel=1e-12)


def test_parquet_with_mapping_and_scale_of_time(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    ref = _reference(11)
    table = pa.table({"time_ms": ref["t"] * 1000.0, "u": ref["u"], "x": ref["x"], "note": ["a"] * N})
    pq.write_table(table, tmp_path / "p.parquet")
    write_manifest(tmp_path, [{"file": "p.parquet", "kind": "rigid", "columns": {"t": "time_ms"},
                               "scale": {"t": 0.001}}])
    run = load_campaign(tmp_path).runs[0]
    assert run.source_format == "Parquet"
    _assert_native(run, ref, rtol=1e-15)


def test_csv_other_columns_spaces_and_bom_are_fine(tmp_path):
    ref = _reference(12)
    lines = ["\ufeffstamp, t , u ,x,comment"] + [f"s{i}, {t:.10g} ,{u:.10g},{x:.10g},ok"
                                                 for i, (t, u, x) in enumerate(zip(ref["t"], ref["u"], ref["x"]))]
    folder = write_csv_run(tmp_path, "r.csv", lines + [",,,,", ""], final_newline=True)
    run = load_campaign(folder).runs[0]
    assert run.n_samples == N
    np.testing.assert_allclose(run.x, ref["x"], rtol=1e-9)


def test_csv_with_crlf_and_quoted_header(tmp_path):
    ref = _reference(13)
    lines = csv_lines(ref)
    lines[0] = '"t","u","x"'
    (tmp_path / "w.csv").write_bytes(("\r\n".join(lines) + "\r\n").encode())
    write_manifest(tmp_path, [entry_for("rigid", "w.csv")])
    run = load_campaign(tmp_path).runs[0]
    np.testing.assert_allclose(run.u, ref["u"], rtol=1e-9)


def test_emps_benchmark_file_reads_with_mapping(tmp_path):
    from conftest import EMPS_DIR

    source = EMPS_DIR / "DATA_EMPS.mat"
    shutil.copyfile(source, tmp_path / "DATA_EMPS.mat")
    write_manifest(tmp_path, [{"file": "DATA_EMPS.mat", "kind": "rigid",
                               "columns": {"t": "t", "u": "vir", "x": "qm", "r": "qg"},
                               "scale": {"x": 1000.0, "r": 1000.0},
                               "controller": {"type": "pv", "kp": 160.18, "kv": 0.24345}}], name="emps")
    campaign = load_campaign(tmp_path)
    run = campaign.runs[0]
    # PROVENANCE.md: 24841 samples at 1 kHz, qm -2.2e-5 ... 0.246378 m, vir -4.3257 ... 4.1385 V.
    assert run.n_samples == 24841
    assert run.sample_time == pytest.approx(1e-3, rel=1e-4)
    assert run.x.min() == pytest.approx(-0.022, abs=5e-4) and run.x.max() == pytest.approx(246.378, abs=5e-3)
    assert run.u.min() == pytest.approx(-4.3257, abs=1e-4) and run.u.max() == pytest.approx(4.1385, abs=1e-4)
    assert run.controller == ControllerSpec("pv", kp=160.18, kv=0.24345)
    assert campaign.warnings == ()


# --- controllers -------------------------------------------------------------------------


@pytest.mark.parametrize("controller, expected", [
    ({"type": "p", "kp": 2.0}, ControllerSpec("p", kp=2.0)),
    ({"type": "pi", "kp": 2.0, "ki": 3}, ControllerSpec("pi", kp=2.0, ki=3.0)),
    ({"type": "pd", "kp": 2.0, "kd": 0.5}, ControllerSpec("pd", kp=2.0, kd=0.5)),
    ({"type": "pid", "kp": 2.0, "ki": 1.0, "kd": 0.5}, ControllerSpec("pid", kp=2.0, ki=1.0, kd=0.5)),
    ({"type": "pv", "kp": 160.18, "kv": 0.24345}, ControllerSpec("pv", kp=160.18, kv=0.24345)),
])
def test_controller_types(tmp_path, controller, expected):
    runs = [(entry_for("step", "s.csv", controller=controller), run_columns("step"))]
    assert load_campaign(write_campaign(tmp_path / "c", {"name": "c"}, runs)).runs[0].controller == expected


def test_writer_accepts_a_controller_spec(tmp_path):
    spec = ControllerSpec("pd", kp=10.0, kd=0.1)
    runs = [(entry_for("step", "s.csv", controller=spec), run_columns("step"))]
    folder = write_campaign(tmp_path / "c", {"name": "c"}, runs)
    assert 'controller = { type = "pd", kp = 10.0, kd = 0.1 }' in (folder / "campaign.toml").read_text()
    assert load_campaign(folder).runs[0].controller == spec


# --- the TOML emitter --------------------------------------------------------------------


def test_toml_emitter_layout():
    doc = {"name": "x", "resolution": 2e-05, "n": 3, "ok": True,
           "runs": [{"file": "a.csv", "kind": "step", "controller": {"type": "p", "kp": 0.02}}]}
    assert dumps_toml(doc) == ('name = "x"\nresolution = 2e-05\nn = 3\nok = true\n\n[[runs]]\n'
                               'file = "a.csv"\nkind = "step"\ncontroller = { type = "p", kp = 0.02 }\n')
    assert tomllib.loads(dumps_toml(doc)) == doc


_scalars = (st.text() | st.integers(min_value=-2**63, max_value=2**63 - 1) | st.booleans()
            | st.floats(allow_nan=False))
_keys = st.text(max_size=8)
_values = st.recursive(_scalars | st.lists(_scalars, max_size=4),
                       lambda inner: st.dictionaries(_keys, inner, max_size=4), max_leaves=12)
_documents = st.dictionaries(
    _keys, _values | st.lists(st.dictionaries(_keys, _values, max_size=4), min_size=1, max_size=3), max_size=6)


@settings(max_examples=200, deadline=None)
@given(_documents)
def test_toml_emitter_round_trips_through_tomllib(document):
    assert tomllib.loads(dumps_toml(document)) == document


def test_toml_emitter_writes_nan_and_inf():
    back = tomllib.loads(dumps_toml({"a": math.inf, "b": -math.inf, "c": math.nan}))
    assert back["a"] == math.inf and back["b"] == -math.inf and math.isnan(back["c"])


# --- writing atomically ------------------------------------------------------------------


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_writer_replaces_a_campaign_folder_and_leaves_no_temp(tmp_path):
    target = make_campaign(tmp_path / "c", ("rigid",))
    (target / "old_extra.txt").write_text("x")
    write_campaign(target, {"name": "second"}, [(entry_for("step", "s.csv"), run_columns("step"))])
    assert sorted(p.name for p in target.iterdir()) == ["campaign.toml", "s.csv"]
    assert load_campaign(target).name == "second"
    assert _leftovers(tmp_path) == []


def test_writer_fills_an_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    write_campaign(tmp_path / "empty", {"name": "e"}, [(entry_for("rigid", "r.csv"), _reference())])
    assert load_campaign(tmp_path / "empty").runs[0].n_samples == N


def test_writer_refuses_to_replace_another_folder(tmp_path):
    other = tmp_path / "docs"
    other.mkdir()
    (other / "thesis.tex").write_text("keep me")
    with pytest.raises(CampaignError, match="not a campaign folder"):
        write_campaign(other, {"name": "e"}, [(entry_for("rigid", "r.csv"), _reference())])
    assert (other / "thesis.tex").read_text() == "keep me" and _leftovers(tmp_path) == []


def test_writer_checks_what_it_wrote_and_keeps_the_old_folder_on_failure(tmp_path):
    target = make_campaign(tmp_path / "c", ("rigid",))
    before = (target / "campaign.toml").read_bytes()
    short = run_columns("rigid", n=100)
    with pytest.raises(CampaignError, match=r"r\.csv: 100 samples over 0\.1 s \(at 1 ms\); a 'rigid' run needs at least 0\.5 s"):
        write_campaign(target, {"name": "bad"}, [(entry_for("rigid", "r.csv"), short)])
    assert (target / "campaign.toml").read_bytes() == before and _leftovers(tmp_path) == []


@pytest.mark.parametrize("manifest, runs, message", [
    ({"name": "x", "runs": []}, [({"file": "a.csv", "kind": "rigid"}, {"t": [0.0]})], "must not hold 'runs'"),
    ({"name": "x"}, [], "at least one run"),
    ({"name": "x"}, [({"kind": "rigid"}, {"t": [0.0]})], "needs 'file'"),
    ({"name": "x"}, [({"file": "../a.csv", "kind": "rigid"}, {"t": [0.0]})], "uses '..'"),
    ({"name": "x"}, [({"file": "a.mat", "kind": "rigid"}, {"t": [0.0]})], "cannot write '.mat'"),
    ({"name": "x"}, [({"file": "a.csv", "kind": "rigid"}, {"t": [0.0, 1.0], "u": [1.0]})], "same, non-zero length"),
    ({"name": "x"}, [({"file": "a.csv", "kind": "rigid"}, {"t,u": [0.0]})], "may not contain"),
    ({"name": "x"}, [({"file": "a.csv", "kind": "rigid"}, {"t": [[0.0]]})], "1-D numeric"),
    ({"name": {1, 2}}, [({"file": "a.csv", "kind": "rigid"}, {"t": [0.0]})], "cannot write set"),
    ({"name": "x"}, [({"file": "a.csv", "kind": "rigid"}, {"t": [0.0]}),
                     ({"file": "a.csv", "kind": "step"}, {"t": [0.0]})], "same file: a.csv"),
])
def test_writer_rejects_bad_input_before_writing(tmp_path, manifest, runs, message):
    with pytest.raises(CampaignError, match=message):
        write_campaign(tmp_path / "out", manifest, runs)
    assert not (tmp_path / "out").exists() and _leftovers(tmp_path) == []
