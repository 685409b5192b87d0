"""Read a result folder into `ReportData`, through `mill_ident.schema` only.

params.json and fit.h5 (`schema.read_fit`), validate.json and validate.h5
(`schema.read_validation`, when the folder has a validate.json). Every check is the
schema's: a malformed file, a missing key or a missing HDF5 file of a stage that ran is a
`ParamsError` / `StageError` naming the file, before any figure is drawn or any file is
written. A missing *dataset* is reported when a figure asks for it, with the same guarantee,
because every figure is drawn in memory before anything is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import StageError
from ..schema import names
from ..schema.artifacts import ArtifactFile
from ..schema.fit import FitDocument, StageRecord, open_fit_artifacts, read_fit
from ..schema.validation import ValidatedRun, ValidationDocument, read_validation


@dataclass(frozen=True, eq=False)
class ReportData:
    """Everything one report shows: the fit and validation documents and their artifacts."""

    folder: Path
    fit: FitDocument
    fit_artifacts: ArtifactFile
    validation: ValidationDocument | None  # None when the folder has no validate.json

    @property
    def campaign(self) -> str:
        """The campaign's name."""
        return self.fit.campaign

    @property
    def notes(self) -> tuple[str, ...]:
        """Remarks on the folder shown in the report's summary."""
        if self.validation is None:
            return (f"No {names.VALIDATE_FILE} in this folder: the closed-loop validation (section 2.6) was "
                    f"not run.",)
        return ()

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
    validation = read_validation(root) if (root / names.VALIDATE_FILE).is_file() else None
    return ReportData(folder=root, fit=fit, fit_artifacts=open_fit_artifacts(fit), validation=validation)
