"""`mill-ident batch`: fit -> validate -> report over many campaigns, resumable, locally or on Dask."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ._common import EXIT_CHECK_FAILED, EXIT_OK, FINITE_FLOAT, SEED, handle_errors, neutral, reading


@click.command("batch")
@click.argument("root", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for one result folder per campaign, summary.csv and summary.html.")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Campaigns run at once (default: the number of cores).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True,
              help="Local worker processes, or a dask.distributed cluster (needs the 'dask' extra).")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Dask scheduler address (with --executor dask; default: a local cluster of --jobs workers).")
@click.option("--force", is_flag=True, help="Redo every campaign, even those with a complete, current result.")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="TOML file: 'seed', tables [ripple], [rigid], [static], [dynamic] as for `fit`, and [validate].")
@click.option("--seed", type=SEED, default=None, help="Seed of the particle swarms (>= 0).")
@click.option("--fail-under", "fail_under", type=FINITE_FLOAT, default=None, metavar="PERCENT",
              help="Exit 1 when a campaign's smallest replay fit % is under PERCENT.")
@click.option("--no-report", "no_report", is_flag=True, help="Fit and validate only: no report.html / report.pdf.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--strict", is_flag=True, help="Exit 1 when any campaign's fit raised a warning (summary column "
                                             "n_warnings).")
@handle_errors
def command(root: Path, out_dir: Path, jobs: int | None, executor: str, scheduler: str | None, force: bool,
            config_file: Path | None, seed: int | None, fail_under: float | None, no_report: bool,
            quiet: bool, strict: bool = False) -> None:
    """Fit, validate and report every campaign of ROOT into OUT/<campaign folder name>/.

    ROOT is a folder whose sub-folders with a campaign.toml are the campaigns, or a batch
    manifest: a TOML file with campaigns = ["path", ...], paths relative to it. A campaign
    whose complete result was made from the same inputs, settings and mill-ident version is
    skipped, and so is a failure on bad input while the campaign folder is unchanged (--force
    redoes both). A failing campaign is recorded in its OUT/<name>/batch.json and in summary.csv
    and does not stop the others. Exit code 0: all done; 1: a campaign failed (or fell under
    --fail-under); 2: ROOT or the options are unusable.
    """
    from ..atomic import check_output_folder
    from ..batch import load_batch_config, run_batch

    check_output_folder(out_dir)
    with reading(config_file or "config"):
        config, validate_settings = load_batch_config(config_file, seed)
    result = run_batch(root, out_dir, jobs=jobs, executor=executor, scheduler=scheduler, force=force,
                       config=config, validate_settings=validate_settings, report=not no_report,
                       fail_under=fail_under, progress=not quiet)
    width = max(len(o.name) for o in result.outcomes)
    below = set(result.below_threshold)
    for o in result.outcomes:
        if not o.ok:
            state = f"FAILED in {o.failed_stage}: {o.error}" + (" (recorded earlier)" if o.reused else "")
        else:
            state = "reused" if o.reused else f"ok ({o.seconds:.1f} s)"
            if o.name in below:
                state += f", replay fit under {fail_under:g} %"
        click.echo(neutral(f"{o.name:<{width}}  {state}"))
    n_ok = len(result.outcomes) - len(result.failed)
    click.echo(f"\n{len(result.outcomes)} campaigns ({result.n_reused} reused from an earlier batch): "
               f"{n_ok} ok, {len(result.failed)} failed; wrote {result.summary_csv} and {result.summary_html}")
    for o in result.failed:
        click.echo(neutral(f"failed {o.name} ({o.failed_stage}): {o.error}"), err=True)
    if below:
        click.echo(f"replay fit under {fail_under:g} %: {', '.join(sorted(below))}", err=True)
    warned = [(r["campaign"], r["n_warnings"]) for r in result.rows if r["n_warnings"]]
    for name, count in warned:
        click.echo(f"warnings {name}: {count} (summary.csv column 'warnings')", err=True)
    sys.exit(EXIT_CHECK_FAILED if result.exit_code or (strict and warned) else EXIT_OK)
