"""The batch summary: ``summary.csv`` (one row per campaign) and ``summary.html`` (the table and
drift plots of K, P, a0, a1, sigma0 across campaigns), from each campaign's stamp and outputs.

Each parameter has its value column, ``<name>_lo`` / ``<name>_hi`` (the bounds of its
params.json interval), and the drift parameters a standard deviation; ``poorly_determined``
lists the parameters a campaign does not determine (qualified names, ";"-separated);
``n_warnings`` / ``warnings`` the fit's warnings, ``n_excluded`` / ``excluded`` the runs the
user left out (``enabled = false``: information, not warnings).

Campaigns are in name order, or in date order (then name) when every campaign that ran
carries a ``date`` in its campaign.toml. The HTML page is self-contained (PNG figures as data
URIs) and rendered by jinja2 with autoescaping: campaign names and error texts are untrusted.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping, Sequence
from urllib.parse import quote

from ..atomic import write_text_atomic
from ..display import neutralise_bidi, shorten
from ..errors import MillIdentError
from ..model.registry import PARAMETERS as REGISTRY
from ..model.registry import ParameterSpec, parameter
from ..schema import names
from ..schema.fit import read_fit
from ..schema.validation import params_mismatch, read_validation


def unit_token(unit: str) -> str:
    """A unit as it goes into a column name: ``mm/(s² V)`` -> ``mm_s2_V``, ``V s/mm`` -> ``V_s_mm``."""
    return re.sub(r"[ /]+", "_", unit.replace("²", "2").replace("(", "").replace(")", ""))


#: The parameter columns: every fitted scalar of the registry (vb is chosen, not fitted).
PARAMETERS: tuple[ParameterSpec, ...] = tuple(p for p in REGISTRY if p.stage != "chosen")
PARAMETER_COLUMNS: tuple[str, ...] = tuple(f"{p.name}_{unit_token(p.unit)}" for p in PARAMETERS)

#: The parameters of the drift plots; each also gets a standard-deviation column.
DRIFT_PARAMETERS: tuple[ParameterSpec, ...] = (parameter("motor", "K"), parameter("ripple", "period"),
                                               parameter("friction", "a0"), parameter("friction", "a1"),
                                               parameter("friction", "sigma0"))
DRIFT_COLUMNS: tuple[str, ...] = tuple(f"{p.name}_{unit_token(p.unit)}" for p in DRIFT_PARAMETERS)
STD_COLUMNS: tuple[str, ...] = tuple(f"{p.name}_std_{unit_token(p.unit)}" for p in DRIFT_PARAMETERS)
#: The bounds of each parameter's interval (params.json ``intervals``), in the parameter's unit.
INTERVAL_COLUMNS: tuple[tuple[str, str], ...] = tuple((f"{p.name}_lo", f"{p.name}_hi") for p in PARAMETERS)
#: Validated kinds whose smallest replay fit % gets a column.
FIT_KINDS = ("step", "tracking", "rigid", "dynamic")
#: The parameters the campaign does not determine (params.json ``poorly_determined``), ";"-separated.
FLAGS_COLUMN = "poorly_determined"
FLAGS_SEPARATOR = ";"
#: The fit's warnings (params.json ``warnings``, identify/warnings.py): how many, and each as
#: ``[class] stage: run: subject: message`` joined by " | " (issue 14: nothing silent).
WARNINGS_COUNT_COLUMN = "n_warnings"
WARNINGS_COLUMN = "warnings"
WARNINGS_SEPARATOR = " | "
#: The campaign's axis type and units ("linear mm V", "rotary deg N m"): the parameter columns'
#: unit suffixes are model.md's (mm, V); a rotary campaign's values in them are in deg and its u unit.
UNITS_COLUMN = "units"
#: The runs the user left out (params.json ``excluded``: ``enabled = false`` in campaign.toml): how
#: many, and each as ``file: reason`` joined by " | ". Information, not warnings: ``--strict`` ignores them.
EXCLUDED_COUNT_COLUMN = "n_excluded"
EXCLUDED_COLUMN = "excluded"

COLUMNS: tuple[str, ...] = (
    ("campaign", "name", "date", "status", "reused", "failed_stage", "error", "time_s")
    + PARAMETER_COLUMNS
    + ("n_harmonics",)
    + STD_COLUMNS
    + tuple(c for pair in INTERVAL_COLUMNS for c in pair)
    + (FLAGS_COLUMN, UNITS_COLUMN, WARNINGS_COUNT_COLUMN, WARNINGS_COLUMN, EXCLUDED_COUNT_COLUMN, EXCLUDED_COLUMN)
    + ("replay_fit_min_percent", "replay_worst_run")
    + tuple(f"replay_fit_{k}_percent" for k in FIT_KINDS)
    + ("fit_check", "result")
)

#: summary.html's table: the CSV's columns less the standard deviations and interval bounds (the
#: drift plots show them) and the result folder (the campaign name links to its report).
_PLOTTED = set(STD_COLUMNS) | {c for pair in INTERVAL_COLUMNS for c in pair}
HTML_COLUMNS: tuple[str, ...] = tuple(c for c in COLUMNS if c != "result" and c not in _PLOTTED)

#: ``status`` of a row whose campaign ran but whose result documents cannot be read (``error`` says why).
UNREADABLE = "unreadable"


@dataclass(frozen=True)
class SummaryRow:
    """One campaign's row: ``values`` by `COLUMNS` name (None or absent: an empty cell)."""

    values: Mapping[str, Any]

    def __getitem__(self, column: str) -> Any:
        return self.values.get(column)


