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
* A stage puts them in ``StageResult.warnings`` (a tuple of `FitWarning`) or, as before, in
  its diagnostics; `collect_stage_warnings` turns what the stages already report
  (``at_bounds``, ``skipped_runs``, ``runs_used``, the rigid stage's LS fallback,
  ``poorly_determined``, ``diagnostics["warnings"]``) into `FitWarning` objects.
* Other checks (e.g. physics sanity, identify/sanity.py) build ``FitWarning(cls, message,
  stage=..., run=..., subject=...)`` with one of `WARNING_CLASSES` and hand them to
  `mill_ident.identify.pipeline.identify` through its result (``FitResult.warnings``);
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


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, (list, tuple)) else []


def collect_stage_warnings(stage: str, result: Any, given_runs: Sequence[Any] = ()) -> tuple[FitWarning, ...]:
    """The warnings of one stage's `StageResult`, from what the stage already reports.

    stage: its name. result: the `StageResult`. given_runs: the `Run` objects the pipeline
    handed to the stage; one the stage neither used nor named as skipped is a ``dropped_run``
    with "not used by the stage" (only when the stage says which runs it used:
    ``diagnostics["runs_used"]`` or ``diagnostics["runs"][i]["file"]``).
    """
    out: list[FitWarning] = list(getattr(result, "warnings", ()) or ())
    diag: Mapping[str, Any] = getattr(result, "diagnostics", {}) or {}
    if not result.success:
        out.append(FitWarning("stage_failed", f"the result is not usable: {result.message}", stage=stage))
    # runs the stage dropped, with the stage's reason
    named: set[str] = set()
    for entry in _as_list(diag.get("skipped_runs")):
        if isinstance(entry, Mapping):
            file = str(entry.get("file", ""))
            named.add(file)
            out.append(FitWarning("dropped_run", f"not used: {entry.get('reason', 'no reason given')}",
                                  stage=stage, run=file))
    used = diag.get("runs_used")
    entries = diag.get("runs")
    if used is None and isinstance(entries, (list, tuple)) and entries and all(
            isinstance(r, Mapping) and ("file" in r or "label" in r) for r in entries):
        used = [r.get("file", r.get("label")) for r in entries]
    if used is not None and given_runs:
        used_set = {str(f) for f in used}
        for run in given_runs:
            if run.file not in used_set and (run.label or "") not in used_set and run.file not in named:
                out.append(FitWarning("dropped_run", f"a '{run.kind}' run the stage did not use (it does not say "
                                                     f"why)", stage=stage, run=run.file))
    # fallbacks: the rigid stage returns LS when IDIM-IV was asked for and failed
    settings = diag.get("settings") if isinstance(diag.get("settings"), Mapping) else {}
    estimator = diag.get("estimator")
    if estimator is not None and settings.get("estimator") not in (None, estimator):
        why = "; ".join(str(m) for m in _as_list(diag.get("messages"))) or f"{settings.get('estimator')} failed"
        out.append(FitWarning("fallback", f"{str(settings.get('estimator')).upper()} was asked for, "
                                          f"{str(estimator).upper()} was used: {why}", stage=stage))
    for message in _as_list(diag.get("fallbacks")):
        out.append(FitWarning("fallback", str(message), stage=stage))
    section = {"ripple": "ripple", "rigid": "motor", "static": "friction", "dynamic": "friction"}.get(stage, "")
    bounds = diag.get("bounds") if isinstance(diag.get("bounds"), Mapping) else {}
    values = getattr(result, "params", {}) or {}
    for name in _as_list(diag.get("at_bounds")):
        box = bounds.get(name)
        value = values.get(name)
        detail = (f"{value:.6g} on the edge of its search box [{box[0]:.6g}, {box[1]:.6g}]"
                  if isinstance(value, (int, float)) and isinstance(box, (list, tuple)) and len(box) == 2
                  else "on the edge of its search box")
        out.append(FitWarning("on_bound", f"ended at {detail}: the optimum may lie beyond it, or the runs show "
                                          f"no effect of it", stage=stage, subject=f"{section}.{name}"))
    for name, why in (getattr(result, "poorly_determined", {}) or {}).items():
        out.append(FitWarning("poorly_determined", str(why), stage=stage, subject=f"{section}.{name}"))
    for message in _as_list(diag.get("warnings")):
        out.append(FitWarning("stage_note", str(message), stage=stage))
    return merge(out)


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
