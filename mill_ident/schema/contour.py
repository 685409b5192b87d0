"""The contour document: contour.json (schema ``mill-ident/contour/1``) and contour.h5.

contour.json holds, in this order::

    schema      "mill-ident/contour/1"
    cases       one entry per simulated run, in run order:
                id, path, feed_mm_s, case (nominal|payload|step), controller (pid|dsmcc),
                contour_error_um {max, mean, std} (dissertation 3.4.1 from the exact error),
                saturated_samples, samples, duration_s, path_length_mm,
                u_max_V {X, Y}, dissertation {max, mean, std} (um, null where the text gives none)
                R^3 cases (ch. 4) add frame, estimate, frame_cost_max and u_max_V.Z
    axes        X, Y: {source (file name or "twin"), K_mm_s2_V, plant (the params.json model part)}
    settings    the rig and controller settings (`simulate.ContourSettings.to_dict`)
    provenance  tool, tool_version, input_hashes {file: sha256}, seed, suite (name or null),
                runtime {wall_time_s, workers} (what depends on the machine)

contour.h5 has one group per case (`names.contour_group`) with the datasets
`names.CONTOUR_DATASETS`. `read_contour` checks every key and type and raises
`ParamsError` naming the file and the key; it never guesses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..atomic import atomic_path, write_json_atomic
from ..errors import ParamsError
from . import names
from .artifacts import read_all, write_datasets
from .checks import Checker, read_result_json

DOCUMENT_KEYS = ("schema", "cases", "axes", "settings", "provenance")
CASE_KEYS = ("id", "path", "feed_mm_s", "case", "controller", "contour_error_um", "saturated_samples", "samples",
             "duration_s", "path_length_mm", "u_max_V", "dissertation")
METRIC_KEYS = ("max", "mean", "std")
AXIS_KEYS = ("source", "K_mm_s2_V", "plant")
PROVENANCE_KEYS = ("tool", "tool_version", "input_hashes", "seed", "suite", "runtime")
CASE_NAMES = ("nominal", "payload", "step")
CONTROLLER_NAMES = ("pid", "dsmcc")
#: R^3 cases (dissertation ch. 4, `contour.r3_suite`): their controllers, and the optional keys
#: frame (trihedron|optimized), estimate (linear|substitute), frame_cost_max (eq. 96, -).
#: u_max_V and axes then carry Z as well.
R3_CONTROLLER_NAMES = ("task-frame", "task-frame+ismc")
OPTIONAL_CASE_KEYS = ("frame", "estimate", "frame_cost_max")
FRAME_NAMES = ("trihedron", "optimized")
ESTIMATE_NAMES = ("linear", "substitute")


@dataclass(frozen=True)
class ContourCaseRecord:
    """One run of contour.json. Errors in um, feed mm/s, times s, lengths mm, commands V."""

    id: str
    path: str
    feed_mm_s: float
    case: str
    controller: str
    contour_error_um: Mapping[str, float]  # max, mean, std
    saturated_samples: int
    samples: int
    duration_s: float
    path_length_mm: float
    u_max_V: Mapping[str, float]  # X, Y (and Z in R^3)
    dissertation: Mapping[str, float | None] | None = None
    frame: str | None = None  # R^3 only (OPTIONAL_CASE_KEYS)
    estimate: str | None = None
    frame_cost_max: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The entry of contour.json's ``cases``."""
        out = {"id": self.id, "path": self.path, "feed_mm_s": self.feed_mm_s, "case": self.case,
               "controller": self.controller,
               "contour_error_um": {k: float(self.contour_error_um[k]) for k in METRIC_KEYS},
               "saturated_samples": int(self.saturated_samples), "samples": int(self.samples),
               "duration_s": float(self.duration_s), "path_length_mm": float(self.path_length_mm),
               "u_max_V": {a: float(self.u_max_V[a]) for a in ("X", "Y", "Z") if a in self.u_max_V},
               "dissertation": None if self.dissertation is None else dict(self.dissertation)}
        for key in OPTIONAL_CASE_KEYS:
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


