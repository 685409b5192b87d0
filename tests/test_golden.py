"""Golden outputs: the shipped campaign's params.json and validate.json must not drift.

tests/golden/thesis-x holds the documents of ``mill-ident fit datasets/thesis-x --seed 0`` and
``mill-ident validate``; a fresh run is compared with them field by field. The comparison walks
both JSON trees, so it follows the schema as it grows: a key that appears or disappears is a
difference too. Rewrite the golden files only on purpose, with ``python3 tests/golden/regenerate.py``.
On the machine the golden files were made on (same library versions, BLAS kernels and SIMD level)
every number must agree to its last digits; on another, each field to what is portable about it
(tests/golden_compare.py, `PORTABLE_TOLERANCES`, measured: issue 28).

reports/thesis-x, the rendered example report, must be current: its documents equal the golden
ones under the same comparison, and its HTML names this tool version.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

import mill_ident
from conftest import SHIPPED_OUTPUTS_GROUP
from golden_compare import compare, is_excluded, machine_signature, tolerance

pytestmark = pytest.mark.xdist_group(SHIPPED_OUTPUTS_GROUP)

REPO = Path(__file__).resolve().parents[1]
GOLDEN_DIR = Path(__file__).resolve().parent / "golden"
GOLDEN = GOLDEN_DIR / "thesis-x"
REPORT = REPO / "reports" / "thesis-x"
DOCUMENTS = ("params.json", "validate.json")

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
    """Tight on the golden file's machine, portable elsewhere (`PORTABLE_TOLERANCES`: the machine is
    read from the two params.json documents)."""
    portable = machine_signature(_read(GOLDEN, "params.json")) != machine_signature(_read(fresh_outputs, "params.json"))
    golden, new = _read(GOLDEN, name), _read(fresh_outputs, name)
    differences = compare(golden, new, portable=portable)
    where = "another machine: portable tolerances" if portable else "the golden file's machine"
    assert not differences, _message(differences, f"{name} of datasets/thesis-x vs tests/golden/thesis-x ({where})",
                                     REGENERATE_GOLDEN)


def test_portable_tolerances_state_what_moves_across_machines():
    """The dynamic stage's and the bootstrap's outputs get their measured spread, the continuous stages
    stay tight, and the machine signature ignores thread counts but not the BLAS kernel."""
    assert tolerance("friction.a0", portable=True) == tolerance("friction.a0") == ("rel", 1e-9)
    assert tolerance("motor.K", portable=True) == ("rel", 1e-9)
    assert tolerance("friction.a3_dyn", portable=True) == ("rel", 0.02)
    assert tolerance("friction.a3_dyn") == ("rel", 1e-9)
    assert tolerance("intervals.friction.a3_dyn.1", portable=True) == ("rel", 0.2)
    assert tolerance("intervals.motor.K.0", portable=True) == ("rel", 2e-3)
    assert tolerance("uncertainty.friction.sigma1", portable=True) == ("rel", 0.5)
    assert is_excluded("diagnostics.dynamic.covariance.matrix.2.0", portable=True)
    assert not is_excluded("diagnostics.dynamic.covariance.matrix.2.0")
    assert is_excluded("results.dynamic.runs.1.burst_chi2.4", portable=True)
    assert not is_excluded("results.static.map_selection", portable=True)
    golden = _read(GOLDEN, "params.json")
    threads = json.loads(json.dumps(golden))
    for blas in threads["provenance"]["runtime"]["machine"]["blas"]:
        blas["num_threads"] = 64
    kernel = json.loads(json.dumps(golden))
    kernel["provenance"]["runtime"]["machine"]["blas"][0]["architecture"] = "SkylakeX"
    assert machine_signature(threads) == machine_signature(golden) != machine_signature(kernel)
    assert machine_signature({}) == (None,)
    # a3_dyn 1 % off: a difference on the golden file's machine, within what another machine may give
    moved = json.loads(json.dumps(golden))
    moved["friction"]["a3_dyn"] *= 1.01
    assert [d.split(":")[0] for d in compare(golden, moved)] == ["friction.a3_dyn"]
    assert compare(golden, moved, portable=True) == []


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
