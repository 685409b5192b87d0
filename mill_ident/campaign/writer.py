"""Writing a campaign folder (campaign-format.md): ``campaign.toml`` and one file per run.

The output is deterministic (same input, same bytes: CSV with ``%.10g``, HDF5 without
timestamps, a small TOML emitter that keeps insertion order) and the folder appears
whole or not at all (built beside the target, then renamed).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
import uuid
from dataclasses import fields, is_dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import CampaignError
from ..units import CONTROLLER_GAINS
from .manifest import MANIFEST_NAME, check_relative_path
from .model import ControllerSpec

#: Extensions `write_campaign` writes (the reader reads more); ``.txt`` is whitespace-separated text.
WRITABLE_EXTENSIONS = (".csv", ".h5", ".hdf5", ".txt")
#: CSV number format: 10 significant digits.
CSV_FLOAT_FORMAT = "%.10g"
#: HDF5 dataset filters: gzip level 9 after byte shuffle.
HDF5_GZIP_LEVEL = 9

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


# --- TOML --------------------------------------------------------------------------------


def _toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: Any) -> str:
    if not isinstance(key, str):
        raise TypeError(f"TOML keys must be strings, got {key!r}")
    return key if _BARE_KEY.fullmatch(key) else _toml_string(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, (list, tuple)) and len(value) > 0 and all(isinstance(v, Mapping) for v in value)


def dumps_toml(document: Mapping[str, Any]) -> str:
    """A TOML text of ``document`` that `tomllib.loads` reads back equal.

    Strings, ints, floats (``repr``; ``inf``, ``nan``), bools, arrays and inline tables;
    a top-level table becomes a ``[section]``, a top-level list of tables an array of
    tables (``[[runs]]``). Keys keep their order, so the same input gives the same text.
    """
    scalars = [(k, v) for k, v in document.items() if not isinstance(v, Mapping) and not _is_table_array(v)]
    sections = [(k, v) for k, v in document.items() if isinstance(v, Mapping)]
    arrays = [(k, v) for k, v in document.items() if _is_table_array(v)]
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars]
    for key, table in sections:
        lines += ["", f"[{_toml_key(key)}]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    for key, tables in arrays:
        for table in tables:
            lines += ["", f"[[{_toml_key(key)}]]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


# --- inputs ------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """numpy scalars and arrays, tuples and ControllerSpec -> TOML-ready Python values; None dropped."""
    if isinstance(value, ControllerSpec):
        gains = CONTROLLER_GAINS.get(value.type, {})
        out = {"type": value.type}
        out.update({f.name: getattr(value, f.name) for f in fields(value)
                    if f.name in gains and (f.name == "kp" or getattr(value, f.name) != 0.0)})
        if value.period_s is not None:
            out["period_s"] = value.period_s
        return out
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value) if getattr(value, f.name) is not None}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _check_column_name(name: Any, *, file: str, suffix: str) -> str:
    if not isinstance(name, str) or not name or name != name.strip():
        raise CampaignError(f"column name {name!r} must be a non-empty string without outer spaces", file=file)
    bad = ',"\r\n' if suffix == ".csv" else "/"
    if any(ch in name for ch in bad):
        raise CampaignError(f"column name {name!r} may not contain any of {bad!r}", file=file)
    return name


def _prepare_signals(entry: Mapping[str, Any], columns: Any, index: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """A ``signals`` run: file name -> (t, values) of each two-column file. A column is a 1-D array
    on the shared ``columns["t"]`` or its own ``(t, values)`` pair (a signal logged on its own clock)."""
    signals = entry["signals"]
    if not isinstance(signals, Mapping) or not isinstance(columns, Mapping):
        raise CampaignError(f"run {index}: 'signals' and columns must be mappings")
    out: dict[str, Any] = {}
    for native, file in signals.items():
        if not isinstance(file, str):
            raise CampaignError(f"run {index}: signals.{native} must be a file name, got {file!r}")
        try:
            check_relative_path(file)
        except ValueError as exc:
            raise CampaignError(str(exc), file=file) from None
        value = columns.get(native)
        if value is None:
            raise CampaignError(f"run {index}: signals names {native} but columns has no {native}", file=file)
        if isinstance(value, tuple) and len(value) == 2:
            t, v = (np.ascontiguousarray(a, dtype=np.float64) for a in value)
        else:
            if "t" not in columns:
                raise CampaignError(f"run {index}: columns needs t for signal {native} (or give it as (t, values))",
                                    file=file)
            t, v = (np.ascontiguousarray(columns["t"], dtype=np.float64), np.ascontiguousarray(value, dtype=np.float64))
        if t.ndim != 1 or t.shape != v.shape or t.size == 0:
            raise CampaignError(f"signal {native}: t and values must be 1-D of the same non-zero length", file=file)
        out[file] = (t, v)
    return _plain(dict(entry)), out


def _write_signal(path: Path, t: np.ndarray, values: np.ndarray) -> None:
    """A two-column text file: ``# t_s value`` then one ``t value`` row per sample (``%.10g``)."""
    with open(path, "wb") as fh:
        np.savetxt(fh, np.column_stack([t, values]), fmt=CSV_FLOAT_FORMAT, delimiter=" ", newline="\n",
                   header="t_s value", comments="# ")


