"""The report as a PDF with the HTML page's content, written with matplotlib's `PdfPages`.

In the HTML page's order (`html.section_numbers`), what a reader looks at first comes first:
the summary with the verdict and the contents (the page of each part), one page per chapter-2
figure with its caption, the adequacy section (verdict, findings, what did not run) and its
figures, then the tables, the contour pages when there are any, and the provenance appendix
(only the settings that differ from the defaults). Text is typeset on A4 portrait pages,
tables as monospaced text. No external PDF tool is used.
Fonts are embedded (Type 42) so the text can be searched and copied: DejaVu, with
Noto Sans CJK as the fallback where installed (`fonts`); every text goes through
`fonts.renderable`, so a character no font has prints as ``[U+XXXX]``, never as a blank box.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import BinaryIO, Sequence

import matplotlib
from matplotlib.lines import Line2D
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from .. import __version__
from . import fonts
from .adequacy import finding_paragraph, verdict_sentence
from .figures import ADEQUACY_SECTION, SECTIONS, LeftOut, ReportFigure, adequacy_content
from .html import FIRST_FIGURE_SECTION, axis_kind, generated_text, section_numbers
from .load import ReportData
from .contour import contour_pdf_pages
from .tables import (GROUP, Table, adequacy_notes, axis_phrase, campaign_table, findings_table, fmt_number, highlights,
                     kinds_line, parameter_table, provenance_tables, report_warnings, stages_table,
                     validation_detail_tables, validation_table, warnings_count)

PAGE_IN = (8.27, 11.69)  # A4 portrait
MARGIN_IN = 0.6
BODY_PT = 7.2  # monospaced table text
LINE_PT = 9.6
#: Width of a monospaced character as a fraction of the font size (DejaVu Sans Mono).
MONO_ADVANCE = 0.602
MAX_TEXT_COLUMN = 46  # characters before a text cell wraps
WARN_COLOUR = "#8a5a00"
#: Mark beside a flagged row's first cell (DejaVu has the glyph).
FLAG_MARK = "⚠"
#: Colour of the verdict line, by verdict.
VERDICT_COLOURS = {"inadequate": "#b3261e", "adequate": "#2e6b31", "undetermined": WARN_COLOUR}


@dataclass
class _Line:
    text: str
    size: float = BODY_PT
    weight: str = "normal"
    family: str = "monospace"
    colour: str = "#1d232b"
    space_before: float = 0.0  # pt
    rule: bool = False  # a thin rule under the line


@dataclass
class _Pages:
    """Lines laid out onto pages: a page is full when the next line would cross the bottom margin."""

    pages: list[list[tuple[float, _Line]]] = field(default_factory=lambda: [[]])
    y_pt: float = 0.0

    def __post_init__(self) -> None:
        self.top_pt = (PAGE_IN[1] - MARGIN_IN) * 72
        self.bottom_pt = MARGIN_IN * 72 + 14
        self.y_pt = self.top_pt

    def add(self, line: _Line, *, keep_with: int = 0) -> None:
        need = line.space_before + max(line.size * 1.35, LINE_PT) + keep_with * LINE_PT
        if self.y_pt - need < self.bottom_pt and self.pages[-1]:
            self.pages.append([])
            self.y_pt = self.top_pt
            line = _Line(**{**line.__dict__, "space_before": 0.0})
        self.y_pt -= line.space_before + max(line.size * 1.35, LINE_PT)
        self.pages[-1].append((self.y_pt, line))


def _chars_per_line(size_pt: float = BODY_PT) -> int:
    return int((PAGE_IN[0] - 2 * MARGIN_IN) * 72 / (size_pt * MONO_ADVANCE))


def _heading(pages: _Pages, text: str, level: int = 2) -> None:
    size = {1: 17.0, 2: 12.5, 3: 10.0}[level]
    pages.add(_Line(text, size=size, weight="bold", family="sans-serif", colour="#1f3b73",
                    space_before=10.0 if level > 1 else 0.0, rule=level == 2), keep_with=7 if level == 2 else 4)


def _paragraph(pages: _Pages, text: str, *, size: float = 8.6, colour: str = "#1d232b") -> None:
    width = int(_chars_per_line(size) * 1.12)  # proportional text runs narrower than monospace
    for i, chunk in enumerate(textwrap.wrap(text, width) or [""]):
        pages.add(_Line(chunk, size=size, family="sans-serif", colour=colour, space_before=3.0 if i == 0 else 0))


def _table_lines(table: Table) -> tuple[list[str], list[list[str]], float]:
    """Header lines, wrapped body rows (each a list of physical lines) and the font size (pt).

    Headers wrap at spaces so that numeric columns are as wide as their numbers; text columns
    wrap at `MAX_TEXT_COLUMN` characters and shrink (down to 8) when the table is too wide;
    a table still too wide is set in a smaller font (down to 5.5 pt).
    """
    n = len(table.columns)
    body = [r for r in table.rows if not r[0].startswith(GROUP)]
    numeric = list(table.numeric) + [False] * (n - len(table.numeric))

    def longest_word(text: str) -> int:
        return max((len(w) for w in text.split()), default=0)

    size = BODY_PT
    room = _chars_per_line(size) - 2 * (n - 1)
    cells = [max([len(r[j]) for r in body if j < len(r)], default=0) for j in range(n)]
    natural = [max(cells[j], longest_word(c), len(c) // 2 + 1) if numeric[j] else max(cells[j], len(c))
               for j, c in enumerate(table.columns)]
    widths = natural if sum(natural) <= room else [
        w if numeric[j] else max(min(w, MAX_TEXT_COLUMN), longest_word(table.columns[j]))
        for j, w in enumerate(natural)]
    while sum(widths) > room:  # shrink the widest text column until the table fits the page
        text_cols = [j for j in range(n) if not numeric[j] and widths[j] > 8]
        if not text_cols:
            break
        j = max(text_cols, key=lambda c: widths[c])
        widths[j] -= 1
    needed = sum(widths) + 2 * (n - 1)
    if needed > _chars_per_line(size):
        size = max(5.5, BODY_PT * _chars_per_line(size) / needed)

    def join(pieces: list[str]) -> str:
        return "  ".join(p.rjust(widths[j]) if numeric[j] else p.ljust(widths[j])
                         for j, p in enumerate(pieces)).rstrip()

    def physical(cells: Sequence[str]) -> list[str]:
        wrapped = [textwrap.wrap(cells[j] if j < len(cells) else "", widths[j], break_long_words=True) or [""]
                   for j in range(n)]
        height = max(len(w) for w in wrapped)
        return [join([w[k] if k < len(w) else "" for w in wrapped]) for k in range(height)]

    header = physical(table.columns)
    rows = [[r[0]] if r[0].startswith(GROUP) else physical(r) for r in table.rows]
    return header, rows, size


#: Tables of at most this many lines are kept on one page with their heading.
KEEP_TOGETHER_LINES = 16


def _table(pages: _Pages, table: Table) -> None:
    if table.flags:  # the mark goes into the cell before the columns are measured
        table = replace(table, rows=tuple((f"{r[0]} {FLAG_MARK}",) + tuple(r[1:]) if table.flag(i) else r
                                          for i, r in enumerate(table.rows)))
    header, rows, size = _table_lines(table)
    n_lines = len(header) + sum(len(r) for r in rows)
    pages.add(_Line(table.title, size=10.0, weight="bold", family="sans-serif", colour="#1f3b73", space_before=10.0),
              keep_with=n_lines if n_lines <= KEEP_TOGETHER_LINES else len(header) + 2)
    header_lines = [_Line(text, size=size, weight="bold", rule=k == len(header) - 1,
                          space_before=2.0 if k == 0 else 0.0) for k, text in enumerate(header)]

    def put_header() -> None:
        for k, line in enumerate(header_lines):
            pages.add(line, keep_with=len(header_lines) - k + 1)

    put_header()
    for index, physical in enumerate(rows):
        if physical and physical[0].startswith(GROUP):
            pages.add(_Line(physical[0][len(GROUP):], size=size, weight="bold", colour="#1f3b73",
                            space_before=3.0), keep_with=1)
            continue
        for text in physical:
            before = len(pages.pages)
            pages.add(_Line(text, size=size))
            if len(pages.pages) != before:  # continued on a new page: repeat the header first
                last = pages.pages[-1].pop()
                pages.y_pt = pages.top_pt
                pages.add(_Line(f"{table.title} (continued)", size=8.0, family="sans-serif", colour="#5b6673"))
                put_header()
                pages.add(last[1])
        if table.flag(index):
            name = table.rows[index][0].removesuffix(f" {FLAG_MARK}")
            for k, chunk in enumerate(textwrap.wrap(f"{FLAG_MARK} {name} {table.flag(index)}",
                                                    _chars_per_line(size) - 4)):
                pages.add(_Line(("  " if k == 0 else "    ") + chunk, size=size, colour=WARN_COLOUR))
    if not table.rows:
        pages.add(_Line("(none)", colour="#5b6673"))
    if table.note:
        _paragraph(pages, table.note, size=7.6, colour="#5b6673")


def _front(pages: _Pages, data: ReportData, figures: Sequence[ReportFigure], left_out: Sequence[LeftOut],
           generated: datetime | None, page_of: dict[str, int]) -> None:
    """Title, warnings, 1 Summary (with the verdict) and the contents with the page of each part."""
    pages.add(_Line(f"{axis_kind(data).upper()} IDENTIFICATION REPORT · DISSERTATION CHAPTER 2", size=8.0,
                    family="sans-serif", colour="#5b6673"))
    for chunk in textwrap.wrap(data.campaign, 60) or [""]:
        pages.add(_Line(chunk, size=17.0, weight="bold", family="sans-serif"))
    _paragraph(pages, f"Result folder {data.folder} · generated {generated_text(generated)} by mill-ident "
                      f"{__version__}", size=8.0, colour="#5b6673")

    warnings = report_warnings(data)
    if warnings:
        pages.add(_Line(f"{FLAG_MARK} Warnings ({len(warnings)})", size=12.5, weight="bold", family="sans-serif",
                        colour=WARN_COLOUR, space_before=10.0, rule=True), keep_with=min(len(warnings), 6))
        for w in warnings:
            _paragraph(pages, f"{w.subject}: {w.text}", colour=WARN_COLOUR)

    _heading(pages, "1 Summary")
    ran = [s.name for s in data.fit.stages.values() if s.ran]
    skipped = [s.name for s in data.fit.stages.values() if not s.ran]
    n_warn = warnings_count(data)
    n_new = sum(not f.numbers for f in figures)
    summary = (f"Identification of the {axis_phrase(data)} from campaign {data.campaign}: {kinds_line(data)}. "
               f"The campaign check raised {n_warn or 'no'} warning{'s' if n_warn != 1 else ''}. "
               f"Stages run: {', '.join(ran) or 'none'}" + (f"; skipped: {', '.join(skipped)}" if skipped else "")
               + f". {len(figures) - n_new} figures of dissertation chapter 2 are reproduced"
               + (f", {len(left_out)} left out" if left_out else "")
               + (f"; {n_new} more go beyond the dissertation." if n_new else "."))
    _paragraph(pages, summary)
    verdict = verdict_sentence(data.adequacy)
    if verdict:
        _paragraph(pages, verdict, size=9.4, colour=VERDICT_COLOURS.get(data.adequacy.verdict, "#1d232b"))
    for label, value in highlights(data):
        pages.add(_Line(f"{label:<28s}{value}", size=8.0))
    for note in data.notes:
        _paragraph(pages, "Note: " + note, colour=WARN_COLOUR)

    numbers = section_numbers()
    _heading(pages, "Contents")
    _paragraph(pages, "The figures one per page in the order of dissertation chapter 2, the model's adequacy, the "
                      "tables; the provenance last, as an appendix.")

    def entry(text: str, key: str, *, bold: bool = False) -> None:
        where = f"page {page_of[key]}" if key in page_of else ""
        width = _chars_per_line() - 10
        pages.add(_Line(f"{text[:width]:<{width}s}{where:>10s}".rstrip(), weight="bold" if bold else "normal",
                        space_before=3.0 if bold else 0.0), keep_with=1 if bold else 0)

    sections = [(FIRST_FIGURE_SECTION + k, section, f"{name} (dissertation section {section})")
                for k, (section, name) in enumerate(SECTIONS.items())]
    sections.append((numbers["adequacy"], ADEQUACY_SECTION, "Model adequacy: does the model hold?"))
    for number, section, name in sections:
        entry(f"{number} {name}", f"section {section}", bold=True)
        for k, fig in enumerate(figures):
            if fig.section == section:
                entry(f"  Figure {k + 1:<3d} {fig.label:<16s} {fig.title}", f"figure {k + 1}")
        for miss in left_out:
            if miss.section == section:
                for i, chunk in enumerate(textwrap.wrap(f"{miss.label} ({miss.title}) left out: {miss.reason}.",
                                                        _chars_per_line() - 4)):
                    pages.add(_Line(("  " if i == 0 else "    ") + chunk, colour=WARN_COLOUR))
    for key, name in (("campaign", "Campaign"), ("stages", "Identification stages"),
                      ("parameters", "Identified parameters"), ("validation", "Validation metrics")):
        entry(f"{numbers[key]} {name}", key, bold=True)
    entry(f"Appendix {numbers['appendix']} Provenance", "appendix", bold=True)


def _adequacy_text(pages: _Pages, data: ReportData) -> None:
    """The adequacy section's text: the verdict, the findings (failed first) and what did not run."""
    _heading(pages, f"{section_numbers()['adequacy']} Model adequacy: does the model hold?")
    verdict = verdict_sentence(data.adequacy)
    if verdict:
        _paragraph(pages, verdict, size=9.4, colour=VERDICT_COLOURS.get(data.adequacy.verdict, "#1d232b"))
    if data.adequacy is not None and data.adequacy.findings:
        pages.add(_Line("Findings of the adequacy tests", size=10.0, weight="bold", family="sans-serif",
                        colour="#1f3b73", space_before=10.0), keep_with=3)
        for finding in data.adequacy.findings:
            colour = {False: VERDICT_COLOURS["inadequate"], True: "#1d232b", None: WARN_COLOUR}[finding.passed]
            _paragraph(pages, finding_paragraph(finding, fmt_number), colour=colour)
        _paragraph(pages, findings_table(data).note, size=7.6, colour="#5b6673")
    for note in adequacy_notes(data, adequacy_content(data).notes):
        _paragraph(pages, note, colour=WARN_COLOUR)


