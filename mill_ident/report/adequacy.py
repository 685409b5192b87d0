"""The report's adequacy section (issue 22): the verdict, the findings, and the arrays behind them.

validate.json's ``adequacy`` block (``{verdict, findings: [{test, run, statistic, threshold,
passed, message, quantities: [{name, value, unit}]}]}``, `mill_ident.validate.adequacy.Adequacy.to_dict`)
is checked by `mill_ident.schema.validation` (a malformed block is a `StageError` naming the file
and the key) and read into `AdequacyShown` (`read_adequacy`). The per-run arrays of validate.h5
(`schema.names.VALIDATE_RESIDUAL_DATASETS`, `VALIDATE_FRF_DATASETS`) are read by
`residual_correlation` and `measured_frf`; every one is optional: what is absent is said in the
section (`figures.adequacy_content`), never filled in.

The validate.h5 layout (per validated run group):

- residual test: ``resid_lags`` (samples), ``resid_xcorr`` (1), ``resid_xcorr_bound`` (1, one per
  lag or a scalar), ``resid_acorr`` (1), ``resid_acorr_bound`` (1);
- frequency response (frf runs): ``frf_f_hz``, ``frf_measured_re`` and ``frf_measured_im`` (mm/V),
  ``frf_model_re``, ``frf_model_im`` (mm/V), ``frf_coherence`` (1), ``frf_magnitude_std_rel`` (1:
  standard deviation of |G| over |G|), ``frf_phase_std_rad`` (rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..display import display_name, neutralise_bidi
from ..errors import StageError
from ..schema import names
from ..schema.artifacts import ArtifactFile
from ..units import DEFAULT_UNITS, CampaignUnits

# --- validate.h5 dataset names (schema.names owns them) ---
RESID_LAGS = names.VALIDATE_RESID_LAGS
RESID_XCORR = names.VALIDATE_RESID_XCORR
RESID_XCORR_BOUND = names.VALIDATE_RESID_XCORR_BOUND
RESID_ACORR = names.VALIDATE_RESID_ACORR
RESID_ACORR_LAGS = names.VALIDATE_RESID_ACORR_LAGS
RESID_ACORR_BOUND = names.VALIDATE_RESID_ACORR_BOUND
FRF_F_HZ = names.VALIDATE_FRF_F
FRF_MEASURED_RE = names.VALIDATE_FRF_MEASURED_RE
FRF_MEASURED_IM = names.VALIDATE_FRF_MEASURED_IM
FRF_MODEL_RE = names.VALIDATE_FRF_MODEL_RE
FRF_MODEL_IM = names.VALIDATE_FRF_MODEL_IM
FRF_COHERENCE = names.VALIDATE_FRF_COHERENCE
FRF_MAGNITUDE_STD_REL = names.VALIDATE_FRF_MAGNITUDE_STD_REL
FRF_PHASE_STD_RAD = names.VALIDATE_FRF_PHASE_STD

#: The test names the section knows, as the findings' ``test`` field names them, and how the page calls them.
TEST_TITLES = {"residuals": "residual test", "frf": "frequency response", "frf.delay": "frequency response: delay",
               "frf.gain": "frequency response: gain (K)", "frf.mode": "frequency response: structural mode",
               "frf.tracking": "response at the tracking frequency", "stroke": "effects along the stroke",
               "stroke.dry_friction": "dry friction along the stroke",
               "stroke.position_force": "force along the stroke"}


@dataclass(frozen=True)
class QuantityShown:
    """A finding's named number: ``delay`` 1.0 ``samples`` (value None: not finite)."""

    name: str
    value: float | None
    unit: str

    @property
    def text(self) -> str:
        """``delay = 1.0 samples``."""
        value = "—" if self.value is None else f"{self.value:.4g}"
        return f"{self.name} = {value} {self.unit}".rstrip()


@dataclass(frozen=True)
class FindingShown:
    """One entry of ``adequacy.findings``: passed True (agrees), False (the model does not hold), None (not run)."""

    test: str
    run: str | None
    statistic: float | None
    threshold: float | None
    passed: bool | None
    message: str
    quantities: tuple[QuantityShown, ...] = ()

    @property
    def result(self) -> str:
        """``failed``, ``passed`` or ``not run``."""
        return {False: "failed", True: "passed", None: "not run"}[self.passed]


@dataclass(frozen=True)
class AdequacyShown:
    """validate.json's ``adequacy``: the verdict and every finding, failed first, then passed, then not run."""

    verdict: str
    findings: tuple[FindingShown, ...]

    @property
    def failed(self) -> tuple[FindingShown, ...]:
        """The findings that say the model does not hold."""
        return tuple(f for f in self.findings if f.passed is False)

    def of(self, passed: bool | None) -> tuple[FindingShown, ...]:
        """The findings with ``passed`` True, False or None."""
        return tuple(f for f in self.findings if f.passed is passed)


