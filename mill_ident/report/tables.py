"""The report's tables: the documents' numbers as rows of text, shared by the HTML page and the PDF.

Every number is one the stages wrote (params.json, validate.json); this module only formats
and arranges them. Parameter names, units, meanings and equations come from the registry
(`mill_ident.model.registry`, through `FitDocument.parameter_values`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Mapping, Sequence

from ..schema import names
from .adequacy import findings_rows
from .load import ReportData

GROUP = "§ "

#: Group heading of each params.json section in the parameter table.
SECTION_TITLES = {"motor": "Rigid body (2.4)", "ripple": "Force ripple (2.3)", "friction": "LuGre friction (2.5)"}

STAGE_SECTIONS = {"ripple": "2.3 force ripple", "rigid": "2.4 rigid body", "static": "2.5 static friction",
                  "dynamic": "2.5 dynamic friction"}

#: Name suffixes that carry a unit (longest first) and how the unit is printed.
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_mm_per_s2_V", "mm/(s² V)"), ("_V_s_per_mm", "V s/mm"), ("_V_per_mm", "V/mm"), ("_mm_per_s2", "mm/s²"),
    ("_mm_per_s", "mm/s"), ("_mm_s2", "mm/s²"), ("_mm_s", "mm/s"), ("_per_cycle", "1/cycle"), ("_percent", "%"),
    ("_V2", "V²"), ("_mm2", "mm²"), ("_hz", "Hz"), ("_Hz", "Hz"), ("_um", "µm"), ("_ms", "ms"), ("_mm", "mm"),
    ("_rad", "rad"), ("_V", "V"), ("_s", "s"),
)

#: Columns of the validation table: validate.json row key, header.
VALIDATION_COLUMNS = (("fit_percent", "fit (%)"), ("fit_signal", "fit on"), ("rmse_mm", "RMSE (mm)"),
                      ("nrmse", "NRMSE"), ("max_error_mm", "max error (mm)"), ("fit_x_percent", "fit x (%)"),
                      ("fit_u_percent", "fit u (%)"))


@dataclass(frozen=True)
class Table:
    """A titled table of already formatted cells; ``numeric[j]`` right-aligns column j.

    A row whose first cell starts with ``GROUP`` is a group heading spanning the table.
    ``flags[i]``, when not empty, is a warning on row i (a parameter the campaign does not
    determine): the HTML page puts an icon beside the row's first cell and the text under the
    row, the PDF a ``!`` and the text.
    """

    key: str
    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    numeric: tuple[bool, ...] = ()
    note: str = ""
    flags: tuple[str, ...] = ()

    def flag(self, index: int) -> str:
        """The warning on row ``index`` ("" when none)."""
        return self.flags[index] if index < len(self.flags) else ""


def is_number(value: Any) -> bool:
    """True for a finite int or float (not a boolean)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(float(value))


def pretty_key(key: str, units: Any = None) -> str:
    """``rms_before_mm`` -> ``rms before (mm)``; keys without a unit suffix just lose underscores.

    units: the campaign's `units.CampaignUnits` (None: mm and V): the unit is shown in them,
    ``rms before (deg)`` on a rotary axis.
    """
    for suffix, unit in UNIT_SUFFIXES:
        if key.endswith(suffix) and len(key) > len(suffix):
            shown = units.label(unit) if units is not None else unit
            return f"{key[:-len(suffix)].replace('_', ' ')} ({shown})"
    return key.replace("_", " ")


def fmt_number(value: Any, digits: int = 4) -> str:
    """A cell: numbers to ``digits`` significant figures, booleans yes/no, None as an em dash."""
    # Not batch.summary._cell on purpose: a report cell is rounded and shows None as a dash; the CSV keeps every digit.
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


def interval_heading(data: ReportData) -> str:
    """``95 % interval`` at the document's level (``interval`` when it states none)."""
    level = data.fit.interval_level
    return f"{100 * level:g} % interval" if level is not None else "interval"


def flag_text(reason: str) -> str:
    """The warning shown on a poorly determined parameter."""
    return f"poorly determined: {reason}"


