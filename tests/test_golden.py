"""Golden outputs: the shipped campaign's params.json and validate.json must not drift.

tests/golden/thesis-x holds the documents of ``mill-ident fit datasets/thesis-x --seed 0`` and
``mill-ident validate``; a fresh run is compared with them field by field. The comparison walks
both JSON trees, so it follows the schema as it grows: a key that appears or disappears is a
difference too. Rewrite the golden files only on purpose, with ``python3 tests/golden/regenerate.py``.

reports/thesis-x, the rendered example report, must be current: its documents equal the golden
ones under the same comparison, and its HTML names this tool version.
"""

from __future__ import annotations

import json
import math
import re
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

import pytest

import mill_ident
from conftest import SHIPPED_OUTPUTS_GROUP

pytestmark = pytest.mark.xdist_group(SHIPPED_OUTPUTS_GROUP)

REPO = Path(__file__).resolve().parents[1]
GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
GOLDEN = GOLDEN_DIR / "thesis-x"
REPORT = REPO / "reports" / "thesis-x"
DOCUMENTS = ("params.json", "validate.json")

#: Key paths (dotted, list items by index, fnmatch patterns) left out of the comparison: what
#: changes from run to run or machine to machine, not results.
EXCLUDED = (
    "provenance.runtime", "provenance.runtime.*",          # wall times, threads, the machine (versions, BLAS, SIMD)
    "*wall_time*", "*stage_seconds*", "*elapsed*",
    "provenance.tool_version", "provenance.version",        # the tool's version (checked apart for reports/)
    "provenance.campaign_root", "*path", "*_dir", "*folder",  # where the files were
    "provenance.params_sha256",                             # hash of a params.json that holds runtimes
    "*generated*", "*timestamp*", "*created*",
)

#: (pattern, "rel" | "abs", tolerance), first match wins; every other number: DEFAULT.
TOLERANCES = (
    ("*fit*percent*", "abs", 1e-6),                         # fit percentages
    ("uncertainty.*", "rel", 1e-6), ("*.uncertainty.*", "rel", 1e-6),
    ("intervals.*", "rel", 1e-6), ("*.intervals.*", "rel", 1e-6),
    ("motor.*", "rel", 1e-9), ("ripple.*", "rel", 1e-9), ("friction.*", "rel", 1e-9),  # the parameters
    ("provenance.params.*", "rel", 1e-9),                   # validate.json's copy of them
    ("diagnostics.*", "rel", 1e-6), ("*.diagnostics.*", "rel", 1e-6),
)
DEFAULT = ("rel", 1e-6)
#: Below this magnitude a relative tolerance is read as absolute (numbers that are zero up to rounding).
ABS_FLOOR = 1e-12


def is_excluded(path: str) -> bool:
    """True when the dotted key path is one of `EXCLUDED` (or lies below one)."""
    return any(fnmatchcase(path, p) or fnmatchcase(path, p + ".*") for p in EXCLUDED)


def tolerance(path: str) -> tuple[str, float]:
    """("rel" | "abs", tolerance) that applies to the number at the dotted key path."""
    for pattern, kind, tol in TOLERANCES:
        if fnmatchcase(path, pattern):
            return kind, tol
    return DEFAULT


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers_differ(path: str, golden: float, new: float) -> str | None:
    if isinstance(golden, float) and isinstance(new, float) and math.isnan(golden) and math.isnan(new):
        return None
    kind, tol = tolerance(path)
    error = abs(new - golden)
    scale = max(abs(golden), abs(new))
    if kind == "abs" and error <= tol:
        return None
    if kind == "rel" and (error <= tol * scale or scale < ABS_FLOOR and error <= ABS_FLOOR):
        return None
    rel = f", relative {error / scale:.3g}" if scale else ""
    return f"{path}: golden {golden!r}, new {new!r} (off by {error:.3g}{rel}; allowed {kind} {tol:g})"


def compare(golden: Any, new: Any, path: str = "") -> list[str]:
    """Every difference between two JSON trees, one line per key path, excluded paths skipped."""
    if path and is_excluded(path):
        return []
    where = path or "<document>"
    if isinstance(golden, dict) and isinstance(new, dict):
        out = []
        for key in list(golden) + [k for k in new if k not in golden]:
            child = f"{path}.{key}" if path else str(key)
            if is_excluded(child):
                continue
            if key not in new:
                out.append(f"{child}: in the golden file, missing now")
            elif key not in golden:
                out.append(f"{child}: new key, not in the golden file")
            else:
                out.extend(compare(golden[key], new[key], child))
        return out
    if isinstance(golden, list) and isinstance(new, list):
        out = [] if len(golden) == len(new) else [f"{where}: {len(golden)} items in the golden file, {len(new)} now"]
        for i, (g, n) in enumerate(zip(golden, new)):
            out.extend(compare(g, n, f"{path}.{i}" if path else str(i)))
        return out
    if _is_number(golden) and _is_number(new):
        diff = _numbers_differ(where, golden, new)
        return [] if diff is None else [diff]
    if type(golden) is not type(new) or golden != new:
        return [f"{where}: golden {golden!r}, new {new!r}"]
    return []


def _read(folder: Path, name: str) -> Any:
    return json.loads((folder / name).read_text(encoding="utf-8"))


