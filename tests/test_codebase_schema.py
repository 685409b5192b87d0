"""The report, the CLI and batch read a fit through the schema's typed fields (params.json
``results``, `mill_ident.schema.results`), never the stages' ``diagnostics`` (issue 27)."""

from __future__ import annotations

import ast
from pathlib import Path

from mill_ident.schema.fit import FitDocument

PACKAGE = Path(__file__).resolve().parents[1] / "mill_ident"
#: The packages that show a fit and may not read its diagnostics back.
READERS = ("report", "cli", "batch")


def diagnostics_reads(source: str) -> list[str]:
    """Every read of a diagnostics dict in ``source``: an attribute ``.diagnostics`` or
    ``.diagnostic``, a call ``diagnostic(...)``, or the key "diagnostics", as "line: what", in line order."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr in ("diagnostics", "diagnostic"):
            found.append(f"{node.lineno}: .{node.attr}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "diagnostic":
            found.append(f"{node.lineno}: diagnostic(...)")
        elif isinstance(node, ast.Constant) and node.value == "diagnostics":
            found.append(f"{node.lineno}: 'diagnostics'")
    return sorted(found, key=lambda text: int(text.split(":")[0]))


def test_the_scan_finds_each_way_of_reading_diagnostics():
    source = ('a = fit.diagnostics["dynamic"]\nb = doc.diagnostic("ripple", "runs")\n'
              'c = diagnostic("rigid")\nd = raw["diagnostics"]\ne = fit.results.dynamic.joint_cost\n')
    assert diagnostics_reads(source) == ["1: .diagnostics", "2: .diagnostic", "3: diagnostic(...)",
                                         "4: 'diagnostics'"]


def test_report_cli_and_batch_never_read_diagnostics():
    files = sorted(f for package in READERS for f in (PACKAGE / package).rglob("*.py"))
    assert len(files) > 20  # the three packages are there
    reads = {str(f.relative_to(PACKAGE)): found for f in files
             if (found := diagnostics_reads(f.read_text(encoding="utf-8")))}
    assert reads == {}


def test_the_fit_document_has_no_generic_diagnostics_reader():
    assert not hasattr(FitDocument, "diagnostic")
