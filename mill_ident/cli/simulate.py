"""`mill-ident simulate`: the digital twin writes a campaign and its truth beside it."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import click

from ..errors import MillIdentError
from ..model.params import load_params
from ..twin import PRESETS, make_campaign, preset, truth_path
from ..twin.effects import UnmodelledEffects
from ._common import SEED, check_outputs, handle_errors


class _Numbers(click.ParamType):
    """A comma-separated list of finite numbers, bound to fields of `UnmodelledEffects` in order:
    the first ``required`` are needed, the rest optional (their defaults). Converts to a dict of
    the fields given, checked by `UnmodelledEffects` (a bad value is a usage error, exit 2)."""

    def __init__(self, metavar: str, names: tuple[str, ...], required: int = 1) -> None:
        self.name = metavar
        self.names = names
        self.required = required

    def get_metavar(self, param: Any, ctx: Any = None) -> str:  # noqa: ARG002 - click's signature
        """The option's value in --help, e.g. ``HZ,DAMPING,PARTICIPATION``."""
        return self.name

    def convert(self, value: Any, param: Any, ctx: Any) -> dict[str, float]:
        """``value`` ("a,b,...") as {field: number}; fails naming the option and what was expected."""
        if isinstance(value, dict):
            return value
        parts = [part.strip() for part in str(value).split(",")]
        if not self.required <= len(parts) <= len(self.names):
            count = (f"{self.required}" if self.required == len(self.names)
                     else f"{self.required} to {len(self.names)}")
            self.fail(f"{value!r}: expected {self.name} ({count} numbers separated by commas)", param, ctx)
        numbers = []
        for part in parts:
            try:
                number = float(part)
            except ValueError:
                self.fail(f"{value!r}: {part!r} is not a number (expected {self.name})", param, ctx)
            if not math.isfinite(number):
                self.fail(f"{value!r}: {part!r} is not a finite number (expected {self.name})", param, ctx)
            numbers.append(number)
        given = dict(zip(self.names, numbers))
        try:
            UnmodelledEffects(**given)
        except MillIdentError as exc:
            self.fail(f"{value!r}: {exc}", param, ctx)
        return given


MODE = _Numbers("HZ,DAMPING,PARTICIPATION", ("mode_frequency_hz", "mode_damping", "mode_participation"), 3)
COULOMB = _Numbers("FRACTION[,WAVELENGTH_MM[,CENTER_MM]]",
                   ("coulomb_variation", "coulomb_wavelength_mm", "coulomb_center_mm"))
DRIFT = _Numbers("V[,PERIOD_S]", ("drift_V", "drift_period_s"))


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
@click.option("--drive-delay", "drive_delay_samples", type=click.IntRange(0, 100), default=0, show_default=True,
              metavar="SAMPLES", help="Unmodelled effect: the drive applies each command this many samples late "
                                      "(0..100; the log keeps the command sent).")
@click.option("--mode", "mode", type=MODE, default=None,
              help="Unmodelled effect: a structural mode between motor and scale, frequency Hz (> 0), damping "
                   "ratio (0 < zeta <= 1), participation p (0..0.9): the scale reads x + q, "
                   "q'' + 2 zeta w q' + w^2 q = -p x''. E.g. 38,0.04,0.05.")
@click.option("--coulomb-variation", "coulomb", type=COULOMB, default=None,
              help="Unmodelled effect: dry friction (a0, a1) times 1 + FRACTION sin(2 pi (x - CENTER_MM) / "
                   "WAVELENGTH_MM) along the stroke; FRACTION 0..0.9, wavelength mm (default 400), centre mm "
                   "(default 0). E.g. 0.35,400.")
@click.option("--drift", "drift", type=DRIFT, default=None,
              help="Unmodelled effect: a slow disturbance V sin(2 pi t / PERIOD_S + random phase) added to d; "
                   "amplitude V (>= 0), period s (default 60). E.g. 0.01,60.")
@handle_errors
def command(preset_name: str, truth_file: Path | None, out_dir: Path, seed: int,
            sample_time_s: float | None, name: str | None, drive_delay_samples: int,
            mode: dict | None, coulomb: dict | None, drift: dict | None) -> None:
    """Log every experiment of dissertation chapter 2 on the digital twin (unmodelled effects off
    unless asked for: --drive-delay, --mode, --coulomb-variation, --drift)."""
    check_outputs(out_dir)
    truth, config = preset(preset_name)
    if truth_file is not None:
        truth = load_params(truth_file)
    changes = {}
    if sample_time_s is not None:
        changes["sample_time"] = sample_time_s
    if name is not None:
        changes["name"] = name
    effects = {"drive_delay_samples": drive_delay_samples} if drive_delay_samples else {}
    for given in (mode, coulomb, drift):
        effects.update(given or {})
    if effects:
        if not hasattr(config, "effects"):
            raise MillIdentError(f"the {preset_name} twin does not simulate unmodelled effects; drop "
                                 f"--drive-delay, --mode, --coulomb-variation and --drift, or use --preset thesis-x")
        changes["effects"] = replace(config.effects, **effects)
    config = replace(config, **changes)
    make_campaign(truth, out_dir, seed=seed, config=config)
    click.echo(f"wrote campaign {out_dir} and truth {truth_path(out_dir)}")