@dataclass(frozen=True, eq=False)
class ContourDocument:
    """contour.json as a typed document. ``source`` is the file it was read from (None when built)."""

    cases: tuple[ContourCaseRecord, ...]
    axes: Mapping[str, Mapping[str, Any]]
    settings: Mapping[str, Any]
    provenance: Mapping[str, Any]
    source: Path | None = field(default=None, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """contour.json as a JSON object, keys in `DOCUMENT_KEYS` order."""
        return {"schema": names.CONTOUR_SCHEMA, "cases": [c.to_dict() for c in self.cases],
                "axes": {a: dict(v) for a, v in self.axes.items()}, "settings": dict(self.settings),
                "provenance": dict(self.provenance)}

    def case(self, case_id: str) -> ContourCaseRecord:
        """The case of id ``case_id``; KeyError if there is none."""
        for c in self.cases:
            if c.id == case_id:
                return c
        raise KeyError(case_id)

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "contour.json") -> "ContourDocument":
        """Strict reader: every key of `DOCUMENT_KEYS` present, nothing unknown, types checked."""
        c = Checker(source, ParamsError)
        c.document(data, names.CONTOUR_SCHEMA, DOCUMENT_KEYS, DOCUMENT_KEYS)
        cases = []
        seen = set()
        for i, entry in enumerate(c.sequence(data, "cases")):
            where = f"cases[{i}]"
            if not isinstance(entry, Mapping):
                raise c.fail(where, "must be an object")
            c.keys(entry, CASE_KEYS + OPTIONAL_CASE_KEYS, where)
            for key in CASE_KEYS:
                c.required(entry, key, where)
            case_id = c.text(entry, "id", where)
            if case_id in seen:
                raise c.fail(f"{where}.id", f"repeats {case_id!r}")
            seen.add(case_id)
            case = c.text(entry, "case", where)
            if case not in CASE_NAMES:
                raise c.fail(f"{where}.case", f"is {case!r}, expected one of {', '.join(CASE_NAMES)}")
            controller = c.text(entry, "controller", where)
            if controller not in CONTROLLER_NAMES + R3_CONTROLLER_NAMES:
                raise c.fail(f"{where}.controller", f"is {controller!r}, expected one of "
                             f"{', '.join(CONTROLLER_NAMES + R3_CONTROLLER_NAMES)}")
            r3 = _r3_keys(c, entry, where)
            metrics = _numbers(c, c.mapping(entry, "contour_error_um", where), METRIC_KEYS, f"{where}.contour_error_um")
            u_block = c.mapping(entry, "u_max_V", where)
            u_max = _numbers(c, u_block, ("X", "Y", "Z") if "Z" in u_block else ("X", "Y"), f"{where}.u_max_V")
            diss = entry["dissertation"]
            if diss is not None:
                if not isinstance(diss, Mapping):
                    raise c.fail(f"{where}.dissertation", "must be an object or null")
                c.keys(diss, METRIC_KEYS, f"{where}.dissertation")
                diss = {k: c.number_or_null(diss.get(k), f"{where}.dissertation.{k}") for k in METRIC_KEYS}
            saturated = c.integer(entry, "saturated_samples", where)
            samples = c.integer(entry, "samples", where)
            if saturated < 0 or samples < 1:
                raise c.fail(where, f"needs saturated_samples >= 0 and samples >= 1, got {saturated}, {samples}")
            cases.append(ContourCaseRecord(
                id=case_id, path=c.text(entry, "path", where), feed_mm_s=_number(c, entry, "feed_mm_s", where),
                case=case, controller=controller, contour_error_um=metrics, saturated_samples=saturated,
                samples=samples, duration_s=_number(c, entry, "duration_s", where),
                path_length_mm=_number(c, entry, "path_length_mm", where), u_max_V=u_max, dissertation=diss, **r3))
        axes = c.mapping(data, "axes")
        c.keys(axes, ("X", "Y", "Z"), "axes")
        for a in ("X", "Y", "Z") if "Z" in axes else ("X", "Y"):
            ax = c.mapping(axes, a, "axes")
            c.keys(ax, AXIS_KEYS, f"axes.{a}")
            c.text(ax, "source", f"axes.{a}")
            _number(c, ax, "K_mm_s2_V", f"axes.{a}")
            c.mapping(ax, "plant", f"axes.{a}")
        settings = c.mapping(data, "settings")
        prov = c.mapping(data, "provenance")
        c.keys(prov, PROVENANCE_KEYS, "provenance")
        for key in PROVENANCE_KEYS:
            c.required(prov, key, "provenance")
        c.text(prov, "tool", "provenance")
        c.text(prov, "tool_version", "provenance")
        c.hashes(prov, "input_hashes", "provenance")
        c.integer(prov, "seed", "provenance")
        if prov["suite"] is not None and not isinstance(prov["suite"], str):
            raise c.fail("provenance.suite", f"must be a string or null, got {prov['suite']!r}")
        c.mapping(prov, "runtime", "provenance")
        return cls(cases=tuple(cases), axes=axes, settings=settings, provenance=prov, source=Path(source))


