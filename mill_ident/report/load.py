"""Read a result folder (``params.json``, ``validate.json``, ``fit.h5``, ``validate.h5``) into `ReportData`.

Everything the report shows comes through here, checked once: a malformed JSON file or a
missing HDF5 file for a stage that ran is a `StageError` (or `ParamsError`) naming the file,
before any figure is drawn or any file is written. Missing *datasets* are reported by
`ArtifactSource.get` when a figure asks for them, with the same guarantee, because every
figure is drawn in memory before anything is written.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from ..errors import ParamsError, StageError
from ..model.params import Params

PARAMS_FILE = "params.json"
VALIDATE_FILE = "validate.json"
FIT_ARTIFACTS_FILE = "fit.h5"
VALIDATE_ARTIFACTS_FILE = "validate.h5"

#: Identification stages in the order of dissertation chapter 2 (sections 2.3-2.5).
STAGE_ORDER = ("ripple", "rigid", "static", "dynamic")


@dataclass(frozen=True)
class StageStatus:
    """Whether an identification stage ran (``status == "ok"``) or was skipped, and why."""

    name: str
    status: str  # "ok" | "skipped" (anything else is shown as given)
    reason: str = ""

    @property
    def ran(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True)
class ValidationRun:
    """One row of ``validate.json`` ``runs``: the run's metrics and its group in ``validate.h5``."""

    file: str
    kind: str
    metrics: Mapping[str, Any]  # every key of the row except file and kind
    group: str  # HDF5 group in validate.h5 holding this run's signals


class ArtifactSource:
    """Named 1-D/2-D arrays of one HDF5 file, read on demand; a missing one is a clear `StageError`.

    ``file`` is the HDF5 path (may not exist when no stage needs it); ``prefix`` restricts
    names to one group (validate.h5 runs).
    """

    def __init__(self, file: Path, prefix: str = "") -> None:
        self.file = Path(file)
        self.prefix = prefix.strip("/")
        self._cache: dict[str, np.ndarray] = {}

    def _full(self, name: str) -> str:
        return f"{self.prefix}/{name}" if self.prefix else name

    def has(self, name: str) -> bool:
        """True when the dataset exists (False also when the file itself is absent)."""
        if name in self._cache:
            return True
        if not self.file.is_file():
            return False
        with _open_h5(self.file) as h5:
            obj = h5.get(self._full(name))
            return isinstance(obj, h5py.Dataset)

    def get(self, name: str, *, needed_by: str = "") -> np.ndarray:
        """The dataset ``name`` as a float array; `StageError` naming file and dataset when absent."""
        if name in self._cache:
            return self._cache[name]
        why = f" (needed by {needed_by})" if needed_by else ""
        if not self.file.is_file():
            raise StageError(f"{self.file}: file is missing; it should hold dataset '{self._full(name)}'{why}")
        with _open_h5(self.file) as h5:
            obj = h5.get(self._full(name))
            if not isinstance(obj, h5py.Dataset):
                raise StageError(f"{self.file}: dataset '{self._full(name)}' is missing{why}")
            try:
                value = np.asarray(obj[()], dtype=float)
            except (TypeError, ValueError) as exc:
                raise StageError(f"{self.file}: dataset '{self._full(name)}' is not numeric: {exc}") from None
        self._cache[name] = value
        return value

    def attr(self, name: str, default: Any = None) -> Any:
        """An attribute of the group (or file root), or ``default``."""
        if not self.file.is_file():
            return default
        with _open_h5(self.file) as h5:
            obj = h5.get(self.prefix) if self.prefix else h5
            if obj is None:
                return default
            value = obj.attrs.get(name, default)
            return value.item() if isinstance(value, np.generic) else value

    def names(self) -> list[str]:
        """Every dataset name under the prefix (relative to it)."""
        if not self.file.is_file():
            return []
        out: list[str] = []
        with _open_h5(self.file) as h5:
            root = h5.get(self.prefix) if self.prefix else h5
            if not isinstance(root, h5py.Group):
                return []
            root.visititems(lambda n, obj: out.append(n) if isinstance(obj, h5py.Dataset) else None)
        return out


@dataclass(frozen=True)
class ReportData:
    """Everything one report shows, read from a result folder."""

    folder: Path
    campaign: str
    params: Params
    params_dict: Mapping[str, Any]  # params.json as read
    campaign_summary: tuple[Mapping[str, Any], ...]
    uncertainty: Mapping[str, Any]
    stages: Mapping[str, StageStatus]
    provenance: Mapping[str, Any]
    diagnostics: Mapping[str, Any]
    fit: ArtifactSource
    validation: Mapping[str, Any] | None  # validate.json as read; None when the folder has none
    validation_runs: tuple[ValidationRun, ...] = ()
    validate_file: Path | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)  # read-time remarks shown in the report

    def stage(self, name: str) -> StageStatus:
        """The status of a stage; one not mentioned in params.json counts as skipped."""
        if name in self.stages:
            return self.stages[name]
        return StageStatus(name, "skipped", "not listed in params.json 'stages'")

    def validation_source(self, run: ValidationRun) -> ArtifactSource:
        if self.validate_file is None:
            raise StageError(f"{self.folder}: validate.json lists runs but names no artifact file")
        return ArtifactSource(self.validate_file, prefix=run.group)

    def runs_of(self, kind: str) -> tuple[ValidationRun, ...]:
        return tuple(r for r in self.validation_runs if r.kind == kind)


