"""The adequacy tests of one replayed run (issue 22): what `validate_run` adds to a `RunValidation`.

- an ``frf`` run: its measured frequency response against the model's (`frf.measure_frf`,
  `frf_model.model_frf`, `frf_compare.compare_frf`: delay, gain, mode findings);
- a ``tracking`` run: the response at its one frequency against the replay's, per span
  (`frf_point.compare_tracking_point`): an estimate recorded in the run's tracking block, not a
  finding of the verdict (`frf_point` module docstring says why);
- every replayed run: the residual test (`residuals.residual_test`), when given one.

`RunAdequacy.signals` are the run's validate.h5 datasets for the report's plots
(`names.VALIDATE_FRF_DATASETS`, `names.VALIDATE_RESIDUAL_DATASETS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..campaign.model import Run
from ..errors import StageError
from ..model.params import Params
from ..schema import names
from .adequacy import Finding
from .frf import MeasuredFrf, measure_frf
from .frf_compare import FrfComparison, compare_frf
from .frf_model import model_frf
from .frf_point import PointComparison, compare_tracking_point
from .residuals import FAMILY_SIGNIFICANCE, SENSITIVITY_SUBSTEPS, ResidualTest, replay_sensitivities, residual_test

if TYPE_CHECKING:
    from .replayed import Replay


@dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """An frf run's measured response (mm/V) on its excited lines, the model's on the same
    lines, and their comparison (`frf_compare.FrfComparison`)."""

    measured: MeasuredFrf
    model_mm_per_V: np.ndarray  # complex, on measured.f_hz (empty when the run could not be analysed)
    comparison: FrfComparison

    def signals(self) -> dict[str, np.ndarray]:
        """The Bode plot's datasets, on the excited lines (none when the run could not be analysed)."""
        m = self.measured
        if not m.usable or not m.f_hz.size:
            return {}
        lines = np.asarray(m.excited, dtype=bool)
        g, model = m.response_mm_per_V[lines], self.model_mm_per_V[lines]
        return {names.VALIDATE_FRF_F: m.f_hz[lines], names.VALIDATE_FRF_MEASURED_RE: g.real,
                names.VALIDATE_FRF_MEASURED_IM: g.imag, names.VALIDATE_FRF_MODEL_RE: model.real,
                names.VALIDATE_FRF_MODEL_IM: model.imag, names.VALIDATE_FRF_COHERENCE: m.coherence[lines],
                names.VALIDATE_FRF_MAGNITUDE_STD_REL: m.magnitude_std_relative[lines],
                names.VALIDATE_FRF_PHASE_STD: m.phase_std_rad[lines]}


@dataclass(frozen=True, eq=False)
class RunAdequacy:
    """What the adequacy tests found on one run; each part None (or empty) where it does not apply."""

    frequency_response: FrequencyResponse | None = None
    tracking_points: tuple[PointComparison, ...] = ()
    residuals: ResidualTest | None = None
    not_run: tuple[Finding, ...] = ()  # tests that could not be made on the run, with why

    def findings(self) -> tuple[Finding, ...]:
        """Every finding of the run's tests."""
        out: list[Finding] = []
        if self.frequency_response is not None:
            out += self.frequency_response.comparison.findings()
        if self.residuals is not None:
            out += self.residuals.findings()
        return tuple(out) + self.not_run

    def signals(self) -> dict[str, np.ndarray]:
        """The run's adequacy datasets for validate.h5."""
        out: dict[str, np.ndarray] = {}
        if self.frequency_response is not None:
            out.update(self.frequency_response.signals())
        if self.residuals is not None:
            out.update(self.residuals.signals())
        return out


def frequency_response(run: Run, params: Params) -> FrequencyResponse:
    """The frf run's measured response against the model ``params`` (`compare_frf`)."""
    measured = measure_frf(run)
    if measured.usable:
        model = model_frf(params, measured.f_hz, measured.sample_time_s, measured.speed_mm_s,
                          positions_mm=measured.crossed_positions_mm())
    else:
        model = np.zeros(0, dtype=complex)
    # the parameters, for the K the data imply; their response, computed once above
    comparison = compare_frf(measured, params, response_mm_per_V=model if measured.usable else None)
    return FrequencyResponse(measured, model, comparison)


def run_adequacy(run: Run, replay: "Replay", params: Params, *,
                 residual_significance: float = FAMILY_SIGNIFICANCE) -> RunAdequacy:
    """The adequacy tests of one replayed ``run`` (module docstring); the residual test at size
    ``residual_significance``, its parameter sensitivities free nuisance (`residuals` module
    docstring). A replay that diverged gets no test (validate_run notes why)."""
    if not np.all(np.isfinite(replay.x_replayed)):
        return RunAdequacy()
    response = frequency_response(run, params) if run.kind == "frf" else None
    points: tuple[PointComparison, ...] = ()
    not_run: list[Finding] = []
    if run.kind == "tracking":
        try:
            points = compare_tracking_point(run, replay)
        except StageError as exc:
            points = (PointComparison(run.file, "whole run", math.nan, complex("nan"), complex("nan"),
                                      complex("nan"), math.nan, 0, str(exc)),)
    sensitivities = replay_sensitivities(run, params, substeps=SENSITIVITY_SUBSTEPS)
    residuals = residual_test(replay, run=run.file, kind=run.kind, sensitivities=sensitivities,
                              significance=residual_significance)
    return RunAdequacy(response, points, residuals, tuple(not_run))
