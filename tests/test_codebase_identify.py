"""The identify/ house (issue 27): one stage signature, typed results as the contract, short functions.

Tests of the codebase itself, by `inspect` and `ast`: they read the source, run no fit.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

from mill_ident.identify.dynamic import fit_dynamic
from mill_ident.identify.dynamic_settings import DynamicSettings
from mill_ident.identify.known import NO_KNOWN
from mill_ident.identify.result import StageBase
from mill_ident.identify.rigid import fit_rigid
from mill_ident.identify.rigid_settings import RigidSettings
from mill_ident.identify.ripple import fit_ripple
from mill_ident.identify.ripple_settings import RippleSettings
from mill_ident.identify.static import fit_static
from mill_ident.identify.static_settings import StaticSettings

PACKAGE = Path(__file__).resolve().parents[1] / "mill_ident"

STAGES = {"ripple": (fit_ripple, RippleSettings), "rigid": (fit_rigid, RigidSettings),
          "static": (fit_static, StaticSettings), "dynamic": (fit_dynamic, DynamicSettings)}

#: fit_<stage>(runs, base, *, settings, known, rng, progress): names and kinds, in order.
SIGNATURE = (("runs", inspect.Parameter.POSITIONAL_OR_KEYWORD), ("base", inspect.Parameter.POSITIONAL_OR_KEYWORD),
             ("settings", inspect.Parameter.KEYWORD_ONLY), ("known", inspect.Parameter.KEYWORD_ONLY),
             ("rng", inspect.Parameter.KEYWORD_ONLY), ("progress", inspect.Parameter.KEYWORD_ONLY))


@pytest.mark.parametrize("stage", list(STAGES))
def test_every_stage_has_the_one_signature(stage):
    function, settings_class = STAGES[stage]
    parameters = inspect.signature(function).parameters
    assert [(p.name, p.kind) for p in parameters.values()] == list(SIGNATURE), stage
    assert parameters["runs"].default is inspect.Parameter.empty
    assert parameters["base"].default == StageBase()
    assert type(parameters["settings"].default) is settings_class
    assert parameters["settings"].default == settings_class()
    assert parameters["known"].default is NO_KNOWN
    assert parameters["rng"].default is None and parameters["progress"].default is None


# --- no module outside a stage reads a stage's diagnostics dict ---------------------------------------

#: The modules that build a stage's diagnostics (the stages themselves; known.py's `mark_fixed`
#: writes the dynamic stage's "known" block) and schema/, which writes and reads the dump.
DIAGNOSTICS_OWNERS = {"identify/ripple.py", "identify/rigid.py", "identify/static.py", "identify/dynamic.py",
                      "identify/presliding.py", "identify/known.py"}
DIAGNOSTICS_DUMP = "schema/"

#: Reads allowed outside the stages: none (file -> count).
DIAGNOSTICS_READS_ALLOWED: dict[str, int] = {}


def _diagnostics_reads(tree: ast.AST) -> list[int]:
    """Line numbers where ``<x>.diagnostics`` is read: subscripted, ``.get(...)``, passed to a
    function, or unpacked into a dict (``{**x.diagnostics}``)."""
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    lines = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr == "diagnostics" and isinstance(node.ctx, ast.Load)):
            continue
        parent = parents.get(node)
        subscripted = isinstance(parent, ast.Subscript) and parent.value is node
        get = isinstance(parent, ast.Attribute) and parent.attr == "get"
        passed = (isinstance(parent, ast.Call) and node in parent.args) or isinstance(parent, ast.keyword)
        unpacked = isinstance(parent, ast.Dict) and any(k is None and v is node
                                                        for k, v in zip(parent.keys, parent.values))
        if subscripted or get or passed or unpacked:
            lines.append(node.lineno)
    return sorted(lines)


def _modules() -> dict[str, ast.AST]:
    return {path.relative_to(PACKAGE).as_posix(): ast.parse(path.read_text(encoding="utf-8"))
            for path in sorted(PACKAGE.rglob("*.py"))}


def test_the_scan_finds_every_kind_of_diagnostics_read():
    source = ("a = r.diagnostics['x']\nb = r.diagnostics.get('x')\nc = f(r.diagnostics)\nd = {**r.diagnostics}\n"
              "e = f(key=r.diagnostics)\nr.diagnostics\ng = r.diagnostics_note['x']\n")
    assert _diagnostics_reads(ast.parse(source)) == [1, 2, 3, 4, 5]


def test_no_module_outside_a_stage_reads_a_stage_diagnostics():
    found: dict[str, list[int]] = {}
    for name, tree in _modules().items():
        if name in DIAGNOSTICS_OWNERS or name.startswith(DIAGNOSTICS_DUMP):
            continue
        lines = _diagnostics_reads(tree)
        if len(lines) > DIAGNOSTICS_READS_ALLOWED.get(name, 0):
            found[name] = lines
    assert not found, "diagnostics read outside the stages (use a typed field): " + "; ".join(
        f"mill_ident/{name}:{','.join(map(str, lines))}" for name, lines in found.items())


# --- no function in identify/ longer than 80 lines of code ----------------------------------------------

MAX_LINES = 80
#: Functions over MAX_LINES allowed to stay so: none.
LONG_BEING_SPLIT: set[tuple[str, str]] = set()


def lines_of_code(node: ast.FunctionDef | ast.AsyncFunctionDef, source_lines: list[str]) -> int:
    """Lines of ``node`` that hold code: its docstring, blank lines and comment-only lines not counted."""
    body = node.body
    docstring = set()
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        docstring = set(range(body[0].lineno, body[0].end_lineno + 1))
    return sum(1 for i in range(node.lineno, node.end_lineno + 1)
               if i not in docstring and source_lines[i - 1].strip() and not source_lines[i - 1].strip().startswith("#"))


def _is_numba_kernel(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Decorated with numba's ``njit``/``jit`` (called or not, bare or ``numba.``-qualified)."""
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in ("njit", "jit", "vectorize", "guvectorize"):
            return True
    return False


def test_the_line_counter_skips_docstrings_comments_and_blank_lines():
    source = 'def f():\n    """Doc\n    string."""\n    # a comment\n\n    x = 1\n    return x\n'
    (node,) = ast.parse(source).body
    assert lines_of_code(node, source.splitlines()) == 3


def test_no_function_in_identify_is_longer_than_80_lines_of_code():
    long = []
    for path in sorted((PACKAGE / "identify").rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        lines = source.splitlines()
        name = path.relative_to(PACKAGE).as_posix()
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not _is_numba_kernel(node):
                n = lines_of_code(node, lines)
                if n > MAX_LINES and (name, node.name) not in LONG_BEING_SPLIT:
                    long.append(f"mill_ident/{name}:{node.lineno} {node.name} ({n} lines)")
    assert not long, "functions over 80 lines of code: " + "; ".join(long)
