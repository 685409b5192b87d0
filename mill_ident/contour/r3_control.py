"""Contour controllers in R^3 (dissertation ch. 4.4-4.5): task-frame state feedback and its ISMC inner loop.

The law itself runs inside the numba loop of `r3_simulate` (private `_r3_loop`); this module
holds its settings, the equations as implemented, and the disturbance-derivative bound of
eq. 125-126.

**Task-frame state feedback (eq. 111-117).** eps is the error in the moving frame F (the linear
estimate e of eq. 103 or the substitute eps of eq. 108, `r3`), T = F^T. With the plant
Q'' + C Q' = B U (eq. 113; per axis b = K, the identified motor constant, c = K c_v, its viscous
term), the law is

    U   = B^-1 (F U_c + U_f)                                        eq. 115
    U_f = -C E' + R'' + C R' = R'' + C Q'_hat                        eq. 117
    U_c = K_P eps + K_D eps' - 2 T F' eps' - T F'' eps + phi         eq. 112
    phi = eta'' + 2 T F' eta' + T F'' eta,  eta = eps - e           eq. 109, 112

which makes eps'' + K_D eps' + K_P eps = 0 (eq. 111) on the nominal plant. **Sign of phi.**
Eq. 110 gives T E'' = (eps'' + 2 T F' eps' + T F'' eps) - phi, and the closed loop of eq. 114-117
is T E'' = -U_c: eq. 111 then needs +phi in U_c; eq. 112 prints -phi (with eta ~ kappa e_t^2 / 2,
well under 0.01 um here, the sign changes nothing measurable). K_P = diag(k_pt, k_pn, k_pb),
K_D = diag(k_dt, k_dn, k_db), Table 7's values by default (1/s^2, 1/s).
Discretisation at the control period T_s (all signals of sample k): eps' and eta' backward
differences of the frame components, eta'' the second backward difference, Q'_hat the encoder's
backward difference, F' = (F_{k+1} - F_k) / T_s (eq. 93, the frames are known ahead from the
path), F'' = (F_{k+1} - 2 F_k + F_{k-1}) / T_s^2. A frame that flips between two samples makes
T F' and T F'' of order 2/T_s and 4/T_s^2 -- the "overtly large but unnecessary correction" of
ch. 4.6.2 that saturates the drives; a smooth frame keeps them of order kappa V.

**ISMC inner loop (eq. 118-133)**, per machine axis, in the velocity loop: the outer law's u
drives the nominal model p_n(s) = b / (s + c) (eq. 118, 120), whose velocity v_r and position
x_r are integrated exactly over each held sample from the axis's position at t = 0. With
gamma = v_r - v (eq. 119) and S = a - G gamma - v_r' (eq. 124; the text's "r" is v_r),

    u_r = u + [(G - c) gamma - G_I int S dt - G_S int sign(S) dt] / b     eq. 124

is what goes to the drive. int S dt = -(gamma + G int gamma dt) needs no acceleration:
int gamma dt = x_r - x_m (nominal minus measured position, both from the same start),
gamma = its backward difference / T_s, S = the backward difference of int S dt / T_s (only its
sign is used, integrated: the control has no switching chatter). Theorem 1 (eq. 125-133):
gamma -> 0 when G_S > sup |d'| (eq. 126), d the lumped disturbance of eq. 122 in mm/s^2.

What the text does not give, chosen here: G = 1000 1/s and G_I = 1000 1/s (the inner loop
about 2.5 x faster than the outer normal loop, sqrt(k_pn) = 387 rad/s, and 12 x slower than the
2 kHz sampling), G_S = `G_S_DEFAULT_MM_S3` on every axis, above the bound
`disturbance_derivative_bound` computes from the identified model along the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ContourError
from ..model.params import Params

#: Controllers of the R^3 suite.
CONTROLLERS_R3 = ("task-frame", "task-frame+ismc")
#: Contour-error estimates the outer loop can use.
ESTIMATES = ("linear", "substitute")
#: Sliding gain of the ISMC, mm/s^3 (above `disturbance_derivative_bound` of the twin axes).
G_S_DEFAULT_MM_S3 = 2.0e4


@dataclass(frozen=True)
class TaskFrameGains:
    """K_P = diag(k_pt, k_pn, k_pb) in 1/s^2 and K_D = diag(k_dt, k_dn, k_db) in 1/s (eq. 111; Table 7)."""

    k_pt: float = 10000.0
    k_dt: float = 100.0
    k_pn: float = 150000.0
    k_dn: float = 500.0
    k_pb: float = 150000.0
    k_db: float = 500.0

    def __post_init__(self) -> None:
        for name in ("k_pt", "k_dt", "k_pn", "k_dn", "k_pb", "k_db"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ContourError(f"task-frame gain {name}: expected a finite number > 0, got {value!r}")

    @property
    def kp(self) -> np.ndarray:
        """(3,) diag K_P (t, n, b), 1/s^2."""
        return np.array([self.k_pt, self.k_pn, self.k_pb])

    @property
    def kd(self) -> np.ndarray:
        """(3,) diag K_D (t, n, b), 1/s."""
        return np.array([self.k_dt, self.k_dn, self.k_db])

    def to_dict(self) -> dict:
        """JSON form, units in the names."""
        return {"k_pt_1_s2": self.k_pt, "k_dt_1_s": self.k_dt, "k_pn_1_s2": self.k_pn, "k_dn_1_s": self.k_dn,
                "k_pb_1_s2": self.k_pb, "k_db_1_s": self.k_db}


@dataclass(frozen=True)
class ISMCGains:
    """Gains of eq. 124 per axis (X, Y, Z): G and G_I in 1/s, G_S in mm/s^3."""

    G: tuple[float, float, float] = (1000.0, 1000.0, 1000.0)
    G_I: tuple[float, float, float] = (1000.0, 1000.0, 1000.0)
    G_S: tuple[float, float, float] = (G_S_DEFAULT_MM_S3, G_S_DEFAULT_MM_S3, G_S_DEFAULT_MM_S3)

    def __post_init__(self) -> None:
        for name in ("G", "G_I", "G_S"):
            value = tuple(getattr(self, name))
            if len(value) != 3 or not all(math.isfinite(v) and v > 0 for v in value):
                raise ContourError(f"ISMC gain {name}: expected three finite numbers > 0 (X, Y, Z), got {value!r}")

    def to_dict(self) -> dict:
        """JSON form, units in the names."""
        return {"G_1_s": list(self.G), "G_I_1_s": list(self.G_I), "G_S_mm_s3": list(self.G_S)}


@dataclass(frozen=True)
class R3ControlSettings:
    """One R^3 controller: ``controller`` (task-frame / task-frame+ismc) on ``estimate`` (linear / substitute)."""

    controller: str = "task-frame"
    estimate: str = "linear"
    gains: TaskFrameGains = field(default_factory=TaskFrameGains)
    ismc: ISMCGains = field(default_factory=ISMCGains)

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS_R3:
            raise ContourError(f"unknown R^3 controller {self.controller!r}; expected one of "
                               f"{', '.join(CONTROLLERS_R3)}")
        if self.estimate not in ESTIMATES:
            raise ContourError(f"unknown contour-error estimate {self.estimate!r}; expected one of "
                               f"{', '.join(ESTIMATES)}")

    @property
    def uses_ismc(self) -> bool:
        """True with the ISMC inner loop (eq. 118-133)."""
        return self.controller == "task-frame+ismc"

    def to_dict(self) -> dict:
        """JSON form."""
        return {"controller": self.controller, "estimate": self.estimate, "gains": self.gains.to_dict(),
                "ismc": self.ismc.to_dict() if self.uses_ismc else None}


def nominal_model(axis: Params) -> tuple[float, float]:
    """(b mm/(s^2 V), c 1/s) of eq. 113/118 from an axis's identified model: b = K, c = K c_v."""
    if axis.motor is None:
        raise ContourError("the axis has no 'motor' section (K, c_v): the R^3 controllers need b and c (eq. 113)")
    return float(axis.motor.K), float(axis.motor.K * axis.motor.c_v)


