"""`mill-ident validate`: replay a campaign's runs on identified parameters (dissertation 2.6)."""

from __future__ import annotations

import sys

import click

from ._common import EXIT_CHECK_FAILED, FINITE_FLOAT, check_outputs, check_run_files, handle_errors, neutral, reading


@click.command("validate")
@click.argument("campaign", type=click.Path(exists=True, file_okay=False, dir_okay=True))
@click.option("--params", "params_file", required=True, type=click.Path(exists=True, dir_okay=False),
              help="params.json to validate (from `mill-ident fit`).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for validate.json and validate.h5.")
@click.option("--fail-under", "fail_under", type=FINITE_FLOAT, default=None, metavar="PERCENT",
              help="Exit 1 when any run's fit % is under PERCENT.")
@click.option("--strict", is_flag=True,
              help="Exit 1 when the adequacy verdict is 'inadequate' (the model does not explain the data).")
@click.option("--json", "as_json", is_flag=True, help="Print validate.json to stdout instead of the table.")
@click.option("--runs", "runs", multiple=True, metavar="GLOB",
              help="Replay only the runs whose file path, file name or label matches GLOB (repeatable).")
@handle_errors
def command(campaign: str, params_file: str, out_dir: str, fail_under: float | None, as_json: bool,
            runs: tuple[str, ...] = (), strict: bool = False) -> None:
    """Replay every step, tracking, rigid, dynamic and frf run of CAMPAIGN on the parameters and score it.

    Closed-loop runs are simulated with their own controller, reference and compensation;
    open-loop runs are free-run on their logged u. Step runs are compared with the ideal
    sampled loop K kp/(s^2 + K kp) (oscillation frequency and envelope growth per cycle),
    tracking runs by their error before and after compensation starts.

    validate.json and validate.h5 replace the folder's earlier pair as one transaction, and the
    folder's report.html / report.pdf (which showed the earlier validation) go with it.
    validate.json records the sha256 of the params.json replayed.

    After the table comes the adequacy verdict (docs/adequacy.md): adequate, inadequate (and
    which finding says so) or undetermined; ``--strict`` makes an inadequate model exit 1.
    """
    from pathlib import Path

    from ..atomic import sha256_file
    from ..campaign import load_campaign
    from ..model.params import load_params
    from ..schema.names import VERDICT_INADEQUATE
    from ..validate import format_adequacy, format_table, validate_campaign, write_validation

    check_outputs(out_dir, campaign=campaign, outputs=("validate.json", "validate.h5"), inputs=(params_file,))
    loaded = load_campaign(campaign, select=runs or None)
    check_run_files(out_dir, loaded)
    with reading(params_file):
        params = load_params(params_file)
    result = validate_campaign(loaded, params, params_sha256=sha256_file(params_file),
                               params_source=str(params_file))
    paths = write_validation(result, out_dir)
    if as_json:
        click.echo(paths["json"].read_text(encoding="utf-8"), nl=False)
    else:
        click.echo(neutral(format_table(result, fail_under_percent=fail_under, units=loaded.units)))
        click.echo(neutral(format_adequacy(result.adequacy)))
    folder_params = Path(out_dir) / "params.json"
    if folder_params.is_file() and sha256_file(folder_params) != sha256_file(params_file):
        click.echo(f"warning: {folder_params} is not the params.json validated ({params_file}); a report of "
                   f"{out_dir} will say so", err=True)
    failed = False
    if fail_under is not None:
        failing = result.failing(fail_under)
        if failing:
            names = ", ".join(f"{r.file} ({r.fit_percent:.2f} %)" for r in failing)
            click.echo(f"fit under {fail_under:g} %: {names}", err=True)
            failed = True
    if strict and result.adequacy is not None and result.adequacy.verdict == VERDICT_INADEQUATE:
        click.echo(f"--strict: the model is inadequate ({len(result.adequacy.failed)} failed finding"
                   f"{'s' if len(result.adequacy.failed) != 1 else ''})", err=True)
        failed = True
    if failed:
        sys.exit(EXIT_CHECK_FAILED)
