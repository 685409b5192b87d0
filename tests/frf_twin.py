"""The twin's own frf run (twin/experiments.frf_run, with its unmodelled effects), loaded as a user's.

`twin_frf_run(seed, effects, periods=...)` simulates the thesis-x twin's frf run on its own stream
(`twin.linear.run_stream(seed, "frf")`), writes it as a one-run campaign under ``folder`` and
loads it back (`mill_ident.load_campaign`): the Run the FRF analysis reads in validate.
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

from mill_ident.campaign import load_campaign, write_campaign
from mill_ident.campaign.model import Run
from mill_ident.model.params import Params
from mill_ident.twin import experiments as ex
from mill_ident.twin.effects import UnmodelledEffects
from mill_ident.twin.linear import run_stream
from mill_ident.twin.presets import preset
from mill_ident.twin.rig import perturbed_compensator


def twin_frf_run(seed: int, effects: UnmodelledEffects = UnmodelledEffects(), *, folder: Path | None = None,
                 truth: Params | None = None, **config) -> Run:
    """The thesis-x twin's frf run of ``seed`` with ``effects`` (TwinConfig fields in ``config``), as loaded;
    ``truth`` in place of the preset's when given."""
    preset_truth, cfg = preset("thesis-x")
    truth = preset_truth if truth is None else truth
    cfg = replace(cfg, effects=effects, **config)
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(seed, "rig_compensator"))
    entry, cols = ex.frf_run(truth, cfg, run_stream(seed, "frf"), rig)
    with tempfile.TemporaryDirectory() as tmp:
        out = write_campaign(Path(folder or tmp) / f"frf-{seed}", {"name": "frf",
                             "encoder_resolution": cfg.encoder_resolution}, [({**entry, "file": "frf.h5"}, cols)])
        return load_campaign(out).runs[0]


def twin_run(seed: int, kind: str, effects: UnmodelledEffects = UnmodelledEffects(), *,
             truth: Params | None = None, **config) -> Run:
    """Another run of the thesis-x twin (``kind``: "tracking", "step", ...), written and loaded like `twin_frf_run`."""
    preset_truth, cfg = preset("thesis-x")
    truth = preset_truth if truth is None else truth
    cfg = replace(cfg, effects=effects, **config)
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(seed, "rig_compensator"))
    entry, cols = getattr(ex, f"{kind}_run")(truth, cfg, run_stream(seed, kind), rig)
    with tempfile.TemporaryDirectory() as tmp:
        out = write_campaign(Path(tmp) / f"{kind}-{seed}", {"name": kind,
                             "encoder_resolution": cfg.encoder_resolution}, [({**entry, "file": f"{kind}.h5"}, cols)])
        return load_campaign(out).runs[0]
