"""Replay a logged run on an identified plant, as the run was done (dissertation 2.6), and score it.

The simulation itself is `mill_ident.model.replay.simulate_run` (its module docstring gives
the rules: open or closed loop, compensation source, initial state, drive limit, known load).
A replay sees the rig as ideal (no DAC quantisation, no noise) except for the encoder
resolution when one is given and the drive's limit (the run's ``u_limit``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np

from .. import __version__
from ..campaign.model import Campaign, Run
from ..identify._settings import CheckedSettings, SettingTypeError, SettingValueError, setting
from ..errors import StageError
from ..model.params import Params
from ..schema import names
from ..model.replay import MODE_CLOSED_LOOP, is_closed_loop
from ..model.threads import single_thread_blas
from ..units import RUN_KINDS, SUBSTEPS_DEFAULT, CampaignUnits
from .adequacy import Adequacy, Finding, assess
from .replayed import Replay, replay_run
from .metrics import FitMetrics, compare, finite_or_none
from .run_adequacy import RunAdequacy, run_adequacy
from .residuals import FAMILY_SIGNIFICANCE
from .stroke import stroke_friction
from .oscillation import ENVELOPE_CYCLES, HYSTERESIS_FRACTION, StepMetrics, analyse_step
from .tracking import SETTLE_S, TrackingMetrics, analyse_tracking


# --- validation of runs and campaigns -----------------------------------------------------

#: Run kinds validated by default: the 2.6 experiments, the rigid and dynamic runs as free runs, and the
#: frf run (closed loop, like tracking: fit on the tracking error e).
DEFAULT_KINDS = ("step", "tracking", "rigid", "dynamic", "frf")


@dataclass(frozen=True)
class ValidateSettings(CheckedSettings):
    """How `validate_campaign` replays and judges runs.

    ``encoder_resolution`` (mm): None takes the campaign's (none when it gives none); the
    replayed rig is otherwise ideal (``dac_bits`` 0: no DAC quantisation).
    ``envelope_tolerance_per_cycle``: largest |growth per cycle - ideal growth per cycle|
    (fractions: 0.05 is five percent per cycle), judged over the first ``envelope_cycles``
    cycles after the step, that passes the oscillation test (2.6.1). The default leaves room
    for a rig compensator a few percent off: on the thesis-x twin (2 % parameter errors) the
    measured envelope departs from the ideal by up to 0.04 per cycle, while K -20 % or
    a0 x 2 make the replay depart by 0.07-0.28 per cycle.
    ``frequency_tolerance_percent`` likewise for the oscillation frequency (K -20 %: +11 %).
    ``tracking_settle_s``: s, loop transient left out after the start and after the switch.
    ``kinds``: the run kinds replayed, a non-empty tuple of campaign run kinds.
    ``adequacy``: make the adequacy tests (`run_adequacy`, `stroke.stroke_friction`) and the
    verdict (`adequacy.assess`); False leaves ``ValidationResult.adequacy`` None.
    """

    kinds: tuple[str, ...] = DEFAULT_KINDS
    encoder_resolution: float | None = setting(None, "float", optional=True, minimum=0.0)  # mm
    dac_bits: int = setting(0, "int", minimum=0)
    substeps: int = setting(SUBSTEPS_DEFAULT, "int", minimum=1)
    envelope_tolerance_per_cycle: float = setting(0.05, "float", minimum=0.0, strict_minimum=True)
    envelope_cycles: float = setting(ENVELOPE_CYCLES, "float", minimum=1.0)
    frequency_tolerance_percent: float = setting(2.0, "float", minimum=0.0, strict_minimum=True)
    hysteresis_fraction: float = setting(HYSTERESIS_FRACTION, "float", minimum=0.0, strict_minimum=True,
                                         maximum=1.0, strict_maximum=True)
    tracking_settle_s: float = setting(SETTLE_S, "float", minimum=0.0)  # s
    #: run the adequacy tests (docs/adequacy.md) and give validate.json its verdict
    adequacy: bool = setting(True, "bool")

    def __post_init__(self) -> None:
        super().__post_init__()
        owner = type(self).__name__
        if not isinstance(self.kinds, (tuple, list)) or not all(isinstance(k, str) for k in self.kinds):
            raise SettingTypeError(owner, "kinds", f"must be a tuple of run kinds, got {self.kinds!r}")
        if not self.kinds or any(k not in RUN_KINDS for k in self.kinds):
            raise SettingValueError(owner, "kinds", f"must be a non-empty subset of {', '.join(RUN_KINDS)}, "
                                                    f"got {tuple(self.kinds)!r}")

    def to_dict(self) -> dict[str, Any]:
        """validate.json's ``settings``."""
        out = asdict(self)
        out["kinds"] = list(self.kinds)
        return out


