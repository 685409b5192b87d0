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
    artifact_name = data.get("signals_file", data.get("artifacts", VALIDATE_ARTIFACTS_FILE))
    artifact = folder / str(artifact_name) if isinstance(artifact_name, str) else folder / VALIDATE_ARTIFACTS_FILE
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping) or "file" not in row or "kind" not in row:
            raise StageError(f"{path}: runs[{i}] must be an object with 'file' and 'kind'")
    if rows and not artifact.is_file():
        raise StageError(f"{artifact}: file is missing; validate.json lists {len(rows)} run(s) whose signals it holds")
    groups = _groups(artifact) if rows else set()
    runs = []
    for i, row in enumerate(rows):
        metrics = {k: v for k, v in row.items() if k not in ("file", "kind", "group")}
        candidates = _group_candidates(row, i)
        group = next((g for g in candidates if g in groups), candidates[0])
        runs.append(ValidationRun(str(row["file"]), str(row["kind"]), metrics, group))
    return data, tuple(runs), artifact


def _groups(path: Path) -> set[str]:
    """Every group path in an HDF5 file."""
    out: set[str] = set()
    with _open_h5(path) as h5:
        h5.visititems(lambda n, obj: out.add(n) if isinstance(obj, h5py.Group) else None)
    return out


def _group_candidates(row: Mapping[str, Any], index: int) -> list[str]:
    """Where a run's signals may sit in validate.h5, most explicit first: the row's own ``group``,
    the run file name, its stem, ``runs/<file>``, the row index."""
    file = str(row["file"])
    names = [str(row["group"])] if row.get("group") else []
    names += [file, Path(file).stem, Path(file).name, f"runs/{file}", f"runs/{Path(file).stem}", str(index),
              f"runs/{index}"]
    return [n.strip("/") for n in dict.fromkeys(names)]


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


# ---------------------------------------------------------------------------------------
# Tables: the report's numbers as rows of text, shared by the HTML page and the PDF so
# that both show the same content.
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Table:
    """A titled table of already formatted cells; ``numeric[j]`` right-aligns column j.

    A row whose first cell starts with ``"§ "`` is a group heading spanning the table.
    """

    key: str
    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    numeric: tuple[bool, ...] = ()
    note: str = ""


GROUP = "§ "

#: Parameters of params.json: (section, name, symbol, unit, meaning). Units as in model.md.
PARAMETER_ROWS: tuple[tuple[str, str, str, str, str], ...] = (
    ("motor", "K", "K", "mm/(s² V)", "equivalent motor constant kd km / m"),
    ("motor", "c_v", "c_v", "V s/mm", "viscous friction at high speed"),
    ("motor", "f_c", "f_c", "V", "Coulomb friction at high speed"),
    ("motor", "offset", "offset", "V", "constant disturbance (gravity, cable)"),
    ("friction", "a0", "a0", "V", "Coulomb level"),
    ("friction", "a1", "a1", "V", "Stribeck excess over Coulomb"),
    ("friction", "v0", "v0", "mm/s", "Stribeck velocity"),
    ("friction", "a2", "a2", "V s/mm", "viscous coefficient"),
    ("friction", "a3", "a3", "V", "extra friction, negative direction (static stage)"),
    ("friction", "sigma0", "σ0", "V/mm", "bristle stiffness"),
    ("friction", "sigma1", "σ1", "V s/mm", "bristle damping"),
    ("friction", "a3_dyn", "a3'", "V", "extra friction, negative direction (dynamic stage)"),
    ("friction", "vb", "vb", "mm/s", "width of the asymmetry ramp (chosen, not fitted)"),
)

#: Name suffixes that carry a unit (longest first) and how the unit is printed.
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_mm_per_s2_V", "mm/(s² V)"), ("_V_s_per_mm", "V s/mm"), ("_V_per_mm", "V/mm"), ("_mm_per_s2", "mm/s²"),
    ("_mm_per_s", "mm/s"), ("_mm_s2", "mm/s²"), ("_mm_s", "mm/s"), ("_per_cycle", "1/cycle"), ("_percent", "%"),
    ("_V2", "V²"), ("_mm2", "mm²"), ("_hz", "Hz"), ("_Hz", "Hz"), ("_um", "µm"), ("_ms", "ms"), ("_mm", "mm"),
    ("_rad", "rad"), ("_V", "V"), ("_s", "s"),
)

STAGE_SECTIONS = {"ripple": "2.3 force ripple", "rigid": "2.4 rigid body", "static": "2.5 static friction",
                  "dynamic": "2.5 dynamic friction"}


