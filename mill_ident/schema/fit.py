"""The fit document: params.json (campaign-format.md, schema ``mill-ident/params/1``) and fit.h5.

params.json holds, in this order::

    schema, campaign, motor, ripple, friction   the model (`Params`; a stage that did not run
                                                leaves its section out)
    intervals           {"level": 0.95, <section>: {<name>: [low, high]}}, or {} when none is known
    poorly_determined   {"<section>.<name>": "why"}
    uncertainty         <section>: {<name>: standard deviation or null}; ripple also
                        "harmonics": [{order, a, b, phase}, ...]
    results             <stage>: the numbers the report and the CLI show, typed (schema/results.py
                        `FitResults`), one object per stage that ran
    diagnostics         <stage>: what the stage reports (JSON for people; nothing reads it back)
    stages              <stage>: {status "ok"|"skipped", reason, and for a stage that ran
                        success, message, nit, nfev}
    provenance          tool, tool_version, input_hashes {file: sha256}, seed, settings,
                        optimiser {<stage>: ...}, runtime (what depends on the machine:
                        stage_seconds {<stage>: s}, the stages' wall times and threads, and
                        machine: python, numpy, scipy, numba versions, the BLAS libraries and
                        their kernels, the CPU's SIMD level; see `MachineProvenance`)
    campaign_summary    one `InspectRow` per run
    units               optional: the campaign's units, when not the default linear mm and V
    warnings            optional: [{class, stage, run, subject, message}], when there is any
    excluded            optional: [{"file", "reason"}] of the runs the user left out
                        (``enabled = false``, ``--runs``), when there is any; information, not
                        warnings

Parameter names are the plain keys of the registry (`mill_ident.model.registry`).
`read_fit` checks the schema id, every required key and every parameter name, and raises
`ParamsError` naming the file and the key; it never guesses a key or a default.
"""

from __future__ import annotations

import hashlib
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from .. import __version__
from ..atomic import ResultTransaction, json_text
from ..campaign.inspect import InspectRow
from ..errors import MillIdentError, ParamsError, StageError
from ..identify.result import jsonable as _jsonable
from ..identify.warnings import FitWarning, read_warnings
from ..units import DEFAULT_UNITS, CampaignUnits
from ..limits import MAX_HARMONIC_ORDER
from ..model.params import Params
from ..model.registry import HARMONIC_FIELDS, PARAMETERS, ParameterSpec, parameters_of
from . import names
from .checks import Checker, read_result_json
from .results import FitResults, read_results
from .artifacts import ArtifactFile, attribute_text, check_schema, hdf5_bytes, read_all, write_datasets

if TYPE_CHECKING:
    from ..identify.pipeline import FitResult

#: Probability of the intervals the document states (campaign-format.md).
INTERVAL_LEVEL = 0.95

#: Diagnostics that describe the run, not the result: kept in provenance.runtime, so that
#: params.json is identical for a given seed whatever the machine or thread count.
RUNTIME_DIAGNOSTICS = ("wall_time_s", "threads", "seconds", "elapsed_s")

#: Top-level keys of params.json, in file order.
DOCUMENT_KEYS = ("schema", "campaign", "motor", "ripple", "friction", "intervals", "poorly_determined",
                 "uncertainty", "results", "diagnostics", "stages", "provenance", "campaign_summary")
#: Keys after `DOCUMENT_KEYS`, written only when they say something (issue 14): ``units`` when not
#: the default linear mm and V, ``warnings`` (identify/warnings.py `FitWarning.to_dict`) when there
#: is at least one, ``excluded`` (the runs the user left out, `Campaign.excluded`: ``enabled = false``
#: in campaign.toml or not matched by ``--runs``; a list of {"file", "reason"}) when there is at least
#: one. A document without them has the default units, no warnings and every run of the campaign used.
#: Excluded runs are the user's choice: information, not warnings (``fit --strict`` ignores them).
OPTIONAL_DOCUMENT_KEYS = ("units", "warnings", "excluded")
#: Keys of one ``excluded`` entry.
EXCLUDED_KEYS = ("file", "reason")
_MODEL_SECTIONS = ("motor", "ripple", "friction")
_REQUIRED_KEYS = tuple(k for k in DOCUMENT_KEYS if k not in _MODEL_SECTIONS)
_PROVENANCE_KEYS = ("tool", "tool_version", "input_hashes", "seed", "settings", "optimiser", "runtime")
_MACHINE_KEYS = ("python", "numpy", "scipy", "numba", "blas", "simd_level", "simd_features")
_BLAS_KEYS = ("internal_api", "version", "architecture", "num_threads")
_HARMONIC_KEYS = tuple(f.name for f in HARMONIC_FIELDS)
_SUMMARY_KEYS = tuple(InspectRow.__dataclass_fields__)


