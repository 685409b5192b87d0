"""Known parameters and priors: values a user already has, from a manifest or a fit config.

A rig's data sheet or an earlier campaign often gives some parameters outright. Both the
campaign manifest (top level) and the fit config (tables ``[fixed]``, ``[priors]``) may say::

    fixed = { K = 561.7 }                              # held at this value, not fitted
    priors = { K = { mean = 561.7, std = 5.0 } }       # fitted, pulled towards the mean

Names are the plain parameter names of the registry (`mill_ident.model.registry`, e.g.
``K``, ``a0``, ``sigma0``); a section-qualified name (``motor.K``) is accepted too. Values
are in the registry's units of that parameter (in the campaign's declared units).

What the stages do with them (docs/model.md "Known parameters and priors"):

- fixed: the parameter is held at the value and removed from the optimiser; its
  standard deviation is 0 and its interval the zero-width ``(value, value)``, marked as
  fixed; the bootstrap's replicates hold it too.
- prior: a Gaussian prior N(mean, std^2). A least-squares stage appends the residual
  ``(value - mean) / std * s`` (s: the stage's residual scale, so the term weighs like one
  data point with a standard deviation ``std``); a stage minimising a cost adds
  ``((value - mean) / std)^2`` times its noise variance. The interval then reflects both
  the data and the prior (a MAP estimate with its Laplace covariance).

Errors are `KnownParameterError` naming the file, the key and, for a misspelt name, the
closest registry name.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import MillIdentError
from ..model.registry import PARAMETERS

#: Keys of a document (manifest top level or fit config) that this module reads.
KNOWN_KEYS = ("fixed", "priors")


class KnownParameterError(MillIdentError):
    """A ``fixed`` or ``priors`` entry that names no parameter or has a bad value."""


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior on one parameter: mean and standard deviation (std > 0), registry units."""

    mean: float
    std: float

    def residual(self, value: float) -> float:
        """(value - mean) / std, dimensionless."""
        return (float(value) - self.mean) / self.std

    def to_dict(self) -> dict[str, float]:
        """JSON-ready: {"mean", "std"}."""
        return {"mean": float(self.mean), "std": float(self.std)}


