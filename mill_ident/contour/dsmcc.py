"""Discrete sliding mode contour control (DSMCC), dissertation eq. 43-83: its settings and task frame.

The law runs in `_contour_sim_kernels` (module docstring there, written in closed form for
the planar rotations); ``tests/contour_naive.py`` writes eq. 64-80 out with 4x4 matrices.
What the text leaves open, settled here (docs/contour.md):

- Units. Model (52) is written here with B = [K T^2/2 ; K T] (the ZOH of K / s^2, eq. 51),
  so b^i of the text is K T and u_FF = R_a / K (eq. 58's T b^-1). s is in mm/s, q in 1/s,
  eta in mm/s^2 (the switching moves s by eta T per sample, eq. 47).
- The velocity of the state x_v (eq. 52) is that of model (52) from the encoder:
  v_hat(k) = (x_m(k) - x_m(k-1)) / T + K T / 2 u(k-1).
- The sliding surface uses C1(k+1) at k+1 (eq. 71-73 with the frame of the next sample),
  so that s(k+1) obeys the reaching law (eq. 78) exactly on the nominal model.
- The disturbance bounds of eq. 83, D_l < C d_w < D_u, are not given. Their mid-point
  (D_u + D_l)/2 is taken as the lumped disturbance of the last sample seen through model
  (52) (``bounds="last-sample"``, the default), their half-width (D_u - D_l)/2 = ``width``
  (0 by default: eta is the only switching gain, as in 3.4). ``bounds="zero"`` centres them
  on zero: eq. 80 plus a switching of eta + width.
- The first-order low pass acts on the switching, the sign(s) terms of eq. 80 and 83 ("to
  smooth out the switching control", 3.1), cut-off `LOWPASS_HZ_DEFAULT`; not on the LTV
  feedback nor on the bounds' mid-point (``filter_midpoint=True`` filters that too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ContourError

#: Cut-off of the low pass on the switching, Hz: a tenth of the 1 kHz control rate.
LOWPASS_HZ_DEFAULT = 100.0
#: Where the disturbance bounds of eq. 83 are centred (module docstring).
BOUNDS = ("last-sample", "zero")


@dataclass(frozen=True)
class DSMCCSettings:
    """Parameters of the DSMCC, (tangent, normal) pairs; defaults are dissertation 3.4's.

    c1p: diag of C1p (eq. 73), each in (0, 1). q: reaching-law rate, 1/s (eq. 77), with
    0 < 1 - q T < 1. eta: switching gain, mm/s^2, >= 0. width: half-width of the bounds of
    eq. 83, mm/s, >= 0. lowpass_hz: cut-off of the low pass on the switching (inf: none).
    bounds: one of `BOUNDS`. filter_midpoint: low-pass the bounds' mid-point as well.
    """

    c1p: tuple[float, float] = (0.8, 0.6)
    q: tuple[float, float] = (200.0, 400.0)
    eta: tuple[float, float] = (0.0, 3.0)
    width: tuple[float, float] = (0.0, 0.0)
    lowpass_hz: float = LOWPASS_HZ_DEFAULT
    bounds: str = "last-sample"
    filter_midpoint: bool = False

    def __post_init__(self) -> None:
        for name in ("c1p", "q", "eta", "width"):
            pair = getattr(self, name)
            if len(pair) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in pair):
                raise ContourError(f"DSMCC {name} must be two finite numbers (tangent, normal), got {pair!r}")
        if not all(0.0 < c < 1.0 for c in self.c1p):
            raise ContourError(f"DSMCC c1p must lie in (0, 1) (eq. 73, 76), got {self.c1p}")
        if any(x < 0 for x in self.eta) or any(x < 0 for x in self.width):
            raise ContourError(f"DSMCC eta and width must be >= 0, got {self.eta}, {self.width}")
        if not self.lowpass_hz > 0:
            raise ContourError(f"DSMCC lowpass_hz must be > 0 Hz (inf: no filter), got {self.lowpass_hz}")
        if self.bounds not in BOUNDS:
            raise ContourError(f"DSMCC bounds must be one of {', '.join(BOUNDS)}, got {self.bounds!r}")

    def check_period(self, sample_time_s: float) -> None:
        """Eq. 47: 0 < 1 - q T < 1 for both directions; ContourError otherwise."""
        for qi in self.q:
            if not 0.0 < 1.0 - qi * sample_time_s < 1.0:
                raise ContourError(f"DSMCC q = {qi} 1/s at T = {sample_time_s} s gives 1 - qT = "
                                   f"{1 - qi * sample_time_s:g}, outside (0, 1) (eq. 47)")

    def lowpass_alpha(self, sample_time_s: float) -> float:
        """The low pass y <- y + alpha (x - y): alpha = 1 - exp(-2 pi f_c T) (1 without a filter)."""
        if math.isinf(self.lowpass_hz):
            return 1.0
        return 1.0 - math.exp(-2.0 * math.pi * self.lowpass_hz * sample_time_s)


def iqsm_eigenvalues(settings: DSMCCSettings) -> np.ndarray:
    """Eigenvalues of the ideal quasi-sliding mode phi_h(k+1) = C1p phi_h(k) (eq. 76); stable inside |z| < 1."""
    return np.linalg.eigvals(np.diag(np.asarray(settings.c1p, dtype=float)))


def tangent_angles(tangent_xy: np.ndarray) -> np.ndarray:
    """The angle (rad, unwrapped) of each path tangent (eq. 60) from (n, 2) derivatives dx/ds, dy/ds."""
    t = np.asarray(tangent_xy, dtype=float)
    norm = np.hypot(t[:, 0], t[:, 1])
    if np.any(norm <= 0) or not np.all(np.isfinite(norm)):
        bad = int(np.flatnonzero(~(norm > 0))[0])
        raise ContourError(f"the path tangent vanishes at reference sample {bad}: the task frame (eq. 60) is undefined")
    return np.unwrap(np.arctan2(t[:, 1], t[:, 0]))
