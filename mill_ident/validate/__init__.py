"""Closed-loop replays and their metrics (dissertation 2.6): oscillation and tracking tests."""

from .metrics import FitMetrics, compare, fit_percent
from .oscillation import (OscillationEstimate, SampledLoopPoles, StepMetrics, analyse_step, estimate_oscillation,
                          ideal_p_loop, sampled_loop_poles)
from ..schema.validation import write_validation
from .adequacy import Adequacy, Finding, Quantity, assess
from .outputs import dumps_validation, format_adequacy, format_table
from .replay import (Replay, RunValidation, ValidateSettings, ValidationResult, replay_run, validate_campaign,
                     validate_run)
from .tracking import ErrorStats, TrackingMetrics, analyse_tracking

__all__ = [
    "validate_campaign", "validate_run", "write_validation", "format_table", "format_adequacy", "dumps_validation",
    "Adequacy", "Finding", "Quantity", "assess",
    "ValidateSettings", "ValidationResult", "RunValidation", "Replay", "replay_run",
    "FitMetrics", "compare", "fit_percent",
    "StepMetrics", "OscillationEstimate", "SampledLoopPoles", "analyse_step", "estimate_oscillation",
    "ideal_p_loop", "sampled_loop_poles",
    "TrackingMetrics", "ErrorStats", "analyse_tracking",
]
