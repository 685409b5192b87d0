"""Typed, validated campaign data: what every stage receives (campaign-format.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..identify.known import NO_KNOWN, KnownParameters
from ..units import DEFAULT_UNITS, U_SATURATION_V, CampaignUnits


@dataclass(frozen=True)
class ControllerSpec:
    """A run's feedback law (campaign-format.md ``controller``).

    ``type`` is one of p, pi, pd, pid (gains kp V/mm, ki V/(mm s), kd V s/mm) or pv
    (kp 1/s, kv V s/mm). Absent gains are 0.

    ``period_s``: s, the period the loop ran at when it is shorter than the logged sample
    interval (a drive closing its loop at 1 ms, logged every 15 ms; the run's median sample
    interval is a whole multiple of it). None: the loop ran at the run's sample time.
    """

    type: str
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    kv: float = 0.0
    period_s: float | None = None  # s; None: the run's sample time


@dataclass(frozen=True)
class KnownLoad:
    """A known load subtracted from u before any stage sees it (campaign-format.md ``known_load``).

    type "gravity": u_load(x) = amplitude * sin(x + phase) on a rotary axis (x and phase in rad);
    "constant": u_load = value; "column": each run's logged ``u_load`` column. amplitude and
    value are in the campaign's declared u unit, phase in its declared x unit, as written in
    campaign.toml (`evaluate` takes canonical x and gives canonical u).
    """

    type: str
    amplitude: float = 0.0
    phase: float = 0.0
    value: float = 0.0

    def evaluate(self, x: np.ndarray, units: CampaignUnits = DEFAULT_UNITS) -> np.ndarray:
        """u_load (canonical u unit) at the canonical positions ``x`` (mm or deg); not for "column"."""
        x = np.asarray(x, dtype=np.float64)
        if self.type == "gravity":
            phase_deg = self.phase * units.x_factor  # declared x unit -> deg
            return units.u_factor * self.amplitude * np.sin(np.deg2rad(x + phase_deg))
        if self.type == "constant":
            return np.full(x.shape, units.u_factor * self.value)
        raise ValueError("a 'column' known load is read from the runs, not evaluated")

    def to_dict(self) -> dict[str, Any]:
        """As campaign.toml writes it."""
        if self.type == "gravity":
            return {"type": "gravity", "amplitude": self.amplitude, "phase": self.phase}
        if self.type == "constant":
            return {"type": "constant", "value": self.value}
        return {"type": "column"}


@dataclass(frozen=True)
class Excitation:
    """What an frf run added to its loop (campaign-format.md ``excitation``).

    signal: "multisine", "chirp", "prbs" or "noise" (units.EXCITATION_SIGNALS). added_to:
    "reference" (r carries it) or "command" (added to u after the controller). f_min_hz,
    f_max_hz: Hz, the band it covers. period_s: s, its period when it repeats (a multisine's
    lines lie on multiples of 1/period_s); None when it does not. start_s: s, in the run's own
    time t, where the first whole period meant for analysis begins (after the loop settled);
    None: at the run's first sample.
    """

    signal: str
    added_to: str
    f_min_hz: float
    f_max_hz: float
    period_s: float | None = None  # s
    start_s: float | None = None  # s, in the run's t

    def to_dict(self) -> dict[str, Any]:
        """As campaign.toml writes it (absent keys left out)."""
        out: dict[str, Any] = {"signal": self.signal, "added_to": self.added_to, "f_min_hz": self.f_min_hz,
                               "f_max_hz": self.f_max_hz}
        if self.period_s is not None:
            out["period_s"] = self.period_s
        if self.start_s is not None:
            out["start_s"] = self.start_s
        return out

    def describe(self) -> str:
        """One line for a person: ``multisine on the reference, 1-200 Hz, period 1 s from t = 1 s``."""
        text = f"{self.signal} on the {self.added_to}, {self.f_min_hz:g}-{self.f_max_hz:g} Hz"
        if self.period_s is not None:
            text += f", period {self.period_s:g} s"
        if self.start_s is not None:
            text += f" from t = {self.start_s:g} s"
        return text


@dataclass(frozen=True, eq=False)
class Run:
    """One logged experiment, in the campaign's canonical units (t s; x, r mm, or deg on a rotary
    axis; u, u_comp, u_load V or the declared u unit, units.CampaignUnits).

    ``u`` is the effective command u - u_load when the campaign declares a known load (the raw
    command is ``u + u_load``); ``u_load`` is None without one.
    """

    file: str  # path relative to the campaign folder, as in campaign.toml
    kind: str
    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    r: np.ndarray | None = None
    u_comp: np.ndarray | None = None
    speed: float | None = None  # mm/s commanded (ripple, static)
    load: str | None = None
    controller: ControllerSpec | None = None
    compensation: bool | None = None
    compensation_from: float | None = None  # s
    label: str | None = None
    sha256: str = ""
    manifest: Mapping[str, Any] = field(default_factory=dict)  # every key of the [[runs]] entry
    warnings: tuple[str, ...] = ()  # soft problems found by the campaign checks
    source_format: str = ""  # e.g. "CSV", "HDF5", "MATLAB v5", "MATLAB v7.3", "TDMS", "Parquet", "text"
    u_load: np.ndarray | None = None  # the known load subtracted from u (canonical u unit)
    u_limit: float | None = None  # drive limit, canonical u unit (the run's, else the campaign's); None: 10 V
    signal_files: Mapping[str, str] = field(default_factory=dict)  # other files of a `signals` run -> sha256
    window: tuple[float, float] | None = None  # s: the crop applied to the file's samples
    #: what an frf run added to its loop; None: not said (every other kind, or an frf run without the table)
    excitation: Excitation | None = None

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    @property
    def sample_time(self) -> float:
        """Median sample interval, s."""
        return float(np.median(np.diff(self.t)))

    @property
    def drive_limit(self) -> float:
        """The drive's limit, canonical u unit: ``u_limit``, else units.U_SATURATION_V (10 V)."""
        return U_SATURATION_V if self.u_limit is None else float(self.u_limit)

    @property
    def duration(self) -> float:
        """s."""
        return float(self.t[-1] - self.t[0])

    def compensation_mask(self) -> np.ndarray:
        """Per sample: was the identified feedforward active (``compensation`` / ``compensation_from``)."""
        if self.compensation_from is not None:
            return self.t >= self.compensation_from
        return np.full(self.t.shape, bool(self.compensation))