def _write_text(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """A whitespace-separated text run file: a header row of names, then one row per sample."""
    with open(path, "wb") as fh:
        np.savetxt(fh, np.column_stack(list(arrays.values())), fmt=CSV_FLOAT_FORMAT, delimiter=" ", newline="\n",
                   header=" ".join(arrays), comments="")


def _prepare_run(entry: Any, columns: Any, index: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not isinstance(entry, Mapping):
        raise CampaignError(f"run {index}: entry must be a mapping of [[runs]] keys, got {type(entry).__name__}")
    if entry.get("signals") is not None:
        return _prepare_signals(entry, columns, index)
    file = entry.get("file")
    if not isinstance(file, str):
        raise CampaignError(f"run {index}: entry needs 'file', a relative path ending in "
                            f"{', '.join(WRITABLE_EXTENSIONS)}")
    try:
        check_relative_path(file)
    except ValueError as exc:
        raise CampaignError(str(exc), file=file) from None
    suffix = PurePosixPath(file).suffix.lower()
    if suffix not in WRITABLE_EXTENSIONS:
        raise CampaignError(f"cannot write '{suffix or '(none)'}' files; writable: {', '.join(WRITABLE_EXTENSIONS)}",
                            file=file)
    if not isinstance(columns, Mapping) or not columns:
        raise CampaignError("columns must be a non-empty mapping name -> 1-D array", file=file)
    arrays: dict[str, np.ndarray] = {}
    for name, values in columns.items():
        _check_column_name(name, file=file, suffix=suffix)
        array = np.asarray(values)
        if array.ndim != 1 or array.dtype.kind not in "iuf":
            raise CampaignError(f"must be a 1-D numeric array, got {array.dtype} of shape {array.shape}",
                                file=file, column=name)
        arrays[name] = np.ascontiguousarray(array, dtype=np.float64)
    lengths = {a.size for a in arrays.values()}
    if len(lengths) != 1 or 0 in lengths:
        raise CampaignError("columns must all have the same, non-zero length; got "
                            + ", ".join(f"{k} {a.size}" for k, a in arrays.items()), file=file)
    return _plain(dict(entry)), arrays


def _write_csv(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    table = np.column_stack(list(arrays.values()))
    with open(path, "wb") as fh:
        np.savetxt(fh, table, fmt=CSV_FLOAT_FORMAT, delimiter=",", newline="\n",
                   header=",".join(arrays), comments="")


def _write_hdf5(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    import h5py

    with h5py.File(path, "w", libver="earliest", track_order=False) as fh:
        for name, values in arrays.items():
            fh.create_dataset(name, data=values, compression="gzip", compression_opts=HDF5_GZIP_LEVEL,
                              shuffle=True, track_times=False)


def _is_campaign_or_empty(folder: Path) -> bool:
    return (folder / MANIFEST_NAME).is_file() or not any(folder.iterdir())


def write_campaign(folder: str | Path, manifest: Mapping[str, Any],
                   runs: Sequence[tuple[Mapping[str, Any], Mapping[str, Any]]], *, check: bool = True) -> Path:
    """Write a campaign folder: ``campaign.toml`` and one ``.csv`` or ``.h5`` file per run.

    ``manifest`` holds the top-level keys (name, axis, encoder_resolution, ...); ``runs`` is
    a list of ``(entry, columns)``: ``entry`` the ``[[runs]]`` table (file, kind, speed,
    load, controller as dict or `ControllerSpec`, compensation, compensation_from, ...;
    None values left out), ``columns`` column name -> 1-D array in the file's units. The
    extension of ``entry["file"]`` picks the format: ``.csv`` (header row, ``%.10g``,
    ``\\n``), ``.txt`` (the same, space-separated) or ``.h5``/``.hdf5`` (one dataset per column
    at the root, gzip 9 + shuffle, no timestamps). An entry with ``signals = {native: file}``
    instead of ``file`` is written as one two-column text file (``# t_s value`` header) per
    signal; its ``columns`` hold ``t`` and each native signal, or a signal's own ``(t, values)``. With ``check`` the finished folder is read back with `load_campaign`
    before it replaces anything, so a campaign this writes is one the workbench reads.

    The folder is built in a temporary folder beside ``folder`` and renamed onto it; an
    existing ``folder`` is replaced only if it is a campaign folder or empty. Returns the
    folder's path. Raises `CampaignError` on bad input (nothing is written then).
    """
    folder = Path(folder)
    if not isinstance(manifest, Mapping):
        raise CampaignError(f"manifest must be a mapping of top-level keys, got {type(manifest).__name__}")
    if "runs" in manifest:
        raise CampaignError("manifest must not hold 'runs': pass them as the runs argument")
    if not runs:
        raise CampaignError("a campaign needs at least one run")
    prepared = [_prepare_run(entry, columns, i + 1) for i, (entry, columns) in enumerate(runs)]
    files = [f for entry, arrays in prepared
             for f in ((entry["file"],) if entry.get("signals") is None else tuple(arrays))]
    duplicates = sorted({f for f in files if files.count(f) > 1})
    if duplicates:
        raise CampaignError(f"two runs would be written to the same file: {', '.join(duplicates)}")
    document = _plain(dict(manifest))
    document["runs"] = [entry for entry, _ in prepared]
    try:
        text = dumps_toml(document)
    except TypeError as exc:
        raise CampaignError(f"{MANIFEST_NAME}: {exc}") from None
    if folder.exists() and (not folder.is_dir() or not _is_campaign_or_empty(folder)):
        raise CampaignError(f"{folder}: exists and is not a campaign folder (no {MANIFEST_NAME}) nor empty; "
                            "not replacing it")

    parent = folder.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=parent))
    try:
        os.chmod(staging, 0o755)
        for entry, arrays in prepared:
            if entry.get("signals") is not None:
                for file, (t, values) in arrays.items():
                    (staging / file).parent.mkdir(parents=True, exist_ok=True)
                    _write_signal(staging / file, t, values)
                continue
            path = staging / entry["file"]
            path.parent.mkdir(parents=True, exist_ok=True)
            if path.suffix.lower() == ".csv":
                _write_csv(path, arrays)
            elif path.suffix.lower() == ".txt":
                _write_text(path, arrays)
            else:
                _write_hdf5(path, arrays)
        with open(staging / MANIFEST_NAME, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        if check:
            from .load import load_campaign

            load_campaign(staging)
        _swap_into_place(staging, folder.absolute())
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return folder


def _swap_into_place(staging: Path, target: Path) -> None:
    """Rename ``staging`` onto ``target``; an existing target is moved aside first, then removed."""
    if not target.exists():
        os.rename(staging, target)
        return
    aside = target.parent / f".{target.name}.{uuid.uuid4().hex}.old"
    os.rename(target, aside)
    try:
        os.rename(staging, target)
    except BaseException:
        os.rename(aside, target)
        raise
    shutil.rmtree(aside, ignore_errors=True)
