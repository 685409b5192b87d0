"""Effects a real rig has and the model of docs/model.md lacks: the twin's unmodelled effects (issue 22).

Each is off by default, and a twin with all of them off logs exactly what it logged before
(the same kernel runs). They exist so that model-adequacy tests can be checked against a rig
whose defect is known:

- ``drive_delay_samples`` n: the drive applies the command n samples late (u[k - n] is held
  over sample k; the log records the command the controller sent, u[k]).
- a structural mode between the motor and the scale: the scale reads x + q, where
  q'' + 2 zeta w q' + w^2 q = -p x'' (w = 2 pi ``mode_frequency_hz``, zeta ``mode_damping``,
  p ``mode_participation``), so x_scale(s)/x(s) = 1 - p s^2 / (s^2 + 2 zeta w s + w^2): a
  resonance at w and an anti-resonance at w / sqrt(1 - p).
- friction that varies along the stroke (guideway preload): the dry friction a0 + a1 e^(...)
  is scaled by 1 + ``coulomb_variation`` sin(2 pi (x - ``coulomb_center_mm``) /
  ``coulomb_wavelength_mm``).
- ``drift_V``: a slow disturbance (V, added to d) of that amplitude, a sinusoid of period
  ``drift_period_s`` with a random phase per run: something slower than a run that the model's
  white d lacks but that a good fit should tolerate (the noisy variant of the false-alarm table).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

from ..errors import MillIdentError


@dataclass(frozen=True)
class UnmodelledEffects:
    """The twin rig's unmodelled effects (all off by default); see the module docstring."""

    drive_delay_samples: int = 0  # samples
    mode_frequency_hz: float = 0.0  # Hz, 0: no mode
    mode_damping: float = 0.04  # 1
    mode_participation: float = 0.0  # 1, p
    coulomb_variation: float = 0.0  # 1, relative amplitude of the dry friction's change along x
    coulomb_wavelength_mm: float = 400.0  # mm
    coulomb_center_mm: float = 0.0  # mm
    drift_V: float = 0.0  # V, amplitude of the slow disturbance
    drift_period_s: float = 60.0  # s

    def __post_init__(self) -> None:
        if isinstance(self.drive_delay_samples, bool) or not isinstance(self.drive_delay_samples, int) \
                or not 0 <= self.drive_delay_samples <= 100:
            raise MillIdentError(f"drive_delay_samples must be an integer in 0..100, got {self.drive_delay_samples!r}")
        checks = (("mode_frequency_hz", self.mode_frequency_hz, 0.0, math.inf),
                  ("mode_damping", self.mode_damping, 0.0, 1.0),
                  ("mode_participation", self.mode_participation, 0.0, 0.9),
                  ("coulomb_variation", self.coulomb_variation, 0.0, 0.9),
                  ("drift_V", self.drift_V, 0.0, math.inf))
        for name, value, low, high in checks:
            if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
                raise MillIdentError(f"{name} must be a number in [{low:g}, {high:g}], got {value!r}")
        for name, value in (("coulomb_wavelength_mm", self.coulomb_wavelength_mm),
                            ("drift_period_s", self.drift_period_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise MillIdentError(f"{name} must be > 0, got {value!r}")
        if self.mode_participation > 0 and not self.mode_frequency_hz > 0:
            raise MillIdentError("a structural mode needs mode_frequency_hz > 0")
        if self.mode_frequency_hz > 0 and not self.mode_damping > 0:
            raise MillIdentError("a structural mode needs mode_damping > 0")

    @property
    def any(self) -> bool:
        """True when at least one effect is on."""
        return (self.drive_delay_samples > 0 or self.mode_participation > 0 or self.coulomb_variation > 0
                or self.drift_V > 0)

    @classmethod
    def from_dict(cls, doc: dict) -> UnmodelledEffects:
        """The effects of a truth file's ``twin.config.effects`` block (`truth_file.config_dict`);
        an unknown key or a bad value is a MillIdentError naming it."""
        if not isinstance(doc, dict):
            raise MillIdentError(f"effects must be a table of the fields of UnmodelledEffects, got {doc!r}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise MillIdentError(f"effects: unknown key(s) {unknown}; expected some of {sorted(known)}")
        return cls(**doc)


def effects_of_truth(truth: str | Path | dict) -> UnmodelledEffects:
    """The unmodelled effects a twin campaign was logged with: from its truth file (a path to
    ``<campaign>.truth.json`` or the document read), ``twin.config.effects``; all off when the
    block is absent (a campaign logged without effects, or one older than them)."""
    doc = truth if isinstance(truth, dict) else json.loads(Path(truth).read_text(encoding="utf-8"))
    block = doc.get("twin", {}).get("config", {}).get("effects")
    return UnmodelledEffects() if block is None else UnmodelledEffects.from_dict(block)
