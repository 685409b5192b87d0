"""`mill-ident inspect CAMPAIGN [--json]`: read and check a campaign, print one line per run."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ._common import handle_errors, neutral


@click.command("inspect")
@click.argument("campaign", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON instead of a table.")
@click.option("--runs", "runs", multiple=True, metavar="GLOB",
              help="Only the runs whose file path, file name or label matches GLOB (repeatable).")
@handle_errors
def command(campaign: Path, as_json: bool, runs: tuple[str, ...] = ()) -> None:
    """Check the campaign folder CAMPAIGN (or its campaign.toml) and summarise its runs.

    Exit 0 when it is usable, 2 when not (the reason on stderr).
    """
    from ..campaign import load_campaign
    from ..campaign.inspect import inspect_campaign
    from ..errors import CampaignError

    report = inspect_campaign(load_campaign(campaign, select=runs or None))
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        click.echo(neutral(report.to_table()), nl=False)
    if not report.usable:
        raise CampaignError(f"{campaign}: no runs to work on")