def parameter_table(data: ReportData) -> Table:
    """Identified parameters (registry order) with their standard deviations, intervals, units,
    meanings and equations; a poorly determined parameter's row carries the reason as its flag."""
    rows: list[tuple[str, ...]] = []
    flags: list[str] = []
    section = None
    for p in data.fit.parameter_values():
        if p.spec.section != section:
            section = p.spec.section
            rows.append((GROUP + SECTION_TITLES[section],))
            flags.append("")
        meaning = p.spec.meaning if p.order is None else f"order {p.order}: {p.spec.meaning}"
        rows.append((p.label, fmt_number(p.value, 5), fmt_number(p.std, 2) if p.std is not None else "",
                     p.interval_text(), _unit(data, p.spec.unit), meaning, p.spec.equation))
        flags.append(flag_text(p.flag) if p.flag else "")
    method = data.fit.interval_method
    interval_note = (f" Interval: holds the true value with probability {data.fit.interval_level:g}, given the "
                     f"campaign's noise and the errors carried in from earlier stages"
                     + (f" (method: {method})" if method else "") + "; blank where none is stated."
                     if data.fit.interval_level is not None else " No stage states an interval.")
    return Table("parameters", "Identified parameters",
                 ("parameter", "value", "± std", interval_heading(data), "unit", "meaning", "equation"),
                 tuple(rows), (False, True, True, True, False, False, False),
                 note="Names as in params.json. ± std: standard deviation from the stage's fit where it is "
                      "known; blank where it is not." + interval_note,
                 flags=tuple(flags) if any(flags) else ())


@dataclass(frozen=True)
class ReportWarning:
    """One entry of the report's warnings box: what it is about, and what is wrong."""

    subject: str  # "friction.sigma1", "stage dynamic", "campaign check"
    text: str


def _units(data: ReportData) -> Any:
    """The campaign's `units.CampaignUnits` (`FitDocument.units`: mm and V when params.json declares none)."""
    return data.fit.units


def _unit(data: ReportData, model_unit: str) -> str:
    """A unit of model.md (mm, µm, V) in the campaign's units (deg, mdeg, N·m on a rotary axis)."""
    return _units(data).label(model_unit)


def axis_phrase(data: ReportData) -> str:
    """``feed axis`` (linear, mm and V) or ``rotary axis (x in deg, u in N·m)``: what the report identifies."""
    u = _units(data)
    if u.is_default:
        return "feed axis"
    return f"{u.axis_type} axis (x in {u.x}, u in {u.u_label})"


def warning_subject(w: Any) -> str:
    """The subject of a `FitWarning` in the box: the parameter, else the run, else the stage."""
    return w.subject or (f"run {w.run}" if w.run else f"stage {w.stage}" if w.stage else w.cls)


def report_warnings(data: ReportData) -> list[ReportWarning]:
    """Everything a reader must know before trusting the numbers: every warning of the fit
    (params.json ``warnings``: dropped runs with their reasons, fallbacks, parameters on a bound,
    poorly determined parameters, physics sanity, ...), each poorly determined parameter, each
    stage that failed or was skipped, the campaign check's warnings."""
    fit_warnings = tuple(getattr(data.fit, "warnings", ()))
    out = [ReportWarning(warning_subject(w), f"{w.cls.replace('_', ' ')}: {w.message}") for w in fit_warnings
           if w.cls not in ("poorly_determined", "campaign_check", "stage_failed")]
    out += [ReportWarning(spec.qualified, flag_text(reason)) for spec, reason in data.fit.flags()]
    for name in names.STAGES:
        st = data.stage(name)
        if st.ran and not st.success:
            out.append(ReportWarning(f"stage {name}", f"failed, its result is not usable: {st.message}"))
        elif not st.ran:
            out.append(ReportWarning(f"stage {name}", f"{st.status}: {st.reason}"))
    n_warn = warnings_count(data)
    if n_warn:
        out.append(ReportWarning("campaign check", f"{n_warn} warning{'s' if n_warn != 1 else ''} on the runs "
                                                   f"(see the campaign table)"))
    return out


def campaign_table(data: ReportData) -> Table:
    """One row per campaign run, as the campaign check summarised it."""
    rows = tuple((r.file, r.kind, fmt_number(r.samples), fmt_number(r.sample_time_ms, 3), fmt_number(r.duration_s, 4),
                  fmt_number(r.travel_mm, 4), fmt_number(r.speed_min_mm_s, 4), fmt_number(r.speed_max_mm_s, 4),
                  fmt_number(r.u_min_V, 3), fmt_number(r.u_max_V, 3), "; ".join(r.warnings))
                 for r in data.fit.campaign_summary)
    table = Table("campaign", "Campaign runs",
                 ("run file", "kind", "samples", "T (ms)", "duration (s)") + tuple(
                     _unit(data, h) for h in ("travel (mm)", "v min (mm/s)", "v max (mm/s)", "u min (V)",
                                              "u max (V)")) + ("warnings",),
                 rows, (False, False) + (True,) * 8 + (False,))
    return excluded_runs_note(data, table)


