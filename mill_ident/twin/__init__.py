"""The digital twin: logs every experiment of dissertation chapter 2, and the presliding run, as a rig would.

`make_campaign(truth, out_dir, seed=...)` writes a campaign folder in the interchange format
and the truth as ``<out_dir>.truth.json`` beside it (never inside).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..atomic import write_json_atomic
from ..errors import MillIdentError
from ..model.params import Params
from . import experiments as ex
from .config import PRESETS, TwinConfig, preset
from .rig import perturbed_compensator

__all__ = ["make_campaign", "campaign_runs", "run_stream", "STREAMS", "preset", "PRESETS", "TwinConfig",
           "truth_path"]


def truth_path(out_dir: str | Path) -> Path:
    """Where the truth of a twin campaign is written: beside the folder, never inside."""
    out = Path(out_dir)
    return out.parent / f"{out.name}.truth.json"


#: Which child of ``SeedSequence(seed)`` each experiment draws its noise (and x0) from:
#: ``spawn_key = (k,)`` for a single run, ``(k, i)`` for run i of a family (ripple jog i in
#: ``ripple_loads`` order, static run i in ``static_speeds`` order).
STREAMS = {"rig_compensator": 0, "ripple": 1, "static": 2, "rigid": 3, "dynamic": 4, "step": 5,
           "tracking": 6, "presliding": 7}


def run_stream(seed: int, experiment: str, index: int | None = None) -> np.random.Generator:
    """The generator of one logged run (or of the rig compensator): see `STREAMS`.

    ``SeedSequence(seed, spawn_key=(k,))`` is the k-th child of ``SeedSequence(seed).spawn``,
    and ``(k, i)`` that child's i-th, so every run has its own independent stream that no
    other run's presence, order or length touches.
    """
    key = (STREAMS[experiment],) if index is None else (STREAMS[experiment], index)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def campaign_runs(truth: Params, *, seed: int = 0, config: TwinConfig | None = None):
    """Simulate every experiment; returns (manifest, [(entry, columns)], rig compensator).

    One independent stream per logged run (`run_stream`, `STREAMS`): each ripple jog and
    each static run its own, so a run's noise does not depend on which others ran. The
    rig compensator and the rigid, dynamic, step and tracking runs keep the children
    (0, 3, 4, 5, 6) they drew from before runs had a stream each, so their logs did not
    change when the presliding run (child 7) was added; the ripple and static families
    (children 1 and 2, formerly one shared stream each) are split per run.
    """
    cfg = config or TwinConfig()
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
    manifest = {"name": cfg.name, "axis": cfg.axis, "encoder_resolution": cfg.encoder_resolution,
                "source": f"mill-ident digital twin, seed {seed}"}
    return manifest, runs, rig


def _named(run, fmt):
    entry, cols = run
    return {**entry, "file": entry["file"] + fmt}, cols


def make_campaign(truth: Params, out_dir: str | Path, *, seed: int = 0,
                  config: "TwinConfig | RotaryConfig | None" = None) -> Path:
    """Write a whole twin campaign to ``out_dir`` and its truth to `truth_path(out_dir)`.

    ``config`` a `twin.rotary.RotaryConfig` (preset "rotary") writes the rotary rig's campaign instead.
    """
    from ..campaign import write_campaign
    from .rotary import RotaryConfig, make_rotary_campaign

    if isinstance(config, RotaryConfig):
        return make_rotary_campaign(truth, out_dir, seed=seed, config=config)
    cfg = config or TwinConfig()
    manifest, runs, rig = campaign_runs(truth, seed=seed, config=cfg)
    out = Path(out_dir)
    write_campaign(out, manifest, runs)
    truth_doc = replace(truth, campaign=cfg.name).to_dict()
    truth_doc["twin"] = {"seed": seed, "config": _config_dict(cfg),
                         "rig_compensator": replace(rig, campaign=cfg.name).to_dict()}
    write_json_atomic(truth_path(out), truth_doc)
    return out


def _config_dict(cfg: TwinConfig) -> dict:
    from dataclasses import asdict

    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
