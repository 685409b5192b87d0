"""The identification pipeline: ripple -> rigid -> static -> dynamic (dissertation 2.3-2.5).

Each stage runs when the campaign has its runs and uses what the earlier stages found
(the ripple model compensates the later stages' data): every stage returns a `StageResult`
whose `StageResult.apply` puts its parameters into the `Params` the next stage starts
from. A missing stage is skipped and said so in ``stages``, never filled with defaults.

Config files (TOML, `FitConfig.from_mapping`) hold ``seed`` and one table per stage with
that stage's settings; nested blocks are sub-tables::

    seed = 0
    [ripple]
    max_order = 12
    [ripple.steady]
    skip_s = 1.0
    [static.swarm]          # SwarmSettings of the static stage
    n_particles = 20
    max_iter = 200
    [dynamic]
    sigma0_bounds = [1.0, 2000.0]
    [dynamic.swarm]         # SwarmSettings of the dynamic stage
    n_particles = 20
    [static]
    map = "auto"            # the static map form: "model" (default), "asymmetric", "generalized", "auto"
    [fixed]                 # known parameters held at a value (identify/known.py)
    K = 561.7
    [priors]                # Gaussian priors: a penalty (value - mean) / std in the stage's fit
    a0 = { mean = 0.16, std = 0.01 }
    [intervals]             # IntervalSettings: the 0.95 intervals (identify/interval_settings.py)
    method = "bootstrap"    # or "delta", "none"
    replicates = 20
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from ..campaign.model import Campaign
from ..errors import MillIdentError
from ..model.params import Params
from ..schema import names
from ..units import DEFAULT_UNITS, CampaignUnits
from ._settings import CheckedSettings, InvalidSetting, SettingTypeError, setting
from .dynamic_settings import DynamicSettings
from .interval_settings import IntervalSettings
from .known import KNOWN_KEYS, NO_KNOWN, KnownParameters, known_parameters, parse_known_parameters
from .result import STAGE_NAMES, NamedValues, StageBase, StageResult, jsonable
from .rigid_settings import RigidSettings
from .ripple_settings import RippleSettings
from .sanity import sanity_warnings
from .static_settings import StaticSettings
from .warnings import FitWarning, campaign_warnings, collect_stage_warnings, merge

if TYPE_CHECKING:  # the stages and the bootstrap (numba) are imported where they run
    from .bootstrap import IntervalsResult

STAGES = STAGE_NAMES
#: Largest seed (numpy's generators and the numba kernels take 64-bit seeds; the CLI's MAX_SEED).
MAX_SEED = 2 ** 63 - 1

#: progress(stage, done, total): called as a stage advances (PSO iterations), for a progress bar.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class FitConfig(CheckedSettings):
    """Everything that decides a fit besides the data: the seed (>= 0) and each stage's settings."""

    seed: int = setting(0, "int", minimum=0, maximum=MAX_SEED)
    ripple: RippleSettings = setting(RippleSettings, "type", factory=True, kind=RippleSettings)
    rigid: RigidSettings = setting(RigidSettings, "type", factory=True, kind=RigidSettings)
    static: StaticSettings = setting(StaticSettings, "type", factory=True, kind=StaticSettings)
    dynamic: DynamicSettings = setting(DynamicSettings, "type", factory=True, kind=DynamicSettings)
    intervals: IntervalSettings = setting(IntervalSettings, "type", factory=True, kind=IntervalSettings)
    #: fixed parameters and priors of the config's ``[fixed]`` and ``[priors]`` tables (identify/known.py)
    known: KnownParameters = setting(NO_KNOWN, "type", kind=KnownParameters)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "config") -> "FitConfig":
        """Build from a mapping like a TOML file: ``seed`` and one table per stage.

        Unknown tables or keys are errors naming them, so a typo never passes silently; a
        value out of range is an error naming the file, the table and the setting, e.g.
        ``fit.toml: [dynamic.swarm] n_particles must be >= 2, got 0``.
        """
        config = cls()
        changes: dict[str, Any] = {}
        for key, value in data.items():
            if key == "seed":
                changes["seed"] = value  # checked by FitConfig below
            elif key in KNOWN_KEYS:
                continue  # read below, both tables together (identify/known.py)
            elif key in STAGES or key == "intervals":
                if not isinstance(value, Mapping):
                    raise SettingTypeError(cls.__name__, f"[{key}]", "must be a table", f"{source}:")
                changes[key] = _replace_checked(getattr(config, key), value, source, (key,))
            else:
                raise MillIdentError(f"{source}: unknown key {key!r}; expected 'seed' or a table of "
                                     f"{', '.join(STAGES)}, intervals, fixed, priors")
        if any(key in data for key in KNOWN_KEYS):
            changes["known"] = parse_known_parameters(data, source)
        try:
            return replace(config, **changes)
        except InvalidSetting as exc:
            raise exc.located(f"{source}:") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``seed`` and each stage's settings (nested blocks as objects); the known
        parameters (``fixed``, ``priors``) when the config has any."""
        out = {"seed": self.seed, **{s: jsonable(asdict(getattr(self, s))) for s in STAGES},
               "intervals": jsonable(asdict(self.intervals))}
        if not self.known.empty:
            out.update(self.known.to_dict())
        return out


def _replace_checked(settings: Any, values: Mapping[str, Any], source: str, table: tuple[str, ...]) -> Any:
    """``settings`` with ``values`` (one TOML table) applied, nested tables recursively."""
    where = f"{source}: [{'.'.join(table)}]"
    owner = type(settings).__name__
    names = {f.name for f in fields(settings)}
    changes = {}
    for key, value in values.items():
        if key not in names:
            raise MillIdentError(f"{where} unknown setting {key!r}; known: {', '.join(sorted(names))}")
        current = getattr(settings, key)
        if is_dataclass(current):
            if not isinstance(value, Mapping):
                raise SettingTypeError(owner, key, f"must be a table [{'.'.join(table + (key,))}], got {value!r}", where)
            value = _replace_checked(current, value, source, table + (key,))
        elif isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        elif isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif current is not None and not isinstance(current, tuple) and not isinstance(value, type(current)):
            raise SettingTypeError(owner, key, f"must be of type {type(current).__name__}, got {value!r}", where)
        changes[key] = value
    try:
        return replace(settings, **changes)
    except InvalidSetting as exc:
        raise exc.located(where) from None
    except (TypeError, ValueError) as exc:
        raise MillIdentError(f"{where} {exc}") from None


@dataclass(frozen=True)
class StageOutcome:
    """What happened to one stage: status 'ok' or 'skipped' (with the reason), its result.

    ``result.success`` tells whether a stage that ran converged (``result.message`` why not).
    """

    name: str
    status: str
    reason: str = ""
    result: StageResult | None = None
    seconds: float = 0.0


@dataclass(frozen=True)
class FitResult:
    """The identified parameters and everything the output documents are built from.

    params: the plain model parameters (uncertainty and diagnostics are in the stages' results).
    stages: one `StageOutcome` per stage, in the order ripple, rigid, static, dynamic.
    config: the seed and settings used. campaign_name: the campaign's name. input_hashes:
    file name -> sha256 of the campaign's manifest and run files. campaign_summary: the
    per-run summary of `inspect_campaign` (JSON-ready). intervals: the interval step's
    result (`IntervalsResult`: params.json ``intervals``, the bootstrap replicates), None when
    the fit was made without one. warnings: every `FitWarning` of the fit (identify/warnings.py:
    dropped runs, fallbacks, parameters on a bound, poorly determined ones, stage notes,
    campaign checks, physics sanity), in that order; params.json ``warnings``. units: the
    campaign's units (params.json ``units`` when not the default mm and V). excluded: runs the
    user left out, (file, reason): ``enabled = false`` or ``--runs`` (params.json ``excluded``);
    deliberate, so information and not warnings. known: the fixed parameters and priors the
    stages held (`known.known_parameters`: the manifest's merged with the config's).
    """

    params: Params
    stages: Mapping[str, StageOutcome]
    config: FitConfig = field(default_factory=FitConfig)
    campaign_name: str = ""
    input_hashes: Mapping[str, str] = field(default_factory=dict)
    campaign_summary: list[dict] = field(default_factory=list)
    intervals: IntervalsResult | None = None
    warnings: tuple[FitWarning, ...] = ()
    units: CampaignUnits = DEFAULT_UNITS
    excluded: tuple[tuple[str, str], ...] = ()
    known: KnownParameters = NO_KNOWN

    def results(self) -> dict[str, StageResult]:
        """The results of the stages that ran, by stage name."""
        return {n: o.result for n, o in self.stages.items() if o.result is not None}

    def artifacts(self) -> dict[str, np.ndarray]:
        """Every stage's artifacts (fit.h5 dataset path -> array)."""
        out: dict[str, np.ndarray] = {}
        for result in self.results().values():
            for name, value in result.artifacts.items():
                out[name] = np.asarray(value)
        if self.intervals is not None:
            out.update(self.intervals.artifacts())
        return out

    @property
    def uncertainty(self) -> NamedValues:
        """One standard deviation per parameter, "section.name" -> value in the registry's unit
        (``fit.uncertainty["friction.sigma0"]``): the stages' own (`StageResult.uncertainty`);
        where a stage states none, the bootstrap replicates' sample standard deviation (ddof 1,
        over the finite replicates) when the interval step ran one. Parameters without either
        (the ripple harmonics, a stage that did not run) are absent."""
        out: dict[str, float] = {}
        for stage, result in self.results().items():
            for key, std in result.uncertainty.items():
                if isinstance(std, (int, float, np.floating)) and not isinstance(std, bool):
                    out[".".join(names.stage_key(stage, key))] = float(std)
        bootstrap = self.intervals.bootstrap if self.intervals is not None else None
        for key, values in (bootstrap.replicates.items() if bootstrap is not None else ()):
            finite = np.asarray(values, dtype=float)
            finite = finite[np.isfinite(finite)]
            if key not in out and finite.size >= 2:
                out[key] = float(np.std(finite, ddof=1))
        return NamedValues(out, "standard deviation")

    def interval(self, name: str) -> tuple[float, float]:
        """The 0.95 interval (low, high) of parameter ``name`` ("section.name", e.g.
        "friction.sigma0"), registry units: the interval step's when it ran (params.json
        ``intervals``), else the stages' own. `UnknownName` (a KeyError) naming the closest
        parameter that has one."""
        return self.intervals_by_name()[name]

    def intervals_by_name(self) -> NamedValues:
        """Every 0.95 interval of the fit, "section.name" -> (low, high); see `interval`."""
        out: dict[str, tuple[float, float]] = {}
        if self.intervals is not None:
            for section, block in self.intervals.block.items():
                if isinstance(block, Mapping):
                    out.update({f"{section}.{n}": (float(lo), float(hi)) for n, (lo, hi) in block.items()})
        else:
            for stage, result in self.results().items():
                out.update({".".join(names.stage_key(stage, key)): (float(lo), float(hi))
                            for key, (lo, hi) in result.intervals.items()})
        return NamedValues(out, "0.95 interval")

    def __repr__(self) -> str:
        """One line: campaign, each stage's status, number of warnings."""
        stages = ", ".join(f"{n} {o.status if o.result is None or o.result.success else 'failed'}"
                           for n, o in self.stages.items())
        return f"<FitResult {self.campaign_name!r}: {stages}; {len(self.warnings)} warnings>"

    def summary(self) -> str:
        """A few lines for a person: each stage's outcome, every scalar parameter with its
        standard deviation and 0.95 interval (registry units), the number of warnings."""
        lines = [f"fit of {self.campaign_name!r} (seed {self.config.seed})"]
        for name, outcome in self.stages.items():
            result = outcome.result
            state = outcome.reason if result is None else (result.message or "ok")
            lines.append(f"  {name:8s} {outcome.status:8s} {outcome.seconds:6.2f} s  {state}")
        std, intervals = self.uncertainty, self.intervals_by_name()
        for section in ("motor", "friction"):
            values = getattr(self.params, section)
            for field_ in fields(values) if values is not None else ():
                value = getattr(values, field_.name)
                if not isinstance(value, float):
                    continue
                key = f"{section}.{field_.name}"
                spread = f" ± {std[key]:.4g}" if key in std else ""
                low_high = f"  [{intervals[key][0]:.4g}, {intervals[key][1]:.4g}]" if key in intervals else ""
                lines.append(f"  {key:24s} {value:12.6g}{spread}{low_high}")
        lines.append(f"  {len(self.warnings)} warning{'s' if len(self.warnings) != 1 else ''}")
        return "\n".join(lines)


def fit(campaign: Campaign, config: FitConfig = FitConfig(), *, progress: Progress | None = None) -> FitResult:
    """Run every stage the campaign has runs for, in order, each on what the earlier found, then the intervals.

    campaign: a loaded `Campaign`. config: seed, stage and interval settings (`FitConfig`).
    progress: optional ``progress(stage, done, total)`` as the swarms iterate (stage
    "intervals" for the bootstrap's replicates). Returns a `FitResult` with its interval step
    (`bootstrap.compute_intervals`, whose replicates re-run the stages through `point_fit`) and
    its warnings; a stage's `StageError` (unusable data) propagates.
    """
    from .bootstrap import compute_intervals

    point = point_fit(campaign, config, progress=progress)
    intervals = compute_intervals(campaign, point, config.intervals, refit=point_fit,
                                  **_progress_kw(progress, "intervals"))
    point = replace(point, intervals=intervals)
    return replace(point, warnings=fit_warnings(campaign, point, stage_runs(campaign)))


def point_fit(campaign: Campaign, config: FitConfig, *, progress: Progress | None = None,
              reuse: Mapping[str, StageResult] | None = None, start: Params | None = None,
              replicate: bool = False) -> FitResult:
    """The stages of `fit` without its interval step and warnings: ripple, rigid, static,
    dynamic, each run when the campaign has its runs, on what the earlier ones found.

    `fit` calls it for the point estimate, and the bootstrap's replicates through the
    `bootstrap.StageRunner` `fit` hands it (``refit``). campaign, config, progress: as `fit`'s.
    reuse: stage name -> a result to take as that stage's instead of running it (the
    replicates reuse the point ripple). start: a replicate's warm start, the point fit's
    parameters: the dynamic stage starts its polish at their sigma0, sigma1, a3_dyn instead of
    running its swarm. replicate: a bootstrap replicate: the dynamic stage skips its own
    covariance and intervals (the replicates replace them). Returns a `FitResult` without
    ``intervals`` and ``warnings``; a stage's `StageError` (unusable data) propagates.

    BLAS runs on one thread meanwhile (`model.threads.single_thread_blas`): the same last bits for
    any environment's BLAS thread setting, which the dynamic stage would amplify.
    """
    from ..model.threads import single_thread_blas

    with single_thread_blas():
        return _run_stages(campaign, config, progress=progress, reuse=reuse, start=start, replicate=replicate)


def _run_stages(campaign: Campaign, config: FitConfig, *, progress: Progress | None,
                reuse: Mapping[str, StageResult] | None, start: Params | None, replicate: bool) -> FitResult:
    """`point_fit`'s stages, in order (its docstring)."""
    from ..campaign.inspect import inspect_campaign
    from .dynamic import fit_dynamic
    from .rigid import fit_rigid
    from .ripple import fit_ripple
    from .static import fit_static

    seeds = np.random.SeedSequence(config.seed).spawn(len(STAGES))
    rngs = {name: np.random.default_rng(s) for name, s in zip(STAGES, seeds)}
    outcomes: dict[str, StageOutcome] = {}
    params = Params(campaign=campaign.name)

    def run_stage(name: str, why_skipped: str, call: Callable[[], StageResult]) -> None:
        nonlocal params
        if why_skipped:
            outcomes[name] = StageOutcome(name, "skipped", why_skipped)
            return
        started = time.perf_counter()
        result = reuse[name] if reuse and name in reuse else call()
        outcomes[name] = StageOutcome(name, "ok", "", result, time.perf_counter() - started)
        params = result.apply(params)

    known = known_parameters(campaign.known, config.known)

    ripple_runs = campaign.runs_of("ripple")
    run_stage("ripple", "" if ripple_runs else "the campaign has no 'ripple' runs",
              lambda: fit_ripple(ripple_runs, StageBase(params=params), settings=config.ripple, known=known,
                                 rng=rngs["ripple"]))

    rigid_runs = campaign.runs_of("rigid")
    run_stage("rigid", "" if rigid_runs else "the campaign has no 'rigid' runs",
              lambda: fit_rigid(rigid_runs, StageBase(params=params), settings=config.rigid, known=known,
                                rng=rngs["rigid"]))

    static_runs = campaign.runs_of("static")
    rigid = outcomes.get("rigid")
    direction = rigid.result.unidentified_offset_direction(known) if rigid and rigid.result else 0
    run_stage("static", "" if static_runs else "the campaign has no 'static' runs",
              lambda: fit_static(static_runs, StageBase(params=params, offset_direction=direction),
                                 settings=config.static, known=known, rng=rngs["static"],
                                 **_progress_kw(progress, "static")))

    # every dynamic and presliding run, fitted jointly; the held parameters' errors go into its intervals
    dynamic_runs = campaign.runs_of("dynamic") + campaign.runs_of("presliding")
    if not dynamic_runs:
        why = "the campaign has no 'dynamic' or 'presliding' run"
    elif params.motor is None:
        why = "needs the motor constant K, but the rigid stage did not run"
    elif params.friction is None:
        why = "needs the static friction map, but the static stage did not run"
    else:
        why = ""
    held_std = {".".join(names.stage_key(stage, key)): std for stage in ("rigid", "static")
                if outcomes.get(stage) is not None and outcomes[stage].result is not None
                for key, std in outcomes[stage].result.uncertainty.items()}
    dynamic_base = StageBase(params=params, std=held_std, encoder_resolution_mm=campaign.encoder_resolution,
                             warm_start=start, replicate=replicate)
    run_stage("dynamic", why, lambda: fit_dynamic(dynamic_runs, dynamic_base, settings=config.dynamic, known=known,
                                                  rng=rngs["dynamic"], **_progress_kw(progress, "dynamic")))

    return FitResult(params=params, stages=outcomes, config=config, campaign_name=campaign.name,
                     input_hashes=campaign.input_hashes(),
                     campaign_summary=inspect_campaign(campaign).to_dict()["runs"],
                     units=campaign.units,
                     excluded=tuple(campaign.excluded),  # information, not warnings
                     known=known)


def stage_runs(campaign: Campaign) -> dict[str, tuple]:
    """Stage name -> the campaign's runs `point_fit` gives that stage (the dynamic stage's: every
    dynamic and presliding run), what `fit_warnings` checks each stage's use of."""
    return {"ripple": campaign.runs_of("ripple"), "rigid": campaign.runs_of("rigid"),
            "static": campaign.runs_of("static"),
            "dynamic": campaign.runs_of("dynamic") + campaign.runs_of("presliding")}


def fit_warnings(campaign: Campaign, fit: FitResult, given: Mapping[str, tuple]) -> tuple[FitWarning, ...]:
    """Every warning of a fit (identify/warnings.py), in order: each stage's (what its result
    reports, and each run it was given but did not use, or could not run on), the interval
    step's poorly determined parameters, the campaign checks', then the physics-sanity checks';
    each message in the campaign's units (`CampaignUnits.label`)."""
    out: list[FitWarning] = []
    for name in STAGES:
        outcome = fit.stages[name]
        if outcome.result is not None:
            out += collect_stage_warnings(name, outcome.result, given.get(name, ()))
        elif given.get(name):  # a stage with runs that could not run: every run of it is unused
            out += [FitWarning("dropped_run", f"not used: the {name} stage did not run ({outcome.reason})",
                               stage=name, run=run.file) for run in given[name]]
    if fit.intervals is not None:
        if fit.intervals.fallback:  # asked for the bootstrap, got the stages' normal intervals
            out.append(FitWarning("fallback", f"the bootstrap did not run, the intervals are the stages' normal "
                                              f"ones: {fit.intervals.fallback}", stage="intervals"))
        flagged = {w.subject for w in out if w.cls == "poorly_determined"}
        out += [FitWarning("poorly_determined", str(why), stage="intervals", subject=key)
                for key, why in fit.intervals.poorly_determined.items() if key not in flagged]
    out += campaign_warnings(campaign)
    out += _sanity_warnings(campaign, fit)
    # every message is worded in model.md's units (mm, µm, V): say them in the campaign's, once, here
    return tuple(replace(w, message=campaign.units.label(w.message)) for w in merge(out))


def _sanity_warnings(campaign: Campaign, fit: FitResult) -> tuple[FitWarning, ...]:
    """Physics-sanity warnings: identify/sanity.py's ``sanity_warnings(campaign, fit)`` (class "sanity")."""
    return tuple(sanity_warnings(campaign, fit))




def _progress_kw(progress: Progress | None, stage: str) -> dict[str, Any]:
    if progress is None:
        return {}
    return {"progress": lambda done, total: progress(stage, done, total)}