def result_values(result_dir: Path) -> dict[str, Any]:
    """The parameter, uncertainty, interval, flag and replay-fit columns of a complete result folder.

    Reads params.json and validate.json through `mill_ident.schema`; an unreadable one is a
    MillIdentError naming the file (the caller reports it in the row).
    """
    fit = read_fit(result_dir)
    validation = read_validation(result_dir)
    stale = params_mismatch(validation, result_dir / names.PARAMS_FILE)
    if stale:
        raise MillIdentError(stale)
    values: dict[str, Any] = {}
    sections = {"motor": fit.params.motor, "ripple": fit.params.ripple, "friction": fit.params.friction}
    for spec, column in zip(PARAMETERS, PARAMETER_COLUMNS):
        section = sections[spec.section]
        values[column] = getattr(section, spec.name) if section is not None else None
    if fit.params.ripple is not None:
        values["n_harmonics"] = len(fit.params.ripple.harmonics)
    for spec, column in zip(DRIFT_PARAMETERS, STD_COLUMNS):
        values[column] = fit.std(spec.section, spec.name)
    for spec, (lo_column, hi_column) in zip(PARAMETERS, INTERVAL_COLUMNS):
        interval = fit.interval(spec.section, spec.name)
        if interval is not None:
            values[lo_column], values[hi_column] = interval
    values[FLAGS_COLUMN] = FLAGS_SEPARATOR.join(spec.qualified for spec, _ in fit.flags())
    units = fit.units
    values[UNITS_COLUMN] = f"{units.axis_type} {units.x} {units.u}"
    values[WARNINGS_COUNT_COLUMN] = len(fit.warnings)
    values[WARNINGS_COLUMN] = WARNINGS_SEPARATOR.join(w.line() for w in fit.warnings)
    values[EXCLUDED_COUNT_COLUMN] = len(fit.excluded)
    values[EXCLUDED_COLUMN] = WARNINGS_SEPARATOR.join(f"{file}: {why}" for file, why in fit.excluded)
    runs = validation.runs
    if runs:
        # an undefined fit is the worst there is
        worst = min(runs, key=lambda r: -math.inf if r.fit_percent is None else r.fit_percent)
        values["replay_fit_min_percent"] = worst.fit_percent
        values["replay_worst_run"] = worst.file
    for kind in FIT_KINDS:
        of_kind = [r.fit_percent for r in runs if r.kind == kind]
        if of_kind and all(v is not None for v in of_kind):
            values[f"replay_fit_{kind}_percent"] = min(of_kind)
    return values


def _sort_key_date(text: str | None) -> datetime | None:
    """A row's date as a naive datetime for sorting and plotting (None when absent or unreadable)."""
    if not text:
        return None
    try:
        return datetime.fromisoformat(text).replace(tzinfo=None)
    except ValueError:
        return None


def order_rows(rows: Sequence[SummaryRow]) -> tuple[tuple[SummaryRow, ...], bool]:
    """Rows in date order (then name) when every campaign that ran has a date, else name order.
    Returns the rows and whether date order was used."""
    ran = [r for r in rows if r["status"] == "ok"]
    by_date = bool(ran) and all(_sort_key_date(r["date"]) is not None for r in ran)
    if by_date:
        dated = sorted((r for r in rows if _sort_key_date(r["date"]) is not None),
                       key=lambda r: (_sort_key_date(r["date"]), r["campaign"]))
        undated = sorted((r for r in rows if _sort_key_date(r["date"]) is None), key=lambda r: r["campaign"])
        return tuple(dated + undated), True
    return tuple(sorted(rows, key=lambda r: r["campaign"])), False


