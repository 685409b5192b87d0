"""What `mill-ident validate` prints: the plain-text table of a validation, or validate.json as text.

The files themselves (validate.json, validate.h5) are written by `mill_ident.schema.validation`.
"""

from __future__ import annotations

import json
import math

from ..schema.validation import validation_document
from ..units import DEFAULT_UNITS, CampaignUnits
from .adequacy import Adequacy
from .replay import ValidationResult


def dumps_validation(result: ValidationResult) -> str:
    """validate.json as text (what ``--json`` prints)."""
    return json.dumps(validation_document(result).to_dict(), indent=2, allow_nan=False)


def _num(value: float | None, fmt: str) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return format(value, fmt)


def format_table(result: ValidationResult, *, fail_under_percent: float | None = None,
                 units: CampaignUnits = DEFAULT_UNITS) -> str:
    """A plain-text table: one line per run, then the oscillation and tracking tests; lengths in the
    campaign's x unit (``units``: mm, or deg on a rotary axis)."""
    lines = [f"validation of campaign {result.campaign!r} ({len(result.runs)} runs)"]
    header = (f"{'file':<28} {'kind':<9} {'mode':<11} {'fit %':>8} {'on':>2} {units.label('rmse mm'):>10} "
              f"{units.label('max mm'):>10} {'fit u %':>8}")
    lines += [header, "-" * len(header)]
    for run in result.runs:
        fit = run.fit
        flag = ""
        if fail_under_percent is not None and run in result.failing(fail_under_percent):
            flag = "  < fail-under"
        lines.append(f"{run.file[:28]:<28} {run.kind:<9} {run.replay.mode:<11} {_num(fit.fit_percent, '8.2f'):>8} "
                     f"{run.fit_signal:>2} {_num(fit.rmse, '10.3g'):>10} {_num(fit.max_error, '10.3g'):>10} "
                     f"{_num(run.u.fit_percent if run.u else None, '8.2f'):>8}{flag}")
    for run in result.runs:
        if run.step is not None:
            s = run.step
            lines.append(f"oscillation {run.file}: f measured {_num(s.measured.frequency_hz, '.4g')} Hz, "
                         f"replayed {_num(s.replayed.frequency_hz, '.4g')} Hz, "
                         f"ideal {_num(s.ideal.frequency_hz if s.ideal else None, '.4g')} Hz; "
                         f"envelope per cycle measured {_num(s.measured.growth_per_cycle, '+.4f')}, "
                         f"replayed {_num(s.replayed.growth_per_cycle, '+.4f')}, "
                         f"ideal {_num(s.reference_growth, '+.4f')} "
                         f"(tolerance ±{s.envelope_tolerance_per_cycle:g}): envelope_ok {s.envelope_ok}")
        if run.tracking is not None:
            tr = run.tracking
            lines.append(f"tracking {run.file}: rms e before/after measured {tr.measured.rms_before_mm:.3g}/"
                         f"{tr.measured.rms_after_mm:.3g} {units.x} (x{_num(tr.measured.reduction_rms, '.3g')}), "
                         f"replayed {tr.replayed.rms_before_mm:.3g}/{tr.replayed.rms_after_mm:.3g} {units.x} "
                         f"(x{_num(tr.replayed.reduction_rms, '.3g')})")
        for note in run.notes:
            lines.append(f"note {run.file}: {note}")
    if result.skipped:
        kinds: dict[str, int] = {}
        for _, kind, _ in result.skipped:
            kinds[kind] = kinds.get(kind, 0) + 1
        counts = ", ".join(f"{n} {kind}" for kind, n in kinds.items())
        lines.append(f"not validated: {counts} run{'s' if len(result.skipped) > 1 else ''} (kinds not replayed)")
    lines.append("fit on: x = position, e = tracking error r - x")
    return "\n".join(lines)


def format_adequacy(adequacy: Adequacy | None) -> str:
    """The verdict and its findings as the CLI prints them after the table: failed findings with
    their statistic and threshold, the tests that passed counted, those that could not run with why."""
    if adequacy is None:
        return "model adequacy: not assessed"
    lines = [f"model adequacy: {adequacy.verdict}"]
    passed = [f for f in adequacy.findings if f.passed is True]
    for finding in adequacy.findings:
        if finding.passed is True:
            continue
        where = f" {finding.run}" if finding.run else ""
        if finding.passed is False:
            lines.append(f"  FAILED {finding.test}{where}: {finding.message} "
                         f"(statistic {_num(finding.statistic, '.4g')} > threshold {_num(finding.threshold, '.4g')})")
        else:
            lines.append(f"  not run {finding.test}{where}: {finding.message}")
    if passed:
        tests = sorted({f.test for f in passed})
        lines.append(f"  passed: {len(passed)} test{'s' if len(passed) != 1 else ''} ({', '.join(tests)})")
    return "\n".join(lines)
