"""The ripple, rigid and static stages as a codebase (issue 27): their settings build without
numba, their modules import one another one way only, their functions stay short, and a bad
setting is refused by one idiom (`InvalidSetting`, naming the class and the field)."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mill_ident.identify._settings import InvalidSetting
from mill_ident.identify.rigid_settings import RigidSettings
from mill_ident.identify.ripple_settings import RippleSettings
from mill_ident.identify.static_settings import StaticSettings

ROOT = Path(__file__).resolve().parents[1]
IDENTIFY = ROOT / "mill_ident" / "identify"
SETTINGS_MODULES = ("ripple_settings", "rigid_settings", "static_settings")
#: The modules of the three stages (issue 27's part of identify/): the stage, its steps, its settings.
STAGE_MODULES = ("ripple", "ripple_grid", "ripple_lsq", "ripple_spectrum", "ripple_settings", "rigid",
                 "rigid_settings", "static", "static_settings", "_filters", "_steady", "_spectrum", "accuracy",
                 "intervals")
MAX_FUNCTION_LINES = 80


def test_the_stage_settings_build_without_numba_scipy_or_the_stages():
    code = (
        "import json, sys\n"
        + "".join(f"import mill_ident.identify.{m}\n" for m in SETTINGS_MODULES)
        + "from mill_ident.identify.ripple_settings import RippleSettings\n"
        "from mill_ident.identify.rigid_settings import RigidSettings\n"
        "from mill_ident.identify.static_settings import StaticSettings\n"
        "RippleSettings(max_order=6); RigidSettings(estimator='ls'); StaticSettings(map='auto')\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'scipy', 'mill_ident'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    loaded = json.loads(out.stdout)
    assert [m for m in loaded if m.split(".")[0] in ("numba", "scipy")] == []
    stages = {f"mill_ident.identify.{m}" for m in ("ripple", "ripple_grid", "ripple_lsq", "ripple_spectrum",
                                                    "rigid", "static", "dynamic", "pipeline")}
    assert stages.isdisjoint(loaded)
    assert {f"mill_ident.identify.{m}" for m in SETTINGS_MODULES} <= set(loaded)


def _imported_identify_modules(path: Path) -> set[str]:
    """The identify/ modules ``path`` imports anywhere: top level, in functions, under TYPE_CHECKING."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)  # from . import _spectrum
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mill_ident.identify."):
            out.add(node.module.split(".")[2])
    return {m for m in out if (IDENTIFY / f"{m}.py").exists()}


def test_the_stage_modules_import_one_another_one_way():
    graph = {m: _imported_identify_modules(IDENTIFY / f"{m}.py") & set(STAGE_MODULES) for m in STAGE_MODULES}

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        return any(n == goal or (n not in seen and reaches(n, goal, seen | {n})) for n in graph[start])

    assert [m for m in STAGE_MODULES if reaches(m, m, set())] == []
    # the ripple stage's steps sit below it, its settings below them
    for step in ("ripple_grid", "ripple_lsq", "ripple_spectrum"):
        assert "ripple_settings" in graph[step] and "ripple" not in graph[step]
    for settings in SETTINGS_MODULES:
        assert graph[settings] <= {"_settings", "_steady", "_spectrum", "pso"}


def _code_lines(node: ast.FunctionDef, lines: list[str]) -> int:
    """Lines of code of a function: its docstring, blank and comment-only lines excluded."""
    doc: set[int] = set()
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        doc = set(range(first.lineno, first.end_lineno + 1))
    return sum(1 for i in range(node.lineno, node.end_lineno + 1)
               if i not in doc and lines[i - 1].strip() and not lines[i - 1].strip().startswith("#"))


def test_no_function_of_the_stages_is_longer_than_80_lines():
    long = []
    for module in STAGE_MODULES:
        path = IDENTIFY / f"{module}.py"
        source = path.read_text()
        lines = source.splitlines()
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _code_lines(node, lines)
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{module}.py:{node.lineno} {node.name}: {n} lines")
    assert long == []


def test_the_line_count_counts_code_only():
    source = 'def f():\n    """Doc\n    string."""\n    # a comment\n\n    x = 1\n    return x\n'
    assert _code_lines(ast.parse(source).body[0], source.splitlines()) == 3


@pytest.mark.parametrize("make, message", [
    (lambda: RippleSettings(noise_band_bins=4.0), "RippleSettings: noise_band_bins must exceed 4.5, got 4.0"),
    (lambda: RippleSettings(max_order=0), "RippleSettings: max_order must be >= 1, got 0"),
    (lambda: RippleSettings(steady={"skip_s": 1.0}), "RippleSettings: steady must be a SteadySettings, got dict"),
    (lambda: RigidSettings(estimator="gls"), "RigidSettings: estimator must be one of 'ls', 'iv', got 'gls'"),
    (lambda: RigidSettings(zoh_alignment=1), "RigidSettings: zoh_alignment must be true or false, got 1"),
    (lambda: StaticSettings(map="auto", criterion="hqic"),
     "StaticSettings: criterion must be one of 'bic', 'aic', got 'hqic'"),
    (lambda: StaticSettings(swarm=None), "StaticSettings: swarm must be a SwarmSettings, got NoneType"),
])
def test_a_bad_setting_names_the_class_and_the_field(make, message):
    with pytest.raises(InvalidSetting) as caught:
        make()
    assert str(caught.value) == message


@pytest.mark.parametrize("stage", ["ripple", "rigid", "static"])
def test_a_stage_refuses_settings_of_another_type_by_name(stage):
    from mill_ident.identify.rigid import fit_rigid
    from mill_ident.identify.ripple import fit_ripple
    from mill_ident.identify.static import fit_static
    wrong = RigidSettings() if stage != "rigid" else StaticSettings()
    call = {"ripple": lambda: fit_ripple([], settings=wrong), "rigid": lambda: fit_rigid([], settings=wrong),
            "static": lambda: fit_static([], settings=wrong, rng=0)}[stage]
    expected = {"ripple": "RippleSettings", "rigid": "RigidSettings", "static": "StaticSettings"}[stage]
    with pytest.raises(InvalidSetting) as caught:
        call()
    assert str(caught.value) == (f"fit_{stage}: settings must be a {expected}, got "
                                 f"{type(wrong).__name__}")
