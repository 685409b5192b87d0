"""The contour section of the report (dissertation ch. 3), shown when the result folder has a contour.json.

`load_contour(folder)` reads contour.json (strictly, `schema.contour.read_contour`) and
contour.h5; `contour_table` lays out the 3.4.1 indices beside the dissertation's numbers;
`contour_figures` draws one contour-error figure per path/feed/case (like figs. 33-34, 36-40,
`contour.figures.plot_contour_error`); `contour_html` is the HTML section and
`contour_pdf_pages` the PDF pages. The hooks in `load`, `html` and `pdf` call these only when
`ReportData.contour` is set, so a folder without contour.json gives the report it always gave.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import jinja2
import numpy as np
from matplotlib.figure import Figure

from ..schema import names
from ..schema.contour import ContourDocument, read_contour, read_contour_signals

#: Section heading in HTML and PDF.
SECTION_TITLE = "Contour lab: PID vs DSMCC (dissertation chapter 3)"
HEADERS = ("path", "feed mm/s", "case", "controller", "|ε|max µm", "|ε|mean µm", "ε std µm",
           "dissertation |ε|max", "|ε|mean", "ε std", "saturated")


@dataclass(frozen=True, eq=False)
class ContourReport:
    """A folder's contour result: the document and its signals (case id -> datasets)."""

    document: ContourDocument
    signals: Mapping[str, Mapping[str, np.ndarray]]


def load_contour(folder: str | Path) -> ContourReport | None:
    """The contour result of ``folder``, None when it has no contour.json; ParamsError / StageError
    naming the file when contour.json or contour.h5 is unusable."""
    root = Path(folder)
    if not (root / names.CONTOUR_FILE).is_file():
        return None
    return ContourReport(read_contour(root), read_contour_signals(root))


def _fmt(value) -> str:
    return "–" if value is None else f"{value:.2f}"


def contour_table(report: ContourReport) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    """(headers, rows) of the 3.4.1 indices per run, with the dissertation's numbers where it gives them."""
    rows = []
    for c in report.document.cases:
        d = c.dissertation or {}
        m = c.contour_error_um
        rows.append((c.path, f"{c.feed_mm_s:.2f}", c.case, c.controller, _fmt(m["max"]), _fmt(m["mean"]),
                     _fmt(m["std"]), _fmt(d.get("max")), _fmt(d.get("mean")), _fmt(d.get("std")),
                     str(c.saturated_samples)))
    return HEADERS, rows


def contour_figures(report: ContourReport) -> list[tuple[str, Figure]]:
    """(title, figure) of the contour error against time, one per path/feed/case, in run order."""
    from ..contour.figures import plot_contour_error

    groups: dict[str, dict[str, Mapping[str, np.ndarray]]] = {}
    titles: dict[str, str] = {}
    for c in report.document.cases:
        key = c.id.rsplit("-", 1)[0]
        if c.id in report.signals:
            groups.setdefault(key, {})[c.controller] = report.signals[c.id]
            titles[key] = f"{c.path}, {c.feed_mm_s:.2f} mm/s, {c.case}: contour error"
    return [(titles[k], plot_contour_error(runs, title=titles[k])) for k, runs in groups.items()]


_TEMPLATE = """
<section id="contour">
  <h2>{{ title }}</h2>
  <p>Two-axis contouring simulated on the axes' models (X: {{ kx }} mm/(s² V), Y: {{ ky }} mm/(s² V)),
  decoupled PID and DSMCC with the dissertation's parameters; contour error exact (eq. 9), indices of 3.4.1.
  Seed {{ seed }}{% if suite %}, suite {{ suite }}{% endif %}. See <code>contour.json</code>, <code>contour.h5</code>.</p>
  <table>
    <thead><tr>{% for h in headers %}<th>{{ h }}</th>{% endfor %}</tr></thead>
    <tbody>{% for row in rows %}<tr>{% for cell in row %}<td>{{ cell }}</td>{% endfor %}</tr>{% endfor %}</tbody>
  </table>
  {% for fig in figures %}
  <figure><img src="{{ fig.uri }}" alt="{{ fig.title }}"><figcaption>{{ fig.title }}</figcaption></figure>
  {% endfor %}
</section>
"""


def contour_html(report: ContourReport) -> str:
    """The contour section as HTML (jinja2, autoescaped; figures as PNG data URIs)."""
    from .plots import figure_png, png_data_uri

    headers, rows = contour_table(report)
    figures = [{"title": t, "uri": png_data_uri(figure_png(f))} for t, f in contour_figures(report)]
    doc = report.document
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    return env.from_string(_TEMPLATE).render(
        title=SECTION_TITLE, headers=headers, rows=rows, figures=figures, seed=doc.provenance["seed"],
        suite=doc.provenance["suite"], kx=f"{doc.axes['X']['K_mm_s2_V']:g}", ky=f"{doc.axes['Y']['K_mm_s2_V']:g}")


def add_contour_section(page: str, report: ContourReport | None) -> str:
    """``page`` (the report's HTML) with the contour section before its provenance section (or its end)."""
    if report is None:
        return page
    section = contour_html(report)
    for anchor in ('<section id="provenance">', "<footer>", "</body>"):
        if anchor in page:
            return page.replace(anchor, section + anchor, 1)
    return page + section


def contour_pdf_pages(report: ContourReport | None, *, page_size_in: tuple[float, float] = (8.27, 11.69)) -> list[Figure]:
    """The PDF pages of the contour section: the table on one page, then one page per figure."""
    if report is None:
        return []
    headers, rows = contour_table(report)
    page = Figure(figsize=page_size_in)
    page.text(0.06, 0.95, SECTION_TITLE, fontsize=12.5, fontweight="bold", color="#1f3b73", va="top")
    widths = (8, 7, 8, 7, 7, 7, 7, 7, 7, 7, 4)
    short = ("path", "feed", "case", "ctrl", "max", "mean", "std", "d.max", "d.mean", "d.std", "sat")
    lines = [" ".join(h.ljust(w) for h, w in zip(short, widths))]
    lines += [" ".join(str(c).ljust(w) for c, w in zip(r, widths)) for r in rows]
    note = ("Contour error in µm (exact, eq. 9; 3.4.1 indices); d.* the dissertation's numbers (Tables 5-6, "
            "3.4.4), – where it gives none.")
    page.text(0.06, 0.91, "\n".join(textwrap.wrap(note, 100)), fontsize=8, va="top")
    page.text(0.06, 0.87, "\n".join(lines), fontsize=7.2, family="monospace", va="top")
    pages = [page]
    for title, fig in contour_figures(report):
        pages.append(fig)
    return pages