def kinds_line(data: ReportData) -> str:
    """``5 ripple, 1 rigid, ...`` in the order of the campaign, with the total duration."""
    counts: dict[str, int] = {}
    for r in data.fit.campaign_summary:
        counts[r.kind] = counts.get(r.kind, 0) + 1
    total = sum(r.duration_s for r in data.fit.campaign_summary if r.duration_s is not None)
    parts = ", ".join(f"{n} {k}" for k, n in counts.items())
    return f"{sum(counts.values())} runs ({parts}), {total:.1f} s of data"


def warnings_count(data: ReportData) -> int:
    """Warnings of the campaign check over all runs."""
    return sum(len(r.warnings) for r in data.fit.campaign_summary)


def stages_table(data: ReportData) -> Table:
    """Each identification stage (ran or skipped, and why), then the validation."""
    rows = []
    seconds = data.fit.provenance.runtime["stage_seconds"]
    for name in names.STAGES:
        st = data.stage(name)
        if st.ran:
            status = "ran" if st.success else "ran, not usable"
            reason = f"{st.message} ({float(seconds[name]):.1f} s)"
        else:
            status, reason = st.status, st.reason
        rows.append((name, STAGE_SECTIONS[name], status, reason))
    v = data.validation
    if v is None:
        rows.append(("validation", "2.6 closed-loop validation", "not run", f"no {names.VALIDATE_FILE} in the folder"))
    else:
        kinds = ", ".join(dict.fromkeys(s.kind for s in v.skipped))
        text = f"{len(v.runs)} run(s) replayed"
        if v.skipped:
            text += f"; {len(v.skipped)} not validated ({kinds})"
        rows.append(("validation", "2.6 closed-loop validation", "ran" if v.runs else "no runs", text))
    return Table("stages", "Identification stages", ("stage", "dissertation section", "status", "reason"),
                 tuple(rows), (False, False, False, False))


def static_map_tables(data: ReportData) -> list[Table]:
    """The static map forms scored by the information criterion (identify/static.py), when the fit
    chose among forms or the form is not model.md's; empty otherwise."""
    static = data.fit.results.static
    selection = static.map_selection if static is not None else None
    if selection is None:
        return []
    u = _unit(data, "V")
    rows = tuple((s.form + (" (chosen)" if s.form == selection.form else ""), str(s.k),
                  fmt_number(s.rss_V2), fmt_number(s.aic), fmt_number(s.bic))
                 for s in selection.scores)
    return [Table("static_map", f"Static map form: {selection.form}", ("form", "free parameters", f"RSS ({u}²)",
                                                                        "AIC", "BIC"),
                  rows, (False, True, True, True, True), note=selection.reason)]


def validation_table(data: ReportData) -> Table:
    """One row per replayed run: its fit and errors."""
    rows = tuple((run.file, run.kind) + tuple(fmt_number(run.metric(key)) for key, _ in VALIDATION_COLUMNS)
                 for run in data.validated_runs)
    note = ("fit % = 100 (1 - ||y - ŷ|| / ||y - mean y||) of the replay against the measurement, on x (step, "
            "open loop) or on the tracking error r - x (tracking); NRMSE = ||y - ŷ|| / ||y - mean y||.")
    return Table("validation", "Validation runs (replayed on the identified model)",
                 ("run file", "kind") + tuple(_unit(data, label) for _, label in VALIDATION_COLUMNS), rows,
                 (False, False, True, False, True, True, True, True, True), note=note)


def _paired_table(key: str, title: str, block: Mapping[str, Any], units: Any = None) -> list[Table]:
    """A metrics block with ``measured``/``replayed`` sub-objects as a side-by-side table, other
    entries as name/value rows."""
    tables = []
    meas, rep = block["measured"], block["replayed"]
    metrics = list(dict.fromkeys([*meas.keys(), *rep.keys()]))
    rows = tuple((pretty_key(n, units), fmt_number(meas.get(n)), fmt_number(rep.get(n))) for n in metrics)
    tables.append(Table(key, title, ("metric", "measured", "replayed"), rows, (False, True, True)))
    other = {k: v for k, v in block.items() if k not in ("measured", "replayed")}
    if other:
        rows = tuple((" / ".join(pretty_key(p, units) for p in name.split(" / ")), fmt_number(v))
                     for name, v in _flatten(other))
        tables.append(Table(key + "_other", title + ": test settings and verdicts", ("metric", "value"), rows,
                            (False, True)))
    return tables


