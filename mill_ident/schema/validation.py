"""The validation document: validate.json (schema ``mill-ident/validate/1``) and validate.h5.

validate.json holds::

    schema, campaign, fit_definition
    runs        one row per replayed run: file, kind, group (its validate.h5 group), the fit
                of the replay (fit_percent on fit_signal, rmse_mm, nrmse, max_error_mm, fit_x/e/u
                _percent), mode, compensation_source, sample_time_s, n_samples, initial_state,
                the x/e/u metrics, step (2.6.1) and tracking (2.6.2) blocks or null, control
                (tracking runs: RMS of the control signal with compensation off and on) or null,
                notes
    skipped     runs not validated: file, kind, reason
    summary     n_runs, min_fit_percent, worst_run, envelope_ok, frequency_ok, tracking reductions
    settings    the `ValidateSettings`
    provenance  tool, tool_version, campaign_root, input_hashes {file: sha256}, params_sha256,
                params (the model validated), encoder_resolution_mm
    adequacy    does the model hold (docs/adequacy.md): verdict ("adequate", "inadequate",
                "undetermined") and findings, each {test, run (file or null: the campaign),
                statistic, threshold (the test's unit; null when it could not run), passed
                (true, false, or null: not run), message (one sentence), quantities [{name,
                value, unit}]}, failed findings first. Absent in a document written before the
                adequacy tests existed.

validate.h5 holds one group per run (`names.validate_group`) with the ``names.VALIDATE_*``
datasets the run has (among them its residual test's correlations, `names.VALIDATE_RESIDUAL_DATASETS`,
and an frf run's frequency response, `names.VALIDATE_FRF_DATASETS`), and attributes file, kind, mode,
fit_signal, fit_percent.
`read_validation` checks the schema id and every required key; errors name the file and key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import h5py
import numpy as np

from ..atomic import ResultTransaction, json_text
from ..errors import StageError
from . import names
from .checks import Checker, read_json
from .artifacts import ArtifactFile, attribute_text, check_schema, hdf5_bytes

if TYPE_CHECKING:
    from ..validate.replay import ValidationResult

#: Keys of validate.json, in file order; all but ``adequacy`` are required.
DOCUMENT_KEYS = ("schema", "campaign", "fit_definition", "runs", "skipped", "summary", "settings", "provenance",
                 "adequacy")
REQUIRED_DOCUMENT_KEYS = DOCUMENT_KEYS[:-1]
#: Keys of ``adequacy``, of one of its findings, of one of a finding's quantities.
ADEQUACY_KEYS = ("verdict", "findings")
FINDING_KEYS = ("test", "run", "statistic", "threshold", "passed", "message", "quantities")
QUANTITY_KEYS = ("name", "value", "unit")
#: Keys of a ``runs`` row, in file order.
RUN_KEYS = ("file", "kind", "group", "fit_percent", "fit_signal", "rmse_mm", "nrmse", "max_error_mm",
            "fit_x_percent", "fit_e_percent", "fit_u_percent", "mode", "compensation_source", "sample_time_s",
            "n_samples", "initial_state", "x", "e", "u", "step", "tracking", "control", "notes")
SUMMARY_KEYS = ("n_runs", "min_fit_percent", "worst_run", "envelope_ok", "frequency_ok",
                "tracking_reduction_measured", "tracking_reduction_replayed")
PROVENANCE_KEYS = ("tool", "tool_version", "campaign_root", "input_hashes", "params_sha256", "params",
                   "encoder_resolution_mm")

FIT_DEFINITION = ("fit_percent = 100 (1 - ||y - y_hat|| / ||y - mean(y)||) (MATLAB compare) of the replay against "
                  "the measurement, on the run's fit_signal: 'x' position (step and open-loop runs), 'e' tracking "
                  "error r - x (closed-loop runs following a moving reference: tracking, closed-loop rigid); "
                  "nrmse = ||y - y_hat|| / ||y - mean(y)||")


@dataclass(frozen=True)
class ValidatedRun:
    """One ``runs`` row: the fields every reader uses, and the whole row as written (``row``)."""

    file: str
    kind: str
    group: str
    fit_percent: float | None
    fit_signal: str
    mode: str
    step: Mapping[str, Any] | None
    tracking: Mapping[str, Any] | None
    control: Mapping[str, Any] | None
    notes: tuple[str, ...]
    row: Mapping[str, Any] = field(repr=False)

    def metric(self, key: str) -> Any:
        """Entry ``key`` of the row (one of `RUN_KEYS`)."""
        return self.row[key]


@dataclass(frozen=True)
class SkippedRun:
    """A run of the campaign that was not validated, and why."""

    file: str
    kind: str
    reason: str


@dataclass(frozen=True, eq=False)
class ValidationDocument:
    """A validation as validate.json holds it. ``source``: the validate.json it was read from."""

    campaign: str
    fit_definition: str
    runs: tuple[ValidatedRun, ...]
    skipped: tuple[SkippedRun, ...]
    summary: Mapping[str, Any]
    settings: Mapping[str, Any]
    provenance: Mapping[str, Any]
    adequacy: Mapping[str, Any] | None = None  # validate.json's checked ``adequacy`` block, if it has one
    source: Path | None = field(default=None, compare=False)

    @property
    def signals_path(self) -> Path:
        """validate.h5 beside the validate.json this was read from."""
        if self.source is None:
            raise StageError("this validation document was not read from a file: it has no validate.h5 beside it")
        return self.source.parent / names.VALIDATE_ARTIFACTS_FILE

    def runs_of(self, kind: str) -> tuple[ValidatedRun, ...]:
        """The validated runs of one kind, in file order."""
        return tuple(r for r in self.runs if r.kind == kind)

    def signals(self, run: ValidatedRun) -> ArtifactFile:
        """The validate.h5 group of ``run``, read on demand."""
        return ArtifactFile(self.signals_path, group=run.group)

    def to_dict(self) -> dict[str, Any]:
        """validate.json's content, keys in `DOCUMENT_KEYS` order."""
        return {"schema": names.VALIDATE_SCHEMA, "campaign": self.campaign, "fit_definition": self.fit_definition,
                "runs": [dict(r.row) for r in self.runs],
                "skipped": [{"file": s.file, "kind": s.kind, "reason": s.reason} for s in self.skipped],
                "summary": dict(self.summary), "settings": dict(self.settings), "provenance": dict(self.provenance),
                **({"adequacy": dict(self.adequacy)} if self.adequacy is not None else {})}

    @classmethod
    def from_dict(cls, data: Any, *, source: str | Path = names.VALIDATE_FILE) -> "ValidationDocument":
        """Check and read validate.json's content; StageError naming ``source`` and the key."""
        c = Checker(str(source), StageError)
        c.document(data, names.VALIDATE_SCHEMA, DOCUMENT_KEYS, REQUIRED_DOCUMENT_KEYS)
        runs = tuple(_read_run(c, row, i) for i, row in enumerate(c.sequence(data, "runs")))
        skipped = []
        for i, row in enumerate(c.sequence(data, "skipped")):
            where = f"skipped[{i}]"
            if not isinstance(row, Mapping):
                raise c.fail(where, "must be an object")
            c.keys(row, ("file", "kind", "reason"), where)
            skipped.append(SkippedRun(c.text(row, "file", where), c.text(row, "kind", where),
                                      c.text(row, "reason", where)))
        summary = c.mapping(data, "summary")
        c.keys(summary, SUMMARY_KEYS, "summary")
        for key in SUMMARY_KEYS:
            c.required(summary, key, "summary")
        provenance = c.mapping(data, "provenance")
        c.keys(provenance, PROVENANCE_KEYS, "provenance")
        for key in PROVENANCE_KEYS:
            c.required(provenance, key, "provenance")
        c.hashes(provenance, "input_hashes", "provenance")
        return cls(campaign=c.text(data, "campaign"), fit_definition=c.text(data, "fit_definition"), runs=runs,
                   skipped=tuple(skipped), summary=summary, settings=c.mapping(data, "settings"),
                   provenance=provenance, adequacy=_read_adequacy(c, data), source=Path(source))