def _message(differences: list[str], what: str, fix: str) -> str:
    return f"{what}: {len(differences)} field(s) differ\n  " + "\n  ".join(differences) + f"\n{fix}"


REGENERATE_GOLDEN = ("If the change of results is intended, regenerate the golden files with "
                     "`python3 tests/golden/regenerate.py` and say why in the commit.")


def _report_regeneration_hint() -> str:
    """How to bring reports/thesis-x up to date: the repository's report regeneration script(s)."""
    scripts = sorted(p.relative_to(REPO).as_posix() for p in REPO.rglob("*regenerate*.py")
                     if "golden" not in p.parts and ".git" not in p.parts)
    how = " or ".join(f"`python3 {s}`" for s in scripts) or "the report regeneration script"
    return f"reports/thesis-x is stale: regenerate it with {how}."


# --- the comparison itself ----------------------------------------------------------------


def test_compare_reports_every_differing_field():
    golden = {"motor": {"K": 342.0, "c_v": 0.005}, "uncertainty": {"motor": {"K": 0.07}},
              "runs": [{"fit_percent": 99.0}], "provenance": {"runtime": {"python": "3.11"}, "seed": 0}}
    new = {"motor": {"K": 342.0 * (1 + 2e-9), "c_v": 0.005 * (1 + 5e-10)},
           "uncertainty": {"motor": {"K": 0.07 * (1 + 5e-7)}},
           "runs": [{"fit_percent": 99.0 + 2e-6}, {"fit_percent": 1.0}],
           "provenance": {"runtime": {"python": "3.12"}, "seed": 1, "extra": True}}
    differences = compare(golden, new)
    assert [d.split(":")[0] for d in differences] == ["motor.K", "runs", "runs.0.fit_percent", "provenance.seed",
                                                       "provenance.extra"]
    assert compare(golden, golden) == []
    assert compare({"a": 1.0}, {"a": "1.0"}) == ["a: golden 1.0, new '1.0'"]
    assert compare({"a": float("nan")}, {"a": float("nan")}) == []
    assert compare({"diagnostics": {"x": 0.0}}, {"diagnostics": {"x": 1e-13}}) == []


def test_tolerance_table_covers_the_documented_classes():
    assert tolerance("motor.K") == ("rel", 1e-9)
    assert tolerance("ripple.harmonics.1.phase") == ("rel", 1e-9)
    assert tolerance("uncertainty.friction.sigma0") == ("rel", 1e-6)
    assert tolerance("runs.2.fit_x_percent") == ("abs", 1e-6)
    assert tolerance("summary.min_fit_percent") == ("abs", 1e-6)
    assert tolerance("diagnostics.dynamic.cost") == ("rel", 1e-6)
    assert is_excluded("provenance.runtime.stage_seconds.ripple")
    assert is_excluded("provenance.tool_version") and not is_excluded("provenance.seed")


# --- the shipped campaign against its golden files -----------------------------------------


@pytest.fixture(scope="module")
def fresh_outputs(shipped_outputs):
    """params.json and validate.json of the README's fit + validate on datasets/thesis-x, seed 0
    (conftest's `shipped_outputs`: `regenerate.produce`)."""
    return shipped_outputs


@pytest.mark.parametrize("name", DOCUMENTS)
def test_shipped_campaign_matches_its_golden_output(fresh_outputs, name):
    golden, new = _read(GOLDEN, name), _read(fresh_outputs, name)
    differences = compare(golden, new)
    assert not differences, _message(differences, f"{name} of datasets/thesis-x vs tests/golden/thesis-x",
                                     REGENERATE_GOLDEN)


def test_golden_parameters_are_the_dissertation_axis_fitted():
    """The golden file itself is sane: every stage ran and the parameters are near the twin's truth."""
    golden = _read(GOLDEN, "params.json")
    truth = _read(REPO / "datasets", "thesis-x.truth.json")
    assert {name: s["status"] for name, s in golden["stages"].items()} == dict.fromkeys(
        ("ripple", "rigid", "static", "dynamic"), "ok")
    assert golden["motor"]["K"] == pytest.approx(truth["motor"]["K"], rel=1e-3)
    for key in ("a0", "a1", "a2"):
        assert golden["friction"][key] == pytest.approx(truth["friction"][key], rel=0.01), key
    assert golden["friction"]["sigma0"] == pytest.approx(truth["friction"]["sigma0"], rel=0.05)


# --- the rendered example report is current ------------------------------------------------


@pytest.mark.parametrize("name", DOCUMENTS)
def test_example_report_documents_equal_the_golden_ones(name):
    differences = compare(_read(GOLDEN, name), _read(REPORT, name))
    assert not differences, _message(differences, f"reports/thesis-x/{name} vs tests/golden/thesis-x/{name}",
                                     _report_regeneration_hint())


def test_example_report_names_this_tool_version():
    html = (REPORT / "report.html").read_text(encoding="utf-8")
    generator = re.search(r'<meta name="generator" content="mill-ident ([^"]+)">', html)
    assert generator is not None, "reports/thesis-x/report.html has no generator meta tag"
    assert generator.group(1) == mill_ident.__version__, _report_regeneration_hint()
