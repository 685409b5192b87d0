"""The hostile corpus of issue 15, input side: every case is generated here from code (no shipped files).

Each case builds a small campaign, config or params.json that is wrong in one way and runs
`mill-ident fit` or `validate` in-process (click's CliRunner) with ``--out`` pointing at a
folder that already holds an earlier result. Every case must end with exit 2, exactly one
stderr line, starting ``error:`` and naming the file (and key, row or column), no
traceback, and the output folder byte-for-byte as it was.

Classes: data files (CSV, HDF5, Parquet, MATLAB, TDMS), manifests, configs, params.json,
resource bombs (declared sizes, chunk counts, grids, harmonic orders). CLI paths and
signals are H3's (tests of the output side).
"""

from __future__ import annotations

import hashlib
import json
import re
import os
from pathlib import Path
from typing import Callable

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import csv_lines, make_campaign, run_columns
from mill_ident.campaign import dumps_toml
from mill_ident.cli import main
from mill_ident.limits import ENV_MAX_INPUT_BYTES

REPO = Path(__file__).resolve().parents[1]
GOLDEN_PARAMS = REPO / "tests" / "golden" / "thesis-x" / "params.json"


# --- building blocks ----------------------------------------------------------------------


def _tree(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` by relative path (empty folders count as names)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        out[rel] = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "<dir>"
    return out


def _old_result(folder: Path) -> Path:
    """An earlier result folder: what a failing command must leave untouched."""
    folder.mkdir(parents=True)
    (folder / "params.json").write_text(GOLDEN_PARAMS.read_text(encoding="utf-8"), encoding="utf-8")
    (folder / "fit.h5").write_bytes(b"\x89HDF old artifacts")
    (folder / "validate.json").write_text('{"old": true}\n', encoding="utf-8")
    return folder


def _campaign(tmp: Path, kind: str = "rigid") -> Path:
    return make_campaign(tmp / "camp", [kind])


def _manifest(folder: Path) -> dict:
    import tomllib

    return tomllib.loads((folder / "campaign.toml").read_text(encoding="utf-8"))


def _write_manifest(folder: Path, document: dict) -> None:
    (folder / "campaign.toml").write_text(dumps_toml(document), encoding="utf-8")


def _edit_run(folder: Path, **changes) -> Path:
    document = _manifest(folder)
    document["runs"][0].update(changes)
    _write_manifest(folder, document)
    return folder


def _swap_file(folder: Path, name: str) -> Path:
    """Point the first run at ``name`` (same kind), returning the new file's path."""
    _edit_run(folder, file=name)
    return folder / name


def _columns(kind: str = "rigid") -> dict[str, np.ndarray]:
    return run_columns(kind)


def _fit(tmp: Path, campaign: Path, *extra: str) -> list[str]:
    return ["fit", str(campaign), "--out", str(tmp / "out"), "--quiet", "--no-intervals", *extra]


# --- data files -----------------------------------------------------------------------------


def data_symlink_loop(tmp):
    c = _campaign(tmp)
    (c / "rigid_0.csv").unlink()
    os.symlink("rigid_0.csv", c / "rigid_0.csv")
    return _fit(tmp, c), "rigid_0.csv"


def data_symlink_out_of_campaign(tmp):
    c = _campaign(tmp)
    outside = tmp / "outside.csv"
    (c / "rigid_0.csv").rename(outside)
    os.symlink(outside, c / "rigid_0.csv")
    return _fit(tmp, c), "rigid_0.csv"


def data_run_file_is_a_folder(tmp):
    c = _campaign(tmp)
    (c / "rigid_0.csv").unlink()
    (c / "rigid_0.csv").mkdir()
    return _fit(tmp, c), "rigid_0.csv"


def _parquet(tmp, arrays, names):
    import pyarrow as pa
    import pyarrow.parquet as pq

    c = _campaign(tmp)
    path = _swap_file(c, "run.parquet")
    pq.write_table(pa.table([pa.array(a) for a in arrays], names=names), path)
    return c


def data_parquet_duplicate_x(tmp):
    cols = _columns()
    c = _parquet(tmp, [cols["t"], cols["u"], cols["x"], cols["x"] + 1.0], ["t", "u", "x", "x"])
    return _fit(tmp, c), "run.parquet"


def data_parquet_uint64_time_beyond_2_53(tmp):
    cols = _columns()
    t = np.arange(cols["t"].size, dtype=np.uint64) + np.uint64(2 ** 53 + 1)
    c = _parquet(tmp, [t, cols["u"], cols["x"]], ["t", "u", "x"])
    return _fit(tmp, c), "run.parquet"


def data_parquet_text_column(tmp):
    cols = _columns()
    c = _parquet(tmp, [cols["t"], [f"{v}" for v in cols["u"]], cols["x"]], ["t", "u", "x"])
    return _fit(tmp, c), "run.parquet"


def data_parquet_garbage(tmp):
    c = _campaign(tmp)
    _swap_file(c, "run.parquet").write_bytes(b"PAR1" + os.urandom(2000))
    return _fit(tmp, c), "run.parquet"


def _hdf5(tmp, build: Callable[[h5py.File, dict, Path], None], name="run.h5"):
    c = _campaign(tmp)
    path = _swap_file(c, name)
    with h5py.File(path, "w") as fh:
        build(fh, _columns(), c)
    return c


def data_hdf5_bomb_3e8_chunks(tmp):
    def build(fh, cols, c):
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh.create_dataset("x", shape=(300_000_000,), chunks=(1,), compression="gzip", dtype="f8")
    c = _hdf5(tmp, build)
    assert (c / "run.h5").stat().st_size < 20_000  # a small file that declares 2.2 GiB
    return _fit(tmp, c), "run.h5"


def data_hdf5_too_many_chunks(tmp):
    def build(fh, cols, c):
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh.create_dataset("x", shape=(3_000_000,), chunks=(1,), dtype="f8")
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def data_hdf5_external_link(tmp):
    def build(fh, cols, c):
        with h5py.File(tmp / "outside.h5", "w") as other:
            other["x"] = cols["x"]
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh["x"] = h5py.ExternalLink(str(tmp / "outside.h5"), "/x")
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def data_hdf5_soft_link_to_external_link(tmp):
    def build(fh, cols, c):
        with h5py.File(tmp / "outside.h5", "w") as other:
            other["x"] = cols["x"]
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh["elsewhere"] = h5py.ExternalLink(str(tmp / "outside.h5"), "/x")
        fh["x"] = h5py.SoftLink("/elsewhere")
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def data_hdf5_group_is_external_link(tmp):
    def build(fh, cols, c):
        with h5py.File(tmp / "outside.h5", "w") as other:
            for k, v in cols.items():
                other[f"g/{k}"] = v
        fh["data"] = h5py.ExternalLink(str(tmp / "outside.h5"), "/g")
    c = _hdf5(tmp, build)
    _edit_run(c, group="data")
    return _fit(tmp, c), "run.h5"


def data_hdf5_external_raw_storage(tmp):
    def build(fh, cols, c):
        fh["t"], fh["u"] = cols["t"], cols["u"]
        ds = fh.create_dataset("x", shape=cols["x"].shape, dtype="f8",
                               external=[(str(tmp / "raw.bin"), 0, h5py.h5f.UNLIMITED)])
        ds[...] = cols["x"]
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def data_hdf5_virtual_dataset(tmp):
    def build(fh, cols, c):
        with h5py.File(tmp / "source.h5", "w") as other:
            other["x"] = cols["x"]
        layout = h5py.VirtualLayout(shape=cols["x"].shape, dtype="f8")
        layout[:] = h5py.VirtualSource(str(tmp / "source.h5"), "x", shape=cols["x"].shape)
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh.create_virtual_dataset("x", layout)
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def data_hdf5_int64_beyond_2_53(tmp):
    def build(fh, cols, c):
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh["x"] = np.arange(cols["x"].size, dtype=np.int64) + np.int64(2 ** 60)
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def data_hdf5_garbage(tmp):
    c = _campaign(tmp)
    _swap_file(c, "run.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(3000))
    return _fit(tmp, c), "run.h5"


def data_hdf5_truncated(tmp):
    def build(fh, cols, c):
        for k, v in cols.items():
            fh[k] = v
    c = _hdf5(tmp, build)
    data = (c / "run.h5").read_bytes()
    (c / "run.h5").write_bytes(data[: len(data) // 2])
    return _fit(tmp, c), "run.h5"


def data_hdf5_matrix_column(tmp):
    def build(fh, cols, c):
        fh["t"], fh["u"] = cols["t"], cols["u"]
        fh["x"] = np.column_stack([cols["x"]] * 3)
    return _fit(tmp, _hdf5(tmp, build)), "run.h5"


def _csv(tmp, columns: dict) -> Path:
    c = _campaign(tmp)
    (c / "rigid_0.csv").write_text("\n".join(csv_lines(columns)) + "\n", encoding="utf-8")
    return c


def data_csv_x_near_1e307(tmp):
    cols = _columns()
    cols["x"] = cols["x"] * 1e305 + 1e307
    return _fit(tmp, _csv(tmp, cols)), "rigid_0.csv"


def data_csv_u_megavolts(tmp):
    cols = _columns()
    cols["u"] = cols["u"] * 1e7
    return _fit(tmp, _csv(tmp, cols)), "rigid_0.csv"


def data_csv_time_in_picoseconds(tmp):
    cols = _columns()
    cols["t"] = np.arange(cols["t"].size) * 1e-12
    return _fit(tmp, _csv(tmp, cols)), "rigid_0.csv"


def data_csv_time_nan(tmp):
    cols = _columns()
    cols["t"][40] = np.nan
    return _fit(tmp, _csv(tmp, cols)), "rigid_0.csv"


def data_csv_time_backwards(tmp):
    cols = _columns()
    cols["t"][40] = cols["t"][10]
    return _fit(tmp, _csv(tmp, cols)), "rigid_0.csv"


def data_csv_x_inf(tmp):
    cols = _columns()
    cols["x"][7] = np.inf
    return _fit(tmp, _csv(tmp, cols)), "rigid_0.csv"


def data_csv_not_utf8(tmp):
    c = _campaign(tmp)
    (c / "rigid_0.csv").write_bytes(b"t,u,x\n0,\xff\xfe,1\n")
    return _fit(tmp, c), "rigid_0.csv"


def data_csv_binary_garbage(tmp):
    c = _campaign(tmp)
    (c / "rigid_0.csv").write_bytes(bytes(range(256)) * 20)
    return _fit(tmp, c), "rigid_0.csv"


def data_csv_header_only(tmp):
    c = _campaign(tmp)
    (c / "rigid_0.csv").write_text("t,u,x\n", encoding="utf-8")
    return _fit(tmp, c), "rigid_0.csv"


def data_csv_extra_fields(tmp):
    lines = csv_lines(_columns())
    lines[30] += ",1,2,3"
    c = _campaign(tmp)
    (c / "rigid_0.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return _fit(tmp, c), "rigid_0.csv"


def data_mat_garbage(tmp):
    c = _campaign(tmp)
    _swap_file(c, "run.mat").write_bytes(b"MATLAB 5.0 MAT-file" + os.urandom(400))
    return _fit(tmp, c), "run.mat"


def data_tdms_garbage(tmp):
    c = _campaign(tmp)
    _swap_file(c, "run.tdms").write_bytes(b"TDSm" + os.urandom(400))
    return _fit(tmp, c), "run.tdms"


# --- resource limits by MILL_IDENT_MAX_INPUT_BYTES (each format's declared-size check) -----


def _small_budget(monkeypatch):
    monkeypatch.setenv(ENV_MAX_INPUT_BYTES, "4K")


def limit_csv(tmp, monkeypatch):
    c = _campaign(tmp)
    _small_budget(monkeypatch)
    return _fit(tmp, c), "rigid_0.csv"


def limit_hdf5(tmp, monkeypatch):
    c = make_campaign(tmp / "camp", ["rigid"], ext=".h5")
    _small_budget(monkeypatch)
    return _fit(tmp, c), "rigid_0.h5"


def limit_parquet(tmp, monkeypatch):
    cols = _columns()
    c = _parquet(tmp, [cols["t"], cols["u"], cols["x"]], ["t", "u", "x"])
    _small_budget(monkeypatch)
    return _fit(tmp, c), "run.parquet"


def limit_mat(tmp, monkeypatch):
    import scipy.io

    c = _campaign(tmp)
    scipy.io.savemat(_swap_file(c, "run.mat"), _columns())
    _small_budget(monkeypatch)
    return _fit(tmp, c), "run.mat"


def limit_tdms(tmp, monkeypatch):
    from nptdms import ChannelObject, TdmsWriter

    c = _campaign(tmp)
    with TdmsWriter(str(_swap_file(c, "run.tdms"))) as writer:
        writer.write_segment([ChannelObject("g", k, v) for k, v in _columns().items()])
    _small_budget(monkeypatch)
    return _fit(tmp, c), "run.tdms"


def limit_env_not_a_number(tmp, monkeypatch):
    c = make_campaign(tmp / "camp", ["rigid"], ext=".h5")
    monkeypatch.setenv(ENV_MAX_INPUT_BYTES, "lots")
    return _fit(tmp, c), ENV_MAX_INPUT_BYTES


# --- manifests --------------------------------------------------------------------------------


def _manifest_case(run_kind="rigid", **changes):
    def case(tmp):
        c = _campaign(tmp, run_kind)
        _edit_run(c, **changes)
        return _fit(tmp, c), "campaign.toml"
    return case


def _controller_case(**gains):
    def case(tmp):
        c = _campaign(tmp, "step")
        document = _manifest(c)
        document["runs"][0]["controller"].update(gains)
        _write_manifest(c, document)
        return _fit(tmp, c), "campaign.toml"
    return case


manifest_scale_t_subnormal = _manifest_case(scale={"t": 1e-320})
manifest_scale_x_1e300 = _manifest_case(scale={"x": 1e300})
manifest_scale_u_nan = _manifest_case(scale={"u": float("nan")})
manifest_speed_inf = _manifest_case(speed=float("inf"))
manifest_sample_time_negative = _manifest_case(sample_time=-1.0)
manifest_file_dotdot = _manifest_case(file="../rigid_0.csv")
manifest_file_absolute = _manifest_case(file="/etc/passwd.csv")
manifest_unknown_kind = _manifest_case(kind="rigidd")
manifest_columns_not_a_table = _manifest_case(columns="x")
manifest_kp_1e300 = _controller_case(kp=1e300)
manifest_kp_negative = _controller_case(kp=-0.02)
manifest_kp_zero = _controller_case(kp=0.0)
manifest_kp_text = _controller_case(kp="abc")
manifest_kp_inf = _controller_case(kp=float("inf"))


def manifest_kd_negative(tmp):
    c = _campaign(tmp, "step")
    document = _manifest(c)
    document["runs"][0]["controller"] = {"type": "pd", "kp": 0.02, "kd": -0.5}
    _write_manifest(c, document)
    return _fit(tmp, c), "campaign.toml"


def manifest_encoder_resolution_zero(tmp):
    c = _campaign(tmp)
    document = _manifest(c)
    document["encoder_resolution"] = 0.0
    _write_manifest(c, document)
    return _fit(tmp, c), "campaign.toml"


def manifest_not_utf8(tmp):
    c = _campaign(tmp)
    (c / "campaign.toml").write_bytes(b'name = "\xff\xfe"\n')
    return _fit(tmp, c), "campaign.toml"


def manifest_toml_syntax(tmp):
    c = _campaign(tmp)
    (c / "campaign.toml").write_text('name = "x\n[[runs]]\n', encoding="utf-8")
    return _fit(tmp, c), "campaign.toml"


def manifest_runs_not_tables(tmp):
    c = _campaign(tmp)
    (c / "campaign.toml").write_text('name = "x"\nruns = 5\n', encoding="utf-8")
    return _fit(tmp, c), "campaign.toml"


# --- configs (fit --config) ---------------------------------------------------------------------


def _config_case(text: str | bytes):
    def case(tmp):
        c = _campaign(tmp)
        path = tmp / "fit.toml"
        (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
        return _fit(tmp, c, "--config", str(path)), "fit.toml"
    return case


config_a3_dyn_bounds_text = _config_case('[dynamic]\na3_dyn_bounds = ["a", "b"]\n')
config_period_range_text = _config_case('[ripple]\nperiod_range_mm = "thirty"\n')
config_dynamic_n_particles = _config_case("[dynamic]\nn_particles = 0\n")
config_swarm_n_particles_zero = _config_case("[dynamic.swarm]\nn_particles = 0\n")
config_resample_step_1e_9 = _config_case("[ripple]\nresample_step_mm = 1e-9\n")
config_sigma0_bounds_reversed = _config_case("[dynamic]\nsigma0_bounds = [2000.0, 1.0]\n")
config_sigma0_bounds_inf = _config_case("[dynamic]\nsigma0_bounds = [1.0, inf]\n")
config_sigma1_bounds_nan = _config_case("[dynamic]\nsigma1_bounds = [nan, 5.0]\n")
config_max_order_nan = _config_case("[ripple]\nmax_order = nan\n")
config_max_iter_negative = _config_case("[static.swarm]\nmax_iter = -1\n")
config_max_iter_huge = _config_case("[static.swarm]\nmax_iter = 1000000000\n")
config_max_order_zero = _config_case("[ripple]\nmax_order = 0\n")
config_max_order_huge = _config_case("[ripple]\nmax_order = 10000000\n")
config_zero_padding_huge = _config_case("[ripple]\nzero_padding = 1000000\n")
config_replicates_huge = _config_case("[intervals]\nreplicates = 1000000000\n")
config_seed_negative = _config_case("seed = -1\n")
config_unknown_table = _config_case("[dynamc]\nmembers = 3\n")
config_not_utf8 = _config_case(b"seed = 1 # \xff\xfe\n")
config_toml_syntax = _config_case("[ripple\nmax_order = 3\n")
config_float_huge = _config_case("[static.swarm]\ntol = 1e300\n")


# --- params.json (validate --params) -----------------------------------------------------------


def _params_case(edit: Callable[[dict], object] | None = None, *, text: str | bytes | None = None):
    def case(tmp):
        c = _campaign(tmp)
        path = tmp / "hostile.json"
        if text is not None:
            (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
        else:
            document = json.loads(GOLDEN_PARAMS.read_text(encoding="utf-8"))
            edit(document)
            path.write_text(json.dumps(document), encoding="utf-8")
        return ["validate", str(c), "--params", str(path), "--out", str(tmp / "out")], "hostile.json"
    return case


def _set(section, key, value):
    return lambda d: d[section].__setitem__(key, value)


def _harmonic_order(value):
    return lambda d: d["ripple"]["harmonics"][0].__setitem__("order", value)


params_K_1e308 = _params_case(_set("motor", "K", 1e308))
params_K_negative = _params_case(_set("motor", "K", -342.0))
params_cv_negative = _params_case(_set("motor", "c_v", -0.005))
params_sigma0_negative = _params_case(_set("friction", "sigma0", -120.0))
params_sigma1_negative = _params_case(_set("friction", "sigma1", -0.5))
params_a2_negative = _params_case(_set("friction", "a2", -0.005))
params_a0_1e300 = _params_case(_set("friction", "a0", 1e300))
params_period_zero = _params_case(_set("ripple", "period", 0.0))
params_order_1e7 = _params_case(_harmonic_order(10 ** 7))
params_order_zero = _params_case(_harmonic_order(0))
params_orders_repeat = _params_case(lambda d: d["ripple"]["harmonics"].append(dict(d["ripple"]["harmonics"][0])))
params_2000_harmonics = _params_case(lambda d: d["ripple"].__setitem__(
    "harmonics", [{"order": 1 + k % 900, "a": 0.0, "b": 0.0, "phase": 0.0} for k in range(2000)]))
params_motor_null = _params_case(lambda d: d.__setitem__("motor", None))
params_motor_missing = _params_case(lambda d: d.pop("motor"))
params_K_text = _params_case(_set("motor", "K", "342"))
params_empty_object = _params_case(text="{}")
params_nested_100000 = _params_case(text="[" * 100_000 + "]" * 100_000)
params_nested_object_100 = _params_case(text='{"a":' * 100 + "1" + "}" * 100)
params_order_10_400 = _params_case(text=GOLDEN_PARAMS.read_text(encoding="utf-8").replace(
    '"order": 1,', '"order": 1' + "0" * 400 + ",", 1))
params_integer_5000_digits = _params_case(text=GOLDEN_PARAMS.read_text(encoding="utf-8").replace(
    '"order": 1,', '"order": 1' + "0" * 5000 + ",", 1))
params_K_nan_literal = _params_case(text=re.sub(r'"K": [-+0-9.eE]+', '"K": NaN', GOLDEN_PARAMS.read_text(encoding="utf-8"),
                                                 count=1))
params_not_utf8 = _params_case(text=b'{"schema": "\xff"}')
params_not_json = _params_case(text="schema = params\n")


# --- a result folder read back (report) and a truth file (simulate --truth) --------------------


def _report_case(edit: Callable[[dict], object] | None = None, *, text: str | None = None):
    def case(tmp):
        folder = _old_result(tmp / "out")
        if text is not None:
            (folder / "params.json").write_text(text, encoding="utf-8")
        else:
            document = json.loads(GOLDEN_PARAMS.read_text(encoding="utf-8"))
            edit(document)
            (folder / "params.json").write_text(json.dumps(document), encoding="utf-8")
        return ["report", str(folder), "--html", str(folder / "report.html")], "params.json"
    return case


report_K_1e308 = _report_case(_set("motor", "K", 1e308))
report_order_1e7 = _report_case(_harmonic_order(10 ** 7))
report_nested_100000 = _report_case(text="[" * 100_000 + "]" * 100_000)
report_seed_negative = _report_case(lambda d: d["provenance"].__setitem__("seed", -1))
report_nit_negative = _report_case(lambda d: d["stages"]["rigid"].__setitem__("nit", -5))
report_samples_negative = _report_case(lambda d: d["campaign_summary"][0].__setitem__("samples", -1))
report_uncertainty_order_huge = _report_case(
    lambda d: d["uncertainty"]["ripple"]["harmonics"][0].__setitem__("order", 10 ** 9))


def _truth_case(edit: Callable[[dict], object]):
    def case(tmp):
        path = tmp / "truth.json"
        document = json.loads(GOLDEN_PARAMS.read_text(encoding="utf-8"))
        edit(document)
        path.write_text(json.dumps(document), encoding="utf-8")
        return ["simulate", "--truth", str(path), "--out", str(tmp / "out")], "truth.json"
    return case


truth_K_1e308 = _truth_case(_set("motor", "K", 1e308))
truth_sigma0_negative = _truth_case(_set("friction", "sigma0", -1.0))
truth_order_10_7 = _truth_case(_harmonic_order(10 ** 7))


# --- resource bombs inside a stage --------------------------------------------------------------


def bomb_ripple_grid(tmp):
    """resample_step_mm at its floor (10 nm) over 2 km of travel: 2e8 bins, refused before allocating."""
    c = make_campaign(tmp / "camp", ["ripple"])
    _edit_run(c, scale={"x": 1000.0}, speed=4000.0)
    path = tmp / "fit.toml"
    path.write_text("[ripple]\nresample_step_mm = 1e-5\n", encoding="utf-8")
    return _fit(tmp, c, "--config", str(path)), "ripple_0.csv"


CASES = {name: case for name, case in globals().items()
         if name.split("_")[0] in ("data", "limit", "manifest", "config", "params", "report", "truth", "bomb")
         and callable(case)}


def test_the_corpus_has_at_least_60_cases():
    assert len(CASES) >= 60, len(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_input_is_one_error_line_exit_2_and_touches_nothing(name, tmp_path, monkeypatch):
    case = CASES[name]
    args, named = case(tmp_path, monkeypatch) if name.startswith("limit") else case(tmp_path)
    out = tmp_path / "out"
    if not out.exists():  # a report case brings its own result folder
        _old_result(out)
    before = _tree(out)
    result = CliRunner().invoke(main, args)
    stderr = result.stderr
    assert result.exit_code == 2, (result.exit_code, stderr, result.exception)
    assert "Traceback" not in stderr and "Traceback" not in result.output
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert named in lines[0], (named, lines[0])
    assert _tree(out) == before, "the output folder changed"


# --- the limits themselves ---------------------------------------------------------------------


def test_the_input_budget_follows_the_environment_or_the_available_memory(monkeypatch):
    from mill_ident.limits import MAX_DEFAULT_INPUT_BYTES, MIN_INPUT_BYTES, max_input_bytes

    monkeypatch.delenv(ENV_MAX_INPUT_BYTES, raising=False)
    assert MIN_INPUT_BYTES <= max_input_bytes() <= MAX_DEFAULT_INPUT_BYTES
    for text, expected in (("268435456", 268435456), ("256M", 256 * 1024 ** 2), ("1.5G", 3 * 1024 ** 3 // 2),
                           ("4KiB", 4096)):
        monkeypatch.setenv(ENV_MAX_INPUT_BYTES, text)
        assert max_input_bytes() == expected, text


def test_a_fit_h5_bomb_is_refused_before_it_is_read(tmp_path):
    from mill_ident.errors import StageError
    from mill_ident.schema.artifacts import ArtifactFile, read_all

    path = tmp_path / "fit.h5"
    with h5py.File(path, "w") as fh:
        fh.attrs["schema"] = "mill-ident/fit-artifacts/1"
        fh.create_dataset("ripple/0/x_mm", shape=(300_000_000,), chunks=(1,), compression="gzip", dtype="f8")
    with pytest.raises(StageError, match=r"fit\.h5: dataset 'ripple/0/x_mm' of shape \(300000000,\) declares 2\.24 GiB"):
        ArtifactFile(path).get("ripple/0/x_mm")
    with pytest.raises(StageError, match="declares 2.24 GiB"):
        read_all(path, "mill-ident/fit-artifacts/1")


_MEASURED = """
import resource, sys
from mill_ident.cli import main
try:
    main(sys.argv[1:])
finally:
    sys.stderr.write(f"\\nmaxrss_kib={resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}\\n")
"""


@pytest.mark.parametrize("budget", [None, "100G"])
def test_the_hdf5_bomb_in_a_real_process_stays_small_and_fast(tmp_path, budget):
    """The 3e8-chunk file (9.5 GB of RSS before issue 15) in its own process: refused in seconds, in little
    memory, by the declared size or, with a budget of 100 GiB, by the chunk count."""
    import subprocess
    import sys

    args, named = data_hdf5_bomb_3e8_chunks(tmp_path)
    out = _old_result(tmp_path / "out")
    before = _tree(out)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop(ENV_MAX_INPUT_BYTES, None)
    if budget:
        env[ENV_MAX_INPUT_BYTES] = budget
    # timeout: a guard against the hang the declared size used to cause, not a speed measurement
    proc = subprocess.run([sys.executable, "-c", _MEASURED, *args], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=120)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(lines) == 2 and lines[0].startswith("error: run.h5") and named in lines[0], lines
    assert ("chunks" if budget else "2.24 GiB") in lines[0]
    rss_mib = int(lines[1].split("=")[1]) / 1024
    # Refused before any chunk is read: about 50 MiB with numba's cache warm. A cold cache (a fresh
    # clone, or kernels just edited) compiles in this process and peaks near 750 MiB; the bound is
    # the 2 GB less a margin, far below the 9.5 GB the file used to cost.
    assert rss_mib < 1536, rss_mib
    assert _tree(out) == before