@dataclass(frozen=True)
class StageRecord:
    """What params.json says of one stage: status "ok" (it ran) or "skipped" (with the reason).

    For a stage that ran: ``success`` (False: the fit is not usable, ``message`` says why),
    ``message``, iterations ``nit`` and evaluations ``nfev``; None for a skipped stage.
    """

    name: str
    status: str
    reason: str = ""
    success: bool | None = None
    message: str = ""
    nit: int | None = None
    nfev: int | None = None

    @property
    def ran(self) -> bool:
        """True when the stage ran."""
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """The ``stages.<name>`` entry of params.json."""
        out: dict[str, Any] = {"status": self.status, "reason": self.reason}
        if self.ran:
            out.update(success=self.success, message=self.message, nit=self.nit, nfev=self.nfev)
        return out


@dataclass(frozen=True)
class ParameterValue:
    """One identified number for a table: its registry entry, value and standard deviation.

    ``order`` is the harmonic order for the per-harmonic fields a, b, phase (None otherwise).
    ``interval``: its (low, high) at the document's `FitDocument.interval_level`, None where
    none is stated; ``flag``: why the campaign does not determine it (``poorly_determined``),
    None when it is not flagged.
    """

    spec: ParameterSpec
    value: float
    std: float | None
    order: int | None = None
    interval: tuple[float, float] | None = None
    flag: str | None = None

    @property
    def label(self) -> str:
        """``K``, ``sigma0``; per harmonic ``a_2``, ``phase_6``."""
        return self.spec.name if self.order is None else f"{self.spec.name}_{self.order}"

    def interval_text(self) -> str:
        """``[low, high]`` with enough significant digits to tell the bounds apart; "" without one."""
        if self.interval is None:
            return ""
        low, high = self.interval
        digits = 4
        width, size = high - low, max(abs(low), abs(high))
        if width > 0 and size > 0 and np.isfinite(size / width):
            digits = int(min(8, max(4, np.ceil(np.log10(size / width)) + 2)))
        return f"[{low:.{digits}g}, {high:.{digits}g}]"


@dataclass(frozen=True)
class BlasLibrary:
    """One BLAS library loaded in the fitting process, as threadpoolctl's ``threadpool_info()`` reports it.

    ``internal_api``: "openblas", "mkl", "blis", ...; ``version``: the library's (None when it
    does not say); ``architecture``: the kernel it chose for this CPU (OpenBLAS' core name,
    e.g. "Haswell", "SkylakeX"; None when the library does not say); ``num_threads``: its
    thread pool's size. Two machines whose BLAS kernels differ can round a product differently
    in the last bit (experiments/README.md, "BLAS kernels").
    """

    internal_api: str
    version: str | None
    architecture: str | None
    num_threads: int

    def to_dict(self) -> dict[str, Any]:
        """One entry of ``provenance.runtime.machine.blas``."""
        return {"internal_api": self.internal_api, "version": self.version, "architecture": self.architecture,
                "num_threads": self.num_threads}


@dataclass(frozen=True)
class MachineProvenance:
    """Where a fit was computed: the numerical libraries' versions, the BLAS kernels, the CPU's SIMD level.

    ``blas`` is sorted by library and version (not by the order the process loaded them in).
    ``simd_level`` is the highest of numpy's baseline and dispatched CPU feature groups this CPU
    has (numpy 2: "X86_V2", "X86_V3" for AVX2 + FMA, "X86_V4" for AVX-512; numpy 1.26: e.g.
    "AVX2", "AVX512_SKX"); ``simd_features`` all of them, lowest first. ``provenance.runtime.machine``
    of params.json; like the rest of ``runtime`` it describes the run, not the result.
    """

    python: str
    numpy: str
    scipy: str
    numba: str
    blas: tuple[BlasLibrary, ...]
    simd_level: str
    simd_features: tuple[str, ...]

    @classmethod
    def current(cls) -> "MachineProvenance":
        """The machine and libraries of this process (the BLAS libraries numpy and scipy.linalg load)."""
        import numba
        import scipy.linalg  # scipy's own BLAS is loaded with scipy.linalg: threadpoolctl sees it then
        from threadpoolctl import threadpool_info

        blas = sorted((BlasLibrary(internal_api=str(info.get("internal_api")),
                                   version=_text_or_none(info.get("version")),
                                   architecture=_text_or_none(info.get("architecture")),
                                   num_threads=int(info.get("num_threads", 0)))
                       for info in threadpool_info() if info.get("user_api") == "blas"),
                      key=lambda b: (b.internal_api, b.version or "", b.architecture or ""))  # not load order
        simd = np.__config__.CONFIG["SIMD Extensions"]
        features = tuple(str(f) for f in [*simd["baseline"], *simd["found"]])
        return cls(python=platform.python_version(), numpy=np.__version__, scipy=scipy.__version__,
                   numba=numba.__version__, blas=tuple(blas), simd_level=features[-1] if features else "none",
                   simd_features=features)

    def to_dict(self) -> dict[str, Any]:
        """``provenance.runtime.machine`` of params.json."""
        return {"python": self.python, "numpy": self.numpy, "scipy": self.scipy, "numba": self.numba,
                "blas": [b.to_dict() for b in self.blas], "simd_level": self.simd_level,
                "simd_features": list(self.simd_features)}


