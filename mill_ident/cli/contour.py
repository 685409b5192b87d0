"""`mill-ident contour`: two-axis contouring under PID and DSMCC on identified (or twin) axes (dissertation ch. 3).

Every argument is checked, every path sampled and every feed checked against the drive's
saturation before anything is simulated or written; a bad one is one ``error:`` line, exit 2.
"""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..errors import ContourError
from ._common import handle_errors


def _split(value: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [v.strip().lower() for v in value.split(",") if v.strip()]
    if not items:
        raise ContourError(f"--{what}: expected one or more of {', '.join(allowed)}, got {value!r}")
    for item in items:
        if item not in allowed:
            raise ContourError(f"--{what}: unknown {what.rstrip('s')} {item!r}; expected one of {', '.join(allowed)}")
    return list(dict.fromkeys(items))


@click.command("contour")
@click.option("--x", "x_file", type=click.Path(path_type=Path), default=None,
              help="params.json (a fit's or a twin truth) of the X axis; default with --suite: the chapter 3 twin.")
@click.option("--y", "y_file", type=click.Path(path_type=Path), default=None, help="params.json of the Y axis.")
@click.option("--path", "path_name", default="guitar", show_default=True,
              help="guitar, dogbone, circle (eq. 85) or a CSV knot file (x_mm,y_mm).")
@click.option("--feed", "feed_mm_s", type=float, default=None,
              help="Feed along the path, mm/s [default: 20; the circle: eq. 85's 37.7].")
@click.option("--controllers", default="pid,dsmcc", show_default=True, help="Comma-separated: pid, dsmcc.")
@click.option("--case", "case_names", default="nominal", show_default=True,
              help="Comma-separated: nominal, payload (4 kg on Y), step (3 V on X, 0.083-0.75 s).")
@click.option("--compensation/--no-compensation", default=False, show_default=True,
              help="Add the identified friction and ripple feedforward to both controllers.")
@click.option("--suite", "suite_name", default=None,
              help="Run a whole suite instead: 'dissertation' (Tables 5-6, figs. 38-40) or 'r3' "
                   "(ch. 4: X-Y-Z on the 3-D dog-bone, or --path FILE.csv of x,y,z knots).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the process noise.")
@click.option("--jobs", default=None, type=int, help="Threads over cases [default: the CPUs available].")
@click.option("--figures/--no-figures", default=True, show_default=True, help="Write the PNG figures.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Result folder: contour.json, contour.h5, contour-figures/.")
@handle_errors
def command(x_file, y_file, path_name, feed_mm_s, controllers, case_names, compensation, suite_name, seed, jobs,
            figures, out_dir) -> None:
    """Simulate X-Y contouring on the identified model under PID and DSMCC (dissertation ch. 3)."""
    from ..atomic import sha256_file
    from ..contour import axes as _axes
    from ..contour.cases import SUITES, CaseSpec, suite_specs
    from ..contour.checks import suite_checks
    from ..contour.outputs import contour_document, write_outputs
    from ..contour.pool import default_workers
    from ..contour.shapes import BUILTIN_PATHS
    from ..contour.simulate import CASES, CONTROLLERS, ContourSettings
    from ..contour.suite import run_cases
    from ..contour.tables import format_table

    start = time.perf_counter()
    if jobs is not None and jobs < 1:
        raise ContourError(f"--jobs must be >= 1, got {jobs}")
    if suite_name == "r3":  # dissertation ch. 4 (issue 13): X-Y-Z on the 3-D dog-bone or an x,y,z knot file
        _run_r3(out_dir, x_file=x_file, y_file=y_file, path=path_name, feed_mm_s=feed_mm_s, seed=seed, workers=jobs,
                figures=figures)
        return
    if suite_name is not None:
        if suite_name not in SUITES:
            raise ContourError(f"--suite: unknown suite {suite_name!r}; expected one of {', '.join(SUITES)}")
        specs = suite_specs(suite_name)
    else:
        if x_file is None or y_file is None:
            raise ContourError("--x and --y (params.json of each axis) are required without --suite")
        ctrls = _split(controllers, CONTROLLERS, "controllers")
        cases = _split(case_names, CASES, "case")
        if path_name not in BUILTIN_PATHS and not path_name.lower().endswith(".csv"):
            raise ContourError(f"--path: unknown path {path_name!r}; expected one of {', '.join(BUILTIN_PATHS)} "
                               f"or a CSV knot file")
        feed = feed_mm_s if feed_mm_s is not None else (None if path_name == "circle" else 20.0)
        specs = [CaseSpec(path_name, feed, case, ctrl) for case in cases for ctrl in ctrls]
    hashes = {}
    axes = {}
    for name, file in (("X", x_file), ("Y", y_file)):
        if file is None:
            axes[name] = ("twin", _axes.twin_axis(name))
        else:
            if not file.is_file():
                raise ContourError(f"--{name.lower()}: {file}: file not found")
            axes[name] = (file.name, _axes.load_axis(file, name))
            hashes[f"{name.lower()}:{file.name}"] = sha256_file(file)
    for spec in specs:
        if spec.path not in BUILTIN_PATHS and Path(spec.path).is_file():
            hashes[f"path:{Path(spec.path).name}"] = sha256_file(spec.path)
    settings = ContourSettings(compensation=compensation)
    results = run_cases(specs, axes["X"][1], axes["Y"][1], settings=settings, seed=seed, workers=jobs)
    elapsed = time.perf_counter() - start
    workers = jobs or default_workers(len(specs))
    document = contour_document(results, axes=axes, settings=settings, seed=seed, suite=suite_name,
                                input_hashes=hashes, runtime={"wall_time_s": round(elapsed, 3), "workers": workers})
    write_outputs(out_dir, results, document, figures=figures)
    click.echo(format_table(results))
    checks = suite_checks(results)
    if checks:
        click.echo("")
        _echo_checks(checks)
    if any(r.run.saturated_samples for r in results):
        click.echo("warning: some runs saturated the drive (see the 'sat' column)", err=True)
    click.echo(f"\nwrote {out_dir} ({len(results)} runs, {time.perf_counter() - start:.1f} s)")



def _echo_checks(checks) -> None:
    """One line per measured target (`contour.checks.Check`): ``[ok]`` or ``[MISS]``, name, text."""
    for c in checks:
        click.echo(f"[{'ok' if c.passed else 'MISS'}] {c.name}: {c.text}")


def _r3_axes(x_file, y_file, hashes: dict[str, str]) -> dict:
    """"X"/"Y"/"Z" -> (source, Params): --x/--y params.json (hashed into ``hashes``) or the twins; Z the twin."""
    from ..atomic import sha256_file
    from ..contour import axes as _axes
    from ..contour.r3_simulate import twin_axes_r3

    x_twin, y_twin, z_twin = twin_axes_r3()
    axes = {}
    for axis, file, twin in (("X", x_file, x_twin), ("Y", y_file, y_twin)):
        if file is None:
            axes[axis] = ("twin", twin)
        else:
            if not Path(file).is_file():
                raise ContourError(f"--{axis.lower()}: {file}: file not found")
            axes[axis] = (Path(file).name, _axes.load_axis(file, axis))
            hashes[f"{axis.lower()}:{Path(file).name}"] = sha256_file(file)
    axes["Z"] = ("twin", z_twin)
    return axes


def _run_r3(out_dir: Path, *, x_file, y_file, path: str | None, feed_mm_s: float | None, seed: int,
            workers: int | None, figures: bool) -> None:
    """``--suite r3``: the suite on the twins (or --x/--y params.json for X and Y; Z is the preset),
    printed as a table with issue 13's checks. ``path``: a CSV of x,y,z knots, or anything else for
    the built-in ``dogbone3d`` (--path defaults to a planar path). ``feed_mm_s`` None: 20 mm/s
    (ch. 4.6.1). Everything is checked before anything is written."""
    from ..atomic import sha256_file
    from ..contour.r3 import FEED_R3_MM_S, path_3d
    from ..contour.r3_suite import run_r3_suite

    name = path if (path is not None and str(path).lower().endswith(".csv")) else "dogbone3d"
    hashes: dict[str, str] = {}
    if name != "dogbone3d":
        if not Path(name).is_file():
            raise ContourError(f"{name}: knot file not found")
        path_3d(name)  # the knots are checked before any simulation
        hashes[f"path:{Path(name).name}"] = sha256_file(name)
    axes = _r3_axes(x_file, y_file, hashes)
    feed = FEED_R3_MM_S if feed_mm_s is None else float(feed_mm_s)
    result = run_r3_suite(out_dir, seed=seed, workers=workers, figures=figures, path=name, feed_mm_s=feed, axes=axes,
                          input_hashes=hashes)
    click.echo(result.table)
    click.echo("")
    _echo_checks(result.checks)
    click.echo(f"\nwrote {out_dir} ({len(result.results)} runs, {result.wall_time_s:.1f} s)")
