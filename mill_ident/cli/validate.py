"""`mill-ident validate`: replay a campaign's runs on identified parameters (dissertation 2.6)."""

from __future__ import annotations

import sys

import click

from ._common import EXIT_CHECK_FAILED, handle_errors


@click.command("validate")
@click.argument("campaign", type=click.Path(exists=True, file_okay=False, dir_okay=True))
@click.option("--params", "params_file", required=True, type=click.Path(exists=True, dir_okay=False),
              help="params.json to validate (from `mill-ident fit`).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for validate.json and validate.h5.")
@click.option("--fail-under", "fail_under", type=float, default=None, metavar="PERCENT",
              help="Exit 1 when any run's fit % is under PERCENT.")
@click.option("--json", "as_json", is_flag=True, help="Print validate.json to stdout instead of the table.")
@handle_errors
def command(campaign: str, params_file: str, out_dir: str, fail_under: float | None, as_json: bool) -> None:
    """Replay every step, tracking, rigid and dynamic run of CAMPAIGN on the parameters and score it.

    Closed-loop runs are simulated with their own controller, reference and compensation;
    open-loop runs are free-run on their logged u. Step runs are compared with the ideal
    sampled loop K kp/(s^2 + K kp) (oscillation frequency and envelope growth per cycle),
    tracking runs by their error before and after compensation starts.
    """
    from ..atomic import sha256_file
    from ..campaign import load_campaign
    from ..model.params import load_params
    from ..validate import format_table, validate_campaign, write_validation

    loaded = load_campaign(campaign)
    params = load_params(params_file)
    result = validate_campaign(loaded, params, params_sha256=sha256_file(params_file))
    paths = write_validation(result, out_dir)
    if as_json:
        click.echo(paths["json"].read_text(encoding="utf-8"), nl=False)
    else:
        click.echo(format_table(result, fail_under_percent=fail_under))
    if fail_under is not None:
        failing = result.failing(fail_under)
        if failing:
            names = ", ".join(f"{r.file} ({r.fit_percent:.2f} %)" for r in failing)
            click.echo(f"fit under {fail_under:g} %: {names}", err=True)
            sys.exit(EXIT_CHECK_FAILED)
