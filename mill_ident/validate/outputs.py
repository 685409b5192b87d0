"""What `validate` leaves behind: validate.json (metrics, provenance), validate.h5 (signals), a table."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import h5py
import numpy as np

from ..atomic import atomic_path, write_json_atomic
from .replay import RunValidation, ValidationResult

JSON_NAME = "validate.json"
H5_NAME = "validate.h5"


def h5_group_name(index: int, run: RunValidation) -> str:
    """HDF5 group of a run: its position and file name with anything but [A-Za-z0-9._-] as '_'."""
    return f"{index:03d}_{re.sub(r'[^A-Za-z0-9._-]', '_', run.file)}"


def validation_dict(result: ValidationResult) -> dict:
    """validate.json's content: `ValidationResult.to_dict` with each run's HDF5 group named."""
    data = result.to_dict()
    for index, (run, entry) in enumerate(zip(result.runs, data["runs"])):
        entry["group"] = h5_group_name(index, run)
    data["signals_file"] = H5_NAME
    return data


def write_validation(result: ValidationResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``out_dir/validate.json`` and ``out_dir/validate.h5``, each atomically; return their paths.

    validate.h5 has one group per run (see `h5_group_name`, attributes ``file``, ``kind``,
    ``mode``, ``fit_percent``, ``fit_signal``) with datasets t_s, x_measured_mm, x_replayed_mm,
    u_measured_V, u_replayed_V, r_mm (closed-loop runs), u_comp_measured_V (when the run
    logged it), u_comp_replayed_V (closed loop) and x_ideal_mm (step runs under P control).
    validate.json names each run's group in its row (``group``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, h5_path = out / JSON_NAME, out / H5_NAME
    with atomic_path(h5_path) as tmp:
        with h5py.File(tmp, "w") as h5:
            h5.attrs["schema"] = "mill-ident/validate-signals/1"
            h5.attrs["campaign"] = result.campaign
            for index, run in enumerate(result.runs):
                group = h5.create_group(h5_group_name(index, run))
                replay = run.replay
                group.attrs["file"] = run.file
                group.attrs["kind"] = run.kind
                group.attrs["mode"] = replay.mode
                group.attrs["fit_signal"] = run.fit_signal
                group.attrs["fit_percent"] = run.fit_percent
                columns = {"t_s": replay.t, "x_measured_mm": replay.x_measured,
                           "x_replayed_mm": replay.x_replayed, "u_measured_V": replay.u_measured,
                           "u_replayed_V": replay.u_replayed}
                if replay.r is not None:
                    columns["r_mm"] = replay.r
                if replay.u_comp_measured is not None:
                    columns["u_comp_measured_V"] = replay.u_comp_measured
                if replay.u_comp_replayed is not None:
                    columns["u_comp_replayed_V"] = replay.u_comp_replayed
                if run.x_ideal is not None:
                    columns["x_ideal_mm"] = run.x_ideal
                for name, values in columns.items():
                    group.create_dataset(name, data=np.asarray(values, dtype=np.float64), compression="gzip",
                                         compression_opts=4, shuffle=True)
    write_json_atomic(json_path, validation_dict(result))
    return {"json": json_path, "h5": h5_path}


def dumps_validation(result: ValidationResult) -> str:
    """validate.json as text (what ``--json`` prints)."""
    return json.dumps(validation_dict(result), indent=2, allow_nan=False)


def _num(value: float | None, fmt: str) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return format(value, fmt)


def format_table(result: ValidationResult, *, fail_under_percent: float | None = None) -> str:
    """A plain-text table: one line per run, then the oscillation and tracking tests."""
    lines = [f"validation of campaign {result.campaign!r} ({len(result.runs)} runs)"]
    header = (f"{'file':<28} {'kind':<9} {'mode':<11} {'fit %':>8} {'on':>2} {'rmse mm':>10} {'max mm':>10} "
              f"{'fit u %':>8}")
    lines += [header, "-" * len(header)]
    for run in result.runs:
        fit = run.fit
        flag = ""
        if fail_under_percent is not None and run in result.failing(fail_under_percent):
            flag = "  < fail-under"
        lines.append(f"{run.file[:28]:<28} {run.kind:<9} {run.replay.mode:<11} {_num(fit.fit_percent, '8.2f'):>8} "
                     f"{run.fit_signal:>2} {_num(fit.rmse, '10.3g'):>10} {_num(fit.max_error, '10.3g'):>10} "
                     f"{_num(run.u.fit_percent if run.u else None, '8.2f'):>8}{flag}")
    for run in result.runs:
        if run.step is not None:
            s = run.step
            lines.append(f"oscillation {run.file}: f measured {_num(s.measured.frequency_hz, '.4g')} Hz, "
                         f"replayed {_num(s.replayed.frequency_hz, '.4g')} Hz, "
                         f"ideal {_num(s.ideal.frequency_hz if s.ideal else None, '.4g')} Hz; "
                         f"envelope per cycle measured {_num(s.measured.growth_per_cycle, '+.4f')}, "
                         f"replayed {_num(s.replayed.growth_per_cycle, '+.4f')}, "
                         f"ideal {_num(s.reference_growth, '+.4f')} "
                         f"(tolerance ±{s.envelope_tolerance_per_cycle:g}): envelope_ok {s.envelope_ok}")
        if run.tracking is not None:
            tr = run.tracking
            lines.append(f"tracking {run.file}: rms e before/after measured {tr.measured.rms_before_mm:.3g}/"
                         f"{tr.measured.rms_after_mm:.3g} mm (x{_num(tr.measured.reduction_rms, '.3g')}), "
                         f"replayed {tr.replayed.rms_before_mm:.3g}/{tr.replayed.rms_after_mm:.3g} mm "
                         f"(x{_num(tr.replayed.reduction_rms, '.3g')})")
        for note in run.notes:
            lines.append(f"note {run.file}: {note}")
    if result.skipped:
        kinds: dict[str, int] = {}
        for _, kind, _ in result.skipped:
            kinds[kind] = kinds.get(kind, 0) + 1
        counts = ", ".join(f"{n} {kind}" for kind, n in kinds.items())
        lines.append(f"not validated: {counts} run{'s' if len(result.skipped) > 1 else ''} (kinds not replayed)")
    lines.append("fit on: x = position, e = tracking error r - x")
    return "\n".join(lines)