def _quantity(q: Mapping[str, Any], units: CampaignUnits) -> QuantityShown:
    value = q["value"]
    return QuantityShown(neutralise_bidi(q["name"]), None if value is None else float(value),
                         units.label(neutralise_bidi(q["unit"])))


def _finding(entry: Mapping[str, Any], units: CampaignUnits) -> FindingShown:
    def number(key: str) -> float | None:
        return None if entry[key] is None else float(entry[key])

    return FindingShown(test=neutralise_bidi(entry["test"]),
                        run=display_name(entry["run"]) if entry["run"] is not None else None,
                        statistic=number("statistic"), threshold=number("threshold"), passed=entry["passed"],
                        message=units.label(neutralise_bidi(entry["message"])),
                        quantities=tuple(_quantity(q, units) for q in entry["quantities"]))


def read_adequacy(block: Mapping[str, Any], source: str, units: CampaignUnits = DEFAULT_UNITS) -> AdequacyShown:
    """validate.json's ``adequacy`` block as shown: run names shortened and bidi controls of the texts
    neutralised (`mill_ident.display`), messages and units in the campaign's ``units``
    (`CampaignUnits.label`: a no-op on the default units and on text already in them), findings
    ordered failed, passed, not run (stable) whatever order the file gives. The block is the one
    `schema.validation` checked key by key; anything else is a `StageError` naming ``source``."""
    if not isinstance(block, Mapping) or not isinstance(block.get("findings"), list):
        raise StageError(f"{source}: 'adequacy' was not checked by mill_ident.schema.validation")
    shown = [_finding(f, units) for f in block["findings"]]
    order = {False: 0, True: 1, None: 2}
    return AdequacyShown(str(block["verdict"]), tuple(sorted(shown, key=lambda f: order[f.passed])))


# --- the arrays of validate.h5 ----------------------------------------------------------------------
@dataclass(frozen=True)
class ResidualCorrelation:
    """A run's residual test arrays: lags (samples) and correlations (1) with their bounds (per lag).

    ``xcorr``: cross-correlation of the residual with the exogenous signal (command in open loop,
    reference in closed loop); ``acorr``: the residual's autocorrelation. Either may be None (absent).
    """

    run: str
    lags: np.ndarray
    xcorr: np.ndarray | None
    xcorr_bound: np.ndarray | None
    acorr: np.ndarray | None
    acorr_bound: np.ndarray | None
    missing: tuple[str, ...]  # the datasets of the layout this run's group lacks
    acorr_lags: np.ndarray | None = None  # samples, the autocorrelation's own lags (None: ``lags``)


def _bound(source: ArtifactFile, name: str, n: int, run: str) -> np.ndarray | None:
    """A bound dataset as one value per lag (a scalar is repeated); None when absent."""
    if not source.has(name):
        return None
    value = source.get(name, needed_by=f"the residual plot of run '{run}'").ravel()
    if value.size == 1:
        return np.full(n, float(value[0]))
    if value.size != n:
        raise StageError(f"{source.file}: dataset '{source.group}/{name}' has {value.size} values, expected 1 or "
                         f"{n} (one per lag of '{RESID_LAGS}')")
    return value


def _series(source: ArtifactFile, name: str, n: int, what: str) -> np.ndarray | None:
    if not source.has(name):
        return None
    value = source.get(name, needed_by=what).ravel()
    if value.size != n:
        raise StageError(f"{source.file}: dataset '{source.group}/{name}' has {value.size} values, expected {n}")
    return value


RESIDUAL_DATASETS = names.VALIDATE_RESIDUAL_DATASETS
FRF_DATASETS = names.VALIDATE_FRF_DATASETS


def residual_correlation(source: ArtifactFile, run: str) -> ResidualCorrelation | None:
    """The residual arrays of one run's validate.h5 group; None when it has no lags or no correlation."""
    if not source.has(RESID_LAGS) or not (source.has(RESID_XCORR) or source.has(RESID_ACORR)):
        return None
    what = f"the residual plot of run '{run}'"
    lags = source.get(RESID_LAGS, needed_by=what).ravel()
    n = lags.size
    acorr_lags = source.get(RESID_ACORR_LAGS, needed_by=what).ravel() if source.has(RESID_ACORR_LAGS) else None
    m = n if acorr_lags is None else acorr_lags.size
    missing = tuple(name for name in RESIDUAL_DATASETS if not source.has(name) and name != RESID_ACORR_LAGS)
    return ResidualCorrelation(run, lags, _series(source, RESID_XCORR, n, what),
                               _bound(source, RESID_XCORR_BOUND, n, run), _series(source, RESID_ACORR, m, what),
                               _bound(source, RESID_ACORR_BOUND, m, run), missing, acorr_lags)