def _tables_text(pages: _Pages, data: ReportData) -> None:
    """The tables: campaign, stages, parameters, validation metrics."""
    numbers = section_numbers()
    _heading(pages, f"{numbers['campaign']} Campaign")
    _table(pages, campaign_table(data))
    _heading(pages, f"{numbers['stages']} Identification stages")
    _table(pages, stages_table(data))
    _heading(pages, f"{numbers['parameters']} Identified parameters")
    _table(pages, parameter_table(data))
    _heading(pages, f"{numbers['validation']} Validation metrics")
    vt = validation_table(data)
    if vt.rows:
        _table(pages, vt)
    else:
        _paragraph(pages, "No validated runs" + ("" if data.validation is not None
                                                 else ": this folder has no validate.json") + ".")
    for table in validation_detail_tables(data):
        _table(pages, table)


def _appendix_text(pages: _Pages, data: ReportData) -> None:
    """Appendix A: the provenance, only the settings that differ from the defaults."""
    _heading(pages, f"Appendix {section_numbers()['appendix']} Provenance")
    for table in provenance_tables(data):
        _table(pages, table)


@dataclass(frozen=True)
class _Page:
    """One page of the PDF: laid-out text (``lines``), a report figure (``figure``, its running
    ``number``) or a page already drawn (``drawn``: the contour section's)."""

    kind: str  # "text" or "figure"
    lines: list = field(default_factory=list)
    figure: ReportFigure | None = None
    number: int = 0
    drawn: Figure | None = None
    starts: tuple[str, ...] = ()  # the contents keys that begin on this page


