"""Parameter sets of the feed-drive model and their params.json form.

Names and units are those of ``shared/spec/model.md``; the JSON layout is the one of
``campaign-format.md`` (schema ``mill-ident/params/1``). A stage that did not run leaves
its part ``None`` here and out of the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ParamsError
from ..units import VB_DEFAULT_MM_S

SCHEMA = "mill-ident/params/1"


@dataclass(frozen=True)
class Harmonic:
    """One ripple harmonic (eq. 16-17): amplitude ``a*u + b`` (V), phase (rad)."""

    order: int
    a: float  # V/V: amplitude growth with the nominal control
    b: float  # V: amplitude at zero control
    phase: float  # rad, in [0, 2*pi)

    def canonical(self) -> "Harmonic":
        """The same harmonic with ``b >= 0`` and phase in [0, 2*pi) (model.md sign rule)."""
        a, b, q = self.a, self.b, self.phase
        if b < 0:
            a, b, q = -a, -b, q + math.pi
        return Harmonic(int(self.order), float(a), float(b), float(q % (2 * math.pi)))


@dataclass(frozen=True)
class RippleParams:
    """Force ripple f_r(x, u) = sum (a_n u + b_n) sin(2 pi n x / P + q_n) (eq. 16-17)."""

    period: float  # mm, fundamental spatial period P
    harmonics: tuple[Harmonic, ...]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(orders, a, b, phase) as float64 arrays for the kernels."""
        h = self.harmonics
        return (np.array([x.order for x in h], dtype=np.float64),
                np.array([x.a for x in h], dtype=np.float64),
                np.array([x.b for x in h], dtype=np.float64),
                np.array([x.phase for x in h], dtype=np.float64))

    def force(self, x_mm: np.ndarray, u_v: np.ndarray) -> np.ndarray:
        """Ripple disturbance in V at positions ``x_mm`` under commanded control ``u_v``."""
        x = np.asarray(x_mm, dtype=float)
        u = np.asarray(u_v, dtype=float)
        out = np.zeros(np.broadcast(x, u).shape)
        for h in self.harmonics:
            out += (h.a * u + h.b) * np.sin(2 * np.pi * h.order * x / self.period + h.phase)
        return out


@dataclass(frozen=True)
class MotorParams:
    """Rigid body (section 2.4): K in mm/(s^2 V), c_v in V s/mm, f_c and offset in V."""

    K: float
    c_v: float
    f_c: float
    offset: float = 0.0


@dataclass(frozen=True)
class FrictionParams:
    """LuGre friction (eq. 29, 37, 38 as settled in model.md), all in V, mm, s.

    a0, a1 (V), v0 (mm/s), a2 (V s/mm), a3 (V) come from the static stage; sigma0 (V/mm),
    sigma1 (V s/mm), a3_dyn (V) from the dynamic stage and are ``None`` until it ran.
    """

    a0: float
    a1: float
    v0: float
    a2: float
    a3: float
    sigma0: float | None = None
    sigma1: float | None = None
    a3_dyn: float | None = None
    vb: float = VB_DEFAULT_MM_S

    @property
    def has_dynamic(self) -> bool:
        return self.sigma0 is not None and self.sigma1 is not None

    def stribeck(self, v_mm_s: np.ndarray) -> np.ndarray:
        """g(v) = a0 + a1 exp(-(v/v0)^2), V (eq. 29)."""
        v = np.asarray(v_mm_s, dtype=float)
        return self.a0 + self.a1 * np.exp(-(v / self.v0) ** 2)

    def steady_state(self, v_mm_s: np.ndarray, *, dynamic_asymmetry: bool = False) -> np.ndarray:
        """F_ss(v) = sign(v) g(v) + a2 v - a3 s(v), V (eq. 37 for |v| >= vb)."""
        v = np.asarray(v_mm_s, dtype=float)
        a3 = self.a3_dyn if (dynamic_asymmetry and self.a3_dyn is not None) else self.a3
        s = np.clip(-v / self.vb, 0.0, 1.0)
        return np.sign(v) * self.stribeck(v) + self.a2 * v - a3 * s


