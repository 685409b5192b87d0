"""Last-bit changes of the data stay last-bit changes (issue 28): the stand-in for another machine.

Another machine (another BLAS kernel) changes the last bits of intermediate results. These tests
change the shipped campaign's logged u and x by a relative 1e-12 (each sample times 1 + 1e-12 z, z
standard normal; three seeds) and bound how far each output moves. A continuous step moves an
output by about its condition number times 1e-12; each bound below is the measured largest change
over the seeds times a margin, and says why that size is right.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import DATASET, REPO
from mill_ident.campaign import load_campaign
from mill_ident.identify import bootstrap
from mill_ident.identify.result import StageBase
from mill_ident.identify.rigid import fit_rigid
from mill_ident.identify.static import fit_static
from mill_ident.model.params import Params, load_params

GOLDEN_PARAMS = REPO / "tests" / "golden" / "thesis-x" / "params.json"
RELATIVE = 1e-12
SEEDS = (0, 1, 2)
#: Measured over SEEDS (2026-12-25): K 7e-11, c_v 6e-10, f_c 2.8e-9 (f_c and c_v share the
#: velocity's sign switch: a condition number near 1e3); the Newey-West standard deviations 3e-7
#: (their window is chosen from the residual's correlation, a smooth function of it). Bounds: 30x.
RIGID_BOUNDS = {"K": 3e-9, "c_v": 3e-8, "f_c": 1e-7, "offset": 1e-7}
RIGID_STD_BOUND = 1e-5
#: Measured: the static map's five parameters within 1e-12 (a smooth least-squares problem). Bound: 1000x.
STATIC_BOUND = 1e-9
#: The noise level is measured through replays of the closed loop with the rig's encoder counts and
#: DAC steps in it. A rounding in a loop is discontinuous: a last bit moves one sample across a
#: count, and the replay's path forks from there (experiments/README.md, "Amplifiers"), so a run's
#: level gets a partly fresh draw of its quantisation noise. Measured over SEEDS on four static runs:
#: a run's level by up to 2.8 %, the band gains by up to 2.1 %, the campaign's level (their median)
#: by up to 0.49 %. A run's level has a sampling error of 3.5 % (its standard deviation over noise
#: seeds, tests/test_noise_shape.py), and across BLAS kernels one run moved 17 %: the bound for a run
#: is 25 %, i.e. of the order of its own sampling error, never more. The campaign level, a median
#: over runs, is bounded at 1.5 % (3x the measured), under half its sampling error.
RUN_LEVEL_BOUND = 0.25
CAMPAIGN_LEVEL_BOUND = 0.015
#: The band gains (medians over the runs, like the level): 5x the measured 2.1 %.
GAIN_BOUND = 0.1


def _perturbed(runs, seed: int):
    rng = np.random.default_rng(seed)
    return tuple(dataclasses.replace(run, u=np.asarray(run.u, float) * (1 + RELATIVE * rng.standard_normal(run.n_samples)),
                                     x=np.asarray(run.x, float) * (1 + RELATIVE * rng.standard_normal(run.n_samples)),
                                     sha256="")
                 for run in runs)


def _relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b)) if max(abs(a), abs(b)) > 0 else 0.0


@pytest.fixture(scope="module")
def shipped():
    """The shipped campaign and its golden parameters (no fit needed: the stages re-run here)."""
    return load_campaign(DATASET), load_params(GOLDEN_PARAMS)


def _rigid_then_static(runs, ripple_params: Params):
    rigid = fit_rigid(runs, ripple_params)
    static = fit_static(runs, StageBase(params=rigid.apply(ripple_params)))
    return rigid, static


def test_the_rigid_and_static_stages_move_by_a_condition_number_times_the_change(shipped):
    campaign, params = shipped
    ripple_only = Params(ripple=params.ripple)
    rigid, static = _rigid_then_static(campaign.runs, ripple_only)
    for seed in SEEDS:
        moved_rigid, moved_static = _rigid_then_static(_perturbed(campaign.runs, seed), ripple_only)
        for name, bound in RIGID_BOUNDS.items():
            assert _relative(getattr(moved_rigid.motor, name), getattr(rigid.motor, name)) <= bound, (seed, name)
        for name, std in rigid.uncertainty.items():
            if std:
                assert _relative(moved_rigid.uncertainty[name], std) <= RIGID_STD_BOUND, (seed, name)
        for name in ("a0", "a1", "v0", "a2", "a3"):
            assert _relative(getattr(moved_static.friction, name), getattr(static.friction, name)) <= STATIC_BOUND, \
                (seed, name)


def test_the_noise_level_moves_by_less_than_its_own_sampling_error(shipped):
    campaign, params = shipped
    static = campaign.runs_of("static")
    chosen = tuple(static[i] for i in (0, 5, 10, 15))
    rig = bootstrap.campaign_rig(campaign)
    four = dataclasses.replace(campaign, runs=chosen)
    level = bootstrap.estimate_noise_level(four, params, rig=rig)
    for seed in SEEDS:
        moved = bootstrap.estimate_noise_level(dataclasses.replace(four, runs=_perturbed(chosen, seed)), params, rig=rig)
        assert _relative(moved.noise_std_V, level.noise_std_V) <= CAMPAIGN_LEVEL_BOUND, seed
        for run in chosen:
            assert _relative(moved.per_run[run.file], level.per_run[run.file]) <= RUN_LEVEL_BOUND, (seed, run.file)
        gains = np.asarray(moved.band_gains) / np.asarray(level.band_gains) - 1.0
        assert np.max(np.abs(gains)) <= GAIN_BOUND, seed
        # the bands themselves do not move at all: they are set by the runs' lengths and sample times
        assert moved.band_edges_hz == level.band_edges_hz