@dataclass(frozen=True, eq=False)
class Campaign:
    """A campaign folder read and checked: manifest fields and its runs in file order."""

    # Parallel to manifest.Manifest's fields on purpose: there as declared, here in canonical units (load.py converts).
    root: Path
    name: str
    axis: str | None
    encoder_resolution: float | None  # mm per count
    runs: tuple[Run, ...]
    manifest: Mapping[str, Any] = field(default_factory=dict)
    manifest_sha256: str = ""
    warnings: tuple[str, ...] = ()  # campaign-level ones, then each run's prefixed with its file
    units: CampaignUnits = field(default_factory=CampaignUnits)
    u_limit: float | None = None  # canonical u unit; None: units.U_SATURATION_V (10 V)
    known_load: KnownLoad | None = None
    #: the manifest's ``fixed`` and ``priors`` tables (identify/known.py); none known by default
    known: KnownParameters = NO_KNOWN
    #: runs left out by the user, (file, reason): ``enabled = false`` or not selected by ``--runs``
    excluded: tuple[tuple[str, str], ...] = ()

    @property
    def axis_type(self) -> str:
        """"linear" or "rotary"."""
        return self.units.axis_type

    def limit_of(self, run: Run) -> float:
        """The drive limit of ``run`` (canonical u unit): its own, the campaign's, else 10 V."""
        if run.u_limit is None and self.u_limit is not None:  # a run not made by the loader
            return self.u_limit
        return run.drive_limit

    def runs_of(self, kind: str) -> tuple[Run, ...]:
        """The runs of one kind (``"ripple"``, ``"rigid"``, ...), in file order."""
        return tuple(r for r in self.runs if r.kind == kind)

    def input_hashes(self) -> dict[str, str]:
        """sha256 of campaign.toml and of every run file, by relative path."""
        out = {"campaign.toml": self.manifest_sha256}
        for r in self.runs:
            out[r.file] = r.sha256
            out.update(r.signal_files)
        return out

    def run_counts(self) -> dict[str, int]:
        """Number of runs by kind, kinds in order of their first run."""
        counts: dict[str, int] = {}
        for run in self.runs:
            counts[run.kind] = counts.get(run.kind, 0) + 1
        return counts

    def __repr__(self) -> str:
        """One line: name, runs by kind, canonical units (the arrays stay out of it)."""
        kinds = ", ".join(f"{n} {kind}" for kind, n in self.run_counts().items())
        return f"<Campaign {self.name!r}: {len(self.runs)} runs ({kinds}); x {self.units.x}, u {self.units.u}>"

    def summary(self) -> str:
        """A few lines for a person: name and folder, axis and units, runs by kind with their
        samples and duration (s), known parameters, runs left out, warnings."""
        lines = [f"campaign {self.name!r} ({self.root})",
                 f"  {self.axis_type} axis{f' {self.axis!r}' if self.axis else ''}; x {self.units.x}, u {self.units.u}"
                 + (f" (declared {self.units.declared_x}, {self.units.declared_u})"
                    if (self.units.declared_x, self.units.declared_u) != (self.units.x, self.units.u) else "")]
        for kind, count in self.run_counts().items():
            runs = self.runs_of(kind)
            lines.append(f"  {kind:10s} {count:3d} run{'s' if count != 1 else ' '}, {sum(r.n_samples for r in runs):8d} samples, "
                         f"{sum(r.duration for r in runs):8.1f} s")
        if not self.known.empty:
            lines.append(f"  known: fixed {', '.join(self.known.fixed) or '-'}; priors {', '.join(self.known.priors) or '-'}")
        if self.excluded:
            lines.append(f"  left out: {', '.join(file for file, _ in self.excluded)}")
        lines.append(f"  {len(self.warnings)} warning{'s' if len(self.warnings) != 1 else ''}")
        return "\n".join(lines)