def _lay_out(data: ReportData, figures: Sequence[ReportFigure], left_out: Sequence[LeftOut],
             generated: datetime | None, page_of: dict[str, int], contour: Sequence[Figure]) -> list[_Page]:
    """Every page in order: front (summary with the verdict, contents), the chapter-2 figures, the
    adequacy text and figures, the tables, the contour pages, the appendix. Consecutive text parts
    flow on the same pages; a figure starts its own."""
    out: list[_Page] = []
    flow: list[_Pages] = []

    def text(write) -> None:
        if not flow:
            flow.append(_Pages())
        write(flow[0])

    def flush() -> None:
        for lines in (flow[0].pages if flow else []):
            if lines:
                out.append(_Page("text", lines=lines))
        flow.clear()

    text(lambda p: _front(p, data, figures, left_out, generated, page_of))
    for section in list(SECTIONS) + [ADEQUACY_SECTION]:
        if section == ADEQUACY_SECTION:
            text(lambda p: _adequacy_text(p, data))
        for number, fig in enumerate(figures, start=1):
            if fig.section == section:
                flush()
                out.append(_Page("figure", figure=fig, number=number))
    text(lambda p: _tables_text(p, data))
    if contour:
        flush()
        out.extend(_Page("figure", drawn=page) for page in contour)
    text(lambda p: _appendix_text(p, data))
    flush()
    return out


