"""The identification report of one result folder: a self-contained HTML page and a PDF.

`write_report(folder)` reads the folder's fit and validation documents through
`mill_ident.schema` (`load`), draws every chapter-2 figure they support (`figures` decides
what and from which artifacts, `plots` draws), lays out the tables (`tables`) and writes
``report.html`` (`html`) and ``report.pdf`` (`pdf`) atomically: on any error (a missing
artifact of a stage that ran, a malformed file) neither file is written.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from ..atomic import atomic_path
from ..schema import names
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


def write_report(folder: str | Path, *, html_path: str | Path | None = None, pdf_path: str | Path | None = None,
                 generated: datetime | None = None) -> ReportResult:
    """Write the report of the result folder ``folder`` (default ``folder/report.html`` and ``.pdf``).

    Raises `StageError` / `ParamsError` naming the file (and dataset) when the folder cannot
    make a complete report; then nothing is written.
    """
    root = Path(folder)
    data = load_report_data(root)
    figures, left_out = build_figures(data)
    pngs = [figure_png(f.figure) for f in figures]
    html = render_html(data, figures, left_out, generated=generated, pngs=pngs)
    html_target = Path(html_path) if html_path is not None else root / names.REPORT_HTML_FILE
    pdf_target = Path(pdf_path) if pdf_path is not None else root / names.REPORT_PDF_FILE
    with atomic_path(pdf_target) as tmp_pdf:
        layout = write_pdf(tmp_pdf, data, figures, left_out, generated=generated)
        os.chmod(tmp_pdf, REPORT_FILE_MODE)
        with atomic_path(html_target) as tmp_html:
            tmp_html.write_text(html, encoding="utf-8")
            os.chmod(tmp_html, REPORT_FILE_MODE)
    return ReportResult(html_target, pdf_target, tuple(f.label for f in figures),
                        tuple(f"{m.label}: {m.reason}" for m in left_out), layout)