@dataclass(frozen=True)
class FitProvenance:
    """Where a fit came from: tool and version, input files' sha256, seed, settings, optimisers, runtime.

    ``runtime`` is what depends on the machine (times, threads); ``machine`` the machine itself,
    written inside ``runtime`` (``provenance.runtime.machine``); None for a params.json written
    before it was recorded.
    """

    tool: str
    tool_version: str
    input_hashes: Mapping[str, str]
    seed: int
    settings: Mapping[str, Any]
    optimiser: Mapping[str, Any]
    runtime: Mapping[str, Any]
    machine: MachineProvenance | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``provenance`` block of params.json."""
        runtime = dict(self.runtime)
        if self.machine is not None:
            runtime["machine"] = self.machine.to_dict()
        return {"tool": self.tool, "tool_version": self.tool_version, "input_hashes": dict(self.input_hashes),
                "seed": self.seed, "settings": dict(self.settings), "optimiser": dict(self.optimiser),
                "runtime": runtime}


@dataclass(frozen=True, eq=False)
class FitDocument:
    """A fit as params.json holds it. ``source`` is the params.json it was read from (None when built).

    ``results`` holds the numbers the report and the CLI show, typed (`FitResults`);
    ``diagnostics`` is the stages' JSON dump for people, which nothing reads back.
    """

    params: Params
    uncertainty: Mapping[str, Mapping[str, Any]]
    intervals: Mapping[str, Any]
    poorly_determined: Mapping[str, str]
    results: FitResults
    diagnostics: Mapping[str, Mapping[str, Any]]
    stages: Mapping[str, StageRecord]
    provenance: FitProvenance
    campaign_summary: tuple[InspectRow, ...]
    source: Path | None = field(default=None, compare=False)
    warnings: tuple[FitWarning, ...] = ()  # every warning of the fit (identify/warnings.py)
    units: CampaignUnits = DEFAULT_UNITS  # the campaign's units: every value is in units.x / units.u
    #: the runs the user left out, (file, reason), in campaign.toml order: information, not warnings
    excluded: tuple[tuple[str, str], ...] = ()

    def unit_of(self, spec: ParameterSpec) -> str:
        """The unit of a registry parameter in this fit's campaign units ("N·m s/deg" on a rotary axis)."""
        return self.units.label(spec.unit)

    @property
    def campaign(self) -> str:
        """The campaign's name."""
        return self.params.campaign

    @property
    def artifacts_path(self) -> Path:
        """fit.h5 beside the params.json this was read from."""
        if self.source is None:
            raise MillIdentError("this fit document was not read from a file: it has no fit.h5 beside it")
        return self.source.parent / names.FIT_ARTIFACTS_FILE

    def stage(self, name: str) -> StageRecord:
        """The record of stage ``name`` (every stage is listed in a valid document)."""
        return self.stages[name]

    def std(self, section: str, name: str) -> float | None:
        """Standard deviation of ``section.name``, None where the stage did not determine one."""
        return self.uncertainty.get(section, {}).get(name)

    @property
    def interval_level(self) -> float | None:
        """Probability of the stated intervals (0.95), None when the document states none."""
        level = self.intervals.get("level")
        return float(level) if level is not None else None

    @property
    def interval_method(self) -> str | None:
        """How the intervals were found ("bootstrap", "delta", ...), None when not said."""
        method = self.intervals.get("method")
        return str(method) if method is not None else None

    def interval(self, section: str, name: str) -> tuple[float, float] | None:
        """(low, high) of ``section.name`` at `interval_level`, None where none is stated."""
        pair = self.intervals.get(section, {}).get(name) if section in _MODEL_SECTIONS else None
        return (float(pair[0]), float(pair[1])) if pair is not None else None

    def flag(self, section: str, name: str) -> str | None:
        """Why the campaign does not determine ``section.name`` (``poorly_determined``), None if it does."""
        return self.poorly_determined.get(f"{section}.{name}")

    def flags(self) -> list[tuple[ParameterSpec, str]]:
        """Every ``poorly_determined`` entry as (registry spec, reason), in registry order."""
        return [(spec, self.poorly_determined[spec.qualified]) for spec in PARAMETERS
                if spec.qualified in self.poorly_determined]

    def harmonic_std(self, order: int, name: str) -> float | None:
        """Standard deviation of field ``name`` (a, b, phase) of the ripple harmonic of ``order``."""
        for h in self.uncertainty.get("ripple", {}).get("harmonics", ()):
            if h["order"] == order:
                return h[name]
        return None

    def parameter_values(self) -> list[ParameterValue]:
        """Every identified number in registry order (motor, ripple with its harmonics, friction),
        with its standard deviation, interval and flag where the document states them."""
        out: list[ParameterValue] = []
        p = self.params
        for section, obj in (("motor", p.motor), ("ripple", p.ripple), ("friction", p.friction)):
            if obj is None:
                continue
            for spec in parameters_of(section):
                value = getattr(obj, spec.name)
                if value is not None:
                    out.append(ParameterValue(spec, float(value), self.std(section, spec.name),
                                              interval=self.interval(section, spec.name),
                                              flag=self.flag(section, spec.name)))
            if section == "ripple":
                for h in obj.harmonics:
                    for spec in HARMONIC_FIELDS[1:]:
                        out.append(ParameterValue(spec, float(getattr(h, spec.name)),
                                                  self.harmonic_std(h.order, spec.name), order=h.order))
        return out

    # --- building and (de)serialising ------------------------------------------------------
    @classmethod
    def from_result(cls, result: "FitResult") -> "FitDocument":
        """The document of a pipeline result (`mill_ident.identify.identify`)."""
        uncertainty: dict[str, dict[str, Any]] = {}
        intervals: dict[str, dict[str, list[float]]] = {}
        methods: list[str] = []
        poorly_determined: dict[str, str] = {}
        diagnostics: dict[str, dict[str, Any]] = {}
        optimiser: dict[str, Any] = {}
        runtime_of: dict[str, dict[str, Any]] = {}
        stages: dict[str, StageRecord] = {}
        for name in names.STAGES:
            outcome = result.stages[name]
            stage = outcome.result
            if outcome.status != "ok" or stage is None:
                stages[name] = StageRecord(name, outcome.status, outcome.reason)
                continue
            # the stages word their messages in model.md's units (mm, µm, V): say them in the campaign's
            stages[name] = StageRecord(name, "ok", outcome.reason, bool(stage.success),
                                       result.units.label(str(stage.message)), int(stage.nit), int(stage.nfev))
            section = names.STAGE_SECTION[name]
            for key, value in _jsonable(stage.uncertainty).items():
                where, plain = names.stage_key(name, key)
                _spec_of(where, plain, f"stage {name} uncertainty")
                uncertainty.setdefault(where, {})[plain] = value
            for key, (low, high) in stage.intervals.items():
                where, plain = names.stage_key(name, key)
                _spec_of(where, plain, f"stage {name} intervals")
                intervals.setdefault(where, {})[plain] = [float(low), float(high)]
            if stage.intervals:
                method = stage.diagnostics.get("intervals_method")
                if isinstance(method, str) and method not in methods:
                    methods.append(method)
            for key, why in stage.poorly_determined.items():
                spec = _spec_of(section, key, f"stage {name} poorly_determined")
                poorly_determined[spec.qualified] = result.units.label(str(why))
            diag = _jsonable(stage.diagnostics)
            runtime_of[name] = {k: diag.pop(k) for k in RUNTIME_DIAGNOSTICS if k in diag}
            diagnostics[name] = diag
            if stage.optimiser:
                optimiser[name] = _jsonable(stage.optimiser)
        runtime_extra: dict[str, Any] = {}
        if result.intervals is not None:
            # the interval step (identify/bootstrap.py) supersedes the stages' own intervals
            intervals = {k: v for k, v in _jsonable(result.intervals.block).items() if k != "level"}
            if isinstance(intervals.get("method"), str):  # worded in model.md's units (its noise level in V)
                intervals["method"] = result.units.label(intervals["method"])
            if result.intervals.diagnostics:
                optimiser["intervals"] = _jsonable(result.intervals.diagnostics)
            for key, why in result.intervals.poorly_determined.items():
                poorly_determined.setdefault(key, str(why))
            runtime_extra["intervals_seconds"] = round(result.intervals.seconds, 3)
        provenance = FitProvenance(
            tool="mill-ident", tool_version=__version__, input_hashes=dict(result.input_hashes),
            seed=int(result.config.seed), settings=result.config.to_dict(), optimiser=optimiser,
            runtime={"stage_seconds": {n: round(o.seconds, 3) for n, o in result.stages.items()},
                     "stages": {n: v for n, v in runtime_of.items() if v}, **runtime_extra},
            machine=MachineProvenance.current())
        return cls(params=result.params, uncertainty=uncertainty,
                   intervals=({"level": INTERVAL_LEVEL, **({"method": ", ".join(methods)} if methods else {}),
                               **intervals} if intervals else {}),
                   poorly_determined=poorly_determined, diagnostics=diagnostics, stages=stages, provenance=provenance,
                   results=FitResults.from_stages({n: o.result if o.status == "ok" else None
                                                   for n, o in result.stages.items()}),
                   campaign_summary=tuple(InspectRow(**{**row, "warnings": tuple(row["warnings"])})
                                          for row in result.campaign_summary),
                   warnings=tuple(result.warnings), units=result.units,
                   excluded=tuple((str(f), str(why)) for f, why in result.excluded))

    def to_dict(self) -> dict[str, Any]:
        """params.json's content, keys in `DOCUMENT_KEYS` order."""
        out = self.params.to_dict()
        out.update({
            "intervals": _jsonable(self.intervals),
            "poorly_determined": dict(self.poorly_determined),
            "uncertainty": _jsonable(self.uncertainty),
            "results": self.results.to_dict(),
            "diagnostics": _jsonable(self.diagnostics),
            "stages": {name: self.stages[name].to_dict() for name in names.STAGES},
            "provenance": _jsonable(self.provenance.to_dict()),
            "campaign_summary": [row.to_dict() for row in self.campaign_summary],
        })
        if not self.units.is_default:
            out["units"] = self.units.to_dict()
        if self.warnings:
            out["warnings"] = [w.to_dict() for w in self.warnings]
        if self.excluded:
            out["excluded"] = [{"file": file, "reason": why} for file, why in self.excluded]
        return out

    @classmethod
    def from_dict(cls, data: Any, *, source: str | Path = names.PARAMS_FILE) -> "FitDocument":
        """Check and read params.json's content; ParamsError naming ``source`` and the key."""
        c = Checker(str(source), ParamsError)
        c.document(data, names.PARAMS_SCHEMA, DOCUMENT_KEYS + OPTIONAL_DOCUMENT_KEYS, _REQUIRED_KEYS)
        params = Params.from_dict(data, source=str(source))
        stages = _read_stages(c, data)
        _check_sections_match_stages(c, data, stages)
        return cls(params=params, uncertainty=_read_uncertainty(c, data), intervals=_read_intervals(c, data),
                   poorly_determined=_read_poorly_determined(c, data),
                   results=read_results(c, data, {name: record.ran for name, record in stages.items()}),
                   diagnostics=_read_diagnostics(c, data),
                   stages=stages, provenance=_read_provenance(c, data),
                   campaign_summary=_read_summary(c, data), source=Path(source),
                   warnings=_read_warnings(c, data), units=_read_units(c, data),
                   excluded=_read_excluded(c, data))