@dataclass(frozen=True, eq=False)
class RunValidation:
    """One run replayed and scored. ``fit_signal`` names what ``fit_percent`` is computed on:

    ``"e"`` (tracking error r - x) for closed-loop runs that follow a moving reference
    (tracking, closed-loop rigid), where x alone is dominated by r; ``"x"`` otherwise.
    """

    file: str
    kind: str
    replay: Replay
    fit_signal: str
    x: FitMetrics
    e: FitMetrics | None  # tracking error r - x, mm (closed loop)
    u: FitMetrics | None  # command, V (closed loop; an open-loop replay reuses the logged u)
    step: StepMetrics | None = None
    tracking: TrackingMetrics | None = None
    x_ideal: np.ndarray | None = None  # mm, ideal sampled loop (step runs under P control)
    control: ControlRms | None = None  # tracking runs with a compensation switch
    notes: tuple[str, ...] = ()
    adequacy: RunAdequacy | None = None  # the run's adequacy tests (run_adequacy), None when not made

    @property
    def fit(self) -> FitMetrics:
        """The metrics of ``fit_signal``."""
        return self.e if self.fit_signal == "e" else self.x

    @property
    def fit_percent(self) -> float:
        """fit % of the replay on ``fit_signal``."""
        return self.fit.fit_percent

    def signals(self) -> dict[str, np.ndarray]:
        """The run's validate.h5 datasets by name (`mill_ident.schema.names`): measured and
        replayed x and u, and where the run has them r, the tracking error r - x, the
        feedforward u_comp, the feedback part u - u_comp, the ideal loop."""
        rp = self.replay
        out = {names.VALIDATE_T: rp.t, names.VALIDATE_X_MEASURED: rp.x_measured,
               names.VALIDATE_X_REPLAYED: rp.x_replayed, names.VALIDATE_U_MEASURED: rp.u_measured,
               names.VALIDATE_U_REPLAYED: rp.u_replayed}
        if rp.r is not None:
            out[names.VALIDATE_R] = rp.r
            out[names.VALIDATE_E_MEASURED] = rp.r - rp.x_measured
            out[names.VALIDATE_E_REPLAYED] = rp.r - rp.x_replayed
        if rp.u_comp_measured is not None:
            out[names.VALIDATE_U_COMP_MEASURED] = rp.u_comp_measured
        if rp.u_comp_replayed is not None:
            out[names.VALIDATE_U_COMP_REPLAYED] = rp.u_comp_replayed
        if rp.u_comp_measured is not None and rp.u_comp_replayed is not None:
            out[names.VALIDATE_U_FEEDBACK_MEASURED] = rp.u_measured - rp.u_comp_measured
            out[names.VALIDATE_U_FEEDBACK_REPLAYED] = rp.u_replayed - rp.u_comp_replayed
        if self.x_ideal is not None:
            out[names.VALIDATE_X_IDEAL] = self.x_ideal
        if self.adequacy is not None:
            out.update(self.adequacy.signals())
        return out

    def _tracking_block(self) -> dict[str, Any] | None:
        """The tracking test's block, with the response at the tracking frequency against the
        replay's (`frf_point`) per span when the adequacy tests estimated it."""
        if self.tracking is None:
            return None
        block = self.tracking.to_dict()
        if self.adequacy is not None and self.adequacy.tracking_points:
            block["response_at_frequency"] = [p.to_dict() for p in self.adequacy.tracking_points]
        return block

    def to_dict(self) -> dict[str, Any]:
        """The run's row of validate.json (less its validate.h5 group, which the schema adds)."""
        fit = self.fit
        return {
            "file": self.file, "kind": self.kind,
            "fit_percent": finite_or_none(fit.fit_percent), "fit_signal": self.fit_signal,
            "rmse_mm": finite_or_none(fit.rmse), "nrmse": finite_or_none(fit.nrmse),
            "max_error_mm": finite_or_none(fit.max_error),
            "fit_x_percent": finite_or_none(self.x.fit_percent),
            "fit_e_percent": finite_or_none(self.e.fit_percent) if self.e is not None else None,
            "fit_u_percent": finite_or_none(self.u.fit_percent) if self.u is not None else None,
            "mode": self.replay.mode, "compensation_source": self.replay.compensation_source,
            "sample_time_s": self.replay.sample_time, "n_samples": int(self.replay.t.size),
            "initial_state": {"x0_mm": self.replay.x0, "v0_mm_per_s": self.replay.v0},
            "x": self.x.to_dict("mm"),
            "e": self.e.to_dict("mm") if self.e is not None else None,
            "u": self.u.to_dict("V") if self.u is not None else None,
            "step": self.step.to_dict() if self.step is not None else None,
            "tracking": self._tracking_block(),
            "control": self.control.to_dict() if self.control is not None else None,
            "notes": list(self.notes),
        }


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """Every validated run of a campaign, what was left out and why, and where it came from."""

    campaign: str
    runs: tuple[RunValidation, ...]
    skipped: tuple[tuple[str, str, str], ...]  # (file, kind, reason)
    settings: ValidateSettings
    provenance: Mapping[str, Any]
    adequacy: Adequacy | None = None  # does the model hold (validate.adequacy), None when not assessed

    def failing(self, fail_under_percent: float) -> tuple[RunValidation, ...]:
        """Runs whose fit % is under ``fail_under_percent`` (an undefined fit fails too)."""
        return tuple(r for r in self.runs
                     if not (math.isfinite(r.fit_percent) and r.fit_percent >= fail_under_percent))

    def __repr__(self) -> str:
        """One line: campaign, runs validated by kind, the smallest fit %, runs skipped."""
        kinds: dict[str, int] = {}
        for run in self.runs:
            kinds[run.kind] = kinds.get(run.kind, 0) + 1
        fits = [r.fit_percent for r in self.runs if math.isfinite(r.fit_percent)]
        worst = f"min fit {min(fits):.2f} %" if fits else "no fit %"
        return (f"<ValidationResult {self.campaign!r}: {len(self.runs)} runs "
                f"({', '.join(f'{n} {k}' for k, n in kinds.items())}); {worst}; {len(self.skipped)} skipped>")

    def summary(self) -> str:
        """A few lines for a person: each run's fit % (and on what signal), the oscillation test's
        verdicts, the runs skipped by reason."""
        lines = [f"validation of {self.campaign!r}: {len(self.runs)} runs"]
        for run in self.runs:
            line = f"  {run.file:24s} {run.kind:10s} fit {run.fit_percent:7.2f} % on {run.fit_signal}"
            if run.step is not None and run.step.envelope_ok is not None:
                line += (f"; envelope {'ok' if run.step.envelope_ok else 'FAILED'}, "
                         f"frequency {'ok' if run.step.frequency_ok else 'FAILED'}")
            lines.append(line)
        by_reason: dict[str, list[str]] = {}
        for file, _, why in self.skipped:
            by_reason.setdefault(why, []).append(file)
        lines += [f"  skipped {len(files)} run{'s' if len(files) != 1 else ''} ({why}): {', '.join(files[:3])}"
                  + (", ..." if len(files) > 3 else "") for why, files in by_reason.items()]
        return "\n".join(lines)

    def summary_record(self) -> dict[str, Any]:
        """validate.json's ``summary``: the smallest fit % and its run, the oscillation verdicts,
        the tracking error reductions (measured and replayed)."""
        fits = [r.fit_percent for r in self.runs if math.isfinite(r.fit_percent)]
        steps = [r.step for r in self.runs if r.step is not None and r.step.envelope_ok is not None]
        trackings = [r.tracking for r in self.runs if r.tracking is not None]
        worst = min(self.runs, key=lambda r: r.fit_percent if math.isfinite(r.fit_percent) else -math.inf)
        return {
            "n_runs": len(self.runs),
            "min_fit_percent": finite_or_none(min(fits)) if fits else None,
            "worst_run": worst.file,
            "envelope_ok": all(s.envelope_ok for s in steps) if steps else None,
            "frequency_ok": all(s.frequency_ok for s in steps) if steps else None,
            "tracking_reduction_measured": [finite_or_none(t.measured.reduction_rms) for t in trackings],
            "tracking_reduction_replayed": [finite_or_none(t.replayed.reduction_rms) for t in trackings],
        }


