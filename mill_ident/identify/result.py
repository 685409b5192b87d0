"""The one result shape of every identification stage.

Each stage (ripple, rigid, static, dynamic) returns a subclass of `StageResult`: the same
fields, keyed by the plain parameter names of the registry (`mill_ident.model.registry`),
plus typed views (``.ripple``, ``.motor``, ``.friction``) and `StageResult.apply`, which
puts the stage's parameters into a `Params`.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import asdict, dataclass, field, is_dataclass
from typing import Any, Iterator, Mapping

import numpy as np

from ..errors import UnknownName
from ..model.params import Params

#: Stage names in pipeline order.
STAGE_NAMES = ("ripple", "rigid", "static", "dynamic")


@dataclass(frozen=True, eq=False, kw_only=True)
class StageResult:
    """What one stage found and how.

    stage: "ripple" | "rigid" | "static" | "dynamic".
    success: the fit converged and is usable; when False, ``message`` says why.
    message: one line on the outcome.
    nit: iterations of the stage's optimiser (least-squares, IV or swarm iterations).
    nfev: objective (or residual) evaluations.
    params: plain parameter name -> value (ripple: {"period": P, "harmonics": [{order, a,
        b, phase}, ...]}), in the units of the registry.
    uncertainty: standard deviations, same keys (None where not determined); a key
        "section.name" states a parameter of another section (`schema.names.stage_key`: the
        static stage's "motor.offset" when it found an apparent offset).
    intervals: 0.95 intervals (low, high), same keys; may be empty.
    poorly_determined: plain parameter name -> one sentence: why the campaign does not
        determine it, and which run would pin it (campaign-format.md); empty when none.
    diagnostics: JSON-ready details, including every number the report shows.
    artifacts: fit.h5 dataset path ("ripple/0/x_mm") -> array, for the figures.
    optimiser: settings and counts of the optimiser that ran (PSO: method, n_particles,
        ..., seed information), or empty.
    warnings: `mill_ident.identify.warnings.FitWarning` objects the stage raises itself
        (beyond what `collect_stage_warnings` reads from its diagnostics); empty when none.
    """

    stage: str
    success: bool
    message: str
    nit: int
    nfev: int
    params: Mapping[str, Any]
    uncertainty: Mapping[str, Any]
    intervals: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    poorly_determined: Mapping[str, str] = field(default_factory=dict)
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    artifacts: Mapping[str, np.ndarray] = field(default_factory=dict, repr=False)
    optimiser: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[Any, ...] = ()

    def apply(self, params: Params) -> Params:
        """``params`` with this stage's section set (each subclass knows its section)."""
        raise NotImplementedError(f"{type(self).__name__}.apply")


class NamedValues(Mapping):
    """A read-only mapping "section.name" (`schema.names.stage_key`, e.g. "friction.sigma0") ->
    value, whose unknown name raises `UnknownName` naming the closest known one."""

    def __init__(self, values: Mapping[str, Any], what: str) -> None:
        self._values = dict(values)
        self._what = what

    def __getitem__(self, name: str) -> Any:
        if name not in self._values:
            raise UnknownName(unknown_name_message(name, self._values, self._what))
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._values!r})"


def unknown_name_message(name: Any, known: Mapping[str, Any] | list[str], what: str) -> str:
    """``no <what> for 'name'; did you mean 'closest'? (known: ...)``."""
    names = list(known)
    close = difflib.get_close_matches(str(name), names, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"no {what} for {name!r}{hint} (known: {', '.join(names) or 'none'})"


def jsonable(obj: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays to Python, non-finite floats to None."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def swarm_optimiser(pso: Any) -> dict[str, Any]:
    """The ``optimiser`` block of a swarm stage from its `PSOResult` (JSON-ready)."""
    return jsonable({"method": "particle swarm (eq. 34-36)", **pso.settings, "nit": pso.nit,
                     "nfev": pso.nfev, "message": pso.message})