def _contents_pages(pages: Sequence[_Page]) -> dict[str, int]:
    """The page (1-based) where each part of the contents begins: ``figure k``, ``section 2.3`` (its
    first figure), ``section adequacy``, ``campaign``, ``stages``, ``parameters``, ``validation``, ``appendix``."""
    numbers = section_numbers()
    headings = {f"{numbers['adequacy']} Model adequacy: does the model hold?": f"section {ADEQUACY_SECTION}",
                **{f"{numbers[k]} {name}": k for k, name in (("campaign", "Campaign"),
                                                              ("stages", "Identification stages"),
                                                              ("parameters", "Identified parameters"),
                                                              ("validation", "Validation metrics"))},
                f"Appendix {numbers['appendix']} Provenance": "appendix"}
    out: dict[str, int] = {}
    for index, page in enumerate(pages, start=1):
        if page.figure is not None:
            out.setdefault(f"figure {page.number}", index)
            out.setdefault(f"section {page.figure.section}", index)
        for _, line in page.lines:
            if line.family == "sans-serif" and line.text in headings:  # a heading, not its contents line
                out.setdefault(headings[line.text], index)
    return out


def laid_out_pages(data: ReportData, figures: Sequence[ReportFigure], left_out: Sequence[LeftOut], *,
                   generated: datetime | None = None, contour: Sequence[Figure] = ()) -> list[_Page]:
    """Every page of the PDF in order, the contents stating the page of each part: laid out twice,
    the second time with the pages the first found (the contents' lines are as many either way)."""
    first = _lay_out(data, figures, left_out, generated, {}, contour)
    return _lay_out(data, figures, left_out, generated, _contents_pages(first), contour)


