"""Shared fixtures: twin campaigns made once per session (seeded), the shipped campaigns."""

from __future__ import annotations

from pathlib import Path

import sys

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
    from mill_ident.identify.pipeline import identify

    campaign = load_campaign(folder)
    return Fitted(folder, truth, campaign, identify(campaign))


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


@pytest.fixture(autouse=True)
def _no_numba_environment_leak():
    """A test must not leave NUMBA_NUM_THREADS changed in this process: numba re-reads it at its
    next compilation and then refuses every later thread change (it broke whole CI runs once)."""
    import os

    before = os.environ.get("NUMBA_NUM_THREADS")
    yield
    assert os.environ.get("NUMBA_NUM_THREADS") == before, "the test changed NUMBA_NUM_THREADS in os.environ"