# --- files ---------------------------------------------------------------------------------
def fit_artifacts(result: "FitResult") -> dict[str, np.ndarray]:
    """Every artifact of the stages that ran and the interval step's replicates, by fit.h5 path."""
    out: dict[str, np.ndarray] = {}
    for outcome in result.stages.values():
        if outcome.result is not None:
            for name, value in outcome.result.artifacts.items():
                out[name] = np.asarray(value)
    if result.intervals is not None:
        out.update(result.intervals.artifacts())
    return out


def write_fit(result: "FitResult | FitDocument", out_dir: str | Path, *,
              artifacts: Mapping[str, np.ndarray] | None = None) -> dict[str, Path]:
    """Write ``fit.h5`` and ``params.json`` into ``out_dir``, all or nothing; return their paths.

    result: a `FitResult` (its stages' artifacts go to fit.h5) or a `FitDocument` with its
    ``artifacts``. Both files are made in memory first (a NaN in the document is a ValueError
    and an artifact whose name is not one of `names.FIT_DATASETS` a MillIdentError, before
    anything is written), then swapped in by one `ResultTransaction`: after any interruption
    the folder holds the old pair or the new pair. The same transaction removes what the new
    parameters make stale (`stale_after_fit`): a validate.json / validate.h5 that replayed other
    parameters, and report.html / report.pdf of the earlier fit. A write that fails (full
    disk, read-only folder) is an `OutputError` naming the file.
    """
    if isinstance(result, FitDocument):
        document, datasets = result, dict(artifacts or {})
    else:
        if artifacts is not None:
            raise MillIdentError("write_fit: 'artifacts' is only for a FitDocument; a FitResult brings its own")
        document, datasets = FitDocument.from_result(result), fit_artifacts(result)
    unknown = sorted(n for n in datasets if not names.is_fit_dataset(n))
    if unknown:
        raise MillIdentError(f"{names.FIT_ARTIFACTS_FILE}: artifact(s) {', '.join(unknown)} are not declared in "
                             f"mill_ident.schema.names.FIT_DATASETS")
    out = Path(out_dir)
    h5_path, json_path = out / names.FIT_ARTIFACTS_FILE, out / names.PARAMS_FILE
    text = json_text(document.to_dict())
    h5_bytes = hdf5_bytes(lambda h5: write_datasets(h5, datasets, schema=names.FIT_ARTIFACTS_SCHEMA,
                                                    campaign=attribute_text(document.campaign)))
    with ResultTransaction() as txn:
        txn.write_bytes(h5_path, h5_bytes)
        txn.write_text(json_path, text)
        for stale in stale_after_fit(out, hashlib.sha256(text.encode("utf-8")).hexdigest()):
            txn.remove(stale)
    return {"params": json_path, "artifacts": h5_path}