def _cell(value: Any) -> str:
    # Not report.tables.fmt_number on purpose: a CSV cell keeps every digit (repr) and leaves None empty.
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    return repr(value) if isinstance(value, float) else str(value)


def write_csv(path: Path, rows: Sequence[SummaryRow]) -> None:
    """summary.csv: a header of `COLUMNS`, one row per campaign; empty cells for missing values."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in COLUMNS])
    write_text_atomic(path, buffer.getvalue())


def _error_bar(row: SummaryRow, spec: ParameterSpec, std_column: str) -> tuple[float, float]:
    """(below, above) of a drift point: to its interval's bounds where there is one, else one std."""
    value = row[f"{spec.name}_{unit_token(spec.unit)}"]
    low, high = row[f"{spec.name}_lo"], row[f"{spec.name}_hi"]
    if low is not None and high is not None:
        return max(0.0, value - low), max(0.0, high - value)
    std = row[std_column] or 0.0
    return std, std


def _flagged(row: SummaryRow, spec: ParameterSpec) -> bool:
    return spec.qualified in (row[FLAGS_COLUMN] or "").split(FLAGS_SEPARATOR)


def drift_figure(rows: Sequence[SummaryRow], by_date: bool):
    """One panel per drift parameter over the campaigns (error bars: the interval where the
    campaign states one, else one standard deviation; a poorly determined value as an open red
    marker).

    In name order the x axis has one place per campaign (a failed one leaves a gap, its label
    in red); in date
    order it is the date. Returns a matplotlib Figure (Agg, no pyplot state), or None when
    no campaign has any drift parameter.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..report.plots import plain

    if not any(row[c] is not None for row in rows for c in DRIFT_COLUMNS):
        return None
    fig = Figure(figsize=(8.0, 1.9 * len(DRIFT_PARAMETERS) + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(DRIFT_PARAMETERS), 1, sharex=True)
    if by_date:
        rows = [r for r in rows if _sort_key_date(r["date"]) is not None]
        xs = [_sort_key_date(r["date"]) for r in rows]
    else:
        xs = list(range(len(rows)))
    for ax, spec, column, std_column in zip(axes, DRIFT_PARAMETERS, DRIFT_COLUMNS, STD_COLUMNS):
        label = f"{spec.name} ({spec.unit})"
        points = [(x, r[column], _error_bar(r, spec, std_column), _flagged(r, spec))
                  for x, r in zip(xs, rows) if r[column] is not None]
        if points:
            px, py, bars, flagged = zip(*points)
            below, above = [b[0] for b in bars], [b[1] for b in bars]
            ax.errorbar(px, py, yerr=[below, above] if any(below) or any(above) else None, fmt="o-", color="C0",
                        ms=4, lw=1, capsize=3)
            marked = [(x, y) for x, y, f in zip(px, py, flagged) if f]
            if marked:
                mx, my = zip(*marked)
                ax.plot(mx, my, "o", ms=9, mfc="none", mec="C3", mew=1.5, label="poorly determined")
                ax.legend(fontsize=7, loc="best")
        else:
            ax.text(0.5, 0.5, "not identified in any campaign", transform=ax.transAxes, ha="center",
                    va="center", color="0.4")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    if by_date:
        for x, row in zip(xs, rows):  # dates alone do not say which campaign a point is
            if row[DRIFT_COLUMNS[0]] is not None:
                axes[0].annotate(plain(row["campaign"]), (x, row[DRIFT_COLUMNS[0]]), textcoords="offset points",
                                 xytext=(4, 4), fontsize=7, color="0.3")
        fig.autofmt_xdate()
        axes[-1].set_xlabel("campaign date")
    else:
        axes[-1].set_xticks(xs)
        labels = axes[-1].set_xticklabels([plain(r["campaign"]) for r in rows], rotation=30, ha="right")
        for label, row in zip(labels, rows):
            if row["status"] != "ok":
                label.set_color("C3")  # failed: no point above it
        axes[-1].set_xlabel("campaign (name order)")
    return fig


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>mill-ident batch: {{ n }} campaigns</title>
<style>
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; vertical-align: top; }
th { background: #f3f3f3; }
td.text { text-align: left; }
tr.failed td { background: #fdecea; }
tr.below td { background: #fff6e0; }
td.flag, td.flagged { color: #8a5a00; font-weight: 600; background: #fff4d6; }
.error { white-space: pre-wrap; font-family: monospace; max-width: 40em; text-align: left; }
img { max-width: 100%; }
</style>
</head>
<body>
<h1>mill-ident batch</h1>
<p>{{ n }} campaigns ({{ n_reused }} reused from an earlier batch): {{ n_ok }} ok, {{ n_failed }} failed{% if fail_under is not none %}; replay fit under {{ fail_under }} %: {{ n_below }}{% endif %}.
{% if n_flagged %}{{ n_flagged }} with poorly determined parameters (⚠, column {{ flags_column }}).{% endif %}
Order: {{ "campaign date" if by_date else "campaign folder name" }}. mill-ident {{ version }}, {{ generated }}.</p>
<table>
<thead><tr>{% for c in columns %}<th>{{ c }}</th>{% endfor %}</tr></thead>
<tbody>
{% for row in rows %}
<tr{% if row.css %} class="{{ row.css }}"{% endif %}>
{% for c in columns %}
{% if c == "campaign" and row.link %}<td class="text"><a href="{{ row.link }}">{{ row.cells[c] }}</a></td>
{% elif c == "error" %}<td class="error">{{ row.cells[c] }}</td>
{% elif c == flags_column %}<td class="text{% if row.cells[c] %} flag{% endif %}">{% if row.cells[c] %}⚠ {% endif %}{{ row.cells[c] }}</td>
{% elif c in row.flagged %}<td class="flagged" title="poorly determined">{{ row.cells[c] }} ⚠</td>
{% elif c in text_columns %}<td class="text">{{ row.cells[c] }}</td>
{% else %}<td>{{ row.cells[c] }}</td>{% endif %}
{% endfor %}
</tr>
{% endfor %}
</tbody>
</table>
{% if drift %}
<h2>Drift of the key parameters</h2>
<p>Error bars: the campaign's interval where params.json states one, else one standard deviation where the
stage reports it. An open red circle marks a value the campaign does not determine (column poorly_determined).</p>
<img alt="K, P, a0, a1 and sigma0 across campaigns" src="{{ drift }}">
{% else %}
<p>No campaign was identified: no drift plots.</p>
{% endif %}
</body>
</html>
"""