def pretty_key(key: str) -> str:
    """``rms_before_mm`` -> ``rms before (mm)``; keys without a unit suffix just lose underscores."""
    for suffix, unit in UNIT_SUFFIXES:
        if key.endswith(suffix) and len(key) > len(suffix):
            return f"{key[:-len(suffix)].replace('_', ' ')} ({unit})"
    return key.replace("_", " ")


def fmt_number(value: Any, digits: int = 4) -> str:
    """A cell: numbers to ``digits`` significant figures, booleans yes/no, None as an em dash."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value != 0 and (abs(value) >= 1e6 or abs(value) < 1e-4):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(f"({fmt_number(v, digits)})" if isinstance(v, (list, tuple)) else fmt_number(v, digits)
                         for v in value) if value else "—"
    if isinstance(value, Mapping):
        return "; ".join(f"{pretty_key(str(k))} = {fmt_number(v, digits)}" for k, v in value.items())
    return str(value)


def _flatten(mapping: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.extend(_flatten(value, f"{name} / "))
        else:
            out.append((name, value))
    return out


def _std(section: Mapping[str, Any], name: str, unit: str) -> Any:
    """Standard deviation of ``name`` in an uncertainty section: by plain name, or by the
    stages' ``<name>_<unit>`` key (``a2_V_s_per_mm``, static.py)."""
    for key in (name, f"{name}_{unit.replace(' ', '_').replace('/', '_per_')}"):
        if key in section:
            return section[key]
    return None


def _harmonic_std(section: Mapping[str, Any], order: int, name: str) -> Any:
    harmonics = section.get("harmonics")
    if isinstance(harmonics, list):
        for h in harmonics:
            if isinstance(h, Mapping) and h.get("order") == order and name in h:
                return h[name]
    for key in (f"{name}_{order}", f"{name}{order}", f"order{order}_{name}"):
        if key in section:
            return section[key]
    by_order = section.get(str(order))
    if isinstance(by_order, Mapping):
        return by_order.get(name)
    return None


def _unc_section(unc: Mapping[str, Any], *names: str) -> dict[str, Any]:
    """The uncertainty entries of a params.json section, also looked up under the stage names
    (``friction`` = ``static`` + ``dynamic``), first found wins."""
    out: dict[str, Any] = {}
    for name in names:
        sec = unc.get(name)
        if isinstance(sec, Mapping):
            for key, value in sec.items():
                out.setdefault(str(key), value)
    return out


def parameter_table(data: ReportData) -> Table:
    """Identified parameters with units and, where known, standard deviations."""
    params = data.params_dict
    unc = data.uncertainty
    rows: list[tuple[str, ...]] = []

    def std_cell(value: Any) -> str:
        return fmt_number(float(value), 2) if is_number(value) else ""

    motor = params.get("motor")
    if isinstance(motor, Mapping):
        rows.append((GROUP + "Rigid body (2.4, eq. 21-28)",))
        sec = _unc_section(unc, "motor", "rigid")
        for section, name, symbol, unit, meaning in PARAMETER_ROWS:
            if section == "motor" and name in motor:
                rows.append((symbol, fmt_number(motor[name], 5), std_cell(_std(sec, name, unit)), unit, meaning))
    ripple = data.params.ripple
    if ripple is not None:
        rows.append((GROUP + "Force ripple (2.3, eq. 16-17)",))
        sec = _unc_section(unc, "ripple")
        rows.append(("P", fmt_number(ripple.period, 5), std_cell(_std(sec, "period", "mm")), "mm",
                     "fundamental spatial period"))
        for h in ripple.harmonics:
            n = h.order
            rows.append((f"a_{n}", fmt_number(h.a, 4), std_cell(_harmonic_std(sec, n, "a")), "V/V",
                         f"order {n}: amplitude growth with the nominal control"))
            rows.append((f"b_{n}", fmt_number(h.b, 4), std_cell(_harmonic_std(sec, n, "b")), "V",
                         f"order {n}: amplitude at zero control"))
            rows.append((f"q_{n}", fmt_number(h.phase, 4), std_cell(_harmonic_std(sec, n, "phase")), "rad",
                         f"order {n}: phase"))
    friction = params.get("friction")
    if isinstance(friction, Mapping):
        rows.append((GROUP + "LuGre friction (2.5, eq. 29, 37, 38)",))
        sec = _unc_section(unc, "friction", "static", "dynamic")
        for section, name, symbol, unit, meaning in PARAMETER_ROWS:
            if section == "friction" and name in friction:
                rows.append((symbol, fmt_number(friction[name], 5), std_cell(_std(sec, name, unit)), unit, meaning))
    return Table("parameters", "Identified parameters", ("parameter", "value", "± std", "unit", "meaning"),
                 tuple(rows), (False, True, True, False, False),
                 note="± std: standard deviation from the stage's fit where it is known; blank where it is not.")


