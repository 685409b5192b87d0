"""`mill-ident report DIR`: the identification and validation of one result folder as HTML and PDF."""

from __future__ import annotations

from pathlib import Path

import click

from ._common import handle_errors, neutral


@click.command("report")
@click.argument("folder", type=click.Path(path_type=Path, file_okay=False))
@click.option("--html", "html_path", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Where to write the HTML page [default: FOLDER/report.html].")
@click.option("--pdf", "pdf_path", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Where to write the PDF [default: FOLDER/report.pdf].")
@handle_errors
def command(folder: Path, html_path: Path | None, pdf_path: Path | None) -> None:
    """Write the report of FOLDER (params.json, validate.json, fit.h5, validate.h5 from
    `mill-ident fit` and `mill-ident validate`): one self-contained HTML page and a PDF
    with every figure of dissertation chapter 2 the folder supports.

    Both files are written as one transaction. --html and --pdf may not name the same file nor
    an input of the report (params.json, fit.h5, validate.json, validate.h5); a validate.json
    that replayed other parameters than FOLDER/params.json is shown with a warning."""
    from ..report import report_targets, write_report  # matplotlib and jinja2 only when this command runs

    report_targets(folder, html_path, pdf_path)  # before the work: collisions, writability
    result = write_report(folder, html_path=html_path, pdf_path=pdf_path)
    click.echo(f"wrote {result.html_path} and {result.pdf_path} ({len(result.figures)} figures, "
               f"{result.pdf.total} PDF pages)")
    for line in result.left_out:
        click.echo(neutral(f"left out {line}"))
    for line in result.warnings:
        click.echo(f"warning: {line}", err=True)
