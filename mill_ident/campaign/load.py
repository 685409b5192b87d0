"""`load_campaign`: a campaign folder -> a checked `Campaign` in canonical units (campaign-format.md).

Per run, in this order: read the file (or the one-file-per-signal ``signals``, aligned on the
x file's time base by campaign/text_signals.py), apply ``scale`` (file -> declared units),
convert the declared units to the canonical ones (units.CampaignUnits: mm or deg, V or the
declared u), crop to ``window``, subtract the known load (u_eff = u - u_load), then check.
Runs with ``enabled = false``, or not matched by ``select`` (``--runs GLOB``), are not read;
`Campaign.excluded` lists them with the reason.
"""

from __future__ import annotations

import fnmatch
from dataclasses import replace
from pathlib import Path, PurePosixPath
from typing import Sequence

import numpy as np

from ..atomic import sha256_file
from ..errors import CampaignError
from ..units import CLOSED_LOOP_KINDS, CampaignUnits
from .checks import (check_compensation_from, check_frf, check_kind, check_length, check_magnitudes, check_time,
                     column_display, fail, soft_warnings)
from .manifest import MANIFEST_NAME, Manifest, RunEntry, check_control_period, read_manifest
from .model import Campaign, ControllerSpec, KnownLoad, Run
from .readers import RawTable, read_table

#: Native columns every run needs; ``r`` joins them on closed-loop kinds.
_REQUIRED = ("t", "u", "x")


def _similar_files(root: Path, file: str) -> str:
    import difflib

    target = root / file
    parent = target.parent if target.parent.is_dir() else root
    names = sorted(p.name for p in parent.iterdir() if p.is_file() and p.name != MANIFEST_NAME)
    match = difflib.get_close_matches(Path(file).name, names, n=1, cutoff=0.6)
    return f" (did you mean '{match[0]}'?)" if match else ""


def _signals_table(entry: RunEntry) -> tuple[RawTable, dict[str, str]]:
    """The run of a ``signals`` entry as one table on the x file's time base (text_signals.align_signals)."""
    from .text_signals import align_signals, read_signal

    signals = {name: read_signal(path, file) for name, (file, path) in entry.signals.items()}
    t, values = align_signals(signals, base="x")
    lines = signals["x"].lines
    columns = {"t": t, **values}
    hashes = {file: sha256_file(path) for name, (file, path) in entry.signals.items() if name != "x"}
    table = RawTable(format="text signals", columns=columns, found=tuple(columns),
                     row_label=lambda i: f"line {lines[i]} (of the x file)", row_number=lambda i: int(lines[i]))
    return table, hashes


def _convert_controller(controller: ControllerSpec | None, units: CampaignUnits) -> ControllerSpec | None:
    """Gains from declared to canonical units: u/x gains scale by u_factor / x_factor (pv's kp, 1/s, not)."""
    if controller is None or (units.x_factor == 1.0 and units.u_factor == 1.0):
        return controller
    ratio = units.u_factor / units.x_factor
    return replace(controller, kp=controller.kp * (1.0 if controller.type == "pv" else ratio),
                   ki=controller.ki * ratio, kd=controller.kd * ratio, kv=controller.kv * ratio)


def _load_run(root: Path, entry: RunEntry, encoder_resolution: float | None = None, *,
              units: CampaignUnits = CampaignUnits(), known_load: KnownLoad | None = None,
              u_limit: float | None = None) -> Run:
    """One run in canonical units (module docstring); ``encoder_resolution`` and ``u_limit`` already canonical."""
    file = entry.file
    if entry.signals:
        return _finish_run(root, entry, *_signals_table(entry), encoder_resolution=encoder_resolution,
                           units=units, known_load=known_load, u_limit=u_limit)
    if not entry.path.exists():
        raise fail(f"run file not found in the campaign folder{_similar_files(root, file)}", file=file)
    if not entry.path.is_file():
        raise fail("is not a file", file=file)
    natives = [n for n in entry.columns if n != "u_load" or (known_load is not None and known_load.type == "column")]
    displays = {n: column_display(n, entry.columns[n]) for n in natives}
    wanted: dict[str, str] = {}
    for native in natives:
        wanted.setdefault(entry.columns[native], displays[native])
    table = read_table(entry.path, file=file, wanted=wanted, group=entry.group)
    return _finish_run(root, entry, table, {}, encoder_resolution=encoder_resolution, units=units,
                       known_load=known_load, u_limit=u_limit)


