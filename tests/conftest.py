"""Shared fixtures: twin campaigns made once per session (seeded), the shipped campaigns."""

from __future__ import annotations

import sys
from datetime import datetime, timezone
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATASET = REPO / "datasets" / "thesis-x"
EMPS_DIR = REPO / "datasets" / "EMPS"
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def twin_thesis(tmp_path_factory):
    """(campaign folder, truth Params) of the thesis-x preset, seed 7, made once per session."""
    from mill_ident.twin import make_campaign, preset

    truth, cfg = preset("thesis-x")
    out = tmp_path_factory.mktemp("twin") / "thesis-x"
    make_campaign(truth, out, seed=7, config=cfg)
    return out, truth


class Fitted:
    """A campaign, its truth and the pipeline's fit of it (made once per session)."""

    def __init__(self, folder, truth, campaign, result):
        self.folder = folder
        self.truth = truth
        self.campaign = campaign
        self.result = result
        self.params = result.params


def _fit(folder, truth):
    from mill_ident.campaign import load_campaign
    from mill_ident.identify.interval_settings import IntervalSettings
    from mill_ident.identify.pipeline import FitConfig, fit

    campaign = load_campaign(folder)
    # the point fit and the stages' own intervals: tests/test_bootstrap.py bootstraps default_fit itself
    return Fitted(folder, truth, campaign, fit(campaign, FitConfig(intervals=IntervalSettings(method="none"))))


@pytest.fixture(scope="session")
def default_fit():
    """The shipped campaign datasets/thesis-x fitted with default settings, and its truth."""
    from mill_ident.model.params import load_params

    return _fit(DATASET, load_params(DATASET.parent / "thesis-x.truth.json"))


@pytest.fixture(scope="session")
def odd_fit(tmp_path_factory):
    """A twin campaign of another axis: K 500, P 24, orders {1, 3, 5}, 0.5 ms, more noise."""
    from truths import CONFIG_ODD, TRUTH_ODD

    from mill_ident.twin import make_campaign

    folder = make_campaign(TRUTH_ODD, tmp_path_factory.mktemp("odd") / "odd", seed=11, config=CONFIG_ODD)
    return _fit(folder, TRUTH_ODD)


@pytest.fixture(scope="session")
def heavy_fit(tmp_path_factory):
    """A twin campaign of a heavier axis: K 250, P 40, orders {2, 4, 7}, 2 ms, coarse noisy encoder."""
    from truths import CONFIG_HEAVY, TRUTH_HEAVY

    from mill_ident.twin import make_campaign

    folder = make_campaign(TRUTH_HEAVY, tmp_path_factory.mktemp("heavy") / "heavy", seed=12, config=CONFIG_HEAVY)
    return _fit(folder, TRUTH_HEAVY)


@pytest.fixture(scope="session")
def default_result_folder(default_fit, tmp_path_factory):
    """The real outputs of fit and validate on the shipped campaign (params.json, fit.h5, validate.*)."""
    from mill_ident.schema import write_fit, write_validation
    from mill_ident.validate import validate_campaign

    out = tmp_path_factory.mktemp("result") / "thesis-x"
    write_fit(default_fit.result, out)
    write_validation(validate_campaign(default_fit.campaign, default_fit.params), out)
    return out


#: The xdist group of the modules that read `shipped_outputs` (one worker makes it once for all).
SHIPPED_OUTPUTS_GROUP = "shipped-outputs"


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Every test module is its own xdist group (``--dist loadgroup``: a module's fixtures are made
    once, as with loadfile) unless it names a shared group (`SHIPPED_OUTPUTS_GROUP`)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