@dataclass(frozen=True)
class ControlRms:
    """RMS of a tracking run's control signal before and after compensation starts (Fig. 31), V.

    ``signal`` is "u - u_comp" (the feedback part, when the run logged its feedforward) or
    "u"; off: samples before ``switch_time_s``, on: from it.
    """

    signal: str
    switch_time_s: float
    measured_off_V: float
    measured_on_V: float
    replayed_off_V: float
    replayed_on_V: float

    def to_dict(self) -> dict[str, Any]:
        """The ``control`` block of a validate.json row."""
        return {"signal": self.signal, "switch_time_s": self.switch_time_s,
                "measured": {"rms_off_V": finite_or_none(self.measured_off_V),
                             "rms_on_V": finite_or_none(self.measured_on_V)},
                "replayed": {"rms_off_V": finite_or_none(self.replayed_off_V),
                             "rms_on_V": finite_or_none(self.replayed_on_V)}}


def control_rms(replay: Replay, switch_time_s: float) -> ControlRms | None:
    """`ControlRms` of a replayed tracking run; None when no sample lies on one side of the switch."""
    t = replay.t
    off, on = t < switch_time_s, t >= switch_time_s
    if not off.any() or not on.any():
        return None
    u_meas, u_rep, signal = replay.u_measured, replay.u_replayed, "u"
    if replay.u_comp_measured is not None and replay.u_comp_replayed is not None:
        u_meas, u_rep, signal = u_meas - replay.u_comp_measured, u_rep - replay.u_comp_replayed, "u - u_comp"

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x ** 2)))

    return ControlRms(signal, float(switch_time_s), rms(u_meas[off]), rms(u_meas[on]), rms(u_rep[off]),
                      rms(u_rep[on]))


