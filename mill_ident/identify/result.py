"""The one result shape of every identification stage.

Each stage (ripple, rigid, static, dynamic) returns a subclass of `StageResult`: the same
fields, keyed by the plain parameter names of the registry (`mill_ident.model.registry`),
plus typed views (``.ripple``, ``.motor``, ``.friction``) and `StageResult.apply`, which
puts the stage's parameters into a `Params`.

Every stage function has the one signature

    fit_<stage>(runs, base, *, settings, known, rng, progress) -> <Stage>Result

runs: the campaign's runs (`Run`; each stage picks its kinds). base: what the earlier stages
found and what the pipeline knows about the fit (`StageBase`; a plain `Params` is read as
``StageBase(params=base)``). settings: the stage's settings class (default its defaults).
known: the fixed parameters and priors (`identify.known.KnownParameters`, default NO_KNOWN).
rng: a numpy Generator, an int seed, or None meaning ``default_rng(0)`` (stages without
randomness ignore it). progress: ``progress(done, total)`` as the stage's swarm iterates, or None.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import asdict, dataclass, field, is_dataclass
from collections.abc import Callable
from typing import Any, Iterator, Mapping

import numpy as np

from ..errors import SettingTypeError, UnknownName
from ..model.params import Params

#: Stage names in pipeline order.
STAGE_NAMES = ("ripple", "rigid", "static", "dynamic")


#: A stage's ``rng``: a generator, a seed, or None for ``default_rng(0)`` (`stage_generator`).
StageRng = np.random.Generator | int | None
#: A stage's ``progress``: called as ``progress(done, total)`` while its optimiser iterates, or None.
StageProgress = Callable[[int, int], None] | None

@dataclass(frozen=True)
class StageBase:
    """What a stage starts from: the earlier stages' results and what the pipeline knows of the fit.

    params: what the earlier stages found (the ripple compensates the later stages' data; the
        dynamic stage holds K, offset and the static map). std: "section.name" -> standard
        deviation of an earlier stage's parameter, in its registry unit (None: not determined);
        the dynamic stage propagates them into its intervals and the release band of a0, a1.
    encoder_resolution_mm: mm per encoder count of the campaign, or None (the dynamic stage
        then takes the smallest step of the presliding runs' x).
    offset_direction: the rigid stage's unidentified offset direction (+1, -1; 0 when the
        offset is known; `RigidResult.unidentified_offset_direction`), for the static stage.
    warm_start: a bootstrap replicate's start, the point fit's parameters: the dynamic stage
        polishes from their sigma0, sigma1, a3_dyn instead of running its swarm; None: no warm start.
    replicate: a bootstrap replicate: the dynamic stage skips its own covariance and intervals.
    """

    params: Params = field(default_factory=Params)
    std: Mapping[str, float | None] = field(default_factory=dict)
    encoder_resolution_mm: float | None = None
    offset_direction: int = 0
    warm_start: Params | None = None
    replicate: bool = False


def stage_base(base: "StageBase | Params", stage: str) -> StageBase:
    """``base`` as a `StageBase` (a plain `Params` is ``StageBase(params=base)``); a
    `SettingTypeError` naming ``fit_<stage>`` and ``base`` for anything else."""
    if isinstance(base, StageBase):
        return base
    if isinstance(base, Params):
        return StageBase(params=base)
    raise SettingTypeError(f"fit_{stage}", "base", f"must be a StageBase or a Params, got {type(base).__name__}")


def stage_generator(rng: np.random.Generator | int | None) -> np.random.Generator | int:
    """A stage's ``rng`` argument with None read as the seed 0 (``default_rng(0)``); a Generator or
    an int is returned as is, for the stage to check and wrap."""
    return 0 if rng is None else rng


@dataclass(frozen=True)
class SkippedRun:
    """A run a stage was given and left out, with its reason (e.g. the static stage's steady window)."""

    file: str
    reason: str

    def to_dict(self) -> dict[str, str]:
        """JSON-ready: {"file", "reason"}."""
        return {"file": self.file, "reason": self.reason}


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
    diagnostics: JSON-ready details for people (params.json "diagnostics"); no module reads them back.
    artifacts: fit.h5 dataset path ("ripple/0/x_mm") -> array, for the figures.
    optimiser: settings and counts of the optimiser that ran (PSO: method, n_particles,
        ..., seed information), or empty.
    warnings: the stage's `mill_ident.identify.warnings.FitWarning` objects (`stage_warnings`:
        stage_failed, its skipped runs, fallbacks, on_bound, poorly_determined, its notes).
    bounds: the search box (low, high) of every parameter the stage searched, plain name ->
        registry units; empty for a stage without one (ripple, rigid).
    at_bounds: the parameters that ended on an edge of that box.
    runs_used: the runs the stage fitted (their file; the ripple stage: their label).
    skipped_runs: the runs the stage was given and left out, each with its reason (`SkippedRun`).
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
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    at_bounds: tuple[str, ...] = ()
    runs_used: tuple[str, ...] = ()
    skipped_runs: tuple[SkippedRun, ...] = ()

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
