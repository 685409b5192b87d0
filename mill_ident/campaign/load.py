"""`load_campaign`: a campaign folder -> a checked `Campaign` in native units (campaign-format.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import sha256_file
from ..units import CLOSED_LOOP_KINDS
from .checks import (check_compensation_from, check_kind, check_length, check_time, column_display, fail,
                     soft_warnings)
from .manifest import MANIFEST_NAME, RunEntry, read_manifest
from .model import Campaign, Run
from .readers import read_table

#: Native columns every run needs; ``r`` joins them on closed-loop kinds.
_REQUIRED = ("t", "u", "x")


def _similar_files(root: Path, file: str) -> str:
    import difflib

    target = root / file
    parent = target.parent if target.parent.is_dir() else root
    names = sorted(p.name for p in parent.iterdir() if p.is_file() and p.name != MANIFEST_NAME)
    match = difflib.get_close_matches(Path(file).name, names, n=1, cutoff=0.6)
    return f" (did you mean '{match[0]}'?)" if match else ""


def _load_run(root: Path, entry: RunEntry, encoder_resolution: float | None = None) -> Run:
    file = entry.file
    if not entry.path.exists():
        raise fail(f"run file not found in the campaign folder{_similar_files(root, file)}", file=file)
    if not entry.path.is_file():
        raise fail("is not a file", file=file)
    required = list(_REQUIRED) + (["r"] if entry.kind in CLOSED_LOOP_KINDS else [])
    natives = list(entry.columns)  # t, u, x, r, u_comp
    displays = {n: column_display(n, entry.columns[n]) for n in natives}
    wanted: dict[str, str] = {}
    for native in natives:
        wanted.setdefault(entry.columns[native], displays[native])
    table = read_table(entry.path, file=file, wanted=wanted, group=entry.group)
    warnings: list[str] = list(entry.warnings) + table.notes

    values: dict[str, np.ndarray] = {}
    for native in natives:
        name = entry.columns[native]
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
            detail = table.explain_nonfinite(i, entry.columns[native])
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

    t = arrays["t"]
    warnings += check_time(t, file=file, row_label=table.row_label, row_number=table.row_number,
                           column=displays["t"] if time_source is None else f"t (from {time_source})")
    check_length(n_samples, entry.kind, file=file)
    check_compensation_from(t, entry.compensation_from, file=file)
    check_kind(entry.kind, x=arrays["x"], r=arrays.get("r"), encoder_resolution=encoder_resolution, file=file,
               displays=displays)
    warnings += soft_warnings(kind=entry.kind, t=t, u=arrays["u"], x=arrays["x"], r=arrays.get("r"),
                              speed=entry.speed, has_controller=entry.controller is not None)
    return Run(file=file, kind=entry.kind, t=t, u=arrays["u"], x=arrays["x"], r=arrays.get("r"),
               u_comp=arrays.get("u_comp"), speed=entry.speed, load=entry.load, controller=entry.controller,
               compensation=entry.compensation, compensation_from=entry.compensation_from, label=entry.label,
               sha256=sha256_file(entry.path), manifest=dict(entry.raw), warnings=tuple(warnings),
               source_format=table.format)


def load_campaign(path: str | Path) -> Campaign:
    """Read and check a campaign folder (or its ``campaign.toml``): manifest, then every run.

    Returns the runs in native units (t s, u V, x mm, r mm, u_comp V) as float64 contiguous
    arrays, in manifest order. Hard problems raise `CampaignError` naming the file, the
    line/sample or column and what was expected; soft ones are `Run.warnings` and, prefixed
    with the run's file, `Campaign.warnings`.
    """
    manifest = read_manifest(path)
    runs = tuple(_load_run(manifest.root, entry, manifest.encoder_resolution) for entry in manifest.runs)
    warnings = list(manifest.warnings)
    files = [run.file for run in runs]
    for run in runs:
        where = run.file if files.count(run.file) == 1 else f"{run.file} ({run.label})"
        warnings += [f"{where}: {w}" for w in run.warnings]
    return Campaign(root=manifest.root, name=manifest.name, axis=manifest.axis,
                    encoder_resolution=manifest.encoder_resolution, runs=runs,
                    manifest=dict(manifest.document), manifest_sha256=manifest.sha256, warnings=tuple(warnings))
