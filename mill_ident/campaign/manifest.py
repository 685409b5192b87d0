"""Reading and checking ``campaign.toml`` (campaign-format.md), before any run file is opened."""

from __future__ import annotations

import datetime
import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Mapping

from ..errors import CampaignError
from ..identify.known import KNOWN_KEYS, NO_KNOWN, KnownParameters, parse_known_parameters
from ..units import (CLOSED_LOOP_KINDS, CONTROLLER_GAINS, EXCITATION_SIGNALS, EXCITATION_TARGETS,
                     KNOWN_LOAD_TYPES, NATIVE_COLUMNS, RUN_FILE_FORMATS, RUN_KINDS, CampaignUnits,
                     control_periods_per_sample)
from .checks import controller_gain_problem, scale_problem
from .model import ControllerSpec, Excitation, KnownLoad

MANIFEST_NAME = "campaign.toml"

#: Keys of a [[runs]] entry; any other key is an error naming it (campaign-format.md).
RUN_KEYS = ("file", "kind", "speed", "load", "controller", "compensation", "compensation_from",
            "label", "columns", "scale", "group", "sample_time", "signals", "window", "enabled", "u_limit",
            "notes", "excitation")
#: Keys of an frf run's ``excitation`` table (campaign-format.md); signal and added_to are required.
EXCITATION_KEYS = ("signal", "added_to", "f_min_hz", "f_max_hz", "period_s", "start_s")
#: Top-level keys of campaign.toml; any other key is an error naming it. ``source``, ``description``
#: and ``notes`` are free text (the twin writes ``source``); ``date`` (a TOML date or ISO text) orders
#: a batch's campaigns (batch/job.py); ``fixed`` and ``priors`` are the known parameters (identify/known.py).
TOP_KEYS = ("name", "axis", "encoder_resolution", "runs", "units", "axis_type", "u_limit", "known_load",
            "fixed", "priors", "date", "source", "description", "notes")
#: Keys of the ``units`` table.
UNITS_KEYS = ("x", "u")
#: Keys of ``known_load`` per type.
KNOWN_LOAD_KEYS = {"gravity": ("type", "amplitude", "phase"), "constant": ("type", "value"), "column": ("type",)}
#: The ``controller`` key of the loop's period (s), besides ``type`` and the gains.
CONTROL_PERIOD_KEY = "period_s"
#: Native signals a ``signals`` table may name (each a two-column file: time, value).
SIGNAL_NAMES = ("x", "u", "r", "u_comp", "u_load")


@dataclass(frozen=True)
class RunEntry:
    """One ``[[runs]]`` entry, checked: types right, names known, path inside the folder."""

    index: int  # 1-based position among the [[runs]] entries
    file: str  # as written in campaign.toml
    path: Path  # absolute, resolved, inside the campaign folder
    kind: str
    columns: Mapping[str, str]  # native name -> name in the file, for every native column
    scale: Mapping[str, float]  # native name -> factor to native units
    controller: ControllerSpec | None
    speed: float | None
    load: str | None
    compensation: bool | None
    compensation_from: float | None
    label: str
    group: str | None
    sample_time: float | None  # s
    raw: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    #: native name -> (as written, absolute path) of a run given as one two-column file per signal
    signals: Mapping[str, tuple[str, Path]] = field(default_factory=dict)
    window: tuple[float, float] | None = None  # s: keep t0 <= t <= t1
    enabled: bool = True
    u_limit: float | None = None  # in the campaign's declared u unit
    excitation: Excitation | None = None  # an frf run's ``excitation`` table; None: not given