def campaign_table(data: ReportData) -> Table:
    rows = []
    for r in data.campaign_summary:
        warnings = r.get("warnings") or []
        if isinstance(warnings, str):
            warnings = [warnings]
        rows.append((str(r.get("file", "")), str(r.get("kind", "")), fmt_number(r.get("samples")),
                     fmt_number(r.get("sample_time_ms"), 3), fmt_number(r.get("duration_s"), 4),
                     fmt_number(r.get("travel_mm"), 4), fmt_number(r.get("speed_min_mm_s"), 4),
                     fmt_number(r.get("speed_max_mm_s"), 4), fmt_number(r.get("u_min_V"), 3),
                     fmt_number(r.get("u_max_V"), 3), "; ".join(str(w) for w in warnings)))
    return Table("campaign", "Campaign runs",
                 ("run file", "kind", "samples", "T (ms)", "duration (s)", "travel (mm)", "v min (mm/s)",
                  "v max (mm/s)", "u min (V)", "u max (V)", "warnings"),
                 tuple(rows), (False, False) + (True,) * 8 + (False,),
                 note="" if rows else "params.json carries no campaign summary.")


def kinds_line(data: ReportData) -> str:
    """``5 ripple, 1 rigid, ...`` in the order of the campaign format, with total duration."""
    counts: dict[str, int] = {}
    total = 0.0
    for r in data.campaign_summary:
        counts[str(r.get("kind", "?"))] = counts.get(str(r.get("kind", "?")), 0) + 1
        if is_number(r.get("duration_s")):
            total += float(r["duration_s"])
    if not counts:
        return "no campaign summary in params.json"
    parts = ", ".join(f"{n} {k}" for k, n in counts.items())
    return f"{sum(counts.values())} runs ({parts}), {total:.1f} s of data"


def warnings_count(data: ReportData) -> int:
    n = 0
    for r in data.campaign_summary:
        w = r.get("warnings") or []
        n += 1 if isinstance(w, str) else len(w)
    return n


def stages_table(data: ReportData) -> Table:
    """Each identification stage (ran or skipped, and why), then the validation."""
    rows = []
    names = list(STAGE_ORDER) + [n for n in data.stages if n not in STAGE_ORDER]
    runtime = data.provenance.get("runtime")
    seconds = runtime.get("stage_seconds", {}) if isinstance(runtime, Mapping) else {}
    for name in names:
        st = data.stage(name)
        reason = st.reason
        if st.ran and not reason and is_number(seconds.get(name)):
            reason = f"took {float(seconds[name]):.1f} s"
        rows.append((name, STAGE_SECTIONS.get(name, ""), "ran" if st.ran else st.status, reason))
    if data.validation is None:
        rows.append(("validation", "2.6 closed-loop validation", "not run", f"no {VALIDATE_FILE} in the folder"))
    else:
        skipped = data.validation.get("skipped") or []
        kinds = ", ".join(dict.fromkeys(str(r.get("kind")) for r in skipped if isinstance(r, Mapping)))
        text = f"{len(data.validation_runs)} run(s) replayed"
        if skipped:
            text += f"; {len(skipped)} not validated ({kinds})"
        rows.append(("validation", "2.6 closed-loop validation", "ran" if data.validation_runs else "no runs", text))
    return Table("stages", "Identification stages", ("stage", "dissertation section", "status", "reason"),
                 tuple(rows), (False, False, False, False))


VALIDATION_COLUMNS = (("fit_percent", "fit (%)"), ("fit_signal", "fit on"), ("rmse_mm", "RMSE (mm)"),
                      ("nrmse", "NRMSE"), ("max_error_mm", "max error (mm)"), ("fit_x_percent", "fit x (%)"),
                      ("fit_u_percent", "fit u (%)"))


def validation_table(data: ReportData) -> Table:
    rows = []
    for run in data.validation_runs:
        m = run.metrics
        rows.append((run.file, run.kind) + tuple(fmt_number(m.get(key)) for key, _ in VALIDATION_COLUMNS))
    note = ("fit % = 100 (1 - ||y - ŷ|| / ||y - mean y||) of the replay against the measurement, on x (step, "
            "open loop) or on the tracking error r - x (tracking); NRMSE = ||y - ŷ|| / ||y - mean y||.")
    return Table("validation", "Validation runs (replayed on the identified model)",
                 ("run file", "kind") + tuple(label for _, label in VALIDATION_COLUMNS), tuple(rows),
                 (False, False, True, False, True, True, True, True, True), note=note)


