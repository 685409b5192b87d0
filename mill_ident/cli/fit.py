"""`mill-ident fit`: identify ripple, motor constant and LuGre friction of a campaign."""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import click

from ..campaign import load_campaign
from ..errors import MillIdentError
from ..identify.outputs import write_fit
from ..identify.pipeline import FitConfig, FitResult, identify
from ._common import handle_errors


def load_config(path: Path | None, seed: int | None) -> FitConfig:
    data: dict = {}
    if path is not None:
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise MillIdentError(f"{path}: not valid TOML: {exc}") from None
    config = FitConfig.from_mapping(data, source=str(path) if path else "config")
    if seed is not None:
        from dataclasses import replace

        config = replace(config, seed=seed)
    return config


class _Bars:
    """One tqdm bar per stage that reports progress (PSO iterations), on stderr."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bars: dict = {}

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(total=total, desc=f"{stage:8s}", unit="it", file=sys.stderr,
                                          leave=True, dynamic_ncols=True)
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def summary_table(result: FitResult) -> str:
    """The identified parameters with units and standard deviations, and what each stage did."""
    p = result.params
    unc = p.extra.get("uncertainty", {})
    rows: list[tuple[str, str, str, str]] = []

    def add(name: str, value: float, unit: str, std: float | None = None) -> None:
        rows.append((name, f"{value:.6g}", f"{std:.2g}" if std is not None else "", unit))

    if p.ripple is not None:
        u = unc.get("ripple", {})
        add("P", p.ripple.period, "mm", u.get("period"))
        for h in p.ripple.harmonics:
            add(f"a{h.order}", h.a, "V/V")
            add(f"b{h.order}", h.b, "V")
            add(f"q{h.order}", h.phase, "rad")
    if p.motor is not None:
        u = unc.get("motor", {})
        for key, unit in (("K", "mm/(s^2 V)"), ("c_v", "V s/mm"), ("f_c", "V"), ("offset", "V")):
            add(key, getattr(p.motor, key), unit, u.get(key))
    if p.friction is not None:
        u = unc.get("friction", {})
        for key, unit in (("a0", "V"), ("a1", "V"), ("v0", "mm/s"), ("a2", "V s/mm"), ("a3", "V"),
                          ("sigma0", "V/mm"), ("sigma1", "V s/mm"), ("a3_dyn", "V"), ("vb", "mm/s")):
            value = getattr(p.friction, key)
            if value is not None:
                add(key, value, unit, u.get(key))
    widths = [max(len(r[i]) for r in rows + [("parameter", "value", "std", "unit")]) for i in range(4)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(("parameter", "value", "std", "unit"), widths))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.append("")
    for name, outcome in result.stages.items():
        state = f"ok ({outcome.seconds:.1f} s)" if outcome.status == "ok" else f"skipped: {outcome.reason}"
        lines.append(f"stage {name:8s} {state}")
    return "\n".join(lines)


@click.command("fit")
@click.argument("campaign", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for params.json and fit.h5.")
@click.option("--seed", type=int, default=None, help="Seed of the particle swarms (default: config's, else 0).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="TOML file: 'seed' and tables [ripple], [rigid], [static], [dynamic] of stage settings.")
@click.option("--json", "as_json", is_flag=True, help="Print params.json to stdout instead of the table.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@handle_errors
def command(campaign: Path, out_dir: Path, seed: int | None, config_file: Path | None, as_json: bool,
            quiet: bool) -> None:
    """Identify the force ripple, motor constant and LuGre friction of CAMPAIGN (dissertation 2.3-2.5)."""
    config = load_config(config_file, seed)
    loaded = load_campaign(campaign)
    bars = _Bars(enabled=not quiet)
    try:
        result = identify(loaded, config, progress=bars)
    finally:
        bars.close()
    paths = write_fit(result, out_dir)
    if as_json:
        click.echo(json.dumps(result.params.to_dict(), indent=2))
    else:
        click.echo(summary_table(result))
        click.echo(f"\nwrote {paths['params']} and {paths['artifacts']}")
