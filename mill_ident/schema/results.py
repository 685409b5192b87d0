"""params.json ``results``: the numbers the report and the CLI show, one typed object per stage that ran.

Built from the stages' typed result fields (`FitResults.from_stages`), never from their
``diagnostics`` (a JSON dump for people that nothing reads back), and read back by
`read_results` with the schema's `Checker`. Numbers are in model.md's units (mm, V, s), as the
parameters are; a number a stage could not compute (not finite) is ``null``::

    results.ripple    runs: [{label, resampled_residual_rms_V}]        Table 1's order
    results.rigid     velocity_simulation, velocity_relative_error_percent
    results.static    map_selection: {form, criterion, reason, scores: {<form>: {k, rss_V2, aic, bic}}}
                      or null (model.md's form, not chosen among others)
    results.dynamic   joint_cost, runs: [{file, kind, n_samples, cost, ...}] (`RUN_KEYS` per kind)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from . import names
from .checks import Checker

#: The keys of one ``results.dynamic.runs`` entry, by the run's kind.
RUN_KEYS = {"dynamic": ("file", "kind", "n_samples", "cost", "sse_mm2", "rms_position_error_mm"),
            "presliding": ("file", "kind", "n_samples", "cost", "chi2", "n_statistics", "burst_chi2",
                           "hold_point_mm", "noise_std_V")}
_SCORE_KEYS = ("k", "rss_V2", "aic", "bic")


@dataclass(frozen=True)
class RippleRunShown:
    """One ripple run (a constant-speed jog) as the ripple figures show it.

    label: the run's label (``Run.label``, else its file). resampled_residual_rms_V: RMS of the
    control resampled at equal distances less the identified model (eq. 16-17), V.
    """

    label: str
    resampled_residual_rms_V: float | None

    def to_dict(self) -> dict[str, Any]:
        """One entry of ``results.ripple.runs``."""
        return {"label": self.label, "resampled_residual_rms_V": self.resampled_residual_rms_V}


@dataclass(frozen=True)
class RippleShown:
    """``results.ripple``: the runs of Table 1, in its order (the order of fit.h5's ripple runs)."""

    runs: tuple[RippleRunShown, ...]

    def to_dict(self) -> dict[str, Any]:
        """``results.ripple``."""
        return {"runs": [r.to_dict() for r in self.runs]}


@dataclass(frozen=True)
class RigidShown:
    """``results.rigid``: the velocity panel of the rigid figure (dissertation Fig. 23).

    velocity_simulation: how the identified model was simulated on the figure's run, or why it
    was not ("none: ..."). velocity_relative_error_percent: ||v - v_sim|| / ||v|| in %, the
    filtered measured velocity against the simulated one; None without a simulation.
    """

    velocity_simulation: str
    velocity_relative_error_percent: float | None

    def to_dict(self) -> dict[str, Any]:
        """``results.rigid``."""
        return {"velocity_simulation": self.velocity_simulation,
                "velocity_relative_error_percent": self.velocity_relative_error_percent}


@dataclass(frozen=True)
class MapFormScore:
    """One static map form scored (identify/static.py, "Static map forms").

    form: the form's name; k: its free parameters; rss_V2: residual sum of squares, V^2; aic,
    bic: its information criteria (unit-free).
    """

    form: str
    k: int
    rss_V2: float | None
    aic: float | None
    bic: float | None

    def to_dict(self) -> dict[str, Any]:
        """One entry of ``results.static.map_selection.scores`` (keyed by the form)."""
        return {"k": self.k, "rss_V2": self.rss_V2, "aic": self.aic, "bic": self.bic}


@dataclass(frozen=True)
class MapSelectionShown:
    """The static map form identified and why (the stage's `MapSelection`, as shown).

    form: the form identified; criterion: "bic" or "aic"; reason: one line on the choice;
    scores: every form fitted, in the order the stage scored them.
    """

    form: str
    criterion: str
    reason: str
    scores: tuple[MapFormScore, ...]

    def to_dict(self) -> dict[str, Any]:
        """``results.static.map_selection``."""
        return {"form": self.form, "criterion": self.criterion, "reason": self.reason,
                "scores": {s.form: s.to_dict() for s in self.scores}}


@dataclass(frozen=True)
class StaticShown:
    """``results.static``. map_selection: None when the fit used model.md's form without choosing
    among forms (the report and the CLI then show no map-form table)."""

    map_selection: MapSelectionShown | None

    def to_dict(self) -> dict[str, Any]:
        """``results.static``."""
        return {"map_selection": None if self.map_selection is None else self.map_selection.to_dict()}


@dataclass(frozen=True)
class DynamicRunShown:
    """One run fitted by the dynamic stage, at the estimate (the stage's `DynamicRunFit`).

    file; kind: "dynamic" (open loop, eq. 33) or "presliding"; n_samples; cost: its term of the
    joint cost J (1). An open-loop run: sse_mm2 (g_j of eq. 33, mm^2) and rms_position_error_mm
    (sqrt(g_j / n_samples), mm). A presliding run: chi2 (1) over n_statistics burst statistics,
    burst_chi2 (each burst's share, 1), hold_point_mm (the held position x0, mm), noise_std_V
    (the replays' process-noise level, V per sample). None (empty) where not of the run's kind.
    """

    file: str
    kind: str
    n_samples: int
    cost: float | None
    sse_mm2: float | None = None
    rms_position_error_mm: float | None = None
    chi2: float | None = None
    n_statistics: int | None = None
    burst_chi2: tuple[float | None, ...] = ()
    hold_point_mm: float | None = None
    noise_std_V: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """One entry of ``results.dynamic.runs``: the keys of its kind (`RUN_KEYS`)."""
        return {key: list(getattr(self, key)) if key == "burst_chi2" else getattr(self, key)
                for key in RUN_KEYS[self.kind]}


@dataclass(frozen=True)
class DynamicShown:
    """``results.dynamic``: each fitted run (open-loop runs first, then presliding) and the joint
    cost J at the estimate (a chi-square, 1; None when not finite)."""

    runs: tuple[DynamicRunShown, ...]
    joint_cost: float | None

    def runs_of(self, kind: str) -> tuple[DynamicRunShown, ...]:
        """The runs of one kind ("dynamic", "presliding"), in order."""
        return tuple(r for r in self.runs if r.kind == kind)

    @property
    def rms_position_error_mm(self) -> float | None:
        """The first open-loop run's RMS position error, mm (its stick-slip figure); None without one."""
        return next((r.rms_position_error_mm for r in self.runs_of("dynamic")), None)

    def to_dict(self) -> dict[str, Any]:
        """``results.dynamic``."""
        return {"joint_cost": self.joint_cost, "runs": [r.to_dict() for r in self.runs]}


@dataclass(frozen=True)
class FitResults:
    """params.json ``results``: one section per stage that ran, None for a skipped stage."""

    ripple: RippleShown | None = None
    rigid: RigidShown | None = None
    static: StaticShown | None = None
    dynamic: DynamicShown | None = None

    @classmethod
    def from_stages(cls, stages: Mapping[str, Any]) -> "FitResults":
        """The sections of the stage results that ran (stage name -> its `StageResult`, or None),
        from their typed fields."""
        build = {"ripple": _ripple, "rigid": _rigid, "static": _static, "dynamic": _dynamic}
        return cls(**{name: build[name](result) for name, result in stages.items() if result is not None})

    def to_dict(self) -> dict[str, Any]:
        """``results``: the sections present, in stage order."""
        return {name: getattr(self, name).to_dict() for name in names.STAGES if getattr(self, name) is not None}


# --- from the stage results -------------------------------------------------------------------
def _finite(value: Any) -> float | None:
    """``value`` as a float, None when absent or not finite (JSON null)."""
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _ripple(result: Any) -> RippleShown:
    """From `RippleResult.table` and `RippleResult.resampled_residual_rms_V`."""
    return RippleShown(tuple(RippleRunShown(row.label, _finite(result.resampled_residual_rms_V[row.label]))
                             for row in result.table))


def _rigid(result: Any) -> RigidShown:
    """From `RigidResult.velocity_simulation` and `RigidResult.velocity_relative_error_percent`."""
    return RigidShown(str(result.velocity_simulation), _finite(result.velocity_relative_error_percent))


def _static(result: Any) -> StaticShown:
    """From `StaticResult.map_selection`, shown when it is reported (a form asked for or found
    other than model.md's)."""
    selection = result.map_selection
    if not selection.reported:
        return StaticShown(None)
    scores = tuple(MapFormScore(form, int(s["k"]), _finite(s["rss_V2"]), _finite(s["aic"]), _finite(s["bic"]))
                   for form, s in selection.scores.items())
    return StaticShown(MapSelectionShown(str(selection.form), str(selection.criterion), str(selection.reason),
                                         scores))


def _dynamic(result: Any) -> DynamicShown:
    """From `DynamicResult.runs` and `DynamicResult.joint_cost`."""
    runs = tuple(DynamicRunShown(file=str(r.file), kind=str(r.kind), n_samples=int(r.n_samples), cost=_finite(r.cost),
                                 sse_mm2=_finite(r.sse_mm2), rms_position_error_mm=_finite(r.rms_position_error_mm),
                                 chi2=_finite(r.chi2),
                                 n_statistics=None if r.n_statistics is None else int(r.n_statistics),
                                 burst_chi2=tuple(_finite(b) for b in r.burst_chi2),
                                 hold_point_mm=_finite(r.hold_point_mm), noise_std_V=_finite(r.noise_std_V))
                 for r in result.runs)
    return DynamicShown(runs, _finite(result.joint_cost))


# --- reading ----------------------------------------------------------------------------------
def read_results(c: Checker, data: Mapping[str, Any], ran: Mapping[str, bool]) -> FitResults:
    """``results`` of a params.json: exactly one section per stage that ran (``ran``: stage -> it ran)."""
    block = c.mapping(data, "results")
    c.keys(block, names.STAGES, "results")
    for name in names.STAGES:
        if (name in block) != ran[name]:
            state = "ran" if ran[name] else "was skipped"
            raise c.fail(f"results.{name}", f"is {'missing' if ran[name] else 'present'}, but stage "
                                            f"'{name}' {state}")
    read = {"ripple": _read_ripple, "rigid": _read_rigid, "static": _read_static, "dynamic": _read_dynamic}
    return FitResults(**{name: read[name](c, c.mapping(block, name, "results"), f"results.{name}")
                         for name in names.STAGES if name in block})


def _number(c: Checker, entry: Mapping[str, Any], key: str, where: str) -> float | None:
    """``entry[key]`` (required): a finite number or null."""
    return c.number_or_null(c.required(entry, key, where), f"{where}.{key}")


def _object(c: Checker, value: Any, where: str, keys: tuple[str, ...]) -> Mapping[str, Any]:
    """``value``: an object with only ``keys``."""
    if not isinstance(value, Mapping):
        raise c.fail(where, f"must be an object {{{', '.join(keys)}}}, got {type(value).__name__}")
    c.keys(value, keys, where)
    return value


def _read_ripple(c: Checker, block: Mapping[str, Any], where: str) -> RippleShown:
    c.keys(block, ("runs",), where)
    runs = []
    for i, entry in enumerate(c.sequence(block, "runs", where)):
        at = f"{where}.runs[{i}]"
        entry = _object(c, entry, at, ("label", "resampled_residual_rms_V"))
        runs.append(RippleRunShown(c.text(entry, "label", at), _number(c, entry, "resampled_residual_rms_V", at)))
    return RippleShown(tuple(runs))


def _read_rigid(c: Checker, block: Mapping[str, Any], where: str) -> RigidShown:
    c.keys(block, ("velocity_simulation", "velocity_relative_error_percent"), where)
    return RigidShown(c.text(block, "velocity_simulation", where),
                      _number(c, block, "velocity_relative_error_percent", where))


def _read_static(c: Checker, block: Mapping[str, Any], where: str) -> StaticShown:
    c.keys(block, ("map_selection",), where)
    selection = c.required(block, "map_selection", where)
    if selection is None:
        return StaticShown(None)
    at = f"{where}.map_selection"
    selection = _object(c, selection, at, ("form", "criterion", "reason", "scores"))
    scores = []
    for form, entry in c.mapping(selection, "scores", at).items():
        score_at = f"{at}.scores.{form}"
        entry = _object(c, entry, score_at, _SCORE_KEYS)
        scores.append(MapFormScore(str(form), c.integer(entry, "k", score_at, minimum=0),
                                   *(_number(c, entry, key, score_at) for key in _SCORE_KEYS[1:])))
    return StaticShown(MapSelectionShown(c.text(selection, "form", at), c.text(selection, "criterion", at),
                                         c.text(selection, "reason", at), tuple(scores)))


def _read_dynamic(c: Checker, block: Mapping[str, Any], where: str) -> DynamicShown:
    c.keys(block, ("joint_cost", "runs"), where)
    runs = [_read_dynamic_run(c, entry, f"{where}.runs[{i}]")
            for i, entry in enumerate(c.sequence(block, "runs", where))]
    return DynamicShown(tuple(runs), _number(c, block, "joint_cost", where))


def _read_dynamic_run(c: Checker, entry: Any, where: str) -> DynamicRunShown:
    """One ``results.dynamic.runs`` entry: the keys of its kind (`RUN_KEYS`), all of them."""
    if not isinstance(entry, Mapping):
        raise c.fail(where, f"must be an object, got {type(entry).__name__}")
    kind = c.text(entry, "kind", where)
    if kind not in RUN_KEYS:
        raise c.fail(f"{where}.kind", f"must be one of {', '.join(RUN_KEYS)}, got {kind!r}")
    c.keys(entry, RUN_KEYS[kind], where)
    common = {"file": c.text(entry, "file", where), "kind": kind,
              "n_samples": c.integer(entry, "n_samples", where, minimum=0), "cost": _number(c, entry, "cost", where)}
    if kind == "dynamic":
        return DynamicRunShown(**common, sse_mm2=_number(c, entry, "sse_mm2", where),
                               rms_position_error_mm=_number(c, entry, "rms_position_error_mm", where))
    bursts = c.sequence(entry, "burst_chi2", where)
    return DynamicRunShown(**common, chi2=_number(c, entry, "chi2", where),
                           n_statistics=c.integer(entry, "n_statistics", where, minimum=0),
                           burst_chi2=tuple(c.number_or_null(b, f"{where}.burst_chi2[{i}]")
                                            for i, b in enumerate(bursts)),
                           hold_point_mm=_number(c, entry, "hold_point_mm", where),
                           noise_std_V=_number(c, entry, "noise_std_V", where))
