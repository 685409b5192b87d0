"""Goodness of fit of a replayed signal against the measured one (dissertation 2.6).

The fit is MATLAB's ``compare`` figure (normalised root mean square error, as a percentage):

    fit % = 100 * (1 - ||y - y_hat|| / ||y - mean(y)||)

100 % is a perfect replay, 0 % is no better than the measured mean, negative is worse.
``nrmse`` is the ratio itself, ``||y - y_hat|| / ||y - mean(y)||`` (so fit % = 100 (1 - nrmse)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import StageError


@dataclass(frozen=True)
class FitMetrics:
    """How well one replayed signal matches the measured one; errors in the signal's unit."""

    fit_percent: float  # %, MATLAB compare; nan when the measured signal is constant
    rmse: float  # root mean square of measured - replayed
    nrmse: float  # ||y - y_hat|| / ||y - mean(y)||; nan when the measured signal is constant
    max_error: float  # max |measured - replayed|
    n_samples: int

    def to_dict(self, unit: str) -> dict[str, Any]:
        """JSON form with the unit in the names (``rmse_mm``); nan becomes null."""
        return {"fit_percent": finite_or_none(self.fit_percent), f"rmse_{unit}": finite_or_none(self.rmse),
                "nrmse": finite_or_none(self.nrmse), f"max_error_{unit}": finite_or_none(self.max_error),
                "n_samples": self.n_samples}


def finite_or_none(value: float | None) -> float | None:
    """``value`` as a float, or None when it is None, nan or infinite (JSON has no nan)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def compare(measured: np.ndarray, replayed: np.ndarray) -> FitMetrics:
    """Fit %, RMSE, NRMSE and max error of ``replayed`` against ``measured`` (same shape, same unit).

    A replay with non-finite samples (a diverged simulation) scores fit = -inf, errors inf.
    """
    y = np.asarray(measured, dtype=float)
    y_hat = np.asarray(replayed, dtype=float)
    if y.shape != y_hat.shape or y.ndim != 1 or y.size == 0:
        raise StageError(f"compare needs two non-empty 1-D arrays of one shape, got {y.shape} and {y_hat.shape}")
    if not np.all(np.isfinite(y)):
        raise StageError("the measured signal has non-finite samples")
    if not np.all(np.isfinite(y_hat)):
        return FitMetrics(-math.inf, math.inf, math.inf, math.inf, int(y.size))
    error = y - y_hat
    error_norm = float(np.linalg.norm(error))
    spread = float(np.linalg.norm(y - y.mean()))
    nrmse = error_norm / spread if spread > 0 else math.nan
    fit = 100.0 * (1.0 - nrmse) if spread > 0 else math.nan
    return FitMetrics(fit_percent=fit, rmse=float(np.sqrt(np.mean(error ** 2))), nrmse=nrmse,
                      max_error=float(np.max(np.abs(error))), n_samples=int(y.size))


def fit_percent(measured: np.ndarray, replayed: np.ndarray) -> float:
    """MATLAB ``compare`` fit, %: 100 (1 - ||y - y_hat|| / ||y - mean(y)||)."""
    return compare(measured, replayed).fit_percent