def validate_run(run: Run, params: Params, *, settings: ValidateSettings = ValidateSettings(),
                 encoder_resolution: float = 0.0, residual_significance: float = FAMILY_SIGNIFICANCE) -> RunValidation:
    """Replay one run (`replay_run`) and score it: fits of x, e and u; the oscillation test for
    a step run (2.6.1), the tracking test for a tracking run (2.6.2).

    run: a campaign run; step and tracking runs must be closed loop (controller and r).
    params: the parameters under test (needs ``motor``).
    settings: `ValidateSettings` (its ``encoder_resolution`` is not read here).
    encoder_resolution: mm per count of the replayed encoder, 0 for none.
    residual_significance: the size of the run's residual test (`validate_campaign` shares
    `residuals.FAMILY_SIGNIFICANCE` among a campaign's runs).

    A test that cannot be done on the run (no step in r, no compensation switch, a
    controller that is not P for the ideal loop) leaves a line in ``notes``, not an error.
    """
    if run.kind in ("step", "tracking") and not is_closed_loop(run):
        raise StageError(f"{run.file}: a {run.kind} run needs a controller and a logged reference r")
    replay = replay_run(run, params, encoder_resolution=encoder_resolution, dac_bits=settings.dac_bits,
                        substeps=settings.substeps)
    closed = replay.mode == MODE_CLOSED_LOOP
    x_fit = compare(replay.x_measured, replay.x_replayed)
    e_fit = u_fit = None
    if closed:
        e_fit = compare(replay.r - replay.x_measured, replay.r - replay.x_replayed)
        u_fit = compare(replay.u_measured, replay.u_replayed)
    fit_signal = "e" if closed and run.kind != "step" else "x"
    notes: list[str] = []
    step = tracking = x_ideal = None
    if not np.all(np.isfinite(replay.x_replayed)):
        notes.append("the replay diverged (non-finite position): no oscillation or tracking test")
    elif run.kind == "step":
        try:
            step, x_ideal = analyse_step(
                replay.t, replay.r, replay.x_measured, replay.x_replayed, controller_type=run.controller.type,
                kp=run.controller.kp, motor_constant=params.motor.K, sample_time=replay.sample_time,
                v0=replay.v0, envelope_tolerance_per_cycle=settings.envelope_tolerance_per_cycle,
                frequency_tolerance_percent=settings.frequency_tolerance_percent,
                envelope_cycles=settings.envelope_cycles, hysteresis_fraction=settings.hysteresis_fraction)
        except StageError as exc:
            notes.append(f"no oscillation test: {exc}")
        if step is not None and step.ideal is None:
            notes.append(f"no ideal loop: controller {run.controller.type!r} is not P (eq. 41)")
    elif run.kind == "tracking":
        try:
            tracking = analyse_tracking(replay.t, replay.r, replay.x_measured, replay.x_replayed,
                                        run.compensation_mask(), settle_s=settings.tracking_settle_s)
        except StageError as exc:
            notes.append(f"no before/after comparison: {exc}")
    control = control_rms(replay, tracking.switch_time_s) if tracking is not None else None
    adequacy = run_adequacy(run, replay, params, residual_significance=residual_significance) \
        if settings.adequacy else None
    return RunValidation(file=run.file, kind=run.kind, replay=replay, fit_signal=fit_signal, x=x_fit, e=e_fit,
                         u=u_fit, step=step, tracking=tracking, x_ideal=x_ideal, control=control,
                         notes=tuple(notes), adequacy=adequacy)


