"""The report as one self-contained HTML page: inline CSS, figures as base64 PNG data URIs, no scripts.

Rendered with jinja2 (autoescape on), so campaign names, run labels and reasons from the
result folder appear as text, never as markup.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Sequence

import jinja2

from .. import __version__
from .contour import add_contour_section
from .adequacy import verdict_sentence
from .figures import ADEQUACY_SECTION, SECTIONS, LeftOut, ReportFigure, adequacy_content
from .load import ReportData
from .plots import figure_png, png_data_uri
from .tables import (GROUP, adequacy_notes, axis_phrase, campaign_table, findings_table, highlights, kinds_line,
                     parameter_table, provenance_tables, report_warnings, stages_table, static_map_tables,
                     validation_detail_tables, validation_table, warnings_count)

#: Report section number of the first figure section (1 is the summary).
FIRST_FIGURE_SECTION = 2


def section_numbers() -> dict[str, Any]:
    """The report's order, what a reader looks at first: 1 the summary (with the verdict), the figure
    sections (`SECTIONS`), the adequacy section, then the tables (campaign, stages, parameters,
    validation metrics); the provenance last, as appendix A. Shared by the HTML page and the PDF."""
    adequacy = FIRST_FIGURE_SECTION + len(SECTIONS)
    return {"summary": 1, "adequacy": adequacy, "campaign": adequacy + 1, "stages": adequacy + 2,
            "parameters": adequacy + 3, "validation": adequacy + 4, "appendix": "A"}


@dataclass(frozen=True)
class FigureItem:
    """A drawn figure as the template shows it: numbers, title, caption, PNG data URI and size."""

    kind: str  # "figure"
    number: int  # running figure number in the report
    label: str  # dissertation figure numbers, "Figs. 13–15"
    reference: str  # "Figs. 13–15 of the dissertation", "beyond the dissertation"
    title: str
    caption: str
    uri: str
    width: int
    height: int


@dataclass(frozen=True)
class LeftOutItem:
    """A figure left out, as the template shows it, with the reason."""

    kind: str  # "left_out"
    label: str
    title: str
    reason: str


def _environment() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.PackageLoader("mill_ident.report", "templates"), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=False, lstrip_blocks=False)


def _png_size(png: bytes) -> tuple[int, int]:
    """(width, height) in pixels from a PNG's IHDR chunk."""
    width, height = struct.unpack(">II", png[16:24])
    return int(width), int(height)


def figure_numbers(figures: Sequence[ReportFigure]) -> dict[int, int]:
    """Running report figure number (1, 2, ...) of each figure, by ``id``; shared with the PDF."""
    return {id(f): i + 1 for i, f in enumerate(figures)}


def section_entries(section: str, figures: Sequence[ReportFigure], left_out: Sequence[LeftOut],
                    pngs: Sequence[bytes] | None = None) -> list[Any]:
    """The figures (`FigureItem`) and left-out lines (`LeftOutItem`) of one section, in order."""
    numbers = figure_numbers(figures)
    items: list[Any] = []
    for spec_fig, png in zip(figures, pngs if pngs is not None else [b""] * len(figures)):
        if spec_fig.section != section:
            continue
        width, height = _png_size(png) if png else (0, 0)
        items.append(FigureItem("figure", numbers[id(spec_fig)], spec_fig.label, spec_fig.reference,
                                spec_fig.title, spec_fig.caption, png_data_uri(png) if png else "", width, height))
    for miss in left_out:
        if miss.section == section:
            items.append(LeftOutItem("left_out", miss.label, miss.title, miss.reason))
    return items


def sections_context(figures: Sequence[ReportFigure], left_out: Sequence[LeftOut],
                     pngs: Sequence[bytes] | None = None) -> list[dict[str, Any]]:
    """Figure sections (dissertation 2.3-2.6) with their figures and left-out lines, in order."""
    return [{"id": section.replace(".", "-"), "number": FIRST_FIGURE_SECTION + k, "name": name,
             "dissertation": section, "entries": section_entries(section, figures, left_out, pngs)}
            for k, (section, name) in enumerate(SECTIONS.items())]


def axis_kind(data: ReportData) -> str:
    """The report's kicker: ``Feed-axis`` on a linear axis, ``Rotary-axis`` on a rotary one (params.json ``units``)."""
    return "Rotary-axis" if data.fit.units.rotary else "Feed-axis"


def units_context(data: ReportData) -> dict[str, str]:
    """The campaign's units as the page names them (``unit_u`` V, ``unit_x`` mm, ``unit_v`` mm/s on a
    linear axis in V; N·m, deg, deg/s on a rotary one) and the kicker (`axis_kind`)."""
    units = data.fit.units
    return {"axis_kind": axis_kind(data), "unit_u": units.label("V"), "unit_x": units.label("mm"),
            "unit_v": units.label("mm/s")}


def generated_text(generated: datetime | None) -> str:
    """When the report was made, as shown on it (now, UTC, unless ``generated`` is given)."""
    when = generated or datetime.now(timezone.utc)
    return when.strftime("%Y-%m-%d %H:%M UTC") if when.tzinfo else when.strftime("%Y-%m-%d %H:%M")


def render_html(data: ReportData, figures: Sequence[ReportFigure], left_out: Sequence[LeftOut], *,
                generated: datetime | None = None, pngs: Sequence[bytes] | None = None) -> str:
    """The whole report page as a string. ``pngs``: the figures already rendered (else drawn here)."""
    if pngs is None:
        pngs = [figure_png(f.figure) for f in figures]
    sections = sections_context(figures, left_out, pngs)
    ran = [s.name for s in data.fit.stages.values() if s.ran]
    skipped = [s.name for s in data.fit.stages.values() if not s.ran]
    context = {
        "campaign": data.campaign, "folder": str(data.folder), "version": __version__,
        "generated": generated_text(generated), "kinds_line": kinds_line(data), "n_warnings": warnings_count(data),
        "stages_ran": ran, "stages_skipped": skipped, "figures": list(figures), "left_out": list(left_out),
        "n_chapter_2": sum(bool(f.numbers) for f in figures), "n_new": sum(not f.numbers for f in figures),
        "highlights": highlights(data), "notes": list(data.notes), "campaign_table": campaign_table(data),
        "stages_table": stages_table(data), "parameter_table": parameter_table(data), "sections": sections,
        "numbers": section_numbers(), "validation_table": validation_table(data),
        "detail_tables": validation_detail_tables(data), "has_validation": data.validation is not None,
        "provenance_tables": provenance_tables(data), "group_mark": GROUP, "warnings": report_warnings(data),
        "axis_phrase": axis_phrase(data), "static_map_tables": static_map_tables(data), **units_context(data),
        "verdict": verdict_sentence(data.adequacy), "verdict_kind": data.adequacy.verdict if data.adequacy else "",
        "findings_table": findings_table(data), "adequacy_notes": adequacy_notes(data, adequacy_content(data).notes),
        "adequacy_entries": section_entries(ADEQUACY_SECTION, figures, left_out, pngs),
    }
    page = _environment().get_template("report.html").render(**context)
    return add_contour_section(page, data.contour)
