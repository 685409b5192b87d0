"""`mill-ident fit`: identify ripple, motor constant and LuGre friction of a campaign."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from ..campaign import load_campaign
from ..identify.pipeline import FitConfig, fit
from ..schema.fit import FitDocument, fit_artifacts, write_fit
from ._common import SEED, check_outputs, check_run_files, handle_errors, neutral


def load_config(path: Path | None, seed: int | None) -> FitConfig:
    """The fit settings of a TOML file (none: the defaults), with ``seed`` overriding the file's."""
    data: dict = {}
    if path is not None:
        from ..identify._settings import read_config_file

        data = read_config_file(path)  # names the file on unreadable, non-UTF-8 or bad TOML (issue 15)
    config = FitConfig.from_mapping(data, source=str(path) if path else "config")
    if seed is not None:
        from dataclasses import replace

        config = replace(config, seed=seed)
    return config


def with_intervals(config: FitConfig, intervals: bool | None) -> FitConfig:
    """``config`` with the interval step as ``--intervals`` / ``--no-intervals`` says (None: as configured).

    --intervals keeps a configured "bootstrap" or "delta" and turns "none" into "bootstrap";
    --no-intervals sets "none" (the point fit alone: only the stages' own intervals).
    """
    if intervals is None:
        return config
    from dataclasses import replace

    current = config.intervals.method
    method = ("bootstrap" if current == "none" else current) if intervals else "none"
    return replace(config, intervals=replace(config.intervals, method=method))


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


#: What `fit` writes into --out, and what it removes there when stale (schema.fit.stale_after_fit).
OUTPUTS = ("params.json", "fit.h5")
STALE = ("validate.json", "validate.h5", "report.html", "report.pdf")

#: Mark of a parameter the campaign does not determine (params.json ``poorly_determined``).
FLAG_MARK = "!"


def summary_table(document: FitDocument) -> str:
    """The identified parameters with units, standard deviations and intervals (registry order),
    a ``!`` on each parameter the campaign does not determine with the reasons under the table,
    what each stage did, the runs the user left out (`excluded_lines`) and the warnings."""
    level = document.interval_level
    interval_header = f"{100 * level:g} % interval" if level is not None else "interval"
    rows = [(f"{p.label} {FLAG_MARK}" if p.flag else p.label, f"{p.value:.6g}",
             f"{p.std:.2g}" if p.std is not None else "", p.interval_text(), document.unit_of(p.spec))
            for p in document.parameter_values()]
    header = ("parameter", "value", "std", interval_header, "unit")
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    if level is not None:
        method = document.interval_method
        lines.append(f"intervals: {100 * level:g} %" + (f", {method}" if method else ""))
    flags = document.flags()
    if flags:
        lines.append("")
        lines += [f"{FLAG_MARK} poorly determined: {spec.qualified} — {reason}" for spec, reason in flags]
    lines.append("")
    seconds = document.provenance.runtime["stage_seconds"]
    for name, stage in document.stages.items():
        if stage.ran:
            state = f"ok ({seconds[name]:.1f} s)" if stage.success else f"NOT USABLE: {stage.message}"
        else:
            state = f"skipped: {stage.reason}"
        lines.append(f"stage {name:8s} {state}")
    lines += excluded_lines(document)
    lines += static_map_lines(document)
    lines += warnings_lines(document)
    return "\n".join(lines)


def excluded_lines(document: FitDocument) -> list[str]:
    """One line per run the user left out (params.json ``excluded``): ``run dyn2.csv not used:
    enabled = false in campaign.toml``; nothing when every run was used. These runs were left out
    on purpose (``enabled = false``, ``--runs``): information, not warnings, so they do not make
    ``--strict`` exit 1 (issue 14)."""
    if not document.excluded:
        return []
    return [""] + [f"run {file} not used: {why}" for file, why in document.excluded]


