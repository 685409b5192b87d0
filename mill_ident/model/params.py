"""Parameter sets of the feed-drive model and their params.json form.

Names and units are those of ``docs/model.md``; the JSON layout is the one of
``campaign-format.md`` (schema ``mill-ident/params/1``). A stage that did not run leaves
its part ``None`` here and out of the file.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ParamsError
from ..schema import names
from ..schema.checks import check_model_values, physical_problems, read_json
from ..units import VB_DEFAULT_MM_S
from . import friction as _friction

#: Schema id of params.json and of twin truth files (the model part of a fit document).
SCHEMA = names.PARAMS_SCHEMA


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

    def with_offset_moved(self, offset_V: float, direction: int) -> "MotorParams":
        """This motor with ``offset_V`` (V) moved out of f_c into the offset, for rigid runs that all
        moved in ``direction`` (+1, -1): their data give only f_c + offset sign(v) (model.md eq. 22),
        so the offset rises by ``offset_V`` and f_c falls by ``direction * offset_V``."""
        return replace(self, offset=self.offset + offset_V, f_c=self.f_c - direction * offset_V)


@dataclass(frozen=True)
class FrictionParams:
    """LuGre friction (eq. 29, 37, 38 as settled in model.md), all in V, mm, s.

    a0, a1 (V), v0 (mm/s), a2 (V s/mm), a3 (V) come from the static stage; sigma0 (V/mm),
    sigma1 (V s/mm), a3_dyn (V) from the dynamic stage and are ``None`` until it ran.

    The richer static maps (model.md "Static map forms"; `model.friction`): a0_neg, a1_neg (V),
    v0_neg (mm/s), a2_neg (V s/mm) are the negative direction's own Coulomb, Stribeck excess
    (negative: friction rising from low speed), Stribeck velocity and viscous terms, and delta
    the Stribeck exponent; ``None`` (the default, left out of params.json) is model.md's map:
    the positive direction's values and delta = 2.
    """

    # reference.Plant repeats these fields on purpose: that twin is written apart from this code (style habit 5).
    a0: float
    a1: float
    v0: float
    a2: float
    a3: float
    sigma0: float | None = None
    sigma1: float | None = None
    a3_dyn: float | None = None
    vb: float = VB_DEFAULT_MM_S
    a0_neg: float | None = None
    a1_neg: float | None = None
    v0_neg: float | None = None
    a2_neg: float | None = None
    delta: float | None = None

    @property
    def general(self) -> dict[str, float | None]:
        """The general map's extra parameters by name (`model.friction.GENERAL_NAMES`), None = as model.md."""
        return {name: getattr(self, name) for name in _friction.GENERAL_NAMES}

    @property
    def is_model_map(self) -> bool:
        """True for model.md's map (no per-direction terms, delta = 2)."""
        return _friction.is_model_map(**self.general)

    @property
    def has_dynamic(self) -> bool:
        return self.sigma0 is not None and self.sigma1 is not None

    def stribeck(self, v_mm_s: np.ndarray) -> np.ndarray:
        """g_d(v) = a0_d + a1_d exp(-|v/v0_d|^delta), V (eq. 29; model.md: a0 + a1 exp(-(v/v0)^2))."""
        return _friction.directional_stribeck(self.a0, self.a1, self.v0, v_mm_s, self.a0_neg, self.a1_neg,
                                              self.v0_neg, self.delta)

    def steady_state(self, v_mm_s: np.ndarray, *, dynamic_asymmetry: bool = False) -> np.ndarray:
        """F_ss(v) = sign(v) g(v) + a2 v - a3 s(v), V (eq. 37 for |v| >= vb).

        ``dynamic_asymmetry``: use a3_dyn (eq. 38) in place of a3 where the dynamic stage gave one.
        """
        a3 = self.a3_dyn if (dynamic_asymmetry and self.a3_dyn is not None) else self.a3
        return _friction.steady_state_friction(self.a0, self.a1, self.v0, self.a2, a3, v_mm_s, self.vb,
                                               **self.general)

    def bristle_deflection(self, v_mm_s: float) -> float:
        """z_ss(v) = sign(v) g(v) / sigma0, mm: the bristle state of steady sliding at v (0 at rest).

        Needs sigma0 (dynamic stage); `simulate.simulated_friction` fills it in for a simulation.
        """
        if self.sigma0 is None:
            raise ParamsError("the bristle deflection needs 'friction.sigma0' (dynamic stage)")
        return _friction.steady_bristle_deflection(self.a0, self.a1, self.v0, self.sigma0, v_mm_s,
                                                   self.a0_neg, self.a1_neg, self.v0_neg, self.delta)


@dataclass(frozen=True)
class Params:
    """A whole identified (or true) parameter set: the model part of params.json.

    A stage that did not run leaves its part None. What a fit says beyond the model
    (uncertainty, diagnostics, provenance) is the fit document's (`mill_ident.schema.fit`).
    """

    campaign: str = ""
    motor: MotorParams | None = None
    ripple: RippleParams | None = None
    friction: FrictionParams | None = None

    def with_(self, **changes: Any) -> "Params":
        """A copy with the given fields replaced."""
        return replace(self, **changes)

    # --- params.json -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The model part of params.json: schema, campaign and the sections of the stages that ran."""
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
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "params") -> "Params":
        """The model part of a params.json or truth file: schema, campaign, motor, ripple, friction.

        Other top-level keys belong to the document around the model (`mill_ident.schema.fit`
        reads a fit's; a twin truth file has ``twin``) and are not read here. Errors are
        ParamsError naming ``source`` and the key.
        """
        if not isinstance(data, Mapping):
            raise ParamsError(f"{source}: expected a JSON object at the top level")
        if "schema" not in data:
            raise ParamsError(f"{source}: 'schema' is missing; expected {SCHEMA!r}")
        if data["schema"] != SCHEMA:
            raise ParamsError(f"{source}: schema is {data['schema']!r}, expected {SCHEMA!r}")
        if not isinstance(data.get("campaign"), str):
            raise ParamsError(f"{source}: 'campaign' must be a string (the campaign's name), "
                              f"got {data.get('campaign')!r}")
        check_model_values(data, source, ParamsError)  # issue 15: magnitudes and harmonic orders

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
                vb=num("friction", f, "vb", required=False, default=VB_DEFAULT_MM_S),
                **{name: num("friction", f, name, required=False) for name in _friction.GENERAL_NAMES})
            if friction.v0 <= 0 or friction.vb <= 0:
                raise ParamsError(f"{source}: 'friction.v0' and 'friction.vb' must be > 0")
            for name in ("v0_neg", "delta"):
                value = getattr(friction, name)
                if value is not None and not value > 0:
                    raise ParamsError(f"{source}: 'friction.{name}' must be > 0, got {value}")
        return cls(campaign=data["campaign"], motor=motor, ripple=ripple, friction=friction)


def load_params(path: str | Path) -> Params:
    """The model of a params.json (or a twin truth file); ParamsError naming the file.

    Only the model is read (`Params.from_dict`); `mill_ident.schema.read_fit` reads and checks
    a whole fit document.
    """
    p = Path(path)
    params = Params.from_dict(read_json(p, ParamsError), source=str(p))
    for key, what in physical_problems(params)[:1]:  # issue 15: a replay needs a physical model
        raise ParamsError(f"{p}: '{key}' {what}")
    return params
