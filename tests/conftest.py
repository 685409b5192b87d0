"""Shared fixtures: twin campaigns made once per session (seeded), the shipped campaign, shared/ data."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DATASET = REPO / "datasets" / "thesis-x"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return SHARED


@pytest.fixture(scope="session")
def twin_thesis(tmp_path_factory):
    """(campaign folder, truth Params) of the thesis-x preset, seed 7, made once per session."""
    from mill_ident.twin import make_campaign, preset

    truth, cfg = preset("thesis-x")
    out = tmp_path_factory.mktemp("twin") / "thesis-x"
    make_campaign(truth, out, seed=7, config=cfg)
    return out, truth