@dataclass(frozen=True)
class MeasuredFrf:
    """A run's measured frequency response G(f) (mm/V) with coherence and uncertainty, and the model's.

    Any of ``model``, ``coherence``, ``magnitude_std_rel`` (1), ``phase_std_rad`` (rad) may be None (absent).
    """

    run: str
    f_hz: np.ndarray
    measured: np.ndarray  # complex, mm/V
    model: np.ndarray | None  # complex, mm/V
    coherence: np.ndarray | None
    magnitude_std_rel: np.ndarray | None
    phase_std_rad: np.ndarray | None
    missing: tuple[str, ...]


def measured_frf(source: ArtifactFile, run: str) -> MeasuredFrf | None:
    """The frequency-response arrays of one run's validate.h5 group; None without f and the measured G."""
    if not all(source.has(n) for n in (FRF_F_HZ, FRF_MEASURED_RE, FRF_MEASURED_IM)):
        return None
    what = f"the Bode plot of run '{run}'"
    f_hz = source.get(FRF_F_HZ, needed_by=what).ravel()
    n = f_hz.size

    def get(name: str) -> np.ndarray | None:
        return _series(source, name, n, what)

    measured = get(FRF_MEASURED_RE) + 1j * get(FRF_MEASURED_IM)
    re_model, im_model = get(FRF_MODEL_RE), get(FRF_MODEL_IM)
    model = re_model + 1j * im_model if re_model is not None and im_model is not None else None
    missing = tuple(name for name in FRF_DATASETS if not source.has(name))
    return MeasuredFrf(run, f_hz, measured, model, get(FRF_COHERENCE), get(FRF_MAGNITUDE_STD_REL),
                       get(FRF_PHASE_STD_RAD), missing)


# --- text ---------------------------------------------------------------------------------------------
def title_of_test(test: str) -> str:
    """How the page calls a test (`TEST_TITLES`; its own name otherwise)."""
    return TEST_TITLES.get(test, test)


def verdict_sentence(adequacy: AdequacyShown | None) -> str:
    """The summary's verdict line; "" when validate.json has no adequacy block."""
    if adequacy is None:
        return ""
    n_ran = len(adequacy.of(True)) + len(adequacy.of(False))
    if adequacy.verdict == "inadequate":
        failed = adequacy.failed
        text = (f"Model adequacy: inadequate. {len(failed)} of {n_ran} finding{'s' if n_ran != 1 else ''} say"
                f"{'s' if len(failed) == 1 else ''} the model does not hold: ")
        return text + "; ".join(f.message.rstrip(".") for f in failed) + "."
    if adequacy.verdict == "adequate":
        return (f"Model adequacy: adequate. Every test that ran ({n_ran} finding{'s' if n_ran != 1 else ''}) "
                f"agrees with the data.")
    return "Model adequacy: undetermined. No adequacy test could run on this data (the reasons are in the findings)."


def findings_rows(adequacy: AdequacyShown, fmt: Any) -> tuple[tuple[str, ...], ...]:
    """Rows of the findings table: result, test, run, statistic, threshold, finding, quantities."""
    return tuple((f.result, title_of_test(f.test), f.run or "campaign", fmt(f.statistic), fmt(f.threshold), f.message,
                  "; ".join(q.text for q in f.quantities)) for f in adequacy.findings)


def finding_paragraph(finding: FindingShown, fmt: Any) -> str:
    """One finding as a sentence block (the PDF's form of a findings row): ``failed · frequency response ·
    step.csv · statistic 14 against threshold 3: The drive ... late. (delay = 1 samples)``."""
    where = finding.run or "campaign"
    numbers = (f" · statistic {fmt(finding.statistic)} against threshold {fmt(finding.threshold)}"
               if finding.passed is not None else "")
    quantities = "; ".join(q.text for q in finding.quantities)
    return (f"{finding.result} · {title_of_test(finding.test)} · {where}{numbers}: {finding.message}"
            + (f" ({quantities})" if quantities else ""))


def missing_text(names_missing: Sequence[str]) -> str:
    """``resid_acorr and resid_acorr_bound`` (quoted dataset names joined for a sentence)."""
    quoted = [f"'{n}'" for n in names_missing]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + f" and {quoted[-1]}"
