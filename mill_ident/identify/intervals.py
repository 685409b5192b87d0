"""0.95 intervals from bootstrap replicates or from standard deviations (campaign-format.md ``intervals``).

`bootstrap_interval` turns the replicates of one parameter into an interval around the
point estimate; `normal_interval` is the linearised fallback for a parameter the bootstrap
does not re-estimate. Both are plain functions of numbers; `mill_ident.identify.bootstrap`
produces the replicates and assembles the params.json block.

Which bootstrap interval (experiments/README.md, "Interval coverage", has the measurement):

- **basic (pivot)**: [2 theta - q_hi, 2 theta - q_lo] with q the replicate quantiles. It
  corrects the estimator's bias: a replicate is estimated from data made at theta, so its
  departure from theta mirrors the point estimate's departure from the truth. The dynamic
  stage's estimates are biased by the noise (the bristles respond nonlinearly to it), and a
  percentile interval would double that bias where the basic one removes it.
- **studentised width**: with the 20 replicates the budget allows, the 2.5 % and 97.5 %
  empirical quantiles are the extreme replicates and scatter widely. The interval is
  therefore the pivot's centre 2 theta - mean(replicates) plus and minus the replicates'
  standard deviation times Student's t with N - 1 degrees of freedom: ``method="basic-t"``,
  the default. (Splitting the width by the replicates' skew was tried and dropped: from 20
  replicates the skew is mostly noise, and it did not improve the coverage.)
- The interval always contains the point estimate: a bias correction larger than the
  spread would otherwise exclude the number the fit reports, and the two would contradict
  each other; the union is the conservative choice.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats

#: Bootstrap interval constructions `bootstrap_interval` knows.
BOOTSTRAP_INTERVALS = ("basic-t", "basic", "percentile", "normal")


def bootstrap_interval(point: float, replicates: Sequence[float] | np.ndarray, *, level: float = 0.95,
                       method: str = "basic-t", lower_limit: float | None = None) -> tuple[float, float]:
    """A ``level`` interval of a parameter from its point estimate and bootstrap replicates.

    point: the estimate of the fit. replicates: the re-estimates on re-simulated campaigns
    (finite values; at least 2). method: "basic-t" (default: pivot centre 2 point -
    mean(replicates), Student-t half-widths from the replicates' standard deviation), "basic"
    (pivot on the empirical quantiles), "percentile" (the quantiles themselves) or "normal"
    (point ± t sd, no bias correction). lower_limit: the parameter's physical floor (0 for
    a non-negative parameter); the interval is clipped there. The result always contains
    ``point`` (module docstring). Raises ValueError for fewer than 2 finite replicates or an
    unknown method.
    """
    values = np.asarray(replicates, dtype=float)
    values = values[np.isfinite(values)]
    if values.size < 2:
        raise ValueError(f"a bootstrap interval needs at least 2 finite replicates, got {values.size}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    alpha = 1.0 - level
    theta = float(point)
    if method == "percentile":
        low, high = np.quantile(values, [alpha / 2, 1 - alpha / 2])
    elif method == "basic":
        q_lo, q_hi = np.quantile(values, [alpha / 2, 1 - alpha / 2])
        low, high = 2 * theta - q_hi, 2 * theta - q_lo
    elif method in ("basic-t", "normal"):
        sd = float(np.std(values, ddof=1))
        t = float(stats.t.ppf(1 - alpha / 2, values.size - 1))
        centre = theta if method == "normal" else 2 * theta - float(np.mean(values))
        low, high = centre - t * sd, centre + t * sd
    else:
        raise ValueError(f"unknown interval method {method!r}; expected one of {', '.join(BOOTSTRAP_INTERVALS)}")
    low, high = min(float(low), theta), max(float(high), theta)
    if lower_limit is not None:
        low = max(low, float(lower_limit))
        high = max(high, low)
    return low, high


def normal_interval(point: float, std: float, *, level: float = 0.95,
                    lower_limit: float | None = None) -> tuple[float, float]:
    """point ± z std (the linearised interval of a parameter with a standard deviation), clipped at lower_limit."""
    if not (math.isfinite(point) and math.isfinite(std) and std >= 0):
        raise ValueError(f"a normal interval needs a finite point and std >= 0, got {point!r}, {std!r}")
    z = float(stats.norm.ppf(0.5 + level / 2))
    low, high = point - z * std, point + z * std
    if lower_limit is not None:
        low = max(low, float(lower_limit))
        high = max(high, low)
    return float(low), float(high)
