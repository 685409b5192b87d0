"""The parameter registry: every scalar of params.json with its unit, meaning and equation.

One table for the CLI, the report, batch and the stages. Names are the plain params.json
keys (``campaign-format.md``); units and equations are those of ``docs``/model.md, which
follows chapter 2 of Zhao (2014).
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import TYPE_CHECKING

from ..errors import MillIdentError

if TYPE_CHECKING:
    from ..units import CampaignUnits

#: params.json sections, in file order.
SECTIONS = ("motor", "ripple", "friction")
#: The stages, in pipeline order, plus "chosen" for a parameter that is set, not fitted.
STAGES = ("ripple", "rigid", "static", "dynamic", "chosen")


@dataclass(frozen=True)
class ParameterSpec:
    """One model parameter.

    section: params.json section ("motor" | "ripple" | "friction").
    name: plain params.json key within the section.
    unit: unit of the value in the model's units (V, mm, s); `unit_for` gives it in a
        campaign's declared units (deg, N m, ...).
    meaning: one line saying what it is.
    equation: where the dissertation defines it, e.g. "eq. 29, 38".
    stage: the stage that fits it, or "chosen" (set, not fitted).
    """

    section: str
    name: str
    unit: str
    meaning: str
    equation: str
    stage: str

    @property
    def qualified(self) -> str:
        """Section-qualified name, e.g. ``"friction.sigma0"``."""
        return f"{self.section}.{self.name}"

    def unit_for(self, units: "CampaignUnits | None" = None) -> str:
        """`unit` in a campaign's units (units.CampaignUnits): ``V s/mm`` -> ``N·m s/deg`` on a
        rotary axis in deg and N m; unchanged for the default mm and V (or ``units`` None)."""
        return self.unit if units is None else units.label(self.unit)


PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("motor", "K", "mm/(s² V)", "equivalent motor constant kd*km/m", "eq. 14, 21-28", "rigid"),
    ParameterSpec("motor", "c_v", "V s/mm", "viscous coefficient of the rigid-body model", "eq. 21-28", "rigid"),
    ParameterSpec("motor", "f_c", "V", "Coulomb level of the rigid-body model", "eq. 21-28", "rigid"),
    ParameterSpec("motor", "offset", "V", "constant disturbance (gravity, cable pull)",
                  "eq. 22 (offset added)", "rigid"),
    ParameterSpec("ripple", "period", "mm", "fundamental spatial period P of the force ripple",
                  "eq. 16-17", "ripple"),
    ParameterSpec("friction", "a0", "V", "Coulomb level of the Stribeck curve g(v)", "eq. 29, 37", "static"),
    ParameterSpec("friction", "a1", "V", "Stribeck excess over Coulomb", "eq. 29, 37", "static"),
    ParameterSpec("friction", "v0", "mm/s", "Stribeck velocity", "eq. 29, 37", "static"),
    ParameterSpec("friction", "a2", "V s/mm", "viscous friction coefficient", "eq. 37, 38", "static"),
    ParameterSpec("friction", "a3", "V", "extra friction in the negative direction (static map)",
                  "eq. 37", "static"),
    ParameterSpec("friction", "sigma0", "V/mm", "bristle stiffness", "eq. 29, 38", "dynamic"),
    ParameterSpec("friction", "sigma1", "V s/mm", "bristle damping", "eq. 29, 38", "dynamic"),
    ParameterSpec("friction", "a3_dyn", "V", "negative-direction excess refitted on the dynamic run (a3')",
                  "eq. 38", "dynamic"),
    ParameterSpec("friction", "vb", "mm/s", "width of the asymmetry ramp s(v)", "eq. 38, section 2.5.3",
                  "chosen"),
    # the richer static maps (model.md "Static map forms"); absent from params.json for model.md's map
    ParameterSpec("friction", "a0_neg", "V", "Coulomb level in the negative direction (asymmetric map)",
                  "eq. 29, 37 per direction", "static"),
    ParameterSpec("friction", "a1_neg", "V", "Stribeck excess in the negative direction (asymmetric map)",
                  "eq. 29, 37 per direction", "static"),
    ParameterSpec("friction", "v0_neg", "mm/s", "Stribeck velocity in the negative direction (asymmetric map)",
                  "eq. 29, 37 per direction", "static"),
    ParameterSpec("friction", "a2_neg", "V s/mm", "viscous coefficient in the negative direction (asymmetric map)",
                  "eq. 37 per direction", "static"),
    ParameterSpec("friction", "delta", "", "Stribeck exponent (generalized map; model.md: 2)",
                  "eq. 29 generalised", "static"),
)

#: The fields of one ripple harmonic (params.json ``ripple.harmonics[i]``), eq. 16-17.
HARMONIC_FIELDS: tuple[ParameterSpec, ...] = (
    ParameterSpec("ripple", "order", "", "harmonic order n (multiple of 1/P)", "eq. 16-17", "ripple"),
    ParameterSpec("ripple", "a", "V/V", "amplitude growth with the nominal control", "eq. 16-17", "ripple"),
    ParameterSpec("ripple", "b", "V", "amplitude at zero control", "eq. 16-17", "ripple"),
    ParameterSpec("ripple", "phase", "rad", "phase q_n, in [0, 2 pi)", "eq. 16-17", "ripple"),
)

_BY_QUALIFIED = {p.qualified: p for p in PARAMETERS + HARMONIC_FIELDS}


def parameter(section: str, name: str) -> ParameterSpec:
    """The spec of ``section.name``; an unknown parameter raises MillIdentError naming it."""
    try:
        return _BY_QUALIFIED[f"{section}.{name}"]
    except KeyError:
        raise MillIdentError(f"unknown parameter '{section}.{name}'; known: "
                             f"{', '.join(_BY_QUALIFIED)}") from None


def parameters_of(stage_or_section: str) -> tuple[ParameterSpec, ...]:
    """The scalar parameters of a stage ("rigid", "static", ...) or section ("friction", ...).

    In params.json order; ripple harmonic fields are not included (see HARMONIC_FIELDS).
    """
    if stage_or_section in SECTIONS:
        return tuple(p for p in PARAMETERS if p.section == stage_or_section)
    if stage_or_section in STAGES:
        return tuple(p for p in PARAMETERS if p.stage == stage_or_section)
    raise MillIdentError(f"unknown stage or section {stage_or_section!r}; known: "
                         f"{', '.join(SECTIONS + STAGES)}")


def unit(section: str, name: str, units: "CampaignUnits | None" = None) -> str:
    """Unit of ``section.name`` in the campaign's ``units`` (None: model.md's mm and V)."""
    return parameter(section, name).unit_for(units)
