"""Read a result folder into `ReportData`, through `mill_ident.schema` only.

params.json and fit.h5 (`schema.read_fit`), validate.json and validate.h5
(`schema.read_validation`, when the folder has a validate.json). Every check is the
schema's: a malformed file, a missing key or a missing HDF5 file of a stage that ran is a
`ParamsError` / `StageError` naming the file, before any figure is drawn or any file is
written. A missing *dataset* is reported when a figure asks for it, with the same guarantee,
because every figure is drawn in memory before anything is written.

Names are untrusted: the documents the report shows are display copies (`display_copy`) whose
campaign name and run labels are cut to `display.TITLE_CHARS` characters and whose names,
files and reasons have their bidi control characters neutralised (`mill_ident.display`). The
whole name stays in params.json. A validate.json that replayed another params.json than the
folder's (its ``provenance.params_sha256``) is still shown, with a warning (`ReportData.warnings`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from ..display import TITLE_CHARS, display_name, neutralise_bidi

from ..errors import StageError
from ..schema import names
from ..schema.artifacts import ArtifactFile
from ..schema.fit import FitDocument, StageRecord, open_fit_artifacts, read_fit
from ..schema.validation import SkippedRun, ValidatedRun, ValidationDocument, params_mismatch, read_validation
from ..units import DEFAULT_UNITS, CampaignUnits
from .adequacy import AdequacyShown, read_adequacy
from .contour import ContourReport, load_contour


@dataclass(frozen=True, eq=False)
class ReportData:
    """Everything one report shows: the fit and validation documents and their artifacts."""

    folder: Path
    fit: FitDocument
    fit_artifacts: ArtifactFile
    validation: ValidationDocument | None  # None when the folder has no validate.json
    #: characters of the campaign's whole name (params.json), when it is longer than titles show
    name_length: int = 0
    #: why validate.json does not belong to params.json ("" when it does, or there is none)
    stale_validation: str = ""
    #: the contour result (contour.json + contour.h5, `report.contour`), None when the folder has none
    contour: "ContourReport | None" = None
    #: validate.json's ``adequacy`` (issue 22), None when the folder has no validate.json or it has none
    adequacy: AdequacyShown | None = None

    @property
    def campaign(self) -> str:
        """The campaign's name as titles show it (shortened, bidi controls neutralised)."""
        return self.fit.campaign

    @property
    def warnings(self) -> tuple[str, ...]:
        """What the report command prints on stderr (``warning: ...``) besides writing the report."""
        return (self.stale_validation,) if self.stale_validation else ()

    @property
    def notes(self) -> tuple[str, ...]:
        """Remarks on the folder shown in the report's summary."""
        out: list[str] = []
        if self.validation is None:
            out.append(f"No {names.VALIDATE_FILE} in this folder: the closed-loop validation (section 2.6) was "
                       f"not run.")
        if self.stale_validation:
            out.append(f"The validation shown does not belong to these parameters: {self.stale_validation}.")
        if self.name_length:
            out.append(f"The campaign's name has {self.name_length:,} characters; titles show the first "
                       f"{TITLE_CHARS - 1}. The whole name is in {names.PARAMS_FILE} ('campaign').")
        return tuple(out)

    def stage(self, name: str) -> StageRecord:
        """The record of identification stage ``name``."""
        return self.fit.stage(name)

    @property
    def validated_runs(self) -> tuple[ValidatedRun, ...]:
        """Every validated run (none without a validation)."""
        return self.validation.runs if self.validation is not None else ()

    def runs_of(self, kind: str) -> tuple[ValidatedRun, ...]:
        """The validated runs of one kind (none without a validation)."""
        return self.validation.runs_of(kind) if self.validation is not None else ()


def load_report_data(folder: str | Path) -> ReportData:
    """Read a result folder; `StageError` / `ParamsError` naming the file when it is unusable."""
    root = Path(folder)
    if not root.is_dir():
        raise StageError(f"{root}: not a folder")
    fit = read_fit(root)
    validation, adequacy = (read_validation_and_adequacy(root, fit.units) if (root / names.VALIDATE_FILE).is_file()
                            else (None, None))
    stale = params_mismatch(validation, fit.source) if validation is not None and fit.source else ""
    return ReportData(folder=root, fit=display_copy(fit), fit_artifacts=open_fit_artifacts(fit),
                      validation=display_validation(validation) if validation is not None else None,
                      name_length=len(fit.campaign) if len(fit.campaign) > TITLE_CHARS else 0,
                      stale_validation=stale.rstrip("."), contour=load_contour(root), adequacy=adequacy)


def read_validation_and_adequacy(root: Path, units: CampaignUnits = DEFAULT_UNITS
                                 ) -> tuple[ValidationDocument, AdequacyShown | None]:
    """The folder's validation document (`schema.read_validation`, which checks the ``adequacy`` block
    key by key) and that block as the report shows it (`report.adequacy.read_adequacy`; None when
    validate.json has none: written before the adequacy tests existed)."""
    document = read_validation(root)
    block = document.adequacy
    return document, read_adequacy(block, str(document.source), units) if block is not None else None


def display_copy(fit: FitDocument) -> FitDocument:
    """``fit`` as the report shows it: campaign name and run labels shortened, bidi controls of
    names, files (those of the excluded runs too) and warnings neutralised (the numbers untouched)."""
    rows = tuple(replace(r, file=neutralise_bidi(r.file), label=display_name(r.label),
                         warnings=tuple(neutralise_bidi(w) for w in r.warnings)) for r in fit.campaign_summary)
    stages = {k: replace(v, reason=neutralise_bidi(v.reason), message=neutralise_bidi(v.message))
              for k, v in fit.stages.items()}
    excluded = tuple((neutralise_bidi(file), neutralise_bidi(why)) for file, why in fit.excluded)
    return replace(fit, params=replace(fit.params, campaign=display_name(fit.campaign)), campaign_summary=rows,
                   stages=stages, excluded=excluded)


def display_validation(validation: ValidationDocument) -> ValidationDocument:
    """``validation`` as the report shows it: bidi controls of run files, notes and reasons neutralised."""
    runs = tuple(replace(r, file=neutralise_bidi(r.file), notes=tuple(neutralise_bidi(n) for n in r.notes),
                         row={**r.row, "file": neutralise_bidi(r.file)}) for r in validation.runs)
    skipped = tuple(SkippedRun(neutralise_bidi(s.file), s.kind, neutralise_bidi(s.reason))
                    for s in validation.skipped)
    return replace(validation, campaign=display_name(validation.campaign), runs=runs, skipped=skipped)