def validation_detail_tables(data: ReportData) -> list[Table]:
    """Step (2.6.1), tracking (2.6.2) and control-signal metrics of each run, measured beside replayed."""
    out: list[Table] = []
    for run in data.validated_runs:
        for kind, block, title in (("step", run.step, "Closed-loop oscillation test (2.6.1)"),
                                   ("tracking", run.tracking, "Tracking test (2.6.2)"),
                                   ("control", run.control, "Control signal, compensation off and on")):
            if block:
                out.extend(_paired_table(f"{kind}_{len(out)}", f"{title}, {run.file}", block, _units(data)))
    v = data.validation
    skipped = tuple((s.file, s.kind, s.reason) for s in v.skipped) if v is not None else ()
    notes = tuple((run.file, run.kind, "; ".join(run.notes)) for run in data.validated_runs if run.notes)
    if skipped or notes:
        out.append(Table("validation_notes", "Validation: runs left out and notes", ("run file", "kind",
                                                                                     "reason / note"),
                         skipped + notes, (False, False, False)))
    return out


def default_fit_settings() -> dict[str, Any]:
    """params.json ``provenance.settings`` of a fit at the defaults (`FitConfig.to_dict` of the default
    config), from the stages' settings dataclasses (identify/*_settings.py) alone: no stage is imported."""
    from ..identify.dynamic_settings import DynamicSettings
    from ..identify.interval_settings import IntervalSettings
    from ..identify.result import jsonable
    from ..identify.rigid_settings import RigidSettings
    from ..identify.ripple_settings import RippleSettings
    from ..identify.static_settings import StaticSettings

    blocks = {"ripple": RippleSettings, "rigid": RigidSettings, "static": StaticSettings,
              "dynamic": DynamicSettings, "intervals": IntervalSettings}
    return {"seed": 0, **{name: jsonable(asdict(cls())) for name, cls in blocks.items()}}


def default_validate_settings() -> dict[str, Any]:
    """validate.json ``settings`` at the defaults (`ValidateSettings().to_dict()`)."""
    from ..validate.replay import ValidateSettings

    return ValidateSettings().to_dict()


def _plain_json(value: Any) -> Any:
    """``value`` as JSON reads it back (tuples as lists, ints and floats as JSON keeps them)."""
    return json.loads(json.dumps(value))


