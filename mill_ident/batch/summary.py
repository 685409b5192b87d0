"""The batch summary: ``summary.csv`` (one row per campaign) and ``summary.html`` (the table and
drift plots of K, P, a0, a1, sigma0 across campaigns), from each campaign's stamp and outputs.

Campaigns are in name order, or in date order (then name) when every campaign that ran
carries a ``date`` in its campaign.toml. The HTML page is self-contained (PNG figures as data
URIs) and rendered by jinja2 with autoescaping: campaign names and error texts are untrusted.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping, Sequence
from urllib.parse import quote

from ..atomic import write_text_atomic

#: Key parameters of a row: column name (unit in the name), params.json section and key.
PARAMETER_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("K_mm_s2_V", "motor", "K"),
    ("c_v_V_s_mm", "motor", "c_v"),
    ("f_c_V", "motor", "f_c"),
    ("offset_V", "motor", "offset"),
    ("P_mm", "ripple", "period"),
    ("a0_V", "friction", "a0"),
    ("a1_V", "friction", "a1"),
    ("v0_mm_s", "friction", "v0"),
    ("a2_V_s_mm", "friction", "a2"),
    ("a3_V", "friction", "a3"),
    ("sigma0_V_mm", "friction", "sigma0"),
    ("sigma1_V_s_mm", "friction", "sigma1"),
    ("a3_dyn_V", "friction", "a3_dyn"),
)

#: The drift plots: column, its standard-deviation column, label, and the uncertainty
#: section and keys (the stages name them plainly or with their unit) of params.json.
DRIFT: tuple[tuple[str, str, str, str, tuple[str, ...]], ...] = (
    ("K_mm_s2_V", "K_std_mm_s2_V", "K (mm/(s² V))", "motor", ("K",)),
    ("P_mm", "P_std_mm", "P (mm)", "ripple", ("period", "period_mm")),
    ("a0_V", "a0_std_V", "a0 (V)", "friction", ("a0", "a0_V")),
    ("a1_V", "a1_std_V", "a1 (V)", "friction", ("a1", "a1_V")),
    ("sigma0_V_mm", "sigma0_std_V_mm", "σ0 (V/mm)", "friction", ("sigma0", "sigma0_V_per_mm", "sigma0_V_mm")),
)

#: Validated kinds whose smallest replay fit % gets a column.
FIT_KINDS = ("step", "tracking", "rigid", "dynamic")

COLUMNS: tuple[str, ...] = (
    ("campaign", "name", "date", "status", "reused", "failed_stage", "error", "time_s")
    + tuple(c for c, _, _ in PARAMETER_COLUMNS)
    + ("n_harmonics",)
    + tuple(s for _, s, _, _, _ in DRIFT)
    + ("replay_fit_min_percent", "replay_worst_run")
    + tuple(f"replay_fit_{k}_percent" for k in FIT_KINDS)
    + ("fit_check", "result")
)

#: summary.html's table: the CSV's columns less the standard deviations (the drift plots show
#: them) and the result folder (the campaign name links to its report).
HTML_COLUMNS: tuple[str, ...] = tuple(c for c in COLUMNS if c != "result" and c not in {s for _, s, *_ in DRIFT})


@dataclass(frozen=True)
class SummaryRow:
    """One campaign's row: ``values`` by `COLUMNS` name (None or absent: an empty cell)."""

    values: Mapping[str, Any]

    def __getitem__(self, column: str) -> Any:
        return self.values.get(column)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _read_json(path: Path) -> Mapping[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, Mapping) else {}


