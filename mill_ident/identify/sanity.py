"""Physics sanity of a fit: results that cannot be physical are flagged (issue 15, item 5).

Plain functions from a loaded `Campaign` and a fit (`FitResult`, or its parts) to
`mill_ident.identify.warnings.FitWarning` objects of class ``"sanity"``; they never change
a number. `sanity_warnings` runs them all; the fit's warning machinery
(`mill_ident.identify.warnings`) carries them to params.json ``warnings``, the CLI summary,
the report and the batch summary, and ``--strict`` exits 1 on any.

What is flagged:

* a negative Coulomb term (motor ``f_c``, friction ``a0``) or a negative viscous term (motor
  ``c_v``, friction ``a2``): friction that pushes the axis along (model.md: a0, a2, c_v,
  f_c >= 0; eq. 29, 37 and section 2.4), e.g. u all zeros on a rigid run (K = 389 with
  f_c = -2.97 V);
* a parameter within `BOUND_TOLERANCE` of the width of its search box (``StageResult.bounds``)
  of an edge the stage did not itself report (``StageResult.at_bounds``): the optimum may lie beyond (e.g.
  u all zeros on the dynamic run: sigma0 = 1.000, the lower bound);
* a run whose u is constant (peak-to-peak below one DAC step, `dac_step_V`) while x moves
  by more than `MOVING_COUNTS` encoder counts: u is not the command that moved the axis;
* a run whose x spans fewer than `EXCITATION_COUNTS`
  encoder counts (`campaign.encoder_resolution`, else the smallest step of x): the
  excitation is too small for the encoder to show.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from ..campaign.checks import encoder_count
from ..units import DAC_BITS, U_SATURATION_V
from .warnings import FitWarning

#: A parameter this close to an edge of its box, as a fraction of the box width, is on it.
BOUND_TOLERANCE = 1e-6
#: x moving by more than this many encoder counts counts as "the axis moves".
MOVING_COUNTS = 10
#: A run whose x spans fewer encoder counts than this is too small an excitation.
EXCITATION_COUNTS = 5

#: (section, name, what it is): the terms that must not be negative.
_NON_NEGATIVE = (("motor", "f_c", "Coulomb friction"), ("motor", "c_v", "viscous friction"),
                 ("friction", "a0", "Coulomb friction"), ("friction", "a2", "viscous friction"))
_STAGE_OF = {"motor": "rigid", "friction": "static"}
_SECTION_OF = {"ripple": "ripple", "rigid": "motor", "static": "friction", "dynamic": "friction"}


def dac_step_V(bits: int = DAC_BITS, full_scale_V: float = U_SATURATION_V) -> float:
    """One step of the drive's DAC, V: 2 full_scale / 2^bits (units.DAC_BITS over +-U_SATURATION_V)."""
    return 2.0 * full_scale_V / float(2 ** bits)


def sign_warnings(params: Any) -> list[FitWarning]:
    """A negative Coulomb (f_c, a0) or viscous (c_v, a2) friction term of ``params`` (a `Params`)."""
    out = []
    for section, name, what in _NON_NEGATIVE:
        block = getattr(params, section, None)
        value = getattr(block, name, None) if block is not None else None
        if value is not None and math.isfinite(value) and value < 0:
            out.append(FitWarning("sanity", f"{name} = {value:.6g} V{'' if 'Coulomb' in what else ' s/mm'} is "
                                             f"negative: a {what} that pushes the axis along cannot be physical; "
                                             f"check u and its sign against x (and its scale)",
                                  stage=_STAGE_OF[section], subject=f"{section}.{name}"))
    return out


def bound_warnings(stage: str, result: Any) -> list[FitWarning]:
    """Parameters of one stage's `StageResult` on an edge of its search box that the stage did not report.

    Reads ``result.bounds`` ({name: (low, high)}, empty for a stage without a box) and
    ``result.at_bounds``, those the stage reported itself (they are the ``on_bound`` warnings already).
    """
    bounds: Mapping[str, Any] = result.bounds
    reported = set(result.at_bounds)
    values = result.params
    out = []
    for name, box in bounds.items():
        value = values.get(name)
        if name in reported or not isinstance(value, (int, float)) or not isinstance(box, (list, tuple)) \
                or len(box) != 2:
            continue
        low, high = float(box[0]), float(box[1])
        width = high - low
        if not (math.isfinite(width) and width > 0 and math.isfinite(value)):
            continue
        for edge, side in ((low, "lower"), (high, "upper")):
            if abs(value - edge) <= BOUND_TOLERANCE * width:
                out.append(FitWarning("sanity", f"{name} = {value:.6g} is on the {side} edge of its search box "
                                                 f"[{low:.6g}, {high:.6g}]: the runs do not pin it (or its optimum "
                                                 f"lies beyond the box)", stage=stage,
                                      subject=f"{_SECTION_OF.get(stage, stage)}.{name}"))
                break
    return out


def run_warnings(runs: Iterable[Any], encoder_resolution: float | None,
                 limit_of: Callable[[Any], float] | None = None) -> list[FitWarning]:
    """Per run (`Run`): u constant while x moves; x excitation smaller than a few encoder counts.

    limit_of: the run's drive limit (`Campaign.limit_of`; default 10 V), whose DAC step is the
    "constant" threshold."""
    out = []
    for run in runs:
        step = dac_step_V(full_scale_V=limit_of(run) if limit_of is not None else U_SATURATION_V)
        x = np.asarray(run.x, dtype=float)
        u = np.asarray(run.u, dtype=float)
        if x.size < 2:
            continue
        count = encoder_count(x, encoder_resolution)
        travel = float(np.ptp(x))
        u_span = float(np.ptp(u))
        if count is not None and travel > MOVING_COUNTS * count and u_span < step:
            out.append(FitWarning("sanity", f"u is constant ({float(u[0]):.6g} V, peak-to-peak {u_span:.3g} V, below "
                                            f"one DAC step of {step:.3g} V) while x moves {travel:.4g} mm: u is not the "
                                            f"command that moved the axis (wrong column, or a logger that did not record "
                                            f"it)", stage="campaign", run=run.file))
        if count is not None and travel < EXCITATION_COUNTS * count:
            out.append(FitWarning("sanity", f"x spans {travel:.3g} mm, {travel / count:.3g} encoder counts of "
                                            f"{count:.3g} mm: too small an excitation for the encoder to show "
                                            f"(at least {EXCITATION_COUNTS} counts)", stage="campaign", run=run.file))
    return out


def sanity_warnings(campaign: Any, result: Any) -> tuple[FitWarning, ...]:
    """Every physics-sanity warning of a fit: ``campaign`` a `Campaign`, ``result`` a `FitResult`;
    worded in model.md's units (the pipeline's `fit_warnings` says them in the campaign's)."""
    out = run_warnings(campaign.runs, campaign.encoder_resolution, campaign.limit_of)
    out += sign_warnings(result.params)
    for name, outcome in result.stages.items():
        if outcome.result is not None:
            out += bound_warnings(name, outcome.result)
    return tuple(out)