def _finish_run(root: Path, entry: RunEntry, table: RawTable, other_hashes: dict[str, str], *,
                encoder_resolution: float | None, units: CampaignUnits, known_load: KnownLoad | None,
                u_limit: float | None) -> Run:
    file = entry.file
    signals = bool(entry.signals)
    column_load = known_load is not None and known_load.type == "column"
    required = list(_REQUIRED) + (["r"] if entry.kind in CLOSED_LOOP_KINDS else []) + (
        ["u_load"] if column_load else [])
    columns = ({n: n for n in table.columns} if signals else
               {n: c for n, c in entry.columns.items() if n != "u_load" or column_load})
    natives = list(columns)
    displays = {n: (f"'{n}' ({entry.signals[n][0]})" if signals and n in entry.signals else
                    column_display(n, columns[n])) for n in natives}
    warnings: list[str] = list(entry.warnings) + table.notes

    values: dict[str, np.ndarray] = {}
    for native in natives:
        name = columns[native]
        if name in table.columns:
            values[native] = table.columns[name]
    time_source = None  # where t came from when no column holds it
    if "t" not in values and values:
        n = next(iter(values.values())).size
        if table.time is not None and table.time.size == n:
            values["t"] = table.time
            time_source = table.time_source
            if entry.sample_time is not None and n > 1 and not np.isclose(
                    entry.sample_time, table.time[1] - table.time[0], rtol=1e-6):
                warnings.append(f"sample_time = {entry.sample_time:g} s in campaign.toml, but the file has "
                                f"{table.time_source}; using the file's")
        elif entry.sample_time is not None:
            values["t"] = entry.sample_time * np.arange(n, dtype=np.float64)
            time_source = f"sample_time = {entry.sample_time:g} s"
    for native in required:
        if native not in values:
            found = list(table.found)
            shown = ", ".join(f"'{f}'" for f in found[:30]) + (", ..." if len(found) > 30 else "")
            why = f" (a '{entry.kind}' run needs r, the reference position)" if native == "r" else ""
            if native == "u_load":
                why = " (known_load = { type = \"column\" } in campaign.toml: every run logs u_load)"
            if signals:
                raise fail(f"signals has no {native}{why}", file=file)
            if native == "t":
                why = " (and no sample_time in campaign.toml to make t from)"
            raise fail(f"missing column{why}; found: {shown or '(none)'}{table.missing_hint}",
                       file=file, column=displays[native])

    lengths = {native: v.size for native, v in values.items()}
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{displays[n]} {k}" for n, k in lengths.items())
        raise fail(f"columns have different lengths: {detail}", file=file)
    n_samples = lengths["t"]
    if n_samples == 0:
        raise fail("no data rows (empty run)", file=file)

    for native, vector in values.items():
        finite = np.isfinite(vector)
        if finite.all():
            continue
        i = int(np.argmin(finite))
        if table.explain_nonfinite is not None and not (native == "t" and time_source):
            detail = table.explain_nonfinite(i, columns[native])
        else:
            value = vector[i]
            detail = ("NaN" if np.isnan(value) else "Inf" if value > 0 else "-Inf") + \
                ": expected a finite number"
        raise fail(detail, file=file, where=table.row_label(i), column=displays[native],
                   row=table.row_number(i))

    for native, factor in entry.scale.items():
        if native in values:
            values[native] = values[native] * factor
        else:
            warnings.append(f"scale.{native} given, but the run has no {native} column")
    arrays: dict[str, np.ndarray] = {}
    for native, vector in values.items():
        vector = np.ascontiguousarray(vector, dtype=np.float64)
        if any(vector is other for other in arrays.values()):  # two natives mapped to one column
            vector = vector.copy()
        arrays[native] = vector
    arrays = _to_canonical(arrays, units)
    if entry.window is not None:
        arrays = _crop(arrays, entry.window, file=file)
        n_samples = arrays["t"].size
    u_load = None
    if known_load is not None:
        u_load = arrays.pop("u_load") if column_load else known_load.evaluate(arrays["x"], units)
        arrays["u"] = arrays["u"] - u_load
    limit = entry.u_limit * units.u_factor if entry.u_limit is not None else u_limit
    row_label, row_number = table.row_label, table.row_number
    if entry.window is not None:  # rows of the cropped run are offset in the file
        first = int(np.searchsorted(values["t"], entry.window[0], side="left"))
        row_label = (lambda i, f=first, g=table.row_label: g(i + f))
        row_number = (lambda i, f=first, g=table.row_number: g(i + f))
    table = replace(table, row_label=row_label, row_number=row_number)

    check_magnitudes(arrays, file=file, row_label=table.row_label, row_number=table.row_number,
                     displays=displays)  # issue 15: no value beyond a physical range (checks.py)
    t = arrays["t"]
    warnings += check_time(t, file=file, row_label=table.row_label, row_number=table.row_number,
                           column=displays["t"] if time_source is None else f"t (from {time_source})")
    check_length(n_samples, entry.kind, file=file, t=t)
    if n_samples > 1:
        check_control_period(entry, float(np.median(np.diff(t))))  # controller.period_s divides the interval
    check_compensation_from(t, entry.compensation_from, file=file)
    check_kind(entry.kind, x=arrays["x"], r=arrays.get("r"), encoder_resolution=encoder_resolution, file=file,
               displays=displays)
    # saturation is judged on the command the drive was sent: u + u_load
    u_sent = arrays["u"] + u_load if u_load is not None else arrays["u"]
    if entry.kind == "frf":
        warnings += check_frf(t=t, u=u_sent, x=arrays["x"], r=arrays["r"], excitation=entry.excitation,
                              encoder_resolution=encoder_resolution, u_limit=limit, file=file, x_unit=units.x,
                              u_unit=units.u_label)
    warnings += soft_warnings(kind=entry.kind, t=t, u=u_sent, x=arrays["x"], r=arrays.get("r"),
                              speed=entry.speed * units.x_factor if entry.speed is not None else None,
                              has_controller=entry.controller is not None, u_limit=limit,
                              u_unit=units.u_label, x_unit=units.x)
    return Run(file=file, kind=entry.kind, t=t, u=arrays["u"], x=arrays["x"], r=arrays.get("r"),
               u_comp=arrays.get("u_comp"), speed=entry.speed * units.x_factor if entry.speed is not None else None,
               load=entry.load, controller=_convert_controller(entry.controller, units),
               compensation=entry.compensation, compensation_from=entry.compensation_from, label=entry.label,
               sha256=sha256_file(entry.path), manifest=dict(entry.raw), warnings=tuple(warnings),
               source_format=table.format, u_load=u_load, u_limit=limit, signal_files=other_hashes,
               window=entry.window, excitation=entry.excitation)