def _paired_table(key: str, title: str, block: Mapping[str, Any]) -> list[Table]:
    """A metrics block with ``measured``/``replayed`` sub-objects as a side-by-side table, other
    entries as name/value rows."""
    tables = []
    meas = block.get("measured") if isinstance(block.get("measured"), Mapping) else {}
    rep = block.get("replayed") if isinstance(block.get("replayed"), Mapping) else {}
    if meas or rep:
        names = list(dict.fromkeys([*meas.keys(), *rep.keys()]))
        rows = tuple((pretty_key(n), fmt_number(meas.get(n)), fmt_number(rep.get(n))) for n in names)
        tables.append(Table(key, title, ("metric", "measured", "replayed"), rows, (False, True, True)))
    other = {k: v for k, v in block.items() if k not in ("measured", "replayed")}
    if other:
        rows = tuple((" / ".join(pretty_key(p) for p in name.split(" / ")), fmt_number(v))
                     for name, v in _flatten(other))
        tables.append(Table(key + "_other", title + ": test settings and verdicts", ("metric", "value"), rows,
                            (False, True)))
    return tables


def validation_detail_tables(data: ReportData) -> list[Table]:
    """Step (2.6.1) and tracking (2.6.2) metrics of each run, measured beside replayed."""
    out: list[Table] = []
    for run in data.validation_runs:
        for kind, title in (("step", "Closed-loop oscillation test (2.6.1)"), ("tracking", "Tracking test (2.6.2)")):
            block = run.metrics.get(kind)
            if isinstance(block, Mapping) and block:
                out.extend(_paired_table(f"{kind}_{len(out)}", f"{title}, {run.file}", block))
    skipped = (data.validation or {}).get("skipped") or []
    rows = tuple((str(s.get("file", "")), str(s.get("kind", "")), str(s.get("reason", "")))
                 for s in skipped if isinstance(s, Mapping))
    notes = tuple((run.file, run.kind, "; ".join(str(n) for n in run.metrics.get("notes") or []))
                  for run in data.validation_runs if run.metrics.get("notes"))
    if rows or notes:
        out.append(Table("validation_notes", "Validation: runs left out and notes", ("run file", "kind", "reason / note"),
                         rows + notes, (False, False, False)))
    return out


def provenance_tables(data: ReportData) -> list[Table]:
    """Tool version, seed, optimiser settings (flattened), and the input files' SHA-256."""
    prov = dict(data.provenance)
    hashes: Mapping[str, Any] = {}
    for key in ("input_hashes_sha256", "input_sha256", "input_hashes", "inputs", "dataset_hashes"):
        if isinstance(prov.get(key), Mapping):
            hashes = prov.pop(key)
            break
    rows = tuple((" / ".join(name.split(" / ")), fmt_number(v, 6)) for name, v in _flatten(prov))
    if data.validation is not None and isinstance(data.validation.get("provenance"), Mapping):
        rows += tuple((f"validate.json / {name}", fmt_number(v, 6))
                      for name, v in _flatten(data.validation["provenance"]))
    out = [Table("provenance", "Provenance", ("item", "value"), rows, (False, False),
                 note="" if rows else "params.json carries no provenance.")]
    if hashes:
        out.append(Table("hashes", "Input files (SHA-256)", ("file", "sha256"),
                         tuple((str(k), str(v)) for k, v in hashes.items()), (False, False)))
    return out


def highlights(data: ReportData) -> list[tuple[str, str]]:
    """The few numbers a reader looks for first: (label, value with unit)."""
    out: list[tuple[str, str]] = []
    p = data.params
    if p.motor is not None:
        out.append(("motor constant K", f"{p.motor.K:.2f} mm/(s² V)"))
    if p.ripple is not None:
        orders = ", ".join(str(h.order) for h in p.ripple.harmonics)
        out.append(("ripple period P", f"{p.ripple.period:.3f} mm, orders {orders}"))
    if p.friction is not None:
        out.append(("Coulomb + Stribeck", f"a0 = {p.friction.a0:.4g} V, a1 = {p.friction.a1:.4g} V"))
        if p.friction.sigma0 is not None:
            out.append(("bristles", f"σ0 = {p.friction.sigma0:.4g} V/mm, σ1 = {p.friction.sigma1:.4g} V s/mm"))
    fits = [(r.file, r.metrics.get("fit_percent")) for r in data.validation_runs if is_number(r.metrics.get("fit_percent"))]
    if fits:
        worst = min(fits, key=lambda f: f[1])
        out.append(("worst validation fit", f"{worst[1]:.1f} % ({worst[0]})"))
    for run in data.runs_of("tracking"):
        block = run.metrics.get("tracking")
        if isinstance(block, Mapping) and isinstance(block.get("measured"), Mapping):
            red = block["measured"].get("reduction_rms")
            if is_number(red):
                out.append(("tracking error reduction", f"{red:.1f}× rms with compensation ({run.file})"))
    return out
