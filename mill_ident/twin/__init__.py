"""The digital twin: logs every experiment of dissertation chapter 2 as a rig would.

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

__all__ = ["make_campaign", "campaign_runs", "preset", "PRESETS", "TwinConfig", "truth_path"]


def truth_path(out_dir: str | Path) -> Path:
    """Where the truth of a twin campaign is written: beside the folder, never inside."""
    out = Path(out_dir)
    return out.parent / f"{out.name}.truth.json"


def campaign_runs(truth: Params, *, seed: int = 0, config: TwinConfig | None = None):
    """Simulate every experiment; returns (manifest, [(entry, columns)], rig compensator).

    Each experiment draws from its own child of ``SeedSequence(seed)``, so one experiment's
    noise does not depend on which others ran.
    """
    cfg = config or TwinConfig()
    if truth.motor is None or truth.friction is None or not truth.friction.has_dynamic:
        raise MillIdentError("the twin needs a full truth: motor, friction with sigma0 and sigma1 (ripple optional)")
    seeds = np.random.SeedSequence(seed).spawn(8)
    rig = perturbed_compensator(truth, cfg.compensator_error, np.random.default_rng(seeds[0]))
    stream = iter(seeds[1:])

    def rng() -> np.random.Generator:
        return np.random.default_rng(next(stream))

    long_fmt, short_fmt = cfg.long_run_format, cfg.short_run_format
    runs = []
    r_ripple, r_static = rng(), rng()
    for i, load in enumerate(cfg.ripple_loads):
        runs.append(_named(ex.ripple_jog(truth, cfg, r_ripple, rig, i, load), long_fmt))
    runs.append(_named(ex.rigid_run(truth, cfg, rng(), rig), short_fmt))
    for speed in cfg.static_speeds:
        runs.append(_named(ex.static_run(truth, cfg, r_static, rig, speed), long_fmt))
    runs.append(_named(ex.dynamic_run(truth, cfg, rng(), rig), short_fmt))
    runs.append(_named(ex.step_run(truth, cfg, rng(), rig), short_fmt))
    runs.append(_named(ex.tracking_run(truth, cfg, rng(), rig), long_fmt))
    manifest = {"name": cfg.name, "axis": cfg.axis, "encoder_resolution": cfg.encoder_resolution,
                "source": f"mill-ident digital twin, seed {seed}"}
    return manifest, runs, rig


def _named(run, fmt):
    entry, cols = run
    return {**entry, "file": entry["file"] + fmt}, cols


def make_campaign(truth: Params, out_dir: str | Path, *, seed: int = 0,
                  config: TwinConfig | None = None) -> Path:
    """Write a whole twin campaign to ``out_dir`` and its truth to `truth_path(out_dir)`."""
    from ..campaign import write_campaign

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