def changed_settings(settings: Mapping[str, Any], defaults: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """(``table / key``, value, default) of every setting of ``settings`` that differs from ``defaults``,
    nested tables flattened; a setting the defaults lack (fixed parameters, priors, a newer key) is listed
    with the default ``None``."""
    flat_defaults = dict(_flatten(_plain_json(dict(defaults))))
    out = []
    for name, value in _flatten(_plain_json(dict(settings))):
        if name not in flat_defaults:
            out.append((name, value, None))
        elif flat_defaults[name] != value:
            out.append((name, value, flat_defaults[name]))
    return out


#: Note under the provenance appendix: where the whole record is.
PROVENANCE_NOTE = ("Only the settings that differ from the defaults of this version of mill-ident are shown "
                   "(default: — where the setting has none). The whole record stays in the result folder: every "
                   "setting, the optimisers' records (bounds, iterations, random state), the run times and the "
                   "machine in params.json ('provenance'); the validation's settings and provenance in "
                   "validate.json ('settings', 'provenance').")


def provenance_tables(data: ReportData) -> list[Table]:
    """The appendix: tool, version, seed and only the settings that differ from the defaults (fit and
    validation; `changed_settings`), then the input files' SHA-256. The whole dump stays in params.json."""
    prov = data.fit.provenance.to_dict()
    hashes = prov["input_hashes"]
    rows: list[tuple[str, ...]] = [("tool", fmt_number(prov.get("tool")), ""),
                                   ("tool_version", fmt_number(prov.get("tool_version")), ""),
                                   ("seed", fmt_number(prov.get("seed"), 6), fmt_number(0))]
    fit_settings = {k: v for k, v in (prov.get("settings") or {}).items() if k != "seed"}
    defaults = {k: v for k, v in default_fit_settings().items() if k != "seed"}
    rows += [(name, fmt_number(value, 6), fmt_number(default, 6))
             for name, value, default in changed_settings(fit_settings, defaults)]
    if data.validation is not None:
        rows += [(f"{names.VALIDATE_FILE} / {name}", fmt_number(value, 6), fmt_number(default, 6))
                 for name, value, default in changed_settings(data.validation.settings, default_validate_settings())]
    hash_rows = tuple((k, v) for k, v in hashes.items())
    replayed = data.validation.provenance.get("params_sha256") if data.validation is not None else None
    if isinstance(replayed, str):
        hash_rows += ((f"{names.PARAMS_FILE} ({names.VALIDATE_FILE} replayed)", replayed),)
    return [Table("provenance", "Provenance: settings that differ from the defaults", ("item", "value", "default"),
                  tuple(rows), (False, False, False), note=PROVENANCE_NOTE),
            Table("hashes", "Input files (SHA-256)", ("file", "sha256"), hash_rows, (False, False))]


def findings_table(data: ReportData) -> Table:
    """The adequacy findings (validate.json ``adequacy``), failed first: result, test, run, statistic,
    threshold, the one-sentence finding and its quantities. No rows without an adequacy block."""
    rows = findings_rows(data.adequacy, fmt_number) if data.adequacy is not None else ()
    return Table("findings", "Findings of the adequacy tests", ("result", "test", "run", "statistic", "threshold",
                                                                 "finding", "quantities"), rows,
                 (False, False, False, True, True, False, False),
                 note="A test fails when its statistic exceeds its threshold (each in the test's own unit); "
                      "'not run' says why the data could not test it.")


def adequacy_notes(data: ReportData, array_notes: Sequence[str]) -> list[str]:
    """What the adequacy section says is absent: no validation, no ``adequacy`` block, no findings, and
    ``array_notes`` (`figures.adequacy_content`: the residual and frequency-response arrays absent)."""
    if data.validation is None:
        return [f"No {names.VALIDATE_FILE} in this folder: the adequacy tests (residual test, frequency "
                f"response, effects along the stroke) did not run."]
    out = []
    if data.adequacy is None:
        out.append(f"{names.VALIDATE_FILE} has no 'adequacy' block: the adequacy tests (residual test, frequency "
                   f"response, effects along the stroke) did not run, so there is no verdict. A validation by "
                   f"this version of 'mill-ident validate' writes it.")
    elif not data.adequacy.findings:
        out.append(f"{names.VALIDATE_FILE}'s 'adequacy' block lists no findings: no adequacy test ran.")
    return out + list(array_notes)


def highlights(data: ReportData) -> list[tuple[str, str]]:
    """The few numbers a reader looks for first: (label, value with unit)."""
    out: list[tuple[str, str]] = []
    p = data.fit.params
    u = _units(data)
    if not u.is_default:
        out.append(("axis", f"{u.axis_type} axis, x in {u.x}, u in {u.u_label} (declared {u.declared_x}, "
                            f"{u.declared_u})"))
    if p.motor is not None:
        out.append(("motor constant K", f"{p.motor.K:.2f} {u.label('mm/(s² V)')}"))
    if p.ripple is not None:
        orders = ", ".join(str(h.order) for h in p.ripple.harmonics)
        out.append(("ripple period P", f"{p.ripple.period:.3f} {u.label('mm')}, orders {orders}"))
    if p.friction is not None:
        out.append(("Coulomb + Stribeck", f"a0 = {p.friction.a0:.4g} {u.label('V')}, a1 = {p.friction.a1:.4g} "
                                          f"{u.label('V')}"))
        if p.friction.sigma0 is not None:
            marks = {n: " ⚠" if data.fit.flag("friction", n) else "" for n in ("sigma0", "sigma1")}
            out.append(("bristles", f"σ0 = {p.friction.sigma0:.4g} {u.label('V/mm')}{marks['sigma0']}, "
                                    f"σ1 = {p.friction.sigma1:.4g} {u.label('V s/mm')}{marks['sigma1']}"))
    v = data.validation
    if v is not None and v.summary["min_fit_percent"] is not None:
        out.append(("worst validation fit", f"{v.summary['min_fit_percent']:.1f} % ({v.summary['worst_run']})"))
    for run in data.runs_of("tracking"):
        if run.tracking is not None and is_number(run.tracking["measured"]["reduction_rms"]):
            out.append(("tracking error reduction", f"{run.tracking['measured']['reduction_rms']:.1f}× rms with "
                                                    f"compensation ({run.file})"))
    return out


def excluded_runs_note(data: ReportData, table: Table) -> Table:
    """``table`` (the campaign table) with a note under it naming each run the user left out
    (params.json ``excluded``: ``enabled = false``, ``--runs``): ``not used: dyn2.csv — enabled =
    false in campaign.toml``, joined by "; " (names as `load.display_copy` made them safe).
    Information, not warnings (issue 14). Unchanged when every run was used."""
    if not data.fit.excluded:
        return table
    text = "; ".join(f"not used: {file} — {why}" for file, why in data.fit.excluded)
    return replace(table, note=f"{table.note} {text}".strip())
