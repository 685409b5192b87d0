"""A one-screen summary of a loaded campaign: what `mill-ident inspect` prints."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..units import DEFAULT_UNITS, INSPECT_SPEED_WINDOW_S, CampaignUnits
from .model import Campaign, Excitation, Run


@dataclass(frozen=True)
class InspectRow:
    """One run in numbers, in the campaign's canonical units (the key names keep the linear axis's
    mm and V suffixes for compatibility: on a rotary axis travel_mm is in deg, u_min_V in the
    campaign's u unit; `InspectReport.units` and params.json ``units`` say which)."""

    file: str
    kind: str
    label: str
    format: str
    samples: int
    sample_time_ms: float
    duration_s: float
    travel_mm: float  # max(x) - min(x)
    speed_min_mm_s: float  # of the smoothed encoder differences
    speed_max_mm_s: float
    u_min_V: float
    u_max_V: float
    warnings: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: one row of ``mill-ident inspect --json`` (and of params.json's campaign_summary)."""
        return {"file": self.file, "kind": self.kind, "label": self.label, "format": self.format,
                "samples": self.samples, "sample_time_ms": self.sample_time_ms, "duration_s": self.duration_s,
                "travel_mm": self.travel_mm, "speed_min_mm_s": self.speed_min_mm_s,
                "speed_max_mm_s": self.speed_max_mm_s, "u_min_V": self.u_min_V, "u_max_V": self.u_max_V,
                "warnings": list(self.warnings)}


_HEADERS = ("file", "kind", "samples", "T (ms)", "duration (s)", "travel (mm)", "speed (mm/s)", "u (V)",
            "warnings")


def headers(units: CampaignUnits = DEFAULT_UNITS) -> tuple[str, ...]:
    """The table's column headers in the campaign's units."""
    return tuple(units.label(h) for h in _HEADERS)


@dataclass(frozen=True)
class InspectReport:
    """Per-run summary of a campaign, with every warning the checks raised."""

    name: str
    axis: str | None
    root: Path
    encoder_resolution: float | None
    rows: tuple[InspectRow, ...]
    warnings: tuple[str, ...]  # campaign-level, then each run's prefixed with its file
    units: CampaignUnits = DEFAULT_UNITS
    excluded: tuple[tuple[str, str], ...] = ()  # (file, reason) of runs left out by the user
    #: (file, its ``excitation`` table or None when not given) of every frf run, in file order
    excitations: tuple[tuple[str, Excitation | None], ...] = ()

    @property
    def usable(self) -> bool:
        """True when the campaign has runs to work on (loading already refused bad ones)."""
        return len(self.rows) > 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (what ``mill-ident inspect --json`` prints)."""
        out = {"name": self.name, "axis": self.axis, "root": str(self.root),
               "encoder_resolution_mm": self.encoder_resolution, "usable": self.usable,
               "runs": [row.to_dict() for row in self.rows], "warnings": list(self.warnings)}
        if not self.units.is_default:
            out["units"] = self.units.to_dict()
        if self.excluded:
            out["excluded"] = [{"file": f, "reason": why} for f, why in self.excluded]
        if self.excitations:
            out["excitations"] = [{"file": f, "excitation": e.to_dict() if e is not None else None}
                                  for f, e in self.excitations]
        return out

    def to_table(self) -> str:
        """Fixed-width text table, one line per run, units in the headers, warnings below."""
        cells = [headers(self.units)]
        for row in self.rows:
            cells.append((row.file, row.kind, str(row.samples), f"{row.sample_time_ms:.4g}",
                          f"{row.duration_s:.4g}", f"{row.travel_mm:.4g}",
                          f"{row.speed_min_mm_s:.3g} .. {row.speed_max_mm_s:.3g}",
                          f"{row.u_min_V:.3g} .. {row.u_max_V:.3g}", str(len(row.warnings))))
        widths = [max(len(line[k]) for line in cells) for k in range(len(_HEADERS))]
        numeric = {2, 3, 4, 5, 8}

        def fmt(line: tuple[str, ...]) -> str:
            return "  ".join(c.rjust(w) if k in numeric else c.ljust(w)
                             for k, (c, w) in enumerate(zip(line, widths))).rstrip()

        axis = f", axis {self.axis}" if self.axis else ""
        resolution = (f", encoder {self.encoder_resolution * 1e3:g} {self.units.label('µm')}/count"
                      if self.encoder_resolution else "")
        u = self.units
        kind = (f", {u.axis_type} axis, x in {u.x}, u in {u.u_label} (declared {u.declared_x}, {u.declared_u})"
                if not u.is_default else "")
        lines = [f"campaign '{self.name}'{axis}{kind}{resolution}: {len(self.rows)} runs in {self.root}", "",
                 fmt(cells[0]), "  ".join("-" * w for w in widths)]
        lines += [fmt(line) for line in cells[1:]]
        if self.excitations:
            lines += ["", f"frf excitation ({len(self.excitations)} run{'s' if len(self.excitations) != 1 else ''}):"]
            lines += [f"  - {file}: {e.describe() if e is not None else 'not given (unknown)'}"
                      for file, e in self.excitations]
        if self.excluded:
            lines += ["", f"runs left out ({len(self.excluded)}):"]
            lines += [f"  - {file}: {why}" for file, why in self.excluded]
        if self.warnings:
            lines += ["", f"warnings ({len(self.warnings)}):"]
            lines += [f"  - {w}" for w in self.warnings]
        else:
            lines += ["", "no warnings"]
        return "\n".join(lines) + "\n"


def smoothed_speed(run: Run, window_s: float = INSPECT_SPEED_WINDOW_S) -> np.ndarray:
    """Speed, mm/s, from encoder differences ``diff(x)/diff(t)`` under a moving average of ``window_s``."""
    speed = np.diff(run.x) / np.diff(run.t)
    window = int(round(window_s / run.sample_time)) if run.sample_time > 0 else 1
    window = max(1, min(window, speed.size))
    if window == 1:
        return speed
    return np.convolve(speed, np.full(window, 1.0 / window), mode="valid")


def _row(run: Run) -> InspectRow:
    speed = smoothed_speed(run)
    return InspectRow(file=run.file, kind=run.kind, label=run.label or Path(run.file).stem,
                      format=run.source_format, samples=run.n_samples, sample_time_ms=run.sample_time * 1e3,
                      duration_s=run.duration, travel_mm=float(np.max(run.x) - np.min(run.x)),
                      speed_min_mm_s=float(np.min(speed)), speed_max_mm_s=float(np.max(speed)),
                      u_min_V=float(np.min(run.u)), u_max_V=float(np.max(run.u)), warnings=tuple(run.warnings))


def inspect_campaign(campaign: Campaign) -> InspectReport:
    """Summarise ``campaign`` run by run (see `InspectRow` for the quantities and units)."""
    return InspectReport(name=campaign.name, axis=campaign.axis, root=Path(campaign.root),
                         encoder_resolution=campaign.encoder_resolution,
                         rows=tuple(_row(run) for run in campaign.runs), warnings=tuple(campaign.warnings),
                         units=campaign.units,
                         excluded=tuple(campaign.excluded),
                         excitations=tuple((run.file, run.excitation) for run in campaign.runs if run.kind == "frf"))