def validate_campaign(campaign: Campaign, params: Params, *, settings: ValidateSettings = ValidateSettings(),
                      params_sha256: str | None = None, params_source: str | None = None) -> ValidationResult:
    """Replay every run of ``settings.kinds`` in ``campaign`` on ``params``, score it (2.6) and, with
    ``settings.adequacy``, ask whether the model holds (`campaign_adequacy`).

    Raises StageError when ``params`` has no motor constant or the campaign has no run to
    validate. ``params_sha256`` (of the params file, when there is one) goes to the provenance;
    ``params_source`` (that file's name) is named in the error of a missing motor section. BLAS
    runs on one thread (`model.threads.single_thread_blas`, as in the fit): the residual tests'
    small least-squares problems gain nothing from threads, and their last bits then do not
    depend on the thread count.
    """
    with single_thread_blas():
        return _validate_campaign(campaign, params, settings, params_sha256, params_source)


def _validate_campaign(campaign: Campaign, params: Params, settings: ValidateSettings, params_sha256: str | None,
                       params_source: str | None) -> ValidationResult:
    if params.motor is None:
        where = f"{params_source}: " if params_source else ""
        raise StageError(f"{where}validation needs the motor constant K ('motor' section of the parameters)")
    encoder = settings.encoder_resolution
    if encoder is None:
        encoder = campaign.encoder_resolution or 0.0
    runs, skipped = [], []
    share = FAMILY_SIGNIFICANCE / max(sum(run.kind in settings.kinds for run in campaign.runs), 1)
    for run in campaign.runs:
        if run.kind not in settings.kinds:
            skipped.append((run.file, run.kind, f"kind {run.kind!r} is not validated"))
            continue
        runs.append(validate_run(run, params, settings=settings, encoder_resolution=float(encoder),
                                 residual_significance=share))
    if not runs:
        raise StageError(f"campaign {campaign.name!r} has no run of kind {', '.join(settings.kinds)} to validate")
    provenance = {"tool": "mill-ident", "tool_version": __version__, "campaign_root": str(campaign.root),
                  "input_hashes": campaign.input_hashes(), "params_sha256": params_sha256,
                  "params": params.to_dict(), "encoder_resolution_mm": float(encoder)}
    adequacy = campaign_adequacy(campaign, params, runs) if settings.adequacy else None
    return ValidationResult(campaign=campaign.name, runs=tuple(runs), skipped=tuple(skipped), settings=settings,
                            provenance=provenance, adequacy=adequacy)


def campaign_adequacy(campaign: Campaign, params: Params, runs: Sequence[RunValidation]) -> Adequacy:
    """The verdict (`adequacy.assess`) of the validated runs' tests (`run_adequacy`: among them the
    residual tests, at `residuals.FAMILY_SIGNIFICANCE` for the campaign's runs together) and the
    stroke test of the campaign's static runs; a campaign without an frf run says that its
    response was not measured."""
    findings = [f for run in runs if run.adequacy is not None for f in run.adequacy.findings()]
    if not any(run.kind == "frf" for run in runs):
        findings.append(Finding("frf", None, math.nan, math.nan, None,
                                "no frf run was validated: the frequency response was not measured, so a delay or a "
                                "structural mode cannot be seen (docs/campaign-format.md, 'frf runs')"))
    findings += stroke_friction(campaign, params).findings()
    return assess(_in_units(f, campaign.units) for f in findings)


def _in_units(finding: Finding, units: CampaignUnits) -> Finding:
    """``finding`` with its message and quantities' units in the campaign's (deg, N·m on a rotary
    axis: `CampaignUnits.label`); the tests compute in the canonical units, which these are."""
    if units.is_default:
        return finding
    quantities = tuple(replace(q, unit=units.label(q.unit)) for q in finding.quantities)
    return replace(finding, message=units.label(finding.message), quantities=quantities)