def _to_canonical(arrays: dict[str, np.ndarray], units: CampaignUnits) -> dict[str, np.ndarray]:
    """x, r by units.x_factor; u, u_comp, u_load by units.u_factor (declared -> canonical)."""
    if units.x_factor == 1.0 and units.u_factor == 1.0:
        return arrays
    out = dict(arrays)
    for native in ("x", "r"):
        if native in out and units.x_factor != 1.0:
            out[native] = out[native] * units.x_factor
    for native in ("u", "u_comp", "u_load"):
        if native in out and units.u_factor != 1.0:
            out[native] = out[native] * units.u_factor
    return out


def _crop(arrays: dict[str, np.ndarray], window: tuple[float, float], *, file: str) -> dict[str, np.ndarray]:
    """The samples with window[0] <= t <= window[1]; an error when the window misses the run."""
    t = arrays["t"]
    t0, t1 = window
    if t0 > t[-1] or t1 < t[0]:
        raise fail(f"window = [{t0:g}, {t1:g}] s lies outside the run (t from {t[0]:.6g} s to {t[-1]:.6g} s)",
                   file=file)
    keep = (t >= t0) & (t <= t1)
    if np.count_nonzero(keep) < 2:
        raise fail(f"window = [{t0:g}, {t1:g}] s keeps fewer than 2 samples", file=file)
    return {k: np.ascontiguousarray(v[keep]) for k, v in arrays.items()}