def disturbance_derivative_bound(axis: Params, position_mm, velocity_mm_s, acceleration_mm_s2) -> float:
    """sup |d'| (mm/s^3) of eq. 125 along one axis's reference, from its identified model.

    d (eq. 122) is K times the force the nominal model b / (s + c) leaves out: the ripple f_r(x)
    (eq. 16-17) and the static map's Coulomb and Stribeck part (eq. 37) -- the viscous part is c.
    d' = -K (df_r/dx v + dF/dv a), evaluated on the reference outside the presliding zone
    |v| > 10 v_b (within it the LuGre bristles, eq. 29, take over and the derivative is bounded by
    sigma0 |v|, not by the static map's slope at v = 0). Zero where the model has neither part.
    """
    x = np.asarray(position_mm, dtype=float)
    v = np.asarray(velocity_mm_s, dtype=float)
    a = np.asarray(acceleration_mm_s2, dtype=float)
    if axis.motor is None:
        raise ContourError("the axis has no 'motor' section (K)")
    slope = np.zeros_like(x)
    rp = axis.ripple
    if rp is not None and rp.harmonics:
        w = 2 * np.pi / rp.period
        for h in rp.harmonics:
            amp = abs(h.a) * 10.0 + abs(h.b)  # amplitude a u + b, |u| <= 10 V
            slope = slope + amp * h.order * w * np.abs(np.cos(h.order * w * x + h.phase))
    term = slope * np.abs(v)
    fr = axis.friction
    if fr is not None:
        q = v / fr.v0
        dstribeck = np.abs(fr.a1 * 2.0 * q / fr.v0 * np.exp(-q * q))
        sliding = np.abs(v) > 10.0 * fr.vb
        term = term + np.where(sliding, dstribeck * np.abs(a), 0.0)
    return float(axis.motor.K * np.max(term)) if term.size else 0.0