def result_values(result_dir: Path) -> dict[str, Any]:
    """The parameter, uncertainty and replay-fit columns of a complete result folder."""
    params = _read_json(result_dir / "params.json")
    values: dict[str, Any] = {}
    for column, section, key in PARAMETER_COLUMNS:
        block = params.get(section)
        values[column] = _number(block.get(key)) if isinstance(block, Mapping) else None
    ripple = params.get("ripple")
    if isinstance(ripple, Mapping) and isinstance(ripple.get("harmonics"), list):
        values["n_harmonics"] = len(ripple["harmonics"])
    extra = params.get("uncertainty")
    uncertainty = extra if isinstance(extra, Mapping) else {}
    for _, std_column, _, section, keys in DRIFT:
        block = uncertainty.get(section)
        found = None
        if isinstance(block, Mapping):
            found = next((_number(block[k]) for k in keys if _number(block.get(k)) is not None), None)
        values[std_column] = found
    validation = _read_json(result_dir / "validate.json")
    runs = [r for r in validation.get("runs", []) if isinstance(r, Mapping)]
    fits = [(r.get("file"), _number(r.get("fit_percent"))) for r in runs]
    finite = [(f, v) for f, v in fits if v is not None]
    if runs:
        # an undefined fit is the worst there is
        worst = min(fits, key=lambda fv: -math.inf if fv[1] is None else fv[1])
        values["replay_fit_min_percent"] = worst[1] if len(finite) == len(fits) else None
        values["replay_worst_run"] = worst[0]
    for kind in FIT_KINDS:
        of_kind = [_number(r.get("fit_percent")) for r in runs if r.get("kind") == kind]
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
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_csv(path: Path, rows: Sequence[SummaryRow]) -> None:
    """summary.csv: a header of `COLUMNS`, one row per campaign; empty cells for missing values."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in COLUMNS])
    write_text_atomic(path, buffer.getvalue())


def drift_figure(rows: Sequence[SummaryRow], by_date: bool):
    """One panel per drift parameter over the campaigns (error bars: one standard deviation).

    In name order the x axis has one place per campaign (a failed one leaves a gap, its label
    in red); in date
    order it is the date. Returns a matplotlib Figure (Agg, no pyplot state), or None when
    no campaign has any drift parameter.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not any(row[c] is not None for row in rows for c, *_ in DRIFT):
        return None
    fig = Figure(figsize=(8.0, 1.9 * len(DRIFT) + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(DRIFT), 1, sharex=True)
    if by_date:
        rows = [r for r in rows if _sort_key_date(r["date"]) is not None]
        xs = [_sort_key_date(r["date"]) for r in rows]
    else:
        xs = list(range(len(rows)))
    for ax, (column, std_column, label, _, _) in zip(axes, DRIFT):
        points = [(x, r[column], r[std_column]) for x, r in zip(xs, rows) if r[column] is not None]
        if points:
            px, py, ps = zip(*points)
            errors = [s if s is not None else 0.0 for s in ps]
            ax.errorbar(px, py, yerr=errors if any(errors) else None, fmt="o-", color="C0", ms=4, lw=1,
                        capsize=3)
        else:
            ax.text(0.5, 0.5, "not identified in any campaign", transform=ax.transAxes, ha="center",
                    va="center", color="0.4")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    if by_date:
        for x, row in zip(xs, rows):  # dates alone do not say which campaign a point is
            if row[DRIFT[0][0]] is not None:
                axes[0].annotate(_plain(row["campaign"]), (x, row[DRIFT[0][0]]), textcoords="offset points",
                                 xytext=(4, 4), fontsize=7, color="0.3")
        fig.autofmt_xdate()
        axes[-1].set_xlabel("campaign date")
    else:
        axes[-1].set_xticks(xs)
        labels = axes[-1].set_xticklabels([_plain(r["campaign"]) for r in rows], rotation=30, ha="right")
        for label, row in zip(labels, rows):
            if row["status"] != "ok":
                label.set_color("C3")  # failed: no point above it
        axes[-1].set_xlabel("campaign (name order)")
    return fig


def _plain(text: Any) -> str:
    """Text safe for matplotlib: '$' would start mathtext."""
    return str(text).replace("$", r"\$")


def figure_data_uri(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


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
.error { white-space: pre-wrap; font-family: monospace; max-width: 40em; text-align: left; }
img { max-width: 100%; }
</style>
</head>
<body>
<h1>mill-ident batch</h1>
<p>{{ n }} campaigns ({{ n_reused }} reused from an earlier batch): {{ n_ok }} ok, {{ n_failed }} failed{% if fail_under is not none %}; replay fit under {{ fail_under }} %: {{ n_below }}{% endif %}.
Order: {{ "campaign date" if by_date else "campaign folder name" }}. mill-ident {{ version }}, {{ generated }}.</p>
<table>
<thead><tr>{% for c in columns %}<th>{{ c }}</th>{% endfor %}</tr></thead>
<tbody>
{% for row in rows %}
<tr{% if row.css %} class="{{ row.css }}"{% endif %}>
{% for c in columns %}
{% if c == "campaign" and row.link %}<td class="text"><a href="{{ row.link }}">{{ row.cells[c] }}</a></td>
{% elif c == "error" %}<td class="error">{{ row.cells[c] }}</td>
{% elif c in text_columns %}<td class="text">{{ row.cells[c] }}</td>
{% else %}<td>{{ row.cells[c] }}</td>{% endif %}
{% endfor %}
</tr>
{% endfor %}
</tbody>
</table>
{% if drift %}
<h2>Drift of the key parameters</h2>
<p>Error bars: one standard deviation where the stage reports it.</p>
<img alt="K, P, a0, a1 and sigma0 across campaigns" src="{{ drift }}">
{% else %}
<p>No campaign was identified: no drift plots.</p>
{% endif %}
</body>
</html>
"""

_TEXT_COLUMNS = ("campaign", "name", "date", "status", "reused", "failed_stage", "replay_worst_run", "fit_check",
                 "result")


def _html_cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return _cell(value)


def write_html(path: Path, rows: Sequence[SummaryRow], *, by_date: bool, fail_under: float | None,
               version: str, generated: str) -> None:
    """summary.html: the summary table (each campaign linked to its report) and the drift plots."""
    import jinja2

    fig = drift_figure(rows, by_date)
    drift = figure_data_uri(fig) if fig is not None else None
    view = []
    for row in rows:
        css = "failed" if row["status"] == "failed" else ("below" if row["fit_check"] == "fail" else "")
        link = f"{quote(str(row['campaign']))}/report.html" if row["status"] == "ok" else None
        view.append({"css": css, "link": link, "cells": {c: _html_cell(row[c]) for c in HTML_COLUMNS}})
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True)
    html = env.from_string(_TEMPLATE).render(
        n=len(rows), n_ok=sum(r["status"] == "ok" for r in rows), n_failed=sum(r["status"] == "failed" for r in rows),
        n_reused=sum(bool(r["reused"]) for r in rows), n_below=sum(r["fit_check"] == "fail" for r in rows),
        fail_under=fail_under, by_date=by_date, version=version, generated=generated, columns=HTML_COLUMNS,
        text_columns=_TEXT_COLUMNS, rows=view, drift=drift)
    write_text_atomic(path, html)