@dataclass(frozen=True)
class Params:
    """A whole identified (or true) parameter set, as in params.json."""

    campaign: str = ""
    motor: MotorParams | None = None
    ripple: RippleParams | None = None
    friction: FrictionParams | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)  # uncertainty, diagnostics, provenance

    def with_(self, **changes: Any) -> "Params":
        return replace(self, **changes)

    # --- params.json -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"schema": SCHEMA, "campaign": self.campaign}
        if self.motor is not None:
            out["motor"] = {k: float(v) for k, v in asdict(self.motor).items()}
        if self.ripple is not None:
            out["ripple"] = {
                "period": float(self.ripple.period),
                "harmonics": [{"order": int(h.order), "a": float(h.a), "b": float(h.b),
                               "phase": float(h.phase)} for h in self.ripple.harmonics],
            }
        if self.friction is not None:
            fr = {k: v for k, v in asdict(self.friction).items() if v is not None}
            out["friction"] = {k: float(v) for k, v in fr.items()}
        for key, value in self.extra.items():
            if key not in out:
                out[key] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "params") -> "Params":
        if not isinstance(data, Mapping):
            raise ParamsError(f"{source}: expected a JSON object at the top level")
        schema = data.get("schema", SCHEMA)
        if schema != SCHEMA:
            raise ParamsError(f"{source}: schema is {schema!r}, expected {SCHEMA!r}")

        def num(section: str, mapping: Mapping[str, Any], key: str, *, required: bool = True,
                default: float | None = None) -> float | None:
            if key not in mapping:
                if required:
                    raise ParamsError(f"{source}: '{section}.{key}' is missing")
                return default
            value = mapping[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParamsError(f"{source}: '{section}.{key}' must be a finite number, got {value!r}")
            return float(value)

        def section(name: str) -> Mapping[str, Any] | None:
            sec = data.get(name)
            if sec is None:
                return None
            if not isinstance(sec, Mapping):
                raise ParamsError(f"{source}: '{name}' must be an object")
            return sec

        motor = ripple = friction = None
        if (m := section("motor")) is not None:
            motor = MotorParams(K=num("motor", m, "K"), c_v=num("motor", m, "c_v"),
                                f_c=num("motor", m, "f_c"),
                                offset=num("motor", m, "offset", required=False, default=0.0))
            if motor.K <= 0:
                raise ParamsError(f"{source}: 'motor.K' must be > 0, got {motor.K}")
        if (r := section("ripple")) is not None:
            harmonics = r.get("harmonics")
            if not isinstance(harmonics, list):
                raise ParamsError(f"{source}: 'ripple.harmonics' must be a list")
            hs = []
            for i, h in enumerate(harmonics):
                if not isinstance(h, Mapping):
                    raise ParamsError(f"{source}: 'ripple.harmonics[{i}]' must be an object")
                order = h.get("order")
                if isinstance(order, bool) or not isinstance(order, int) or order < 1:
                    raise ParamsError(f"{source}: 'ripple.harmonics[{i}].order' must be a positive integer")
                sec_name = f"ripple.harmonics[{i}]"
                hs.append(Harmonic(order, num(sec_name, h, "a"), num(sec_name, h, "b"),
                                   num(sec_name, h, "phase")))
            period = num("ripple", r, "period")
            if period <= 0:
                raise ParamsError(f"{source}: 'ripple.period' must be > 0, got {period}")
            ripple = RippleParams(period=period, harmonics=tuple(hs))
        if (f := section("friction")) is not None:
            friction = FrictionParams(
                a0=num("friction", f, "a0"), a1=num("friction", f, "a1"), v0=num("friction", f, "v0"),
                a2=num("friction", f, "a2"), a3=num("friction", f, "a3"),
                sigma0=num("friction", f, "sigma0", required=False),
                sigma1=num("friction", f, "sigma1", required=False),
                a3_dyn=num("friction", f, "a3_dyn", required=False),
                vb=num("friction", f, "vb", required=False, default=VB_DEFAULT_MM_S))
            if friction.v0 <= 0 or friction.vb <= 0:
                raise ParamsError(f"{source}: 'friction.v0' and 'friction.vb' must be > 0")
        known = {"schema", "campaign", "motor", "ripple", "friction"}
        extra = {k: v for k, v in data.items() if k not in known}
        return cls(campaign=str(data.get("campaign", "")), motor=motor, ripple=ripple,
                   friction=friction, extra=extra)


def load_params(path: str | Path) -> Params:
    """Read a params.json (or a twin truth file); errors name the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamsError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParamsError(f"{p}: line {exc.lineno}: not valid JSON: {exc.msg}") from None
    return Params.from_dict(data, source=str(p))