@pytest.fixture(scope="session")
def shipped_outputs(tmp_path_factory):
    """What the README's `mill-ident fit` (seed 0, the default bootstrap) and `mill-ident validate`
    write for datasets/thesis-x (tests/golden/regenerate.py `produce`): the golden test's fresh
    outputs and the report tests' real result folder. Read-only: copy it before changing anything.
    The modules that use it share the xdist group `SHIPPED_OUTPUTS_GROUP`."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("golden_regenerate", REPO / "tests" / "golden" / "regenerate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.produce(tmp_path_factory.mktemp("shipped") / "thesis-x")


@pytest.fixture(scope="session")
def bootstrapped_result_folder(shipped_outputs):
    """The shipped campaign's fit with the interval step as `mill-ident fit` runs it (20 replicates:
    intervals in params.json, replicates in fit.h5) and its validation: `shipped_outputs`."""
    return shipped_outputs


#: The xdist group of the modules that read `small_result` (one worker makes it once for all).
SMALL_RESULT_GROUP = "small-result"


@pytest.fixture(scope="session")
def small_result(tmp_path_factory):
    """`campaign_factory.small_validated_result`: the small thesis-x twin campaign, fitted cheaply and
    validated (a `SmallResult`), for the tests of mechanics and labels of test_hostile_outputs,
    test_signals and test_report_units (the xdist group `SMALL_RESULT_GROUP`). Read-only: copy the
    campaign or the result folder before changing anything."""
    from campaign_factory import small_validated_result

    return small_validated_result(tmp_path_factory.mktemp("small-result"))


#: What `flagged_result_folder` states beyond the pipeline's document: 0.95 intervals as factors of
#: the estimates (section -> name -> (low factor, high factor)) and the poorly determined parameters.
FLAGGED_INTERVAL_FACTORS = {"motor": {"K": (0.999, 1.0008)}, "friction": {"a0": (0.99, 1.01), "sigma0": (0.55, 1.3),
                                                                        "sigma1": (0.0, 2.6)}}
FLAGGED_REASONS = {
    "friction.sigma0": "its 95 % interval spans more than a factor of 2 on the stick-slip run alone; a presliding "
                       "run would pin it",
    "friction.sigma1": "its 95 % interval reaches the search bound 0; a presliding run would pin it",
}


def _flagged_copy(base: Path, out: Path) -> Path:
    """The fit document of the result folder ``base`` re-written by the schema writer (`write_fit`)
    into ``out`` with `FLAGGED_INTERVAL_FACTORS` and `FLAGGED_REASONS`; fit.h5's artifacts and
    validate.* as they are."""
    import dataclasses
    import shutil

    from mill_ident.schema import read_fit, read_fit_artifacts, write_fit

    document = read_fit(base)
    sections = {"motor": document.params.motor, "friction": document.params.friction}
    intervals = {"level": 0.95, "method": "bootstrap"}
    for section, factors in FLAGGED_INTERVAL_FACTORS.items():
        intervals[section] = {name: [getattr(sections[section], name) * lo, getattr(sections[section], name) * hi]
                              for name, (lo, hi) in factors.items()}
    flagged = dataclasses.replace(document, intervals=intervals, poorly_determined=dict(FLAGGED_REASONS))
    write_fit(flagged, out, artifacts=read_fit_artifacts(base))
    for name in ("validate.json", "validate.h5"):
        shutil.copy(base / name, out / name)
    return out


@pytest.fixture(scope="session")
def flagged_result_folder(default_result_folder, tmp_path_factory):
    """The real outputs of the shipped campaign without a bootstrap (`default_result_folder`: the CLI
    and batch tests need no interval step) with stated intervals and two poorly determined
    parameters (`_flagged_copy`)."""
    return _flagged_copy(default_result_folder, tmp_path_factory.mktemp("flagged") / "thesis-x")


@pytest.fixture(scope="session")
def flagged_bootstrapped_folder(bootstrapped_result_folder, tmp_path_factory):
    """`flagged_result_folder` made from `bootstrapped_result_folder`: its fit.h5 keeps the
    bootstrap's replicates, so the report draws every figure (`flagged_report`)."""
    return _flagged_copy(bootstrapped_result_folder, tmp_path_factory.mktemp("flagged-boot") / "thesis-x")


#: Markup in the campaign name and two run labels of `flagged_report`: shown as text, never run.
XSS = "<script>alert(1)</script>"
#: The date `flagged_report` states it was generated (a fixed one: the page does not change by the day).
REPORT_GENERATED = datetime(2026, 1, 15, 9, 30, tzinfo=timezone.utc)


@pytest.fixture(scope="session")
def flagged_report(flagged_bootstrapped_folder, tmp_path_factory):
    """The `write_report` (default paths) of a copy of `flagged_bootstrapped_folder` whose campaign name
    and two run labels carry `XSS`: made once for the flags and intervals tests of test_report and the
    browser tests of test_report_browser (both in `SHIPPED_OUTPUTS_GROUP`). Read-only."""
    import json
    import shutil

    from mill_ident.report import write_report

    folder = tmp_path_factory.mktemp("flagged-report") / "campaign"
    shutil.copytree(flagged_bootstrapped_folder, folder)
    params = json.loads((folder / "params.json").read_text())
    params["campaign"] = f"X axis {XSS}"
    params["campaign_summary"][0]["file"] = XSS
    (folder / "params.json").write_text(json.dumps(params))
    validate = json.loads((folder / "validate.json").read_text())
    validate["runs"][-1]["file"] = f"{XSS}.h5"  # its validate.h5 group keeps its name
    (folder / "validate.json").write_text(json.dumps(validate))
    return write_report(folder, generated=REPORT_GENERATED)


@pytest.fixture(autouse=True)
def _no_numba_environment_leak():
    """A test must not leave NUMBA_NUM_THREADS changed in this process: numba re-reads it at its
    next compilation and then refuses every later thread change (it broke whole CI runs once)."""
    import os

    before = os.environ.get("NUMBA_NUM_THREADS")
    yield
    assert os.environ.get("NUMBA_NUM_THREADS") == before, "the test changed NUMBA_NUM_THREADS in os.environ"
