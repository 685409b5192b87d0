"""The report's adequacy section (issue 22): the verdict, the findings, and the arrays behind them.

validate.json's ``adequacy`` block (``{verdict, findings: [{test, run, statistic, threshold,
passed, message, quantities: [{name, value, unit}]}]}``, `mill_ident.validate.adequacy.Adequacy.to_dict`)
is read into `AdequacyShown` (`read_adequacy`: a malformed block is a `StageError` naming the
file and the key). The per-run arrays of validate.h5 are read by `residual_correlation` and
`measured_frf`; every one is optional: what is absent is said in the section (`missing_notes`),
never filled in.

Proposed validate.h5 layout (per validated run group; `mill_ident.schema.validation` owns it):

- residual test: ``resid_lags`` (samples), ``resid_xcorr`` (1), ``resid_xcorr_bound`` (1, one per
  lag or a scalar), ``resid_acorr`` (1), ``resid_acorr_bound`` (1);
- frequency response (frf runs): ``frf_f_hz``, ``frf_measured_re`` and ``frf_measured_im`` (mm/V),
  ``frf_model_re``, ``frf_model_im`` (mm/V), ``frf_coherence`` (1), ``frf_magnitude_std_rel`` (1:
  standard deviation of |G| over |G|), ``frf_phase_std_rad`` (rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..display import display_name, neutralise_bidi
from ..errors import StageError
from ..schema.artifacts import ArtifactFile

VERDICTS = ("adequate", "inadequate", "undetermined")

# --- validate.h5 dataset names (the proposed layout; move to schema.names when the schema owns them) ---
RESID_LAGS = "resid_lags"
RESID_XCORR = "resid_xcorr"
RESID_XCORR_BOUND = "resid_xcorr_bound"
RESID_ACORR = "resid_acorr"
RESID_ACORR_BOUND = "resid_acorr_bound"
FRF_F_HZ = "frf_f_hz"
FRF_MEASURED_RE = "frf_measured_re"
FRF_MEASURED_IM = "frf_measured_im"
FRF_MODEL_RE = "frf_model_re"
FRF_MODEL_IM = "frf_model_im"
FRF_COHERENCE = "frf_coherence"
FRF_MAGNITUDE_STD_REL = "frf_magnitude_std_rel"
FRF_PHASE_STD_RAD = "frf_phase_std_rad"

#: The test names the section knows, as the findings' ``test`` field names them, and how the page calls them.
TEST_TITLES = {"residuals": "residual test", "frf": "frequency response", "stroke": "effects along the stroke"}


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


def _number(value: Any, where: str, source: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise StageError(f"{source}: '{where}' must be a finite number or null, got {value!r}")
    return float(value)


def _text(block: Mapping[str, Any], key: str, where: str, source: str) -> str:
    if key not in block:
        raise StageError(f"{source}: '{where}.{key}' is missing")
    if not isinstance(block[key], str):
        raise StageError(f"{source}: '{where}.{key}' must be a string, got {block[key]!r}")
    return block[key]


def _finding(entry: Any, where: str, source: str) -> FindingShown:
    if not isinstance(entry, Mapping):
        raise StageError(f"{source}: '{where}' must be an object")
    for key in ("test", "run", "statistic", "threshold", "passed", "message", "quantities"):
        if key not in entry:
            raise StageError(f"{source}: '{where}.{key}' is missing")
    run = entry["run"]
    if run is not None and not isinstance(run, str):
        raise StageError(f"{source}: '{where}.run' must be a string or null, got {run!r}")
    if entry["passed"] not in (True, False, None):
        raise StageError(f"{source}: '{where}.passed' must be true, false or null, got {entry['passed']!r}")
    if not isinstance(entry["quantities"], list):
        raise StageError(f"{source}: '{where}.quantities' must be a list")
    quantities = []
    for k, q in enumerate(entry["quantities"]):
        at = f"{where}.quantities[{k}]"
        if not isinstance(q, Mapping):
            raise StageError(f"{source}: '{at}' must be an object")
        quantities.append(QuantityShown(neutralise_bidi(_text(q, "name", at, source)),
                                        _number(q.get("value"), f"{at}.value", source),
                                        neutralise_bidi(_text(q, "unit", at, source))))
    return FindingShown(test=neutralise_bidi(_text(entry, "test", where, source)),
                        run=display_name(run) if run is not None else None,
                        statistic=_number(entry["statistic"], f"{where}.statistic", source),
                        threshold=_number(entry["threshold"], f"{where}.threshold", source),
                        passed=entry["passed"], message=neutralise_bidi(_text(entry, "message", where, source)),
                        quantities=tuple(quantities))


def read_adequacy(block: Any, source: str) -> AdequacyShown:
    """The ``adequacy`` block of validate.json (a mapping, or an object with ``to_dict``) as shown;
    `StageError` naming ``source`` and the key when it is malformed. Findings are ordered failed,
    passed, not run (stable), whatever order the file gives."""
    if hasattr(block, "to_dict") and not isinstance(block, Mapping):
        block = block.to_dict()
    if not isinstance(block, Mapping):
        raise StageError(f"{source}: 'adequacy' must be an object")
    verdict = block.get("verdict")
    if verdict not in VERDICTS:
        raise StageError(f"{source}: 'adequacy.verdict' must be one of {', '.join(VERDICTS)}, got {verdict!r}")
    findings = block.get("findings")
    if not isinstance(findings, list):
        raise StageError(f"{source}: 'adequacy.findings' must be a list")
    shown = [_finding(f, f"adequacy.findings[{i}]", source) for i, f in enumerate(findings)]
    order = {False: 0, True: 1, None: 2}
    return AdequacyShown(verdict, tuple(sorted(shown, key=lambda f: order[f.passed])))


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


RESIDUAL_DATASETS = (RESID_LAGS, RESID_XCORR, RESID_XCORR_BOUND, RESID_ACORR, RESID_ACORR_BOUND)
FRF_DATASETS = (FRF_F_HZ, FRF_MEASURED_RE, FRF_MEASURED_IM, FRF_MODEL_RE, FRF_MODEL_IM, FRF_COHERENCE,
                FRF_MAGNITUDE_STD_REL, FRF_PHASE_STD_RAD)


def residual_correlation(source: ArtifactFile, run: str) -> ResidualCorrelation | None:
    """The residual arrays of one run's validate.h5 group; None when it has no lags or no correlation."""
    if not source.has(RESID_LAGS) or not (source.has(RESID_XCORR) or source.has(RESID_ACORR)):
        return None
    what = f"the residual plot of run '{run}'"
    lags = source.get(RESID_LAGS, needed_by=what).ravel()
    n = lags.size
    missing = tuple(name for name in RESIDUAL_DATASETS if not source.has(name))
    return ResidualCorrelation(run, lags, _series(source, RESID_XCORR, n, what), _bound(source, RESID_XCORR_BOUND, n, run),
                               _series(source, RESID_ACORR, n, what), _bound(source, RESID_ACORR_BOUND, n, run),
                               missing)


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


def missing_text(names_missing: Sequence[str]) -> str:
    """``resid_acorr and resid_acorr_bound`` (quoted dataset names joined for a sentence)."""
    quoted = [f"'{n}'" for n in names_missing]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + f" and {quoted[-1]}"
