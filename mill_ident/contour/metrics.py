"""Performance indices of dissertation 3.4.1 from the exact contour error (ch. 1.3, eq. 9).

|eps|_max: maximum of |eps|; |eps|_mean: absolute value of the mean of eps; eps_std: standard
deviation of eps. eps is the signed distance of the axes' true position to the path
(`error.contour_error_exact`), reported in um.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ContourError


@dataclass(frozen=True)
class ContourMetrics:
    """The indices of 3.4.1, um, over ``samples`` samples."""

    max_um: float
    mean_um: float
    std_um: float
    samples: int

    def to_dict(self) -> dict[str, float]:
        """contour.json's ``contour_error_um``: {max, mean, std}."""
        return {"max": self.max_um, "mean": self.mean_um, "std": self.std_um}


def contour_metrics(error_mm: np.ndarray) -> ContourMetrics:
    """3.4.1 on a contour error signal (mm): |eps|_max, |mean eps|, std eps, all in um."""
    e = np.asarray(error_mm, dtype=float) * 1e3
    if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e)):
        raise ContourError(f"the contour error must be a non-empty finite 1-D signal, got shape {e.shape}")
    return ContourMetrics(max_um=float(np.max(np.abs(e))), mean_um=float(abs(np.mean(e))), std_um=float(np.std(e)),
                          samples=int(e.size))


def exact_contour_error_mm(path, points_mm: np.ndarray, path_param: np.ndarray | None = None) -> np.ndarray:
    """Signed exact contour error (mm) of ``points_mm`` (n, 2) to ``path`` (`path.QuinticPath`).

    The closest point is searched near ``path_param`` (the reference's arc length at each
    sample), as `error.contour_error_exact` does with ``hint_param``.
    """
    from .error import contour_error_exact

    result = contour_error_exact(path, points_mm, hint_param=path_param)
    return _signed(result)


def _signed(result) -> np.ndarray:
    """The signed error (mm) of what `error.contour_error_exact` returns (an array or a result object)."""
    for name in ("signed_mm", "error_mm", "distance_mm", "signed", "error"):
        value = getattr(result, name, None)
        if value is not None:
            return np.asarray(value, dtype=float)
    return np.asarray(result, dtype=float)