@dataclass(frozen=True)
class Manifest:
    """``campaign.toml`` read and checked."""

    # Parallel to model.Campaign's fields on purpose: here as campaign.toml declares them, there in canonical units.
    root: Path
    name: str
    axis: str | None
    encoder_resolution: float | None  # mm per count
    runs: tuple[RunEntry, ...]
    document: Mapping[str, Any]
    sha256: str
    warnings: tuple[str, ...] = ()
    units: CampaignUnits = field(default_factory=CampaignUnits)
    u_limit: float | None = None  # in the declared u unit; None: units.U_SATURATION_V (10 V)
    known_load: KnownLoad | None = None  # amplitude/value in the declared u unit, phase in the declared x unit
    #: ``fixed`` and ``priors`` (identify/known.py); none known when the manifest has neither
    known: KnownParameters = NO_KNOWN


def _error(message: str) -> CampaignError:
    exc = CampaignError(f"{MANIFEST_NAME}: {message}")
    exc.file = MANIFEST_NAME
    return exc


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class _EntryReader:
    """Typed access to one [[runs]] entry with errors that say which entry."""

    def __init__(self, entry: Mapping[str, Any], index: int) -> None:
        self.entry = entry
        file = entry.get("file")
        signals = entry.get("signals")
        if file is None and isinstance(signals, dict) and isinstance(signals.get("x"), str):
            self.where = f"[[runs]] entry {index} (signals x '{signals['x']}')"
        else:
            self.where = f"[[runs]] entry {index}" + (f" (file '{file}')" if isinstance(file, str) else "")

    def error(self, message: str) -> CampaignError:
        return _error(f"{self.where}: {message}")

    def number(self, key: str, *, positive: bool = False) -> float | None:
        value = self.entry.get(key)
        if value is None:
            return None
        if not _is_number(value) or not math.isfinite(value):
            raise self.error(f"'{key}' must be a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.error(f"'{key}' must be > 0, got {value!r}")
        return float(value)

    def text(self, key: str, *, allow_number: bool = False) -> str | None:
        value = self.entry.get(key)
        if value is None:
            return None
        if allow_number and _is_number(value):
            return str(value)
        if not isinstance(value, str):
            raise self.error(f"'{key}' must be a string, got {value!r}")
        return value

    def boolean(self, key: str) -> bool | None:
        value = self.entry.get(key)
        if value is None:
            return None
        if not isinstance(value, bool):
            raise self.error(f"'{key}' must be true or false, got {value!r}")
        return value

    def native_table(self, key: str) -> dict[str, Any]:
        value = self.entry.get(key, {})
        if not isinstance(value, dict):
            raise self.error(f"'{key}' must be a table such as {{ x = ... }}, got {value!r}")
        unknown = [k for k in value if k not in NATIVE_COLUMNS]
        if unknown:
            raise self.error(f"'{key}' names unknown native column(s) {', '.join(map(repr, unknown))}; "
                             f"the native columns are {', '.join(NATIVE_COLUMNS)}")
        return value


def parse_controller(value: Any, *, where: str = "controller") -> ControllerSpec:
    """A ``controller`` table -> `ControllerSpec`; the gains a type takes are in units.CONTROLLER_GAINS."""
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table such as {{ type = \"p\", kp = 0.02 }}, got {value!r}")
    ctype = value.get("type")
    if ctype not in CONTROLLER_GAINS:
        raise ValueError(f"{where} type {ctype!r} is not one of {', '.join(CONTROLLER_GAINS)}")
    allowed = CONTROLLER_GAINS[ctype]
    gains = {k: v for k, v in value.items() if k not in ("type", CONTROL_PERIOD_KEY)}
    period = value.get(CONTROL_PERIOD_KEY)
    if period is not None and (not _is_number(period) or not math.isfinite(period) or period <= 0):
        raise ValueError(f"{where}.{CONTROL_PERIOD_KEY} must be a positive number of seconds (the period the "
                         f"loop ran at), got {period!r}")
    unknown = [k for k in gains if k not in allowed]
    if unknown:
        raise ValueError(f"{where} type '{ctype}' takes {', '.join(allowed)} (and {CONTROL_PERIOD_KEY}, s); "
                         f"unknown gain(s) {', '.join(map(repr, unknown))}")
    if "kp" not in gains:
        raise ValueError(f"{where} type '{ctype}' needs kp ({allowed['kp']})")
    for name, gain in gains.items():
        if not _is_number(gain) or not math.isfinite(gain):
            raise ValueError(f"{where} gain {name} must be a finite number ({allowed[name]}), got {gain!r}")
        problem = controller_gain_problem(ctype, name, float(gain))  # issue 15: sign and range (checks.py)
        if problem:
            raise ValueError(f"{where} {problem} ({allowed[name]})")
    return ControllerSpec(type=ctype, **{k: float(v) for k, v in gains.items()},
                          period_s=float(period) if period is not None else None)


def check_control_period(entry: RunEntry, sample_time: float) -> None:
    """The run's median sample interval ``sample_time`` (s) is a whole multiple of its
    ``controller.period_s`` (`units.control_periods_per_sample`); else a CampaignError naming
    campaign.toml, the run and the key. Nothing to check without a period."""
    period = entry.controller.period_s if entry.controller is not None else None
    if period is None:
        return
    if control_periods_per_sample(sample_time, period) is None:
        ratio, k = sample_time / period, round(sample_time / period)
        where = _EntryReader(entry.raw, entry.index).where
        raise _error(f"{where}: controller.{CONTROL_PERIOD_KEY} = {period:g} s, but the run's median sample "
                     f"interval is {sample_time:.9g} s ({ratio:.6g} periods): expected a period that divides "
                     f"the sample interval a whole number of times (the loop runs k >= 1 times per logged "
                     f"sample), e.g. period_s = {sample_time / max(k, 1):.9g}")


def check_relative_path(file: str) -> None:
    """Raise ValueError unless ``file`` is a non-empty relative path without '..'."""
    if not file.strip():
        raise ValueError("'file' is empty")
    if PurePosixPath(file).is_absolute() or PureWindowsPath(file).drive or file.startswith("\\"):
        raise ValueError(f"'file' must be a path relative to the campaign folder, got absolute '{file}'")
    if ".." in PurePosixPath(file.replace("\\", "/")).parts:
        raise ValueError(f"'file' must stay inside the campaign folder, got '{file}' (uses '..')")


def resolve_run_path(root: Path, file: str) -> Path:
    """``root / file`` resolved, if ``file`` is relative and stays in ``root`` (also through symlinks).

    ``root`` must be resolved. Raises ValueError with the reason otherwise; does not check
    that the file exists.
    """
    check_relative_path(file)
    try:
        path = (root / file).resolve()
    except (RuntimeError, OSError) as exc:  # a symlink loop (RuntimeError before Python 3.13)
        raise ValueError(f"'file' '{file}' cannot be resolved: a symlink loop? ({exc})") from None
    try:
        path.relative_to(root)
    except ValueError:
        raise ValueError(f"'file' '{file}' leaves the campaign folder through a symlink (to {path})") \
            from None
    return path


#: The controller a closed-loop kind's error message shows as an example (the twin's for presliding).
_CONTROLLER_EXAMPLES = {"step": '{ type = "p", kp = 0.02 }',
                        "tracking": '{ type = "pd", kp = 103.8, kd = 0.771 }',
                        "presliding": '{ type = "pid", kp = 197.2, ki = 9862, kd = 1.315 }',
                        "frf": '{ type = "pid", kp = 31.56, ki = 631.1, kd = 0.5260 }'}


def _close_match(word: str, choices: list[str]) -> str:
    match = difflib.get_close_matches(word, choices, n=1, cutoff=0.75)
    return f" (did you mean '{match[0]}'?)" if match else ""


_EXCITATION_EXAMPLE = ('excitation = { signal = "multisine", added_to = "reference", f_min_hz = 1.0, '
                       'f_max_hz = 200.0, period_s = 1.0, start_s = 1.0 }')


def parse_excitation(value: Any, *, where: str = "excitation") -> Excitation:
    """An frf run's ``excitation`` table -> `Excitation`; ValueError naming the key and what is expected.

    signal (one of units.EXCITATION_SIGNALS) and added_to (units.EXCITATION_TARGETS) are required;
    f_min_hz and f_max_hz (Hz) too, with 0 < f_min_hz < f_max_hz; period_s (s, > 0) is required for
    a multisine and then f_min_hz >= 1/period_s (its lowest line); start_s (s) is optional. What
    needs the run's samples (f_max_hz below Nyquist, start_s inside the run) is checked on loading.
    """
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table such as {_EXCITATION_EXAMPLE}, got {value!r}")
    for key in value:
        if key not in EXCITATION_KEYS:
            hint = _close_match(str(key), list(EXCITATION_KEYS))
            raise ValueError(f"{where}: unknown key '{key}'{hint}; known keys: {', '.join(EXCITATION_KEYS)} "
                             "(frequencies in Hz, times in s)")
    texts = {}
    for key, allowed in (("signal", EXCITATION_SIGNALS), ("added_to", EXCITATION_TARGETS)):
        text = value.get(key)
        if text is None:
            raise ValueError(f"{where} needs {key}, one of {', '.join(allowed)}")
        if text not in allowed:
            hint = _close_match(str(text), list(allowed))
            raise ValueError(f"{where}.{key} must be one of {', '.join(allowed)}, got {text!r}{hint}")
        texts[key] = text
    numbers: dict[str, float | None] = {}
    for key in ("f_min_hz", "f_max_hz", "period_s", "start_s"):
        number = value.get(key)
        if number is not None and (not _is_number(number) or not math.isfinite(number)
                                   or (key != "start_s" and number <= 0)):
            what = "a finite number of seconds" if key == "start_s" else f"a positive number ({key[-2:]})"
            raise ValueError(f"{where}.{key} must be {what}, got {number!r}")
        numbers[key] = float(number) if number is not None else None
    f_min, f_max, period = numbers["f_min_hz"], numbers["f_max_hz"], numbers["period_s"]
    for key in ("f_min_hz", "f_max_hz"):
        if numbers[key] is None:
            raise ValueError(f"{where} needs {key} (Hz), the band the {texts['signal']} covers")
    if not f_min < f_max:
        raise ValueError(f"{where}: f_min_hz = {f_min:g} Hz must be below f_max_hz = {f_max:g} Hz")
    if texts["signal"] == "multisine" and period is None:
        raise ValueError(f"{where}: a multisine repeats: it needs period_s (s), the period its lines lie on "
                         "(multiples of 1/period_s)")
    if period is not None and f_min * period < 1.0 - 1e-9:
        raise ValueError(f"{where}: f_min_hz = {f_min:g} Hz is below 1/period_s = {1.0 / period:g} Hz, the lowest "
                         f"frequency a signal of period {period:g} s holds")
    return Excitation(signal=texts["signal"], added_to=texts["added_to"], f_min_hz=f_min, f_max_hz=f_max,
                      period_s=period, start_s=numbers["start_s"])


def check_keys(table: Mapping[str, Any], known: tuple[str, ...] | list[str], where: str) -> None:
    """Every key of ``table`` is one of ``known``; else an error naming the key (with a suggestion)."""
    for key in table:
        if key not in known:
            hint = _close_match(str(key), list(known))
            raise _error(f"{where}: unknown key '{key}'{hint}; known keys: {', '.join(known)}")


def _parse_signals(root: Path, rd: _EntryReader) -> dict[str, tuple[str, Path]]:
    table = rd.entry.get("signals")
    if table is None:
        return {}
    for key in table:
        if key not in SIGNAL_NAMES:
            hint = _close_match(str(key), list(SIGNAL_NAMES))
            raise rd.error(f"signals: unknown signal '{key}'{hint}; the signals are {', '.join(SIGNAL_NAMES)} "
                           "(each file holds time and that signal's value)")
    if "u" not in table:
        raise rd.error("signals needs u (the command) as well as x")
    out: dict[str, tuple[str, Path]] = {}
    for name, file in table.items():
        if not isinstance(file, str):
            raise rd.error(f"signals.{name} must be a file path relative to the campaign folder, got {file!r}")
        try:
            out[name] = (file, resolve_run_path(root, file))
        except ValueError as exc:
            raise rd.error(f"signals.{name}: {exc}") from None
    if rd.entry.get("columns") is not None or rd.entry.get("group") is not None:
        raise rd.error("'columns' and 'group' name columns of one run file; with 'signals' each file holds "
                       "time and one value")
    return out


def _parse_window(rd: _EntryReader) -> tuple[float, float] | None:
    value = rd.entry.get("window")
    if value is None:
        return None
    if (not isinstance(value, list) or len(value) != 2 or not all(_is_number(v) and math.isfinite(v) for v in value)
            or not value[0] < value[1]):
        raise rd.error(f"'window' must be [t0, t1] in s with t0 < t1, got {value!r}")
    return float(value[0]), float(value[1])


def _parse_units(document: Mapping[str, Any]) -> CampaignUnits:
    table = document.get("units", {})
    if not isinstance(table, dict):
        raise _error(f"'units' must be a table such as units = {{ x = \"deg\", u = \"N m\" }}, got {table!r}")
    check_keys(table, UNITS_KEYS, "units")
    for key in UNITS_KEYS:
        if key in table and not isinstance(table[key], str):
            raise _error(f"units.{key} must be a string such as \"mm\" or \"deg\", got {table[key]!r}")
    axis_type = document.get("axis_type")
    if axis_type is not None and not isinstance(axis_type, str):
        raise _error(f"'axis_type' must be \"linear\" or \"rotary\", got {axis_type!r}")
    x_default = "deg" if axis_type == "rotary" else "mm"
    try:
        return CampaignUnits.parse(table.get("x", x_default), table.get("u", "V"), axis_type)
    except ValueError as exc:
        raise _error(str(exc)) from None


def _number(document: Mapping[str, Any], key: str, where: str, *, positive: bool = False) -> float | None:
    value = document.get(key)
    if value is None:
        return None
    if not _is_number(value) or not math.isfinite(value) or (positive and value <= 0):
        raise _error(f"{where}{key} must be a finite{' positive' if positive else ''} number, got {value!r}")
    return float(value)


def _parse_known_load(document: Mapping[str, Any], units: CampaignUnits) -> KnownLoad | None:
    table = document.get("known_load")
    if table is None:
        return None
    if not isinstance(table, dict):
        raise _error(f"'known_load' must be a table such as known_load = {{ type = \"gravity\", amplitude = 4.0, "
                     f"phase = 0.0 }}, got {table!r}")
    kind = table.get("type")
    if kind not in KNOWN_LOAD_TYPES:
        hint = _close_match(str(kind), list(KNOWN_LOAD_TYPES))
        raise _error(f"known_load.type must be one of {', '.join(KNOWN_LOAD_TYPES)}, got {kind!r}{hint}")
    check_keys(table, KNOWN_LOAD_KEYS[kind], f"known_load (type '{kind}')")
    if kind == "gravity":
        if not units.rotary:
            raise _error("known_load type 'gravity' (amplitude * sin(x + phase)) is for a rotary axis; on a linear "
                         "axis gravity is a constant: known_load = { type = \"constant\", value = ... }")
        amplitude = _number(table, "amplitude", "known_load.")
        if amplitude is None:
            raise _error(f"known_load type 'gravity' needs amplitude ({units.declared_u})")
        return KnownLoad("gravity", amplitude=amplitude, phase=_number(table, "phase", "known_load.") or 0.0)
    if kind == "constant":
        value = _number(table, "value", "known_load.")
        if value is None:
            raise _error(f"known_load type 'constant' needs value ({units.declared_u})")
        return KnownLoad("constant", value=value)
    return KnownLoad("column")


def _parse_entry(root: Path, entry: Any, index: int) -> RunEntry:
    if not isinstance(entry, dict):
        raise _error(f"[[runs]] entry {index} must be a table")
    rd = _EntryReader(entry, index)
    warnings: list[str] = []
    file = entry.get("file")
    has_signals = entry.get("signals") is not None
    if has_signals and file is not None:
        raise rd.error("give either 'file' (one file with every column) or 'signals' (one file per signal), "
                       "not both")
    if has_signals:
        signals_table = entry["signals"]
        if not isinstance(signals_table, dict) or not isinstance(signals_table.get("x"), str):
            raise rd.error("'signals' must be a table with at least x and u, e.g. "
                           "signals = { x = \"pos.txt\", u = \"torque.txt\" }")
        file = signals_table["x"]
    elif not isinstance(file, str):
        raise rd.error("needs 'file', the run file's path relative to the campaign folder (or 'signals', "
                       "one two-column file per signal)")
    kind = entry.get("kind")
    if kind is None:
        raise rd.error(f"needs 'kind', one of {', '.join(RUN_KINDS)}")
    if kind not in RUN_KINDS:
        hint = _close_match(str(kind), list(RUN_KINDS))
        raise rd.error(f"unknown kind {kind!r}{hint}; allowed: {', '.join(RUN_KINDS)}")
    try:
        path = resolve_run_path(root, file)
    except ValueError as exc:
        raise rd.error(str(exc)) from None
    suffix = PurePosixPath(file).suffix.lower()
    if not has_signals and suffix not in RUN_FILE_FORMATS:
        raise rd.error(f"unsupported file type '{suffix or '(none)'}'; supported: "
                       f"{', '.join(RUN_FILE_FORMATS)}")
    controller = None
    if entry.get("controller") is not None:
        try:
            controller = parse_controller(entry["controller"])
        except ValueError as exc:
            raise rd.error(str(exc)) from None
    elif kind in CLOSED_LOOP_KINDS:
        example = _CONTROLLER_EXAMPLES.get(kind, _CONTROLLER_EXAMPLES["step"])
        raise rd.error(f"a '{kind}' run needs 'controller', e.g. controller = {example}")
    mapping = rd.native_table("columns")
    for native, name in mapping.items():
        if not isinstance(name, str) or not name:
            raise rd.error(f"columns.{native} must be the column's name in the file, got {name!r}")
    scale = rd.native_table("scale")
    for native, factor in scale.items():
        problem = scale_problem(native, factor)  # issue 15: finite, non-zero and in range (checks.py)
        if problem:
            raise rd.error(problem)
    check_keys(entry, RUN_KEYS, rd.where)
    rd.text("notes")  # free text: only its type is checked
    label = rd.text("label", allow_number=True)
    signals = _parse_signals(root, rd)
    u_limit = rd.number("u_limit", positive=True)
    excitation = None
    if entry.get("excitation") is not None:
        try:
            excitation = parse_excitation(entry["excitation"])
        except ValueError as exc:
            raise rd.error(str(exc)) from None
        if kind != "frf":
            warnings.append(f"an 'excitation' table on a '{kind}' run: kept, not used (only frf runs are "
                            "analysed for their frequency response)")
    return RunEntry(
        index=index, file=file, path=path, kind=kind,
        columns={native: mapping.get(native, native) for native in NATIVE_COLUMNS},
        scale={k: float(v) for k, v in scale.items()},
        controller=controller, speed=rd.number("speed"), load=rd.text("load", allow_number=True),
        compensation=rd.boolean("compensation"), compensation_from=rd.number("compensation_from"),
        label=label if label is not None else PurePosixPath(file).stem,
        group=rd.text("group"), sample_time=rd.number("sample_time", positive=True),
        raw=dict(entry), warnings=tuple(warnings), signals=signals, window=_parse_window(rd),
        enabled=rd.boolean("enabled") is not False, u_limit=u_limit, excitation=excitation)


def read_manifest(folder: str | Path) -> Manifest:
    """Read ``folder/campaign.toml`` and check it (not the run files' contents)."""
    folder = Path(folder)
    if folder.is_file() and folder.name == MANIFEST_NAME:
        folder = folder.parent
    if not folder.exists():
        raise CampaignError(f"{folder}: no such campaign folder")
    if not folder.is_dir():
        raise CampaignError(f"{folder}: not a folder (a campaign is a folder with {MANIFEST_NAME})")
    root = folder.resolve()
    toml_path = root / MANIFEST_NAME
    if not toml_path.is_file():
        raise CampaignError(f"{folder}: no {MANIFEST_NAME} in this folder (see campaign-format.md)")
    raw = toml_path.read_bytes()
    try:
        document = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise _error(f"not UTF-8 text ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise _error(f"TOML syntax error: {exc}") from None
    warnings: list[str] = []
    name = document.get("name")
    if name is None:
        name = root.name
        warnings.append(f"{MANIFEST_NAME} has no 'name'; using the folder name '{name}'")
    elif not isinstance(name, str):
        raise _error(f"'name' must be a string, got {name!r}")
    axis = document.get("axis")
    if axis is not None and not isinstance(axis, str):
        raise _error(f"'axis' must be a string, got {axis!r}")
    resolution = document.get("encoder_resolution")
    if resolution is not None:
        if not _is_number(resolution) or not math.isfinite(resolution) or resolution <= 0:
            raise _error(f"'encoder_resolution' must be a positive number (x unit per count: mm, or deg on a "
                         f"rotary axis), got {resolution!r}")
        resolution = float(resolution)
    check_keys(document, TOP_KEYS, "top level")
    for key in ("source", "description", "notes"):
        if document.get(key) is not None and not isinstance(document[key], str):
            raise _error(f"'{key}' must be a string (free text), got {document[key]!r}")
    if document.get("date") is not None and not isinstance(document["date"], (str, datetime.date)):
        raise _error(f"'date' must be a TOML date (2026-12-01) or ISO text, got {document['date']!r}")
    units = _parse_units(document)
    known_load = _parse_known_load(document, units)
    u_limit = _number(document, "u_limit", "", positive=True)
    known = parse_known_parameters(document, MANIFEST_NAME) if any(k in document for k in KNOWN_KEYS) else NO_KNOWN
    entries = document.get("runs")
    if entries is None:
        raise _error("no [[runs]] entries: a campaign needs at least one run")
    if not isinstance(entries, list) or not entries:
        raise _error("'runs' must be a non-empty array of tables ([[runs]])")
    runs = tuple(_parse_entry(root, entry, i + 1) for i, entry in enumerate(entries))
    if known_load is None or known_load.type != "column":
        for run in runs:
            named = "u_load" in run.signals or "u_load" in run.raw.get("columns", {})
            if named:
                raise _error(f"[[runs]] entry {run.index} (file '{run.file}'): names a u_load signal, but the "
                             "campaign has no known_load = { type = \"column\" }: it would not be used")
    labels = [r.label for r in runs]
    for label in sorted({lb for lb in labels if labels.count(lb) > 1}):
        warnings.append(f"label '{label}' is used by {labels.count(label)} runs")
    return Manifest(root=root, name=name, axis=axis, encoder_resolution=resolution, runs=runs,
                    document=document, sha256=hashlib.sha256(raw).hexdigest(), warnings=tuple(warnings),
                    units=units, u_limit=u_limit, known_load=known_load, known=known)
