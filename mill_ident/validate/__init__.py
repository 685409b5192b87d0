"""Closed-loop replays and their metrics (dissertation 2.6): oscillation and tracking tests."""

from .metrics import FitMetrics, compare, fit_percent
from .oscillation import (OscillationEstimate, SampledLoopPoles, StepMetrics, analyse_step, estimate_oscillation,
                          ideal_p_loop, sampled_loop_poles)
from ..schema.validation import write_validation
from .outputs import dumps_validation, format_table
from .replay import (Replay, RunValidation, ValidateSettings, ValidationResult, replay_run, validate_campaign,
                     validate_run)
from .tracking import ErrorStats, TrackingMetrics, analyse_tracking

__all__ = [
    "validate_campaign", "validate_run", "write_validation", "format_table", "dumps_validation",
    "ValidateSettings", "ValidationResult", "RunValidation", "Replay", "replay_run",
    "FitMetrics", "compare", "fit_percent",
    "StepMetrics", "OscillationEstimate", "SampledLoopPoles", "analyse_step", "estimate_oscillation",
    "ideal_p_loop", "sampled_loop_poles",
    "TrackingMetrics", "ErrorStats", "analyse_tracking",
]