def text_pages(data: ReportData, figures: Sequence[ReportFigure], left_out: Sequence[LeftOut], *,
               generated: datetime | None = None) -> list[list[tuple[float, _Line]]]:
    """The laid-out text pages of the PDF, in order (each a list of (baseline pt, line))."""
    return [p.lines for p in laid_out_pages(data, figures, left_out, generated=generated) if p.kind == "text"]


def _draw_text_page(lines: list[tuple[float, _Line]], page_number: int, total: int, title: str) -> Figure:
    fig = Figure(figsize=PAGE_IN)
    width_pt, height_pt = PAGE_IN[0] * 72, PAGE_IN[1] * 72
    x0 = MARGIN_IN * 72 / width_pt
    for y_pt, line in lines:
        fig.text(x0, y_pt / height_pt, fonts.renderable(line.text), fontsize=line.size, fontweight=line.weight,
                 family=fonts.families(line.family),
                 color=line.colour, va="baseline", ha="left", parse_math=False)
        if line.rule:
            y = (y_pt - 3.0) / height_pt
            fig.add_artist(Line2D([x0, 1 - x0], [y, y], color="#b9c2cc", linewidth=0.6))
    footer = f"{title} · page {page_number} of {total}"
    fig.text(0.5, (MARGIN_IN * 72 - 6) / height_pt, fonts.renderable(footer), fontsize=7, color="#5b6673",
             ha="center", family=fonts.families(),
             parse_math=False)
    return fig


