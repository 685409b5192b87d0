"""Reading and checking ``campaign.toml`` (campaign-format.md), before any run file is opened."""

from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Mapping

from ..errors import CampaignError
from ..units import CLOSED_LOOP_KINDS, CONTROLLER_GAINS, NATIVE_COLUMNS, RUN_FILE_FORMATS, RUN_KINDS
from .model import ControllerSpec

MANIFEST_NAME = "campaign.toml"

#: Keys of a [[runs]] entry that the workbench reads; others are kept in Run.manifest.
RUN_KEYS = ("file", "kind", "speed", "load", "controller", "compensation", "compensation_from",
            "label", "columns", "scale", "group", "sample_time")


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


@dataclass(frozen=True)
class Manifest:
    """``campaign.toml`` read and checked."""

    root: Path
    name: str
    axis: str | None
    encoder_resolution: float | None  # mm per count
    runs: tuple[RunEntry, ...]
    document: Mapping[str, Any]
    sha256: str
    warnings: tuple[str, ...] = ()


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
    gains = {k: v for k, v in value.items() if k != "type"}
    unknown = [k for k in gains if k not in allowed]
    if unknown:
        raise ValueError(f"{where} type '{ctype}' takes {', '.join(allowed)}; unknown gain(s) "
                         f"{', '.join(map(repr, unknown))}")
    if "kp" not in gains:
        raise ValueError(f"{where} type '{ctype}' needs kp ({allowed['kp']})")
    for name, gain in gains.items():
        if not _is_number(gain) or not math.isfinite(gain):
            raise ValueError(f"{where} gain {name} must be a finite number ({allowed[name]}), got {gain!r}")
    return ControllerSpec(type=ctype, **{k: float(v) for k, v in gains.items()})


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
    path = (root / file).resolve()
    try:
        path.relative_to(root)
    except ValueError:
        raise ValueError(f"'file' '{file}' leaves the campaign folder through a symlink (to {path})") \
            from None
    return path


#: The controller a closed-loop kind's error message shows as an example (the twin's for presliding).
_CONTROLLER_EXAMPLES = {"step": '{ type = "p", kp = 0.02 }',
                        "tracking": '{ type = "pd", kp = 103.8, kd = 0.771 }',
                        "presliding": '{ type = "pid", kp = 197.2, ki = 9862, kd = 1.315 }'}


def _close_match(word: str, choices: list[str]) -> str:
    match = difflib.get_close_matches(word, choices, n=1, cutoff=0.75)
    return f" (did you mean '{match[0]}'?)" if match else ""


def _parse_entry(root: Path, entry: Any, index: int) -> RunEntry:
    if not isinstance(entry, dict):
        raise _error(f"[[runs]] entry {index} must be a table")
    rd = _EntryReader(entry, index)
    warnings: list[str] = []
    file = entry.get("file")
    if not isinstance(file, str):
        raise rd.error("needs 'file', the run file's path relative to the campaign folder")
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
    if suffix not in RUN_FILE_FORMATS:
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
        if not _is_number(factor) or not math.isfinite(factor) or factor == 0:
            raise rd.error(f"scale.{native} must be a finite non-zero number, got {factor!r}")
    for key in entry:
        if key not in RUN_KEYS:
            hint = _close_match(key, list(RUN_KEYS))
            if hint:
                warnings.append(f"[[runs]] key '{key}' is not used{hint}")
    label = rd.text("label", allow_number=True)
    return RunEntry(
        index=index, file=file, path=path, kind=kind,
        columns={native: mapping.get(native, native) for native in NATIVE_COLUMNS},
        scale={k: float(v) for k, v in scale.items()},
        controller=controller, speed=rd.number("speed"), load=rd.text("load", allow_number=True),
        compensation=rd.boolean("compensation"), compensation_from=rd.number("compensation_from"),
        label=label if label is not None else PurePosixPath(file).stem,
        group=rd.text("group"), sample_time=rd.number("sample_time", positive=True),
        raw=dict(entry), warnings=tuple(warnings))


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
            raise _error(f"'encoder_resolution' must be a positive number (mm per count), got {resolution!r}")
        resolution = float(resolution)
    entries = document.get("runs")
    if entries is None:
        raise _error("no [[runs]] entries: a campaign needs at least one run")
    if not isinstance(entries, list) or not entries:
        raise _error("'runs' must be a non-empty array of tables ([[runs]])")
    runs = tuple(_parse_entry(root, entry, i + 1) for i, entry in enumerate(entries))
    labels = [r.label for r in runs]
    for label in sorted({lb for lb in labels if labels.count(lb) > 1}):
        warnings.append(f"label '{label}' is used by {labels.count(label)} runs")
    return Manifest(root=root, name=name, axis=axis, encoder_resolution=resolution, runs=runs,
                    document=document, sha256=hashlib.sha256(raw).hexdigest(), warnings=tuple(warnings))