def select_entries(manifest: Manifest, select: str | Sequence[str] | None = None
                   ) -> tuple[list[RunEntry], list[tuple[str, str]]]:
    """The entries to read and the excluded ones as (file, reason): ``enabled = false``, or
    matched by none of the ``select`` glob patterns (fnmatch on the file path, its name, or the
    label). A ``select`` that matches no run is a CampaignError naming it."""
    patterns = [select] if isinstance(select, str) else list(select or [])
    chosen: list[RunEntry] = []
    excluded: list[tuple[str, str]] = []
    for entry in manifest.runs:
        if not entry.enabled:
            excluded.append((entry.file, "enabled = false in campaign.toml"))
            continue
        if patterns:
            names = (entry.file, PurePosixPath(entry.file).name, entry.label)
            if not any(fnmatch.fnmatchcase(n, p) for p in patterns for n in names):
                excluded.append((entry.file, f"not selected by --runs {' '.join(patterns)}"))
                continue
        chosen.append(entry)
    if patterns and not chosen:
        raise CampaignError(f"{MANIFEST_NAME}: --runs {' '.join(patterns)} selects none of the "
                            f"{len(manifest.runs)} run(s) (matched against file paths, file names and labels)")
    if not chosen:
        raise CampaignError(f"{MANIFEST_NAME}: every run has enabled = false: nothing to work on")
    return chosen, excluded


def load_campaign(path: str | Path, *, select: str | Sequence[str] | None = None) -> Campaign:
    """Read and check a campaign folder (or its ``campaign.toml``): manifest, then every run.

    Returns the runs in the campaign's canonical units (t s; x, r mm, or deg on a rotary axis;
    u, u_comp V or the declared u unit, u the effective command u - u_load under a known load)
    as float64 contiguous arrays, in manifest order. select: ``--runs`` glob pattern(s) on file
    path, file name or label (None: every enabled run). Hard problems raise `CampaignError`
    naming the file, the line/sample or column and what was expected; soft ones are
    `Run.warnings` and, prefixed with the run's file, `Campaign.warnings`.
    """
    manifest = read_manifest(path)
    units = manifest.units
    resolution = manifest.encoder_resolution * units.x_factor if manifest.encoder_resolution else None
    u_limit = manifest.u_limit * units.u_factor if manifest.u_limit is not None else None
    entries, excluded = select_entries(manifest, select)
    runs = tuple(_load_run(manifest.root, entry, resolution, units=units, known_load=manifest.known_load,
                           u_limit=u_limit) for entry in entries)
    warnings = list(manifest.warnings)
    files = [run.file for run in runs]
    for run in runs:
        where = run.file if files.count(run.file) == 1 else f"{run.file} ({run.label})"
        warnings += [f"{where}: {w}" for w in run.warnings]
    return Campaign(root=manifest.root, name=manifest.name, axis=manifest.axis,
                    encoder_resolution=resolution, runs=runs,
                    manifest=dict(manifest.document), manifest_sha256=manifest.sha256, warnings=tuple(warnings),
                    units=units, u_limit=u_limit, known_load=manifest.known_load, known=manifest.known,
                    excluded=tuple(excluded))
