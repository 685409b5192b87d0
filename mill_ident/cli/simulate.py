"""`mill-ident simulate`: the digital twin writes a campaign and its truth beside it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from ..model.params import load_params
from ..twin import PRESETS, make_campaign, preset, truth_path
from ._common import SEED, check_outputs, handle_errors


@click.command("simulate")
@click.option("--preset", "preset_name", type=click.Choice(PRESETS), default="thesis-x", show_default=True,
              help="Truth and rig settings to start from.")
@click.option("--truth", "truth_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Any params.json to use as the truth instead of the preset's (needs motor and full friction).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Campaign folder to write; the truth goes to <OUT>.truth.json beside it.")
@click.option("--seed", default=0, show_default=True, type=SEED, help="Seed of every noise source (>= 0).")
@click.option("--sample-time", "sample_time_s", type=float, default=None,
              help="Sample time of every run, s (preset: 0.001).")
@click.option("--name", default=None, help="Campaign name (preset: the preset's name).")
@handle_errors
def command(preset_name: str, truth_file: Path | None, out_dir: Path, seed: int,
            sample_time_s: float | None, name: str | None) -> None:
    """Log every experiment of dissertation chapter 2 on the digital twin."""
    check_outputs(out_dir)
    truth, config = preset(preset_name)
    if truth_file is not None:
        truth = load_params(truth_file)
    changes = {}
    if sample_time_s is not None:
        changes["sample_time"] = sample_time_s
    if name is not None:
        changes["name"] = name
    config = replace(config, **changes)
    make_campaign(truth, out_dir, seed=seed, config=config)
    click.echo(f"wrote campaign {out_dir} and truth {truth_path(out_dir)}")
