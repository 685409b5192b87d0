"""The identification pipeline: ripple -> rigid -> static -> dynamic (dissertation 2.3-2.5).

Each stage runs when the campaign has its runs and uses what the earlier stages found
(the ripple model compensates the later stages' data). A missing stage is skipped and
said so in ``stages``, never filled with defaults.
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from typing import Any, Callable, Mapping

import numpy as np

from .. import __version__
from ..campaign.model import Campaign
from ..errors import MillIdentError
from ..model.params import Params
from .dynamic import DynamicSettings, fit_dynamic
from .rigid import RigidSettings, fit_rigid
from .ripple import RippleSettings, fit_ripple
from .static import StaticSettings, fit_static

STAGES = ("ripple", "rigid", "static", "dynamic")

#: progress(stage, done, total): called as a stage advances (PSO iterations), for a progress bar.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class FitConfig:
    """Everything that decides a fit besides the data: the seed and each stage's settings."""

    seed: int = 0
    ripple: RippleSettings = field(default_factory=RippleSettings)
    rigid: RigidSettings = field(default_factory=RigidSettings)
    static: StaticSettings = field(default_factory=StaticSettings)
    dynamic: DynamicSettings = field(default_factory=DynamicSettings)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "config") -> "FitConfig":
        """Build from a mapping like a TOML file: ``seed`` and one table per stage.

        Unknown tables or keys are errors naming them, so a typo never passes silently.
        """
        config = cls()
        changes: dict[str, Any] = {}
        for key, value in data.items():
            if key == "seed":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise MillIdentError(f"{source}: 'seed' must be a non-negative integer, got {value!r}")
                changes["seed"] = value
            elif key in STAGES:
                if not isinstance(value, Mapping):
                    raise MillIdentError(f"{source}: [{key}] must be a table")
                changes[key] = _replace_checked(getattr(config, key), value, f"{source}: [{key}]")
            else:
                raise MillIdentError(f"{source}: unknown key {key!r}; expected 'seed' or a table of "
                                     f"{', '.join(STAGES)}")
        return replace(config, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, **{s: _jsonable(asdict(getattr(self, s))) for s in STAGES}}


def _replace_checked(settings: Any, values: Mapping[str, Any], where: str) -> Any:
    names = {f.name: f for f in fields(settings)}
    changes = {}
    for key, value in values.items():
        if key not in names:
            raise MillIdentError(f"{where}: unknown setting {key!r}; known: {', '.join(sorted(names))}")
        current = getattr(settings, key)
        if is_dataclass(current) and isinstance(value, Mapping):
            value = _replace_checked(current, value, f"{where}.{key}")
        elif isinstance(current, tuple) and isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        elif isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif current is not None and not isinstance(value, type(current)):
            raise MillIdentError(f"{where}: {key!r} must be of type {type(current).__name__}, got {value!r}")
        changes[key] = value
    try:
        return replace(settings, **changes)
    except (TypeError, ValueError) as exc:
        raise MillIdentError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class StageOutcome:
    """What happened to one stage: status 'ok' or 'skipped' (with the reason), its result."""

    name: str
    status: str
    reason: str = ""
    result: Any = None
    seconds: float = 0.0