def stale_after_fit(out_dir: str | Path, params_sha256: str) -> list[Path]:
    """What a new params.json of sha256 ``params_sha256`` makes stale in ``out_dir``: the
    validation when it replayed other parameters (validate.json records their sha256; one
    that cannot be read counts as other), and the report files of the folder."""
    out = Path(out_dir)
    stale: list[Path] = []
    validation = out / names.VALIDATE_FILE
    if validation.is_file() or (out / names.VALIDATE_ARTIFACTS_FILE).exists():
        from .validation import replayed_params_sha256  # validation.py's reader owns validate.json

        if replayed_params_sha256(validation) != params_sha256:
            stale += [validation, out / names.VALIDATE_ARTIFACTS_FILE]
    stale += [out / names.REPORT_HTML_FILE, out / names.REPORT_PDF_FILE]
    return stale


def read_fit(path: str | Path) -> FitDocument:
    """The fit document of a result folder or of a params.json; ParamsError naming the file when unusable."""
    p, data = read_result_json(path, names.PARAMS_FILE, command="fit", error=ParamsError)
    return FitDocument.from_dict(data, source=p)


def read_fit_artifacts(path: str | Path) -> dict[str, np.ndarray]:
    """Every dataset of a fit.h5 (a file, or a result folder holding one) by its path."""
    p = Path(path)
    if p.is_dir():
        p = p / names.FIT_ARTIFACTS_FILE
    return read_all(p, names.FIT_ARTIFACTS_SCHEMA)