def _caption_figure(fig: ReportFigure, number: int, page_number: int, total: int, title: str) -> Figure:
    """The figure with its caption below, as in the HTML figcaption (mutates the figure: PDF only).

    The caption goes in ``supxlabel`` so that the constrained layout makes room for it; the
    top edge stays free for figures whose legend sits above the axes.
    """
    f = fig.figure
    text = f"Figure {number} ({fig.reference}): {fig.title}. {fig.caption}"
    caption = "\n".join(textwrap.wrap(text, 140)) + f"\n\n{title} · page {page_number} of {total}"
    f.supxlabel(fonts.renderable(caption).replace("$", r"\$"), fontsize=8.2, x=0.01, ha="left", color="#1d232b",
                family=fonts.families())
    return f


@dataclass(frozen=True)
class PdfLayout:
    """How many pages of each part the PDF has, and the page of its first figure (0: none)."""

    text_pages: int
    figure_pages: int
    first_figure_page: int = 0
    #: each page's kind in order: "text" or "figure" (a contour page counts as a figure page)
    kinds: tuple[str, ...] = ()

    @property
    def total(self) -> int:
        return self.text_pages + self.figure_pages


def write_pdf(path: "str | Path | BinaryIO", data: ReportData, figures: Sequence[ReportFigure],
              left_out: Sequence[LeftOut], *, generated: datetime | None = None) -> PdfLayout:
    """Write the PDF to ``path`` or a binary file object (not atomically: `write_report` writes it to
    memory and commits it). Returns its layout."""
    contour_pages = contour_pdf_pages(data.contour, page_size_in=PAGE_IN)
    pages = laid_out_pages(data, figures, left_out, generated=generated, contour=contour_pages)
    total = len(pages)
    when = generated or datetime.now(timezone.utc)
    title = f"mill-ident report: {data.campaign}"
    metadata = {"Title": title, "Creator": f"mill-ident {__version__}",
                "Subject": f"{axis_kind(data).lower()} identification",
                "CreationDate": when if when.tzinfo else when.replace(tzinfo=timezone.utc), "ModDate": None}
    with matplotlib.rc_context({"pdf.fonttype": 42, **fonts.rc()}):
        with PdfPages(path, metadata=metadata) as pdf:
            for index, page in enumerate(pages, start=1):
                if page.kind == "text":
                    pdf.savefig(_draw_text_page(page.lines, index, total, title))
                elif page.figure is not None:
                    pdf.savefig(_caption_figure(page.figure, page.number, index, total, title))
                else:
                    pdf.savefig(page.drawn)
    kinds = tuple(p.kind for p in pages)
    first = next((i for i, p in enumerate(pages, start=1) if p.figure is not None), 0)
    return PdfLayout(kinds.count("text"), kinds.count("figure"), first, kinds)