@dataclass(frozen=True)
class FitResult:
    """The identified parameters (with uncertainty, diagnostics, provenance) and each stage's result."""

    params: Params
    stages: Mapping[str, StageOutcome]

    def artifacts(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for outcome in self.stages.values():
            if outcome.result is not None:
                for name, value in getattr(outcome.result, "artifacts", {}).items():
                    out[name] = np.asarray(value)
        return out


def identify(campaign: Campaign, config: FitConfig = FitConfig(), *,
             progress: Progress | None = None) -> FitResult:
    """Run every stage the campaign has runs for, in order, each on what the earlier found."""
    seeds = np.random.SeedSequence(config.seed).spawn(len(STAGES))
    rngs = {name: np.random.default_rng(s) for name, s in zip(STAGES, seeds)}
    outcomes: dict[str, StageOutcome] = {}
    ripple = motor = static = dynamic = None

    def run_stage(name: str, needs: str, call: Callable[[], Any]) -> Any:
        if needs:
            outcomes[name] = StageOutcome(name, "skipped", needs)
            return None
        started = time.perf_counter()
        result = call()
        outcomes[name] = StageOutcome(name, "ok", "", result, time.perf_counter() - started)
        return result

    ripple_runs = campaign.runs_of("ripple")
    res = run_stage("ripple", "" if ripple_runs else "the campaign has no 'ripple' runs",
                    lambda: fit_ripple(ripple_runs, settings=config.ripple))
    ripple = res.params if res is not None else None

    rigid_runs = campaign.runs_of("rigid")
    res = run_stage("rigid", "" if rigid_runs else "the campaign has no 'rigid' runs",
                    lambda: fit_rigid(rigid_runs, ripple=ripple, settings=config.rigid))
    motor = res.params if res is not None else None

    static_runs = campaign.runs_of("static")
    static_settings = config.static
    if motor is not None and static_settings.offset_V == 0.0:
        # the rigid stage's constant disturbance is not friction: keep it out of the map
        static_settings = replace(static_settings, offset_V=motor.offset)
    static = run_stage("static", "" if static_runs else "the campaign has no 'static' runs",
                       lambda: fit_static(static_runs, ripple=ripple, settings=static_settings,
                                          rng=rngs["static"], **_progress_kw(progress, "static")))
    friction = None
    if static is not None:
        friction = static.friction()

    dynamic_runs = campaign.runs_of("dynamic")
    if not dynamic_runs:
        why = "the campaign has no 'dynamic' run"
    elif motor is None:
        why = "needs the motor constant K, but the rigid stage did not run"
    elif friction is None:
        why = "needs the static friction map, but the static stage did not run"
    else:
        why = ""
    base = Params(campaign=campaign.name, motor=motor, ripple=ripple, friction=friction)
    dynamic = run_stage("dynamic", why, lambda: fit_dynamic(dynamic_runs[0], base, settings=config.dynamic,
                                                            rng=rngs["dynamic"],
                                                            **_progress_kw(progress, "dynamic")))
    if dynamic is not None:
        friction = replace(friction, sigma0=dynamic.sigma0, sigma1=dynamic.sigma1, a3_dyn=dynamic.a3_dyn)

    params = Params(campaign=campaign.name, motor=motor, ripple=ripple, friction=friction,
                    extra=_extras(campaign, config, outcomes))
    return FitResult(params=params, stages=outcomes)


def _progress_kw(progress: Progress | None, stage: str) -> dict[str, Any]:
    if progress is None:
        return {}
    return {"progress": lambda done, total: progress(stage, done, total)}


def _extras(campaign: Campaign, config: FitConfig, outcomes: Mapping[str, StageOutcome]) -> dict[str, Any]:
    from ..campaign.inspect import inspect_campaign

    uncertainty: dict[str, Any] = {}
    diagnostics: dict[str, Any] = {}
    optimiser: dict[str, Any] = {}
    runtime: dict[str, Any] = {}
    section_of = {"ripple": "ripple", "rigid": "motor", "static": "friction", "dynamic": "friction"}
    for name, outcome in outcomes.items():
        result = outcome.result
        if result is None:
            continue
        unc = getattr(result, "uncertainty", None) or {}
        if unc:
            uncertainty.setdefault(section_of[name], {}).update(_parameter_keys(_jsonable(unc)))
        diag = _jsonable(getattr(result, "diagnostics", {}) or {})
        # what depends on the machine, not on the data, goes to provenance.runtime
        runtime[name] = {k: diag.pop(k) for k in _RUNTIME_KEYS if k in diag}
        diagnostics[name] = diag
        pso = getattr(result, "pso", None)
        if pso is not None:
            optimiser[name] = _jsonable({"method": "particle swarm (eq. 34-36)", **getattr(pso, "settings", {}),
                                         "nit": pso.nit, "nfev": pso.nfev, "message": pso.message})
    stages = {name: {"status": o.status, "reason": o.reason} for name, o in outcomes.items()}
    provenance = {
        "tool": "mill-ident",
        "tool_version": __version__,
        "input_hashes_sha256": campaign.input_hashes(),
        "seed": config.seed,
        "settings": config.to_dict(),
        "optimiser": optimiser,
        "runtime": {"stage_seconds": {n: round(o.seconds, 3) for n, o in outcomes.items()},
                    "stages": {n: v for n, v in runtime.items() if v},
                    "python": platform.python_version(), "numpy": np.__version__,
                    "numba": _numba_version()},
    }
    return {"uncertainty": uncertainty, "diagnostics": diagnostics, "stages": stages,
            "provenance": provenance, "campaign_summary": inspect_campaign(campaign).to_dict()["runs"]}


#: Diagnostics that describe the run, not the result: moved to provenance.runtime, so that
#: params.json is identical for a given seed whatever the machine or thread count.
_RUNTIME_KEYS = ("wall_time_s", "threads", "seconds", "elapsed_s")


def _numba_version() -> str:
    import numba

    return numba.__version__


_PARAMETER_NAMES = ("K", "c_v", "f_c", "offset", "period", "harmonics", "a0", "a1", "v0", "a2", "a3_dyn", "a3",
                    "sigma0", "sigma1", "vb", "method")


def _parameter_keys(unc: Mapping[str, Any]) -> dict[str, Any]:
    """Key standard deviations by the parameter names of params.json (``a0_V`` -> ``a0``)."""
    out: dict[str, Any] = {}
    for key, value in unc.items():
        match = next((p for p in _PARAMETER_NAMES if key == p or key.startswith(p + "_")), key)
        out[match] = value
    return out


def _jsonable(obj: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays to Python, non-finite floats to None."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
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