def open_fit_artifacts(document: FitDocument) -> ArtifactFile:
    """fit.h5 beside a read document, for reading on demand; StageError when a stage ran and it is unusable."""
    path = document.artifacts_path
    ran = [s.name for s in document.stages.values() if s.ran]
    if ran:
        if not path.is_file():
            raise StageError(f"{path}: file is missing; stage(s) {', '.join(ran)} ran and their artifacts "
                             f"belong there")
        check_schema(path, names.FIT_ARTIFACTS_SCHEMA)
    return ArtifactFile(path)


# --- reading helpers -------------------------------------------------------------------------
def _spec_of(section: str, name: str, where: str) -> ParameterSpec:
    for spec in PARAMETERS:
        if spec.section == section and spec.name == name:
            return spec
    if section == "ripple" and name == "harmonics":
        return HARMONIC_FIELDS[0]
    raise MillIdentError(f"{where}: {name!r} is not a parameter of section {section!r} "
                         f"(mill_ident.model.registry)")


def _read_stages(c: Checker, data: Mapping[str, Any]) -> dict[str, StageRecord]:
    block = c.mapping(data, "stages")
    c.keys(block, names.STAGES, "stages")
    out = {}
    for name in names.STAGES:
        entry = c.mapping(block, name, "stages")
        where = f"stages.{name}"
        status = c.text(entry, "status", where)
        reason = c.text(entry, "reason", where)
        if status == "ok":
            c.keys(entry, ("status", "reason", "success", "message", "nit", "nfev"), where)
            out[name] = StageRecord(name, status, reason, c.flag(entry, "success", where),
                                    c.text(entry, "message", where), c.integer(entry, "nit", where, minimum=0),
                                    c.integer(entry, "nfev", where, minimum=0))
        elif status == "skipped":
            c.keys(entry, ("status", "reason"), where)
            out[name] = StageRecord(name, status, reason)
        else:
            raise c.fail(f"{where}.status", f"must be 'ok' or 'skipped', got {status!r}")
    return out