def _open_h5(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise StageError(f"{path}: not a readable HDF5 file: {exc}") from None


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise StageError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise StageError(f"{path}: line {exc.lineno}: not valid JSON: {exc.msg}") from None


def _mapping(data: Mapping[str, Any], key: str, source: Path) -> Mapping[str, Any]:
    value = data.get(key, {})
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise StageError(f"{source}: '{key}' must be an object, got {type(value).__name__}")
    return value


def _stages(data: Mapping[str, Any], source: Path) -> dict[str, StageStatus]:
    raw = _mapping(data, "stages", source)
    out: dict[str, StageStatus] = {}
    for name, entry in raw.items():
        if isinstance(entry, str):  # tolerate {"ripple": "ok"}
            out[str(name)] = StageStatus(str(name), entry, "")
            continue
        if not isinstance(entry, Mapping) or "status" not in entry:
            raise StageError(f"{source}: 'stages.{name}' must be an object with 'status' and 'reason'")
        out[str(name)] = StageStatus(str(name), str(entry["status"]), str(entry.get("reason", "") or ""))
    if not raw:
        # An older params.json without 'stages': a stage ran when its parameters are present.
        present = {"ripple": "ripple" in data, "rigid": "motor" in data,
                   "static": "friction" in data,
                   "dynamic": isinstance(data.get("friction"), Mapping) and "sigma0" in data["friction"]}
        for name, ran in present.items():
            out[name] = StageStatus(name, "ok" if ran else "skipped",
                                    "" if ran else "its parameters are absent from params.json")
    return out


def _summary_rows(data: Mapping[str, Any], source: Path) -> tuple[Mapping[str, Any], ...]:
    rows = data.get("campaign_summary", [])
    if rows is None:
        return ()
    if not isinstance(rows, list) or not all(isinstance(r, Mapping) for r in rows):
        raise StageError(f"{source}: 'campaign_summary' must be a list of objects")
    return tuple(rows)


def _validation(folder: Path) -> tuple[Mapping[str, Any] | None, tuple[ValidationRun, ...], Path | None]:
    path = folder / VALIDATE_FILE
    if not path.is_file():
        return None, (), None
    data = _read_json(path)
    if not isinstance(data, Mapping):
        raise StageError(f"{path}: expected a JSON object at the top level")
    rows = data.get("runs", [])
    if not isinstance(rows, list):
        raise StageError(f"{path}: 'runs' must be a list")
    artifact_name = data.get("artifacts", VALIDATE_ARTIFACTS_FILE)
    artifact = folder / str(artifact_name) if isinstance(artifact_name, str) else folder / VALIDATE_ARTIFACTS_FILE
    runs = []
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping) or "file" not in row or "kind" not in row:
            raise StageError(f"{path}: runs[{i}] must be an object with 'file' and 'kind'")
        metrics = {k: v for k, v in row.items() if k not in ("file", "kind", "group")}
        group = str(row.get("group") or _group_name(str(row["file"])))
        runs.append(ValidationRun(str(row["file"]), str(row["kind"]), metrics, group))
    if runs and not artifact.is_file():
        raise StageError(f"{artifact}: file is missing; validate.json lists {len(runs)} run(s) whose signals it holds")
    return data, tuple(runs), artifact


def _group_name(file: str) -> str:
    """The validate.h5 group of a run file when validate.json does not name it (the file's stem)."""
    return Path(file).stem


def load_report_data(folder: str | Path) -> ReportData:
    """Read a result folder. `StageError`/`ParamsError` (naming the file) when it is unusable."""
    root = Path(folder)
    if not root.is_dir():
        raise StageError(f"{root}: not a folder")
    params_path = root / PARAMS_FILE
    if not params_path.is_file():
        raise StageError(f"{root}: no {PARAMS_FILE} here (run 'mill-ident fit' first)")
    raw = _read_json(params_path)
    if not isinstance(raw, Mapping):
        raise ParamsError(f"{params_path}: expected a JSON object at the top level")
    params = Params.from_dict(raw, source=str(params_path))
    stages = _stages(raw, params_path)
    artifact_name = raw.get("artifacts", FIT_ARTIFACTS_FILE)
    fit_file = root / (artifact_name if isinstance(artifact_name, str) else FIT_ARTIFACTS_FILE)
    ran = [s.name for s in stages.values() if s.ran]
    if ran and not fit_file.is_file():
        raise StageError(f"{fit_file}: file is missing; stage(s) {', '.join(ran)} ran and their artifacts belong there")
    validation, runs, validate_file = _validation(root)
    notes = []
    if validation is None:
        notes.append(f"No {VALIDATE_FILE} in this folder: the closed-loop validation (section 2.6) was not run.")
    return ReportData(
        folder=root, campaign=str(raw.get("campaign", "") or root.name), params=params, params_dict=raw,
        campaign_summary=_summary_rows(raw, params_path), uncertainty=_mapping(raw, "uncertainty", params_path),
        stages=stages, provenance=_mapping(raw, "provenance", params_path),
        diagnostics=_mapping(raw, "diagnostics", params_path), fit=ArtifactSource(fit_file),
        validation=validation, validation_runs=runs, validate_file=validate_file, notes=tuple(notes))


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(float(value))
