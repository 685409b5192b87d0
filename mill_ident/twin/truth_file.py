"""The truth file of a twin campaign: ``<out_dir>.truth.json``, beside the folder (never inside)."""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

from ..atomic import write_json_atomic
from ..model.params import Params


def truth_path(out_dir: str | Path) -> Path:
    """Where the truth of a twin campaign is written: beside the folder, never inside."""
    out = Path(out_dir)
    return out.parent / f"{out.name}.truth.json"


def config_dict(config) -> dict:
    """A rig config dataclass as JSON values (tuples as lists).

    Its unmodelled ``effects`` (`effects.UnmodelledEffects`) appear only when one is on, so a
    campaign without them writes the truth file it wrote before effects existed;
    `effects.effects_of_truth` reads them back (all off when absent).
    """
    doc = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items()}
    effects = getattr(config, "effects", None)
    if effects is not None and not effects.any:
        del doc["effects"]
    return doc


def write_truth(out_dir: str | Path, truth: Params, campaign: str, twin: dict) -> Path:
    """Write ``truth`` (renamed to ``campaign``) with the ``twin`` block (seed, config, ...) to `truth_path`."""
    truth_doc = replace(truth, campaign=campaign).to_dict()
    truth_doc["twin"] = twin
    target = truth_path(out_dir)
    write_json_atomic(target, truth_doc)
    return target