def _check_sections_match_stages(c: Checker, data: Mapping[str, Any], stages: Mapping[str, StageRecord]) -> None:
    friction = data.get("friction")
    present = {"ripple": "ripple" in data, "rigid": "motor" in data, "static": "friction" in data,
               "dynamic": isinstance(friction, Mapping) and "sigma0" in friction}
    what = {"ripple": "'ripple'", "rigid": "'motor'", "static": "'friction'", "dynamic": "'friction.sigma0'"}
    for name, there in present.items():
        if there != stages[name].ran:
            state = "ran" if stages[name].ran else "was skipped"
            raise c.fail(f"stages.{name}", f"says the stage {state}, but {what[name]} is "
                                           f"{'absent' if not there else 'present'}")


def _read_uncertainty(c: Checker, data: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    block = c.mapping(data, "uncertainty")
    c.keys(block, _MODEL_SECTIONS, "uncertainty")
    out: dict[str, dict[str, Any]] = {}
    for section, entries in block.items():
        where = f"uncertainty.{section}"
        if not isinstance(entries, Mapping):
            raise c.fail(where, "must be an object")
        allowed = tuple(p.name for p in parameters_of(section)) + (("harmonics",) if section == "ripple" else ())
        c.keys(entries, allowed, where)
        values: dict[str, Any] = {}
        for key, value in entries.items():
            if key == "harmonics":
                values[key] = [_read_harmonic_std(c, h, f"{where}.harmonics[{i}]")
                               for i, h in enumerate(c.sequence(entries, "harmonics", where))]
            else:
                values[key] = c.number_or_null(value, f"{where}.{key}")
        out[section] = values
    return out


def _read_harmonic_std(c: Checker, entry: Any, where: str) -> dict[str, Any]:
    if not isinstance(entry, Mapping):
        raise c.fail(where, "must be an object")
    c.keys(entry, _HARMONIC_KEYS, where)
    out: dict[str, Any] = {"order": c.integer(entry, "order", where, minimum=1, maximum=MAX_HARMONIC_ORDER)}
    for key in _HARMONIC_KEYS[1:]:
        out[key] = c.number_or_null(c.required(entry, key, where), f"{where}.{key}")
    return out


def _read_intervals(c: Checker, data: Mapping[str, Any]) -> dict[str, Any]:
    block = c.mapping(data, "intervals")
    if not block:
        return {}
    c.keys(block, ("level", "method") + _MODEL_SECTIONS, "intervals")
    level = c.number_or_null(c.required(block, "level", "intervals"), "intervals.level")
    if level is None or not 0 < level < 1:
        raise c.fail("intervals.level", f"must be a probability in (0, 1), got {level!r}")
    out: dict[str, Any] = {"level": level}
    if "method" in block:
        out["method"] = c.text(block, "method", "intervals")
    for section in _MODEL_SECTIONS:
        if section not in block:
            continue
        entries = c.mapping(block, section, "intervals")
        c.keys(entries, tuple(p.name for p in parameters_of(section)), f"intervals.{section}")
        bounds = {}
        for key, pair in entries.items():
            where = f"intervals.{section}.{key}"
            if not isinstance(pair, list) or len(pair) != 2:
                raise c.fail(where, f"must be [low, high], got {pair!r}")
            low, high = (c.number_or_null(v, where) for v in pair)
            if low is None or high is None or low > high:
                raise c.fail(where, f"must be [low, high] with low <= high, got {pair!r}")
            bounds[key] = (low, high)
        out[section] = bounds
    return out


def _read_poorly_determined(c: Checker, data: Mapping[str, Any]) -> dict[str, str]:
    block = c.mapping(data, "poorly_determined")
    qualified = tuple(p.qualified for p in PARAMETERS)
    c.keys(block, qualified, "poorly_determined")
    return {key: c.text(block, key, "poorly_determined") for key in block}


def _read_diagnostics(c: Checker, data: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    block = c.mapping(data, "diagnostics")
    c.keys(block, names.STAGES, "diagnostics")
    return {name: c.mapping(block, name, "diagnostics") for name in block}


def _read_provenance(c: Checker, data: Mapping[str, Any]) -> FitProvenance:
    block = c.mapping(data, "provenance")
    c.keys(block, _PROVENANCE_KEYS, "provenance")
    runtime = c.mapping(block, "runtime", "provenance")
    seconds = c.mapping(runtime, "stage_seconds", "provenance.runtime")
    for name in names.STAGES:
        c.number_or_null(c.required(seconds, name, "provenance.runtime.stage_seconds"),
                         f"provenance.runtime.stage_seconds.{name}")
    return FitProvenance(tool=c.text(block, "tool", "provenance"),
                         tool_version=c.text(block, "tool_version", "provenance"),
                         input_hashes=c.hashes(block, "input_hashes", "provenance"),
                         seed=c.integer(block, "seed", "provenance", minimum=0),
                         settings=c.mapping(block, "settings", "provenance"),
                         optimiser=c.mapping(block, "optimiser", "provenance"),
                         runtime={k: v for k, v in runtime.items() if k != "machine"},
                         machine=_read_machine(c, runtime) if "machine" in runtime else None)


def _read_machine(c: Checker, runtime: Mapping[str, Any]) -> MachineProvenance:
    """``provenance.runtime.machine``: every key of `MachineProvenance`, typed."""
    where = "provenance.runtime.machine"
    block = c.mapping(runtime, "machine", "provenance.runtime")
    c.keys(block, _MACHINE_KEYS, where)
    blas = []
    for i, entry in enumerate(c.sequence(block, "blas", where)):
        at = f"{where}.blas[{i}]"
        if not isinstance(entry, Mapping):
            raise c.fail(at, f"must be an object {{{', '.join(_BLAS_KEYS)}}}, got {type(entry).__name__}")
        c.keys(entry, _BLAS_KEYS, at)
        blas.append(BlasLibrary(internal_api=c.text(entry, "internal_api", at),
                                version=_text_or_null(c, entry, "version", at),
                                architecture=_text_or_null(c, entry, "architecture", at),
                                num_threads=c.integer(entry, "num_threads", at, minimum=0)))
    features = c.sequence(block, "simd_features", where)
    if not all(isinstance(f, str) for f in features):
        raise c.fail(f"{where}.simd_features", "must be a list of strings")
    return MachineProvenance(python=c.text(block, "python", where), numpy=c.text(block, "numpy", where),
                             scipy=c.text(block, "scipy", where), numba=c.text(block, "numba", where),
                             blas=tuple(blas), simd_level=c.text(block, "simd_level", where),
                             simd_features=tuple(features))


def _text_or_null(c: Checker, data: Mapping[str, Any], key: str, where: str) -> str | None:
    """``data[key]`` (required): a string or null."""
    value = c.required(data, key, where)
    if value is not None and not isinstance(value, str):
        raise c.fail(f"{where}.{key}", f"must be a string or null, got {value!r}")
    return value


def _text_or_none(value: Any) -> str | None:
    """A library's self-description as text, None when it gives none."""
    return None if value is None else str(value)


def _read_summary(c: Checker, data: Mapping[str, Any]) -> tuple[InspectRow, ...]:
    rows = []
    for i, row in enumerate(c.sequence(data, "campaign_summary")):
        where = f"campaign_summary[{i}]"
        if not isinstance(row, Mapping):
            raise c.fail(where, "must be an object")
        c.keys(row, _SUMMARY_KEYS, where)
        values = {key: c.required(row, key, where) for key in _SUMMARY_KEYS}
        for key in ("file", "kind", "label", "format"):
            c.text(row, key, where)
        c.integer(row, "samples", where, minimum=0)
        for key in ("sample_time_ms", "duration_s", "travel_mm", "speed_min_mm_s", "speed_max_mm_s", "u_min_V",
                    "u_max_V"):
            values[key] = c.number_or_null(values[key], f"{where}.{key}")
        warnings = c.sequence(row, "warnings", where)
        if not all(isinstance(w, str) for w in warnings):
            raise c.fail(f"{where}.warnings", "must be a list of strings")
        values["warnings"] = tuple(warnings)
        rows.append(InspectRow(**values))
    return tuple(rows)


def _read_warnings(c: Checker, data: Mapping[str, Any]) -> tuple[FitWarning, ...]:
    try:
        return read_warnings(data, "warnings")
    except ValueError as exc:
        raise c.fail("warnings", str(exc).removeprefix("warnings: ")) from None


def _read_units(c: Checker, data: Mapping[str, Any]) -> CampaignUnits:
    block = data.get("units")
    if block is None:
        return DEFAULT_UNITS
    if not isinstance(block, Mapping):
        raise c.fail("units", "must be an object")
    c.keys(block, ("axis_type", "x", "u", "declared_x", "declared_u"), "units")
    try:
        return CampaignUnits.from_dict(dict(block))
    except ValueError as exc:
        raise c.fail("units", str(exc)) from None


def _read_excluded(c: Checker, data: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """``excluded`` (absent: no run left out): a non-empty list of {"file": str, "reason": str}."""
    if "excluded" not in data:
        return ()
    entries = c.sequence(data, "excluded")
    if not entries:
        raise c.fail("excluded", "must list at least one run (the key is left out when no run is)")
    out = []
    for i, entry in enumerate(entries):
        where = f"excluded[{i}]"
        if not isinstance(entry, Mapping):
            raise c.fail(where, f"must be an object {{file, reason}}, got {type(entry).__name__}")
        c.keys(entry, EXCLUDED_KEYS, where)
        out.append((c.text(entry, "file", where), c.text(entry, "reason", where)))
    return tuple(out)
