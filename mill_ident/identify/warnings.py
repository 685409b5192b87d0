"""One mechanism for everything a fit must not keep silent (issue 14, "nothing silent").

A `FitWarning` is one thing the reader of a result must know before trusting it: a run that
a stage did not use (and why), a fallback to a simpler method, a parameter that ended on the
edge of its search box, a parameter the campaign does not determine, a physics-sanity
finding, a campaign-check warning on a run. `FitResult.warnings` holds them in the order
they were found; params.json writes them under ``warnings`` (a list of `FitWarning.to_dict`,
the key present only when there is at least one, so a clean fit's document is unchanged);
the CLI summary, the report's warnings box and the batch summary show them, and
``mill-ident fit --strict`` / ``batch --strict`` exit 1 when there is any.

Producing warnings
------------------
* A stage puts its own in ``StageResult.warnings`` (a tuple of `FitWarning`), built by
  `stage_warnings` from its typed fields (failure, skipped runs, fallbacks such as the rigid
  stage's LS for IV, ``at_bounds``, ``poorly_determined``, its notes);
  `collect_stage_warnings` only gathers them, with the runs the pipeline gave the stage that it
  neither used (``runs_used``) nor named (``skipped_runs``).
* Other checks (e.g. physics sanity, identify/sanity.py) build ``FitWarning(cls, message,
  stage=..., run=..., subject=...)`` with one of `WARNING_CLASSES` and hand them to
  `mill_ident.identify.pipeline.fit` through its result (``FitResult.warnings``);
  `merge` keeps the order and drops exact duplicates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

#: Every warning class, with what it means (docs/campaign-format.md "Warnings").
WARNING_CLASSES: Mapping[str, str] = {
    "dropped_run": "a run that a stage was given but did not use, with the reason",
    "fallback": "a stage fell back to a simpler method than the one asked for",
    "on_bound": "a fitted parameter ended on the edge of its search box",
    "poorly_determined": "a parameter the campaign does not determine",
    "stage_failed": "a stage ran but its result is not usable",
    "stage_note": "a stage's own warning on its data or its fit",
    "campaign_check": "a soft problem the campaign checks found on a run",
    "sanity": "a physics-sanity check on the identified model failed",
}


@dataclass(frozen=True)
class FitWarning:
    """One warning of a fit.

    cls: one of `WARNING_CLASSES`. message: one sentence, units in it. stage: the stage it
    concerns ("ripple", "rigid", "static", "dynamic", "intervals", "campaign", "sanity" or ""). run: the
    run file it concerns, or "". subject: the parameter it concerns as ``section.name``
    (``friction.a1``), or "".
    """

    cls: str
    message: str
    stage: str = ""
    run: str = ""
    subject: str = ""

    def __post_init__(self) -> None:
        if self.cls not in WARNING_CLASSES:
            raise ValueError(f"unknown warning class {self.cls!r}; known: {', '.join(WARNING_CLASSES)}")

    def line(self) -> str:
        """``[on_bound] static: friction.a1: ended on ...`` — one line for the terminal."""
        where = ": ".join(p for p in (self.stage, self.run, self.subject) if p)
        return f"[{self.cls}] " + (f"{where}: " if where else "") + self.message

    def to_dict(self) -> dict[str, str]:
        """One entry of params.json ``warnings``."""
        return {"class": self.cls, "stage": self.stage, "run": self.run, "subject": self.subject,
                "message": self.message}

    @classmethod
    def from_dict(cls, entry: Mapping[str, Any]) -> "FitWarning":
        """Inverse of `to_dict` (params.json ``warnings[i]``); ValueError on a malformed entry."""
        if not isinstance(entry, Mapping):
            raise ValueError(f"must be an object, got {entry!r}")
        unknown = set(entry) - {"class", "stage", "run", "subject", "message"}
        if unknown:
            raise ValueError(f"unknown key(s) {', '.join(sorted(unknown))}")
        for key in ("class", "message"):
            if not isinstance(entry.get(key), str):
                raise ValueError(f"'{key}' must be a string")
        for key in ("stage", "run", "subject"):
            if not isinstance(entry.get(key, ""), str):
                raise ValueError(f"'{key}' must be a string")
        return cls(entry["class"], entry["message"], entry.get("stage", ""), entry.get("run", ""),
                   entry.get("subject", ""))


def merge(*groups: Iterable[FitWarning]) -> tuple[FitWarning, ...]:
    """All warnings of ``groups`` in order, exact duplicates dropped."""
    out: list[FitWarning] = []
    for group in groups:
        for w in group:
            if w not in out:
                out.append(w)
    return tuple(out)


#: The registry section of each stage's plain parameter names (a warning's subject "section.name").
STAGE_SECTIONS: Mapping[str, str] = {"ripple": "ripple", "rigid": "motor", "static": "friction",
                                     "dynamic": "friction"}
#: The classes a stage's own warnings start with, in this order (`stage_warnings`): the runs it
#: was given but did not use follow them (`collect_stage_warnings`).
_RUN_CLASSES = ("stage_failed", "dropped_run")


def stage_warnings(stage: str, *, success: bool, message: str, skipped_runs: Sequence[Any] = (),
                   fallbacks: Sequence[str] = (), params: Mapping[str, Any] | None = None,
                   bounds: Mapping[str, Sequence[float]] | None = None, at_bounds: Sequence[str] = (),
                   poorly_determined: Mapping[str, str] | None = None,
                   notes: Sequence[str] = ()) -> tuple[FitWarning, ...]:
    """A stage's own warnings (``StageResult.warnings``), from its typed fields, in this order.

    stage: its name. success, message: `StageResult.success` and ``message`` (``stage_failed``
    when not a success). skipped_runs: the runs it left out (`result.SkippedRun`: file, reason;
    ``dropped_run``). fallbacks: one sentence per simpler method it fell back to (``fallback``).
    params, bounds, at_bounds: its values (plain name -> registry units), its search box (name ->
    (low, high)) and the names that ended on an edge of it (``on_bound``). poorly_determined:
    name -> why (``poorly_determined``). notes: its own warnings on its data or fit (``stage_note``).
    Exact duplicates are dropped (`merge`).
    """
    out: list[FitWarning] = []
    if not success:
        out.append(FitWarning("stage_failed", f"the result is not usable: {message}", stage=stage))
    out += [FitWarning("dropped_run", f"not used: {s.reason}", stage=stage, run=str(s.file)) for s in skipped_runs]
    out += [FitWarning("fallback", str(m), stage=stage) for m in fallbacks]
    section = STAGE_SECTIONS.get(stage, "")
    out += [_on_bound(stage, section, name, (params or {}).get(name), (bounds or {}).get(name))
            for name in at_bounds]
    out += [FitWarning("poorly_determined", str(why), stage=stage, subject=f"{section}.{name}")
            for name, why in (poorly_determined or {}).items()]
    out += [FitWarning("stage_note", str(m), stage=stage) for m in notes]
    return merge(out)


def _on_bound(stage: str, section: str, name: str, value: Any, box: Sequence[float] | None) -> FitWarning:
    """``on_bound``: parameter ``name`` (value in registry units) on an edge of its box (low, high)."""
    detail = (f"{value:.6g} on the edge of its search box [{box[0]:.6g}, {box[1]:.6g}]"
              if isinstance(value, (int, float)) and isinstance(box, (list, tuple)) and len(box) == 2
              else "on the edge of its search box")
    return FitWarning("on_bound", f"ended at {detail}: the optimum may lie beyond it, or the runs show "
                                  f"no effect of it", stage=stage, subject=f"{section}.{name}")


def collect_stage_warnings(stage: str, result: Any, given_runs: Sequence[Any] = ()) -> tuple[FitWarning, ...]:
    """The warnings of one stage's `StageResult`: its own (``result.warnings``, `stage_warnings`),
    with each run the pipeline gave it that it neither used (``result.runs_used``, a file or a
    label) nor named as skipped (``result.skipped_runs``) a ``dropped_run`` after the stage's own
    failure and dropped runs.

    stage: its name. given_runs: the `Run` objects the pipeline handed to the stage.
    """
    own = tuple(result.warnings)
    used = {str(f) for f in result.runs_used}
    named = {s.file for s in result.skipped_runs}
    unused = [FitWarning("dropped_run", f"a '{run.kind}' run the stage did not use (it does not say why)",
                         stage=stage, run=run.file)
              for run in given_runs if run.file not in used and (run.label or "") not in used and run.file not in named]
    head = 0
    while head < len(own) and own[head].cls in _RUN_CLASSES:
        head += 1
    return merge(own[:head], unused, own[head:])


def campaign_warnings(campaign: Any) -> tuple[FitWarning, ...]:
    """The campaign checks' soft warnings (`Campaign.warnings`) as ``campaign_check`` warnings."""
    return tuple(FitWarning("campaign_check", str(w), stage="campaign") for w in campaign.warnings)


def read_warnings(data: Any, source: str = "params.json") -> tuple[FitWarning, ...]:
    """params.json ``warnings`` (absent: none) as `FitWarning` objects; ValueError naming the entry."""
    entries = data.get("warnings", []) if isinstance(data, Mapping) else []
    if not isinstance(entries, list):
        raise ValueError(f"{source}: 'warnings' must be a list")
    out = []
    for i, entry in enumerate(entries):
        try:
            out.append(FitWarning.from_dict(entry))
        except ValueError as exc:
            raise ValueError(f"{source}: warnings[{i}]: {exc}") from None
    return tuple(out)