_TEXT_COLUMNS = ("campaign", "name", "date", "status", "reused", "failed_stage", FLAGS_COLUMN, "replay_worst_run",
                 "fit_check", "result", UNITS_COLUMN, WARNINGS_COLUMN, EXCLUDED_COLUMN)


def _html_cell(value: Any) -> str:
    """A cell of summary.html: floats to 6 digits, names with their bidi controls neutralised and
    cut to `SUMMARY_TEXT_CHARS` characters (summary.csv keeps them whole)."""
    if isinstance(value, float):
        return f"{value:.6g}"
    return neutralise_bidi(shorten(_cell(value), SUMMARY_TEXT_CHARS))


#: Characters of a name or message in a summary.html cell.
SUMMARY_TEXT_CHARS = 300


def write_html(path: Path, rows: Sequence[SummaryRow], *, by_date: bool, fail_under: float | None,
               version: str, generated: str) -> None:
    """summary.html: the summary table (each campaign linked to its report, where it has one) and the drift plots."""
    import jinja2

    from ..report.plots import figure_png, png_data_uri

    fig = drift_figure(rows, by_date)
    drift = png_data_uri(figure_png(fig)) if fig is not None else None
    view = []
    for row in rows:
        css = "failed" if row["status"] in ("failed", UNREADABLE) else ("below" if row["fit_check"] == "fail" else "")
        report = path.parent / str(row["campaign"]) / names.REPORT_HTML_FILE
        link = f"{quote(str(row['campaign']))}/{names.REPORT_HTML_FILE}" \
            if row["status"] == "ok" and report.is_file() else None  # a --no-report batch links nothing
        flagged = {column for spec, column in zip(PARAMETERS, PARAMETER_COLUMNS) if _flagged(row, spec)}
        view.append({"css": css, "link": link, "flagged": flagged,
                     "cells": {c: _html_cell(row[c]) for c in HTML_COLUMNS}})
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True)
    html = env.from_string(_TEMPLATE).render(
        n=len(rows), n_ok=sum(r["status"] == "ok" for r in rows), n_failed=sum(r["status"] in ("failed", UNREADABLE) for r in rows),
        n_reused=sum(bool(r["reused"]) for r in rows), n_below=sum(r["fit_check"] == "fail" for r in rows),
        fail_under=fail_under, by_date=by_date, version=version, generated=generated, columns=HTML_COLUMNS,
        text_columns=_TEXT_COLUMNS, rows=view, drift=drift, flags_column=FLAGS_COLUMN,
        n_flagged=sum(bool(r[FLAGS_COLUMN]) for r in rows))
    write_text_atomic(path, html)