def _r3_keys(c: Checker, entry: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The optional R^3 keys of a case (`OPTIONAL_CASE_KEYS`), checked; {} when absent."""
    out: dict[str, Any] = {}
    for key, allowed in (("frame", FRAME_NAMES), ("estimate", ESTIMATE_NAMES)):
        if key in entry:
            value = c.text(entry, key, where)
            if value not in allowed:
                raise c.fail(f"{where}.{key}", f"is {value!r}, expected one of {', '.join(allowed)}")
            out[key] = value
    if "frame_cost_max" in entry:
        out["frame_cost_max"] = _number(c, entry, "frame_cost_max", where)
    return out


def _number(c: Checker, data: Mapping[str, Any], key: str, where: str) -> float:
    value = c.number_or_null(c.required(data, key, where), f"{where}.{key}")
    if value is None:
        raise c.fail(f"{where}.{key}", "must be a number, got null")
    return value


def _numbers(c: Checker, data: Mapping[str, Any], keys: tuple[str, ...], where: str) -> dict[str, float]:
    c.keys(data, keys, where)
    return {k: _number(c, data, k, where) for k in keys}


def write_contour(document: ContourDocument, out_dir: str | Path, signals: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, Path]:
    """Write contour.h5 then contour.json into ``out_dir``, each atomically; return their paths.

    signals: case id -> {dataset name of `names.CONTOUR_DATASETS`: array}. contour.json goes
    last: its presence means the result is complete. An unknown dataset name is refused
    (ParamsError) before anything is written.
    """
    for case_id, datasets in signals.items():
        unknown = sorted(set(datasets) - set(names.CONTOUR_DATASETS) - set(names.CONTOUR_R3_DATASETS))
        if unknown:
            raise ParamsError(f"{names.CONTOUR_SIGNALS_FILE}: case {case_id}: dataset(s) {', '.join(unknown)} are not "
                              f"declared in mill_ident.schema.names.CONTOUR_DATASETS")
    flat = {f"{names.contour_group(case_id)}/{name}": np.asarray(value)
            for case_id, datasets in signals.items() for name, value in datasets.items()}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    h5_path = out / names.CONTOUR_SIGNALS_FILE
    with atomic_path(h5_path) as tmp:
        write_datasets(tmp, flat, schema=names.CONTOUR_SIGNALS_SCHEMA, campaign="contour")
    json_path = out / names.CONTOUR_FILE
    write_json_atomic(json_path, document.to_dict())
    return {"contour": json_path, "signals": h5_path}


def read_contour(path: str | Path) -> ContourDocument:
    """The contour document of a result folder or of a contour.json; ParamsError naming the file when unusable."""
    p, data = read_result_json(path, names.CONTOUR_FILE, command="contour", error=ParamsError)
    return ContourDocument.from_dict(data, source=str(p))


def read_contour_signals(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """contour.h5 (a file or a result folder holding one): case id -> {dataset: array}."""
    p = Path(path)
    if p.is_dir():
        p = p / names.CONTOUR_SIGNALS_FILE
    flat = read_all(p, names.CONTOUR_SIGNALS_SCHEMA)
    out: dict[str, dict[str, np.ndarray]] = {}
    for key, value in flat.items():
        parts = key.strip("/").split("/")
        if len(parts) == 3 and parts[0] == "cases":
            out.setdefault(parts[1], {})[parts[2]] = value
    return out