def static_map_lines(document: FitDocument) -> list[str]:
    """The static map form and the information-criterion scores (identify/static.py), when the
    fit chose among forms or the form is not model.md's; nothing otherwise."""
    static = document.results.static
    selection = static.map_selection if static is not None else None
    if selection is None:
        return []
    out = [f"\nstatic map: {selection.form} ({selection.reason})"]
    crit = selection.criterion
    u = document.units.u_label if not document.units.is_default else "V"
    for s in selection.scores:
        mark = "*" if s.form == selection.form else " "
        out.append(f"  {mark} {s.form:12s} k={s.k}  RSS={s.rss_V2:.4g} {u}²  AIC={s.aic:.1f}  "
                   f"BIC={s.bic:.1f}" + ("" if crit == "bic" else f"  ({crit.upper()} chooses)"))
    return out


def warnings_lines(document: FitDocument) -> list[str]:
    """The fit's warnings (params.json ``warnings``), one per line, after the units line (issue 14)."""
    out = []
    if not document.units.is_default:
        u = document.units
        out.append(f"\nunits: {u.axis_type} axis, x in {u.x}, u in {u.u_label} (declared {u.declared_x}, "
                   f"{u.declared_u})")
    if document.warnings:
        out.append(f"\nwarnings ({len(document.warnings)}):")
        out += [f"  - {w.line()}" for w in document.warnings]
    return out


@click.command("fit")
@click.argument("campaign", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for params.json and fit.h5.")
@click.option("--seed", type=SEED, default=None, help="Seed of the particle swarms, >= 0 (default: config's, else 0).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="TOML file: 'seed', tables [ripple], [rigid], [static], [dynamic] of stage settings and "
                   "[intervals].")
@click.option("--intervals/--no-intervals", "intervals", default=None,
              help="Compute the 0.95 intervals by the parametric bootstrap (the default, or the config's "
                   "[intervals] method), or skip the interval step (only the stages' own intervals).")
@click.option("--json", "as_json", is_flag=True, help="Print params.json to stdout instead of the table.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@click.option("--runs", "runs", multiple=True, metavar="GLOB",
              help="Fit only the runs whose file path, file name or label matches GLOB (repeatable).")
@click.option("--strict", is_flag=True, help="Exit 1 when the fit raised any warning (they are listed). Runs left "
                                             "out by enabled = false or --runs are not warnings.")
@handle_errors
def command(campaign: Path, out_dir: Path, seed: int | None, config_file: Path | None, intervals: bool | None,
            as_json: bool, quiet: bool, runs: tuple[str, ...] = (), strict: bool = False) -> None:
    """Identify the force ripple, motor constant and LuGre friction of CAMPAIGN (dissertation 2.3-2.5).

    params.json and fit.h5 replace the folder's earlier pair as one transaction; a validation
    of other parameters and the earlier report in OUT are removed with it (they would be stale).
    Each run left out (enabled = false in campaign.toml, or not matched by --runs) is listed as
    "run FILE not used: REASON" and kept in params.json "excluded"; being deliberate, these are
    information, not warnings: --strict exits 1 on warnings only.
    """
    check_outputs(out_dir, campaign=campaign, outputs=OUTPUTS, inputs=(config_file,))
    config = with_intervals(load_config(config_file, seed), intervals)
    loaded = load_campaign(campaign, select=runs or None)
    check_run_files(out_dir, loaded)
    bars = _Bars(enabled=not quiet)
    try:
        result = fit(loaded, config, progress=bars)
    finally:
        bars.close()
    document = FitDocument.from_result(result)
    before = {name for name in STALE if (out_dir / name).exists()}
    paths = write_fit(document, out_dir, artifacts=fit_artifacts(result))
    removed = sorted(name for name in before if not (out_dir / name).exists())
    if as_json:
        click.echo(json.dumps(document.to_dict(), indent=2))
    else:
        click.echo(neutral(summary_table(document)))
        click.echo(f"\nwrote {paths['params']} and {paths['artifacts']}")
    if removed:
        click.echo(f"removed the stale {', '.join(removed)} of the earlier fit from {out_dir}", err=as_json)
    if strict and document.warnings:
        click.echo(f"--strict: {len(document.warnings)} warning(s)", err=True)
        sys.exit(1)
