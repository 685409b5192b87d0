"""The identification report of one result folder: a self-contained HTML page and a PDF.

`write_report(folder)` reads the folder's fit and validation documents through
`mill_ident.schema` (`load`), draws every chapter-2 figure they support (`figures` decides
what and from which artifacts, `plots` draws), lays out the tables (`tables`) and writes
``report.html`` (`html`) and ``report.pdf`` (`pdf`) as one transaction (`mill_ident.atomic`):
on any error (a missing artifact of a stage that ran, a malformed file, an interruption, a full
disk) neither file is written. Names are shown through `mill_ident.display` and `fonts`.

Both files put first what a reader looks at first (`html.section_numbers`): the summary with the
verdict of the adequacy tests, the figures, the adequacy section (`adequacy`: findings, residual
correlations, the measured frequency response), then the tables; the provenance last, as an
appendix with only the settings that differ from the defaults (the whole record stays in
params.json and validate.json).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import matplotlib

from ..atomic import OutputError, ResultTransaction, check_output_folder, pause_point, recover_folder
from ..display import shorten
from ..schema import names
from . import fonts
from .figures import SPECS, LeftOut, ReportFigure, build_figures
from .html import render_html
from .load import ReportData, load_report_data
from .pdf import PdfLayout, write_pdf
from .plots import figure_png

__all__ = ["write_report", "ReportResult", "load_report_data", "build_figures", "render_html", "write_pdf",
           "ReportData", "ReportFigure", "LeftOut", "PdfLayout", "SPECS"]

#: A report is meant to be handed on: readable by others (atomic_path's temp files are 0600).
REPORT_FILE_MODE = 0o644


@dataclass(frozen=True)
class ReportResult:
    """What `write_report` wrote: paths, the figures drawn and left out, the PDF's page layout."""

    html_path: Path
    pdf_path: Path
    figures: tuple[str, ...]  # dissertation labels of the figures drawn, in order ("Figs. 13–15", ...)
    left_out: tuple[str, ...]  # "<label>: <reason>" of the figures left out
    pdf: PdfLayout
    warnings: tuple[str, ...] = ()  # printed as "warning: ..." by the CLI (a validation of other parameters)


def report_targets(folder: str | Path, html_path: str | Path | None = None,
                   pdf_path: str | Path | None = None) -> tuple[Path, Path]:
    """The HTML and PDF paths of the report of ``folder`` (default ``folder/report.html`` and ``.pdf``),
    checked before any work: `OutputError` naming the path when one names an input of the report
    (params.json, fit.h5, validate.json, validate.h5, batch.json of the folder, or the folder),
    when both name the same file, or when its folder cannot be written."""
    root = Path(folder)
    html_target = Path(html_path) if html_path is not None else root / names.REPORT_HTML_FILE
    pdf_target = Path(pdf_path) if pdf_path is not None else root / names.REPORT_PDF_FILE
    inputs = {(root / n).resolve(): n for n in INPUT_FILES}
    resolved = {"--html": html_target.resolve(), "--pdf": pdf_target.resolve()}
    if resolved["--html"] == resolved["--pdf"]:
        raise OutputError(f"{html_target}: --html and --pdf name the same file; give two different paths")
    for option, target in (("--html", html_target), ("--pdf", pdf_target)):
        where = resolved[option]
        if where in inputs:
            raise OutputError(f"{target}: {option} names the report's input {inputs[where]}; "
                              f"choose another file")
        if where == root.resolve() or where.is_dir():
            raise OutputError(f"{target}: {option} names a folder, not a file")
        check_output_folder(target.parent, option)
    return html_target, pdf_target


#: Files of a result folder the report reads (or that batch keeps there): never a report path.
INPUT_FILES = (names.PARAMS_FILE, names.FIT_ARTIFACTS_FILE, names.VALIDATE_FILE, names.VALIDATE_ARTIFACTS_FILE,
               names.BATCH_STAMP_FILE)


def write_report(folder: str | Path, *, html_path: str | Path | None = None, pdf_path: str | Path | None = None,
                 generated: datetime | None = None) -> ReportResult:
    """Write the report of the result folder ``folder`` (default ``folder/report.html`` and ``.pdf``).

    Raises `StageError` / `ParamsError` naming the file (and dataset) when the folder cannot
    make a complete report, `OutputError` when a target is unusable (`report_targets`); then
    nothing is written. Both files are made in memory and swapped in by one
    `ResultTransaction`: an interruption leaves the old pair (or none) or the new pair.
    """
    root = Path(folder)
    html_target = Path(html_path) if html_path is not None else root / names.REPORT_HTML_FILE
    pdf_target = Path(pdf_path) if pdf_path is not None else root / names.REPORT_PDF_FILE
    for place in dict.fromkeys((root, html_target.parent, pdf_target.parent)):
        recover_folder(place)
    html_target, pdf_target = report_targets(root, html_path, pdf_path)
    data = load_report_data(root)
    with matplotlib.rc_context(fonts.rc()):
        figures, left_out = build_figures(data)
        for f in figures:
            make_renderable(f.figure)
        pngs = [figure_png(f.figure) for f in figures]
        html = render_html(data, figures, left_out, generated=generated, pngs=pngs)
        pdf = io.BytesIO()
        layout = write_pdf(pdf, data, figures, left_out, generated=generated)
    pause_point("report-rendered")
    with ResultTransaction() as txn:
        txn.write_bytes(pdf_target, pdf.getvalue(), mode=REPORT_FILE_MODE)
        txn.write_bytes(html_target, html.encode("utf-8"), mode=REPORT_FILE_MODE)
    return ReportResult(html_target, pdf_target, tuple(f.label for f in figures),
                        tuple(f"{m.label}: {m.reason}" for m in left_out), layout, data.warnings)


#: Longest text of one figure artist (a title, a legend entry); longer ones are cut.
MAX_FIGURE_TEXT = 2000


def make_renderable(figure) -> None:
    """Every text of ``figure`` drawable without a missing glyph or a bidi override (`fonts.renderable`),
    in the fallback fonts (matplotlib falls back along an explicit list of families only)."""
    from matplotlib.text import Text

    for text in figure.findobj(Text):
        value = text.get_text()
        if value and not value.isascii() or len(value) > MAX_FIGURE_TEXT:
            text.set_text(fonts.renderable(shorten(value, MAX_FIGURE_TEXT)))
            mono = "monospace" in [f.lower() for f in text.get_fontfamily()]
            text.set_fontfamily(fonts.families("monospace" if mono else "sans-serif"))
