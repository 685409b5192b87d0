"""The linear feed axis' campaign: one stream per logged run, the runs of chapter 2 and the writer.

`make_linear_campaign(truth, out_dir, seed=..., config=...)` writes the campaign folder in the
interchange format and the truth beside it (`truth_file.truth_path`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..campaign import write_campaign
from ..errors import MillIdentError
from ..model.params import Params
from . import experiments as ex
from .rig import perturbed_compensator
from .truth_file import config_dict, write_truth

if TYPE_CHECKING:
    from .config import TwinConfig

#: The experiment number k of each stream, in the order the campaign logs them. Run i of
#: experiment k (ripple jog i in ``ripple_loads`` order, static run i in ``static_speeds``
#: order; 0 for an experiment of one run and for the rig compensator) draws its noise and x0
#: from ``SeedSequence(seed, spawn_key=(k, i))``.
STREAMS = {"rig_compensator": 0, "ripple": 1, "rigid": 2, "static": 3, "dynamic": 4, "presliding": 5,
           "step": 6, "tracking": 7, "frf": 8}


def run_stream(seed: int, experiment: str, index: int = 0) -> np.random.Generator:
    """The generator of run ``index`` of ``experiment`` (or of the rig compensator): see `STREAMS`.

    ``SeedSequence(seed, spawn_key=(k, i))`` is the i-th child of the k-th child of
    ``SeedSequence(seed)``, so every run has its own independent stream that no other
    run's presence, order or length touches.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(STREAMS[experiment], index)))


def campaign_runs(truth: Params, *, config: TwinConfig, seed: int = 0):
    """Simulate every experiment; returns (manifest, [(entry, columns)], rig compensator).

    One independent stream per logged run (`run_stream`, `STREAMS`), so a run's noise does
    not depend on which others ran.
    """
    cfg = config
    if truth.motor is None or truth.friction is None or not truth.friction.has_dynamic:
        raise MillIdentError("the twin needs a full truth: motor, friction with sigma0 and sigma1 (ripple optional)")
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(seed, "rig_compensator"))
    long_fmt, short_fmt = cfg.long_run_format, cfg.short_run_format
    runs = []
    for i, load in enumerate(cfg.ripple_loads):
        runs.append(_named(ex.ripple_jog(truth, cfg, run_stream(seed, "ripple", i), rig, i, load), long_fmt))
    runs.append(_named(ex.rigid_run(truth, cfg, run_stream(seed, "rigid"), rig), short_fmt))
    for i, speed in enumerate(cfg.static_speeds):
        runs.append(_named(ex.static_run(truth, cfg, run_stream(seed, "static", i), rig, speed), long_fmt))
    runs.append(_named(ex.dynamic_run(truth, cfg, run_stream(seed, "dynamic"), rig), short_fmt))
    # 14.5 s by default, longer than the static runs: the long runs' format
    runs.append(_named(ex.presliding_run(truth, cfg, run_stream(seed, "presliding"), rig), long_fmt))
    runs.append(_named(ex.step_run(truth, cfg, run_stream(seed, "step"), rig), short_fmt))
    runs.append(_named(ex.tracking_run(truth, cfg, run_stream(seed, "tracking"), rig), long_fmt))
    # appended last, on its own stream: every other run's file is what it was before the frf run existed
    runs.append(_named(ex.frf_run(truth, cfg, run_stream(seed, "frf"), rig), long_fmt))
    manifest = {"name": cfg.name, "axis": cfg.axis, "encoder_resolution": cfg.encoder_resolution,
                "source": f"mill-ident digital twin, seed {seed}"}
    return manifest, runs, rig


def _named(run, fmt):
    entry, cols = run
    return {**entry, "file": entry["file"] + fmt}, cols


def make_linear_campaign(truth: Params, out_dir: str | Path, *, config: TwinConfig, seed: int = 0) -> Path:
    """Write the linear axis' campaign to ``out_dir`` and its truth beside it (`truth_file.truth_path`)."""
    manifest, runs, rig = campaign_runs(truth, seed=seed, config=config)
    out = Path(out_dir)
    write_campaign(out, manifest, runs)
    write_truth(out, truth, config.name, {"seed": seed, "config": config_dict(config),
                                          "rig_compensator": replace(rig, campaign=config.name).to_dict()})
    return out