def _read_adequacy(c: Checker, data: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """validate.json's ``adequacy`` checked key by key (None when the document has none)."""
    if "adequacy" not in data:
        return None
    block = c.mapping(data, "adequacy")
    c.keys(block, ADEQUACY_KEYS, "adequacy")
    verdict = c.text(block, "verdict", "adequacy")
    if verdict not in names.VERDICTS:
        raise c.fail("adequacy.verdict", f"is {verdict!r}, expected one of {', '.join(names.VERDICTS)}")
    for i, finding in enumerate(c.sequence(block, "findings", "adequacy")):
        where = f"adequacy.findings[{i}]"
        if not isinstance(finding, Mapping):
            raise c.fail(where, "must be an object")
        c.keys(finding, FINDING_KEYS, where)
        for key in FINDING_KEYS:
            c.required(finding, key, where)
        c.text(finding, "test", where)
        c.text(finding, "message", where)
        if finding["run"] is not None:
            c.text(finding, "run", where)
        if finding["passed"] not in (True, False, None):
            raise c.fail(f"{where}.passed", f"must be true, false or null, got {finding['passed']!r}")
        for key in ("statistic", "threshold"):
            c.number_or_null(finding[key], f"{where}.{key}")
        for j, quantity in enumerate(c.sequence(finding, "quantities", where)):
            qwhere = f"{where}.quantities[{j}]"
            if not isinstance(quantity, Mapping):
                raise c.fail(qwhere, "must be an object")
            c.keys(quantity, QUANTITY_KEYS, qwhere)
            c.text(quantity, "name", qwhere)
            c.text(quantity, "unit", qwhere)
            c.number_or_null(c.required(quantity, "value", qwhere), f"{qwhere}.value")
    return block


def _read_run(c: Checker, row: Any, index: int) -> ValidatedRun:
    where = f"runs[{index}]"
    if not isinstance(row, Mapping):
        raise c.fail(where, "must be an object")
    c.keys(row, RUN_KEYS, where)
    for key in RUN_KEYS:
        c.required(row, key, where)
    blocks = {}
    for key in ("step", "tracking", "control"):
        value = row[key]
        if value is not None and not isinstance(value, Mapping):
            raise c.fail(f"{where}.{key}", "must be an object or null")
        blocks[key] = value
    notes = c.sequence(row, "notes", where)
    if not all(isinstance(n, str) for n in notes):
        raise c.fail(f"{where}.notes", "must be a list of strings")
    return ValidatedRun(file=c.text(row, "file", where), kind=c.text(row, "kind", where),
                        group=c.text(row, "group", where),
                        fit_percent=c.number_or_null(row["fit_percent"], f"{where}.fit_percent"),
                        fit_signal=c.text(row, "fit_signal", where), mode=c.text(row, "mode", where),
                        step=blocks["step"], tracking=blocks["tracking"], control=blocks["control"],
                        notes=tuple(notes), row=row)


def validation_document(result: "ValidationResult") -> ValidationDocument:
    """The document of a `validate_campaign` result."""
    runs = []
    for index, run in enumerate(result.runs):
        row = {"file": run.file, "kind": run.kind, "group": names.validate_group(index, run.file), **run.to_dict()}
        runs.append(ValidatedRun(file=run.file, kind=run.kind, group=row["group"], fit_percent=row["fit_percent"],
                                 fit_signal=run.fit_signal, mode=row["mode"], step=row["step"],
                                 tracking=row["tracking"], control=row["control"], notes=tuple(row["notes"]),
                                 row={k: row[k] for k in RUN_KEYS}))
    return ValidationDocument(
        campaign=result.campaign, fit_definition=FIT_DEFINITION, runs=tuple(runs),
        skipped=tuple(SkippedRun(f, k, why) for f, k, why in result.skipped), summary=result.summary_record(),
        settings=result.settings.to_dict(),
        provenance={k: result.provenance[k] for k in PROVENANCE_KEYS},
        adequacy=result.adequacy.to_dict() if result.adequacy is not None else None)


def write_validation(result: "ValidationResult", out_dir: str | Path) -> dict[str, Path]:
    """Write ``out_dir/validate.h5`` and ``out_dir/validate.json``, all or nothing; return their paths.

    Keys of the returned mapping: "json" and "h5". Both files are made in memory, then swapped
    in by one `ResultTransaction` (mill_ident/atomic.py), which also removes the folder's
    report.html and report.pdf: they showed the earlier validation. validate.json's
    ``provenance.params_sha256`` is the sha256 of the params.json replayed (the caller's
    ``params_sha256``); report and batch compare it with the folder's params.json.
    A write that fails is an `OutputError` naming the file.
    """
    document = validation_document(result)
    out = Path(out_dir)
    json_path, h5_path = out / names.VALIDATE_FILE, out / names.VALIDATE_ARTIFACTS_FILE
    text = json_text(document.to_dict())

    def fill(buffer: Any) -> None:
        with h5py.File(buffer, "w") as h5:
            h5.attrs["schema"] = names.VALIDATE_SIGNALS_SCHEMA
            h5.attrs["campaign"] = attribute_text(result.campaign)
            for entry, run in zip(document.runs, result.runs):
                group = h5.create_group(entry.group)
                group.attrs["file"] = run.file
                group.attrs["kind"] = run.kind
                group.attrs["mode"] = entry.mode
                group.attrs["fit_signal"] = run.fit_signal
                group.attrs["fit_percent"] = run.fit_percent
                for name, values in run.signals().items():
                    if name not in names.VALIDATE_DATASETS:
                        raise StageError(f"{names.VALIDATE_ARTIFACTS_FILE}: signal {name!r} is not declared in "
                                         f"mill_ident.schema.names.VALIDATE_DATASETS")
                    group.create_dataset(name, data=np.asarray(values, dtype=np.float64), compression="gzip",
                                         compression_opts=4, shuffle=True)

    h5_bytes = hdf5_bytes(fill)
    with ResultTransaction() as txn:
        txn.write_bytes(h5_path, h5_bytes)
        txn.write_text(json_path, text)
        txn.remove(out / names.REPORT_HTML_FILE)
        txn.remove(out / names.REPORT_PDF_FILE)
    return {"json": json_path, "h5": h5_path}


def params_mismatch(validation: "ValidationDocument", params_path: str | Path) -> str:
    """'' when ``validation`` replayed the params.json at ``params_path`` (same sha256), else why not.

    A validation that recorded no hash (``params_sha256`` null: made by a library call without
    one) cannot be told apart and passes.
    """
    from ..atomic import sha256_file

    recorded = validation.provenance.get("params_sha256")
    if recorded is None:
        return ""
    try:
        actual = sha256_file(params_path)
    except OSError:
        return ""
    if recorded == actual:
        return ""
    where = validation.source or names.VALIDATE_FILE
    return (f"{where} replayed other parameters (params.json sha256 {str(recorded)[:12]}…) than {params_path} "
            f"(sha256 {actual[:12]}…); run 'mill-ident validate' again")


def replayed_params_sha256(path: str | Path) -> str | None:
    """The sha256 of the params.json the validate.json at ``path`` replayed (``provenance.params_sha256``).

    None when the file is missing, cannot be read as a validation document, or recorded no hash:
    `schema.fit.stale_after_fit` then counts that validation as one of other parameters.
    """
    p = Path(path)
    if not p.is_file():
        return None
    try:
        document = ValidationDocument.from_dict(read_json(p, StageError), source=p)
    except StageError:
        return None
    recorded = document.provenance.get("params_sha256")
    return recorded if isinstance(recorded, str) else None


def read_validation(path: str | Path) -> ValidationDocument:
    """The validation document of a result folder or of a validate.json; StageError naming the file.

    validate.h5 must lie beside it with the schema id and a group for every run.
    """
    p = Path(path)
    if p.is_dir():
        p = p / names.VALIDATE_FILE
    if not p.is_file():
        raise StageError(f"{p}: file is missing (run 'mill-ident validate' first)")
    document = ValidationDocument.from_dict(read_json(p, StageError), source=p)
    if document.runs:
        h5 = document.signals_path
        if not h5.is_file():
            raise StageError(f"{h5}: file is missing; {names.VALIDATE_FILE} lists {len(document.runs)} run(s) "
                             f"whose signals it holds")
        check_schema(h5, names.VALIDATE_SIGNALS_SCHEMA)
        groups = ArtifactFile(h5).groups()
        for run in document.runs:
            if run.group not in groups:
                raise StageError(f"{h5}: group '{run.group}' of run '{run.file}' is missing")
    return document
