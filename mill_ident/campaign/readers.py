"""One reader per run-file format (campaign-format.md "Files from other tools").

Each reader returns a `RawTable`: the requested columns as float64 vectors, the names
the file holds (for "missing column" messages) and how to name a sample's place in the
file. Any exception of the underlying library becomes a `CampaignError` naming the file
and the format; the heavy libraries are imported only when a file of theirs is read.

Before any data are read, the sizes the file declares (HDF5 dataset shapes and chunk
counts, Parquet row counts, MATLAB variable shapes, TDMS channel lengths, CSV file size)
are compared with `mill_ident.limits.max_input_bytes` (issue 15: a 1.9 KB HDF5 file may
declare 3e8 chunks). An HDF5 run may not reach outside its file: external links, external
raw-data storage and virtual datasets are refused, so the run file's sha256 covers every
byte read. Integers beyond 2^53 (not exactly representable as float64) are refused.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ..errors import CampaignError, MillIdentError
from ..limits import MAX_HDF5_CHUNKS, ResourceLimitError, check_declared_bytes
from ..units import RUN_FILE_FORMATS
from .checks import fail, sample_label
from .raw_table import RawTable
from .text_signals import read_text_table

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
#: MATLAB v7.3 files are HDF5 behind a 512-byte user block holding the MAT header.
MAT73_USERBLOCK = 512
#: Largest integer a float64 holds exactly; integer columns beyond it are refused.
FLOAT64_EXACT_INT = 2 ** 53


def _nonnumeric(file: str, display: str, detail: str) -> CampaignError:
    return fail(f"expected numbers, {detail}", file=file, column=display)


def as_vector(value: Any, *, file: str, display: str) -> np.ndarray:
    """An array from a binary format as a float64 vector (N, (N,1) and (1,N) accepted)."""
    array = np.asarray(value)
    if array.dtype.kind == "M":  # timestamps (TDMS, Parquet): seconds from the first one
        array = array.reshape(-1)
        return np.ascontiguousarray((array - array[0]) / np.timedelta64(1, "s"), dtype=np.float64)
    if array.dtype.kind not in "iuf":
        what = {"S": "text", "U": "text", "O": "objects (text?)", "b": "true/false values",
                "c": "complex numbers", "V": "compound records"}.get(array.dtype.kind, "data")
        raise _nonnumeric(file, display, f"got {what} (dtype {array.dtype})")
    if array.ndim == 0:
        raise fail("is a single number: expected one value per sample", file=file, column=display)
    squeezed = np.squeeze(array)
    if squeezed.ndim != 1:
        raise fail(f"has shape {array.shape}: expected a vector (one value per sample)",
                   file=file, column=display)
    check_exact_integers(squeezed, file=file, display=display)
    return np.ascontiguousarray(squeezed, dtype=np.float64)


def check_exact_integers(values: np.ndarray, *, file: str, display: str) -> None:
    """Integer data must be within +-2^53, where float64 holds every integer exactly."""
    if values.dtype.kind not in "iu" or values.size == 0 or values.dtype.itemsize < 8:
        return
    beyond = np.flatnonzero((values > FLOAT64_EXACT_INT) | ((values < -FLOAT64_EXACT_INT)
                                                            if values.dtype.kind == "i" else False))
    if beyond.size:
        i = int(beyond[0])
        raise fail(f"integer {int(values[i])} is beyond 2^53 and cannot be represented exactly as a "
                   f"float64 (at {sample_label(i)}); store the column as float64 or offset it",
                   file=file, column=display)


def _declared(file: str, what: str, n_values: float) -> None:
    """`check_declared_bytes` for ``n_values`` values, as a CampaignError naming the file."""
    try:
        check_declared_bytes(8.0 * n_values, file=file, what=what)
    except ResourceLimitError as exc:
        raise fail(str(exc).removeprefix(f"{file}: "), file=file) from None
    except MillIdentError as exc:  # the limit itself is unusable (MILL_IDENT_MAX_INPUT_BYTES)
        raise fail(str(exc), file=file) from None


# --- CSV ---------------------------------------------------------------------------------


def _csv_lines(path: Path) -> list[str]:
    with open(path, encoding="utf-8-sig", newline="") as fh:
        return fh.read().splitlines()


def _fields(line: str) -> list[str]:
    return next(csv.reader([line]), [])


def _read_csv(path: Path, file: str, wanted: Mapping[str, str], group: str | None) -> RawTable:
    """Header row, then one row per sample, ',' separated, '.' decimal point (pandas C engine)."""
    import pandas as pd

    size = path.stat().st_size
    if size == 0:
        raise fail("empty file: expected a header row (t,u,x,...) and one row per sample", file=file)
    _declared(file, "the CSV text", size / 8.0)
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            header_line = fh.readline()
    except UnicodeDecodeError as exc:
        raise fail(f"not UTF-8 text, cannot read as CSV ({exc})", file=file) from None
    names = [h.strip() for h in _fields(header_line.rstrip("\r\n"))]
    if not any(names):
        raise fail("line 1 is empty: expected a header row (t,u,x,...)", file=file, where="line 1", row=1)
    for name in wanted:
        if names.count(name) > 1:
            raise fail(f"the header names column '{name}' {names.count(name)} times", file=file,
                       where="line 1", row=1)
    unique: list[str] = []
    for k, name in enumerate(names):
        unique.append(name if name and name not in unique else f"{name}#{k + 1}")
    try:
        frame = pd.read_csv(path, encoding="utf-8-sig", header=0, names=unique, index_col=False,
                            skip_blank_lines=False, engine="c", skipinitialspace=True)
    except pd.errors.ParserError as exc:
        lines = _csv_lines(path)
        for number, line in enumerate(lines[1:], start=2):
            if len(_fields(line)) > len(names):
                raise fail(f"{len(_fields(line))} fields, but the header (line 1) has {len(names)}",
                           file=file, where=f"line {number}", row=number) from None
        raise fail(f"cannot read as CSV ({exc})", file=file) from None
    except UnicodeDecodeError as exc:
        raise fail(f"not UTF-8 text, cannot read as CSV ({exc})", file=file) from None
    except Exception as exc:  # noqa: BLE001 - any parser failure is a bad file
        raise fail(f"cannot read as CSV ({type(exc).__name__}: {exc})", file=file) from None

    # Rows that are empty in every column at the very end (blank lines, ",,,," from
    # spreadsheets) are not samples; anywhere else they are reported below.
    empty_rows = frame.isna().all(axis=1).to_numpy()
    n_rows = len(frame)
    while n_rows and empty_rows[n_rows - 1]:
        n_rows -= 1
    frame = frame.iloc[:n_rows]
    if n_rows == 0:
        raise fail("no data rows: the file holds a header only", file=file)

    def row_label(i: int) -> str:
        return f"line {i + 2}"

    columns: dict[str, np.ndarray] = {}
    for name, display in wanted.items():
        if name not in names:
            continue
        series = frame[unique[names.index(name)]]
        if series.dtype == bool or not pd.api.types.is_numeric_dtype(series.dtype):
            coerced = pd.to_numeric(series, errors="coerce")
            bad = np.flatnonzero((coerced.isna() & series.notna()).to_numpy())
            if bad.size == 0:  # e.g. a whole column of true/false
                bad = np.array([0])
            i = int(bad[0])
            raise fail(f"expected a number, got '{str(series.iloc[i]).strip()}'", file=file,
                       where=row_label(i), column=display, row=i + 2)
        columns[name] = np.ascontiguousarray(series.to_numpy(dtype=np.float64, na_value=np.nan))

    def explain(i: int, name: str) -> str:
        lines = _csv_lines(path)
        line = lines[i + 1] if i + 1 < len(lines) else ""
        cells = _fields(line)
        position = names.index(name)
        if len(cells) < len(names):
            truncated = " (truncated last row: was the file cut off while writing?)" if i == n_rows - 1 else ""
            return f"the line has {len(cells)} of the header's {len(names)} fields{truncated}"
        cell = cells[position].strip()
        if not cell:
            return "empty cell: expected a number"
        return f"'{cell}' is not a finite number"

    hint = ""
    if len(names) == 1 and any(sep in header_line for sep in ";\t"):
        hint = " (the header has one column: is the file ';' or tab separated? CSV runs use ',')"
    return RawTable(format="CSV", columns=columns, found=tuple(names), row_label=row_label,
                    row_number=lambda i: i + 2, explain_nonfinite=explain, missing_hint=hint)


# --- HDF5 and MATLAB v7.3 ----------------------------------------------------------------


def _hdf5_link_problem(fh: Any, path: str) -> str | None:
    """Why the object at ``path`` (inside an open HDF5 file) must not be read, or None.

    Each component of the path is looked at without following it: an external link (data
    outside the campaign's file, outside its sha256) is refused; a soft link is followed
    (it stays in the file) and its target checked the same way, at most 32 deep.
    """
    import h5py

    parts = [p for p in path.split("/") if p]
    current = ""
    depth = 0
    i = 0
    while i < len(parts):
        candidate = f"{current}/{parts[i]}"
        link = fh.get(candidate, getlink=True)
        if link is None:
            return None  # absent: the caller reports a missing column
        if isinstance(link, h5py.ExternalLink):
            return (f"'{candidate.lstrip('/')}' is an HDF5 external link to '{link.path}' in file "
                    f"'{link.filename}': a run's data must be inside its own file (the campaign's sha256 covers "
                    f"only that file)")
        if isinstance(link, h5py.SoftLink):
            depth += 1
            if depth > 32:
                return f"'{path}' goes through more than 32 soft links (a loop?)"
            target = link.path if link.path.startswith("/") else f"{current}/{link.path}"
            parts = [p for p in target.split("/") if p] + parts[i + 1:]
            current, i = "", 0
            continue
        current = candidate
        i += 1
    return None


def _hdf5_dataset_problem(obj: Any) -> str | None:
    """Why a dataset must not be read (storage outside the file), or None."""
    if getattr(obj, "is_virtual", False):
        return "is a virtual dataset (its data live in other files)"
    try:
        if obj.id.get_create_plist().get_external_count() > 0:
            return "stores its raw data in an external file"
    except Exception:  # noqa: BLE001 - a library without the call: nothing to refuse
        pass
    return None


def _check_hdf5_size(obj: Any, *, file: str, display: str) -> None:
    """Declared size and chunk count of one dataset against `mill_ident.limits`."""
    shape = tuple(int(n) for n in (obj.shape or ()))
    n_values = float(np.prod([float(n) for n in shape])) if shape else 1.0
    _declared(file, f"dataset {display} of shape {shape}", n_values)
    chunks = obj.chunks
    if chunks:
        n_chunks = float(np.prod([math.ceil(n / c) for n, c in zip(shape, chunks)])) if shape else 1.0
        if n_chunks > MAX_HDF5_CHUNKS:
            raise fail(f"dataset of shape {shape} declares {n_chunks:.3g} chunks of shape {tuple(chunks)}, more "
                       f"than {MAX_HDF5_CHUNKS:g} (mill_ident.limits.MAX_HDF5_CHUNKS); rewrite it with "
                       "larger chunks", file=file, column=display)


def _read_hdf5_like(path: Path, file: str, wanted: Mapping[str, str], group: str | None, *,
                    matlab: bool) -> RawTable:
    import h5py

    fmt = "MATLAB v7.3" if matlab else "HDF5"
    try:
        with h5py.File(path, "r") as fh:
            node = fh
            if group is not None:
                problem = _hdf5_link_problem(fh, group)
                if problem:
                    raise fail(f"group {problem}", file=file)
                node = fh.get(group)
                if not isinstance(node, h5py.Group):
                    groups = [k for k in fh if isinstance(fh.get(k, getlink=True), h5py.HardLink)
                              and isinstance(fh.get(k), h5py.Group)]
                    raise fail(f"no group '{group}'; groups at the root: {', '.join(groups) or '(none)'}",
                               file=file)
            prefix = node.name.rstrip("/")
            # classify the members without following external links (they may point anywhere)
            found, subgroups = [], []
            for k in node:
                if isinstance(node.get(k, getlink=True), h5py.ExternalLink):
                    found.append(k)
                    continue
                member = node.get(k)
                if isinstance(member, h5py.Dataset):
                    found.append(k)
                elif isinstance(member, h5py.Group) and not k.startswith("#"):
                    subgroups.append(k)
            columns: dict[str, np.ndarray] = {}
            for name, display in wanted.items():
                inner = name.replace(".", "/") if matlab else name
                problem = _hdf5_link_problem(fh, f"{prefix}/{inner}")
                if problem:
                    raise fail(problem, file=file, column=display)
                obj = node.get(inner)
                if not isinstance(obj, h5py.Dataset):
                    continue
                problem = _hdf5_dataset_problem(obj)
                if problem:
                    raise fail(f"dataset {problem}: a run's data must be inside its own file", file=file,
                               column=display)
                _check_hdf5_size(obj, file=file, display=display)
                if matlab:
                    mclass = obj.attrs.get("MATLAB_class", b"double")
                    mclass = mclass.decode() if isinstance(mclass, bytes) else str(mclass)
                    if mclass in ("char", "cell", "struct", "logical", "function_handle"):
                        raise _nonnumeric(file, display, f"got a MATLAB {mclass}")
                    data = obj[()].T  # MATLAB writes column-major: (1, N) on disk is N x 1
                else:
                    data = obj[()]
                columns[name] = as_vector(data, file=file, display=display)
    except CampaignError:
        raise
    except Exception as exc:  # noqa: BLE001 - a corrupt file can fail in many ways
        raise fail(f"cannot read as {fmt} ({type(exc).__name__}: {exc})", file=file) from None
    hint = f" (groups here: {', '.join(subgroups)}; say which with group = \"...\")" if subgroups else ""
    if matlab and subgroups:
        hint = f" (structs here: {', '.join(subgroups)}; name a field as \"struct.field\")"
    return RawTable(format=fmt, columns=columns, found=tuple(found), missing_hint=hint)


def _read_hdf5(path: Path, file: str, wanted: Mapping[str, str], group: str | None) -> RawTable:
    """One dataset per column, at the root or under ``group``."""
    return _read_hdf5_like(path, file, wanted, group, matlab=False)


# --- MATLAB ------------------------------------------------------------------------------


def mat_version(path: Path) -> str:
    """``"7.3"`` for an HDF5-based MAT file, else ``"5"`` (v4 and v5, both read by scipy)."""
    with open(path, "rb") as fh:
        head = fh.read(MAT73_USERBLOCK + len(HDF5_SIGNATURE))
    if head[MAT73_USERBLOCK:] == HDF5_SIGNATURE or head.startswith(HDF5_SIGNATURE) \
            or b"MATLAB 7.3" in head[:116]:
        return "7.3"
    return "5"


def _mat_field(value: Any, parts: list[str]) -> Any:
    for part in parts:
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _read_mat(path: Path, file: str, wanted: Mapping[str, str], group: str | None) -> RawTable:
    """MATLAB v5 through scipy.io.loadmat; v7.3 (HDF5, arrays stored transposed) through h5py.

    A column may name a struct field as ``"struct.field"``.
    """
    if path.stat().st_size == 0:
        raise fail("empty file: cannot read as MATLAB", file=file)
    if mat_version(path) == "7.3":
        return _read_hdf5_like(path, file, wanted, group, matlab=True)
    import scipy.io

    try:
        variables = scipy.io.whosmat(str(path))
        found = [name for name, _shape, _cls in variables]
        tops = sorted({name.split(".")[0] for name in wanted} & set(found))
        declared = sum(float(np.prod([float(n) for n in shape])) for name, shape, _cls in variables
                       if name in tops)
        _declared(file, f"the variable(s) {', '.join(tops)}", declared)
        data = scipy.io.loadmat(str(path), variable_names=tops, simplify_cells=True) if tops else {}
    except CampaignError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise fail(f"cannot read as MATLAB v5 ({type(exc).__name__}: {exc})", file=file) from None
    columns: dict[str, np.ndarray] = {}
    for name, display in wanted.items():
        parts = name.split(".")
        if parts[0] not in data:
            continue
        value = _mat_field(data[parts[0]], parts[1:]) if len(parts) > 1 else data[parts[0]]
        if value is None:
            continue
        if isinstance(value, dict):
            raise _nonnumeric(file, display, f"got a struct with fields {', '.join(value)}")
        columns[name] = as_vector(value, file=file, display=display)
    structs = [name for name, _shape, cls in variables if cls == "struct"]
    hint = f" (structs here: {', '.join(structs)}; name a field as \"struct.field\")" if structs else ""
    return RawTable(format="MATLAB v5", columns=columns, found=tuple(found), missing_hint=hint)


# --- TDMS --------------------------------------------------------------------------------


def _read_tdms(path: Path, file: str, wanted: Mapping[str, str], group: str | None) -> RawTable:
    """NI TDMS: ``group`` names the group, columns its channels.

    Where no channel carries time, the channels' waveform properties (``wf_increment``,
    ``wf_start_offset``) give it; the loader falls back on the manifest's ``sample_time``.
    """
    import logging

    from nptdms import TdmsFile
    from nptdms.log import log_manager

    # nptdms logs what it finds odd in a corrupt file on stderr; the error below says it once
    level = log_manager.log_level
    log_manager.set_level(logging.CRITICAL)
    try:
        return _read_tdms_quietly(TdmsFile, path, file, wanted, group)
    finally:
        log_manager.set_level(level)


def _read_tdms_quietly(TdmsFile: Any, path: Path, file: str, wanted: Mapping[str, str],  # noqa: N803
                       group: str | None) -> RawTable:
    try:
        metadata = TdmsFile.read_metadata(str(path))
        lengths = [float(len(c)) for g in metadata.groups() for c in g.channels()
                   if g.name == group or group is None]
        _declared(file, f"{len(lengths)} channel(s)", sum(lengths))
        tdms = TdmsFile.read(str(path))
        groups = tdms.groups()
        group_names = [g.name for g in groups]
        if group is not None:
            if group not in group_names:
                raise fail(f"no group '{group}'; groups: {', '.join(group_names) or '(none)'}", file=file)
            chosen = tdms[group]
        elif len(groups) == 1:
            chosen = groups[0]
        elif not groups:
            raise fail("no groups: not a TDMS file, or one without data", file=file)
        else:
            raise fail(f"{len(groups)} groups ({', '.join(group_names) or 'none'}): "
                       "say which with group = \"...\" in campaign.toml", file=file)
        channels = {c.name: c for c in chosen.channels()}
        columns: dict[str, np.ndarray] = {}
        increments: list[tuple[float, float, int]] = []
        for name, display in wanted.items():
            channel = channels.get(name)
            if channel is None:
                continue
            columns[name] = as_vector(channel[:], file=file, display=display)
            props = channel.properties
            if "wf_increment" in props:
                increments.append((float(props["wf_increment"]), float(props.get("wf_start_offset", 0.0)),
                                   columns[name].size))
    except CampaignError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise fail(f"cannot read as TDMS ({type(exc).__name__}: {exc})", file=file) from None
    time = None
    source = None
    if increments:
        increment, offset, n = increments[0]
        if increment > 0:
            time = offset + increment * np.arange(n, dtype=np.float64)
            source = f"channel property wf_increment = {increment:g} s"
    return RawTable(format="TDMS", columns=columns, found=tuple(channels), time=time, time_source=source,
                    missing_hint=f" in group '{chosen.name}'")


# --- Parquet -----------------------------------------------------------------------------


def _read_parquet(path: Path, file: str, wanted: Mapping[str, str], group: str | None) -> RawTable:
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    try:
        parquet = pq.ParquetFile(str(path))
        found = list(parquet.schema_arrow.names)
    except Exception as exc:  # noqa: BLE001
        raise fail(f"cannot read as Parquet ({type(exc).__name__}: {exc})", file=file) from None
    present = [name for name in wanted if name in found]
    for name in present:
        if found.count(name) > 1:
            raise fail(f"the file has {found.count(name)} columns named '{name}': expected one",
                       file=file, column=wanted[name])
    _declared(file, f"{len(present)} column(s) of {parquet.metadata.num_rows} rows",
              float(parquet.metadata.num_rows) * len(present))
    try:
        table = parquet.read(columns=present) if present else None
    except Exception as exc:  # noqa: BLE001
        raise fail(f"cannot read as Parquet ({type(exc).__name__}: {exc})", file=file) from None
    columns: dict[str, np.ndarray] = {}
    for name in present:
        column = table.column(name)
        display = wanted[name]
        if pa.types.is_timestamp(column.type):
            columns[name] = as_vector(column.to_numpy(), file=file, display=display)
        elif pa.types.is_integer(column.type):
            values = column.to_numpy()  # with nulls: float64 with NaN
            check_exact_integers(values, file=file, display=display)
            columns[name] = np.ascontiguousarray(values, dtype=np.float64)
        elif pa.types.is_floating(column.type):
            values = pc.cast(column, pa.float64()).to_numpy()  # nulls become NaN
            columns[name] = np.ascontiguousarray(values, dtype=np.float64)
        else:
            raise _nonnumeric(file, display, f"got a column of type {column.type}")
    return RawTable(format="Parquet", columns=columns, found=tuple(found))


READERS: dict[str, Callable[[Path, str, Mapping[str, str], str | None], RawTable]] = {
    "CSV": _read_csv, "HDF5": _read_hdf5, "MATLAB": _read_mat, "TDMS": _read_tdms, "Parquet": _read_parquet,
}


def read_table(path: Path, *, file: str, wanted: Mapping[str, str], group: str | None = None) -> RawTable:
    """Read the columns ``wanted`` (name in file -> how to show it in messages) of one run file.

    The format follows the extension (units.RUN_FILE_FORMATS). Columns the file lacks are
    simply absent from the result; the caller decides which are required.
    """
    fmt = RUN_FILE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise fail(f"unsupported file type '{path.suffix}'; supported: {', '.join(RUN_FILE_FORMATS)}",
                   file=file)
    if fmt != "CSV" and path.stat().st_size == 0:
        raise fail(f"empty file: cannot read as {fmt}", file=file)
    if fmt == "text":  # whitespace-separated text (campaign/text_signals.py)
        return read_text_table(path, file, wanted, group)
    return READERS[fmt](path, file, wanted, group)