@dataclass(frozen=True)
class KnownParameters:
    """Fixed values and priors by plain parameter name (registry units); ``source`` names where they came from.

    A name is never both fixed and given a prior (`parse_known_parameters` refuses it).
    """

    fixed: Mapping[str, float] = field(default_factory=dict)
    priors: Mapping[str, Prior] = field(default_factory=dict)
    source: str = ""

    @property
    def empty(self) -> bool:
        """True when nothing is fixed and there is no prior."""
        return not self.fixed and not self.priors

    def for_names(self, names) -> "KnownParameters":
        """The entries among ``names`` only (e.g. one stage's parameters)."""
        wanted = set(names)
        return KnownParameters({k: v for k, v in self.fixed.items() if k in wanted},
                               {k: v for k, v in self.priors.items() if k in wanted}, self.source)

    def merged(self, other: "KnownParameters") -> "KnownParameters":
        """Both sets; an entry of ``other`` (e.g. the fit config) replaces one of ``self``
        (e.g. the manifest) for the same name, fixed or prior alike."""
        fixed = {k: v for k, v in self.fixed.items() if k not in other.priors}
        priors = {k: v for k, v in self.priors.items() if k not in other.fixed}
        fixed.update(other.fixed)
        priors.update(other.priors)
        source = " + ".join(s for s in (self.source, other.source) if s)
        return KnownParameters(fixed, priors, source)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: {"fixed": {name: value}, "priors": {name: {mean, std}}}."""
        return {"fixed": {k: float(v) for k, v in self.fixed.items()},
                "priors": {k: p.to_dict() for k, p in self.priors.items()}}


NO_KNOWN = KnownParameters()

_PLAIN = {p.name: p for p in PARAMETERS}
_QUALIFIED = {p.qualified: p for p in PARAMETERS}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def resolve_name(name: Any, where: str) -> str:
    """The plain registry name of ``name`` (plain or section-qualified); an error naming ``where``
    with the closest known name otherwise."""
    if not isinstance(name, str):
        raise KnownParameterError(f"{where}: parameter names must be strings, got {name!r}")
    if name in _PLAIN:
        return name
    if name in _QUALIFIED:
        return _QUALIFIED[name].name
    close = difflib.get_close_matches(name, list(_PLAIN) + list(_QUALIFIED), n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise KnownParameterError(f"{where}: unknown parameter {name!r}{hint} "
                              f"(known: {', '.join(_PLAIN)})")


def parse_known_parameters(document: Mapping, source: str) -> KnownParameters:
    """The ``fixed`` and ``priors`` tables of ``document`` (a manifest's or fit config's top level).

    Other keys of ``document`` are not looked at (the manifest and config readers own them).
    ``fixed`` maps names to numbers; ``priors`` maps names to ``{mean = <number>, std = <number
    > 0>}``. Raises `KnownParameterError` naming ``source`` and the key, e.g.
    ``campaign.toml: fixed.Kx: unknown parameter 'Kx'; did you mean 'K'?``.
    """
    if not isinstance(document, Mapping):
        raise KnownParameterError(f"{source}: expected a table at the top level")
    fixed: dict[str, float] = {}
    priors: dict[str, Prior] = {}
    raw_fixed = document.get("fixed", {})
    if not isinstance(raw_fixed, Mapping):
        raise KnownParameterError(f"{source}: 'fixed' must be a table of parameter = value, got {raw_fixed!r}")
    for key, value in raw_fixed.items():
        name = resolve_name(key, f"{source}: fixed.{key}")
        if not _is_number(value):
            raise KnownParameterError(f"{source}: fixed.{key} must be a finite number, got {value!r}")
        fixed[name] = float(value)
    raw_priors = document.get("priors", {})
    if not isinstance(raw_priors, Mapping):
        raise KnownParameterError(f"{source}: 'priors' must be a table of parameter = {{ mean, std }}, "
                                  f"got {raw_priors!r}")
    for key, value in raw_priors.items():
        where = f"{source}: priors.{key}"
        name = resolve_name(key, where)
        if not isinstance(value, Mapping):
            raise KnownParameterError(f"{where} must be a table {{ mean = <number>, std = <number> }}, got {value!r}")
        extra = sorted(set(value) - {"mean", "std"})
        if extra:
            raise KnownParameterError(f"{where}: unknown key {extra[0]!r}; expected 'mean' and 'std'")
        for part in ("mean", "std"):
            if part not in value:
                raise KnownParameterError(f"{where}: '{part}' is missing")
            if not _is_number(value[part]):
                raise KnownParameterError(f"{where}.{part} must be a finite number, got {value[part]!r}")
        if not value["std"] > 0:
            raise KnownParameterError(f"{where}.std must be > 0, got {value['std']!r}")
        if name in fixed:
            raise KnownParameterError(f"{where}: {name!r} is also fixed; give it either a value or a prior")
        priors[name] = Prior(float(value["mean"]), float(value["std"]))
    return KnownParameters(fixed, priors, source)


# --- stages that take known values through their settings ----------------------------------------

#: The dynamic stage's parameters (identify/dynamic.py), each with its search-box setting.
DYNAMIC_BOXES = {"sigma0": "sigma0_bounds", "sigma1": "sigma1_bounds", "a3_dyn": "a3_dyn_bounds"}
#: Relative width of the box a fixed value is held in (the swarm needs low < high).
_HOLD_WIDTH = 1e-9


def hold_in_boxes(settings: Any, known: KnownParameters, boxes: Mapping[str, str] = DYNAMIC_BOXES) -> Any:
    """``settings`` (a stage's frozen settings) with the search box of each fixed parameter shrunk
    to [value, value (1 + 1e-9)]: the swarm and the polish hold it; `mark_fixed` then writes the
    exact value. A value outside what the box allows (sigma0 <= 0, sigma1 or a3_dyn < 0) raises
    `KnownParameterError` naming the source."""
    from dataclasses import replace

    changes = {}
    for name, field_name in boxes.items():
        if name not in known.fixed:
            continue
        value = float(known.fixed[name])
        if value < 0 or (name == "sigma0" and value <= 0):
            raise KnownParameterError(f"{known.source or 'known parameters'}: fixed.{name} = {value:g} is outside "
                                      f"the parameter's range ({'> 0' if name == 'sigma0' else '>= 0'})")
        changes[field_name] = (value, value + _HOLD_WIDTH * max(abs(value), 1e-12))
    return replace(settings, **changes) if changes else settings


def mark_fixed(result: Any, known: KnownParameters, names: tuple[str, ...] = tuple(DYNAMIC_BOXES)) -> Any:
    """``result`` (a `StageResult`) with each fixed parameter of ``names`` at its exact value,
    standard deviation 0 and the zero-width interval (value, value); its ``friction`` (if any)
    likewise; ``diagnostics["known"]`` lists them. Unchanged when none of ``names`` is fixed."""
    from dataclasses import replace

    fixed = {n: float(known.fixed[n]) for n in names if n in known.fixed and n in result.params}
    if not fixed:
        return result
    changes: dict[str, Any] = {
        "params": {**result.params, **fixed},
        "uncertainty": {**result.uncertainty, **{n: 0.0 for n in fixed}},
        "intervals": {**result.intervals, **{n: (v, v) for n, v in fixed.items()}},
        "poorly_determined": {k: v for k, v in result.poorly_determined.items() if k not in fixed},
        "diagnostics": {**result.diagnostics, "known": {"fixed": fixed, "source": known.source}},
    }
    friction = getattr(result, "friction", None)
    if friction is not None:
        changes["friction"] = replace(friction, **{n: v for n, v in fixed.items() if hasattr(friction, n)})
    return replace(result, **changes)


#: What each kind of entry is supported for (the stages that hold or weigh it, model.md
#: "Known parameters and priors"); any other name is refused by `check_supported`.
SUPPORTED_FIXED = ("K", "c_v", "f_c", "offset", "a0", "a1", "v0", "a2", "a3", "a0_neg", "a1_neg", "v0_neg",
                   "a2_neg", "delta", "sigma0", "sigma1", "a3_dyn", "vb")
SUPPORTED_PRIORS = ("K", "c_v", "f_c", "offset", "a0", "a1", "v0", "a2", "a3", "a0_neg", "a1_neg", "v0_neg",
                    "a2_neg", "delta")


def check_supported(known: KnownParameters) -> None:
    """`KnownParameterError` for an entry no stage can respect yet (a fixed ripple period, a prior
    on the dynamic stage's parameters), naming the source and the key: never silently ignored."""
    for name in known.fixed:
        if name not in SUPPORTED_FIXED:
            raise KnownParameterError(f"{known.source or 'known parameters'}: fixed.{name}: fixing {name!r} is not "
                                      f"supported (the stage that fits it cannot hold it); fixed may name "
                                      f"{', '.join(SUPPORTED_FIXED)}")
    for name in known.priors:
        if name not in SUPPORTED_PRIORS:
            raise KnownParameterError(f"{known.source or 'known parameters'}: priors.{name}: a prior on {name!r} is "
                                      f"not supported yet; priors may name {', '.join(SUPPORTED_PRIORS)} "
                                      f"(fix it instead, or leave it to the data)")


def known_parameters(manifest: KnownParameters, config: KnownParameters) -> KnownParameters:
    """The known parameters of a fit: the campaign manifest's ``fixed``/``priors``
    (``Campaign.known``) merged with the fit config's (``FitConfig.known``; the config wins per
    name, `KnownParameters.merged`), each entry one a stage supports (`check_supported`)."""
    known = manifest.merged(config)
    check_supported(known)
    return known
