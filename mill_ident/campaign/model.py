"""Typed, validated campaign data: what every stage receives (campaign-format.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np


@dataclass(frozen=True)
class ControllerSpec:
    """A run's feedback law (campaign-format.md ``controller``).

    ``type`` is one of p, pi, pd, pid (gains kp V/mm, ki V/(mm s), kd V s/mm) or pv
    (kp 1/s, kv V s/mm). Absent gains are 0.
    """

    type: str
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    kv: float = 0.0


@dataclass(frozen=True, eq=False)
class Run:
    """One logged experiment, in native units (t s, u V, x mm, r mm, u_comp V)."""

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
    source_format: str = ""  # e.g. "CSV", "HDF5", "MATLAB v5", "MATLAB v7.3", "TDMS", "Parquet"

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    @property
    def sample_time(self) -> float:
        """Median sample interval, s."""
        return float(np.median(np.diff(self.t)))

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

    root: Path
    name: str
    axis: str | None
    encoder_resolution: float | None  # mm per count
    runs: tuple[Run, ...]
    manifest: Mapping[str, Any] = field(default_factory=dict)
    manifest_sha256: str = ""
    warnings: tuple[str, ...] = ()  # campaign-level ones, then each run's prefixed with its file

    def runs_of(self, kind: str) -> tuple[Run, ...]:
        """The runs of one kind (``"ripple"``, ``"rigid"``, ...), in file order."""
        return tuple(r for r in self.runs if r.kind == kind)

    def input_hashes(self) -> dict[str, str]:
        """sha256 of campaign.toml and of every run file, by relative path."""
        out = {"campaign.toml": self.manifest_sha256}
        out.update({r.file: r.sha256 for r in self.runs})
        return out
