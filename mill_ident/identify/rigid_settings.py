"""Settings of the rigid-body stage (`fit_rigid`), apart from the stage so that building them
imports neither numba (the stage's simulations) nor scipy (its filters).
"""

from __future__ import annotations

from dataclasses import dataclass

from ._settings import CheckedSettings, setting

#: The estimators ``[rigid] estimator`` may name: IDIM-LS and IDIM-IV (`rigid` module docstring).
ESTIMATORS = ("ls", "iv")
#: How sign(v) is formed (``[rigid] sign_regressor``): filtered at the full rate, or of the decimated v.
SIGN_REGRESSORS = ("filtered", "decimated")


@dataclass(frozen=True)
class RigidSettings(CheckedSettings):
    """Numerical settings of the rigid-body stage (defaults: the EMPS benchmark's recipe).

    cutoff_hz: Butterworth cut-off, Hz, capped at ``max_cutoff_fraction_of_nyquist`` of Nyquist.
    filter_order: Butterworth order (applied forward and backward: zero phase).
    decimated_rate_hz: data rate after decimation, Hz; the factor follows each run's sample
        time (10 at 1 kHz, 20 at 2 kHz, 5 at 500 Hz).
    edge_time_s: s cut at both ends of every run after decimation (filter start-up); 0.5 s is
        the benchmark's 50 samples at 100 Hz.
    min_speed_fraction: samples with |v| below this fraction of the run's peak |v| are dropped.
    min_speed_mm_s: absolute floor of that threshold, mm/s.
    low_speed_guard_s: also drop samples within this time, s, of a full-rate sample below the
        threshold: the anti-alias filter spreads the non-Coulomb friction of a reversal
        (Stribeck, pre-sliding) over its neighbours. 0 by default, as in the EMPS recipe.
    min_peak_speed_mm_s: a run whose peak |v| stays below this, mm/s, has too little motion.
    sign_regressor: ``"filtered"`` (sign(v) at the full rate, then decimated like every column)
        or ``"decimated"`` (sign of the decimated velocity).
    zoh_alignment: centre the held command on the sample instants, (u[k-1] + u[k]) / 2. False:
        u is taken as sampled (a fast loop logged slowly), and u', v and sign(v) pass through
        `triangle_average`, the smoothing the double-difference acceleration applies to x''.
    estimator: ``"ls"`` (IDIM-LS) or ``"iv"`` (IDIM-IV refinement, see the `rigid` module docstring).
    iv_max_iterations, iv_tolerance: IV stops when the relative change of theta is below it.
    min_samples_per_direction: decimated samples needed in each direction for the offset to
        be identified apart from f_c.
    max_condition_number: limit on the condition number of the column-normalised regressor
        (rank deficiency: the stage refuses); above ``warn_condition_number`` it warns.
    warn_relative_std: warn when a parameter's standard deviation exceeds this fraction of it.
    min_samples: fewest decimated samples the regression accepts.
    """

    cutoff_hz: float = setting(100.0, "float", minimum=0.0, strict_minimum=True)
    filter_order: int = setting(4, "int", minimum=1)
    max_cutoff_fraction_of_nyquist: float = setting(0.4, "float", minimum=0.0, maximum=1.0, strict_minimum=True,
                                                    strict_maximum=True)
    decimated_rate_hz: float = setting(100.0, "float", minimum=0.0, strict_minimum=True)
    edge_time_s: float = setting(0.5, "float", minimum=0.0)
    min_speed_fraction: float = setting(0.01, "float", minimum=0.0, maximum=1.0, strict_maximum=True)
    min_speed_mm_s: float = setting(0.0, "float", minimum=0.0)
    min_peak_speed_mm_s: float = setting(1.0, "float", minimum=0.0)
    low_speed_guard_s: float = setting(0.0, "float", minimum=0.0)
    sign_regressor: str = setting("filtered", "choice", choices=SIGN_REGRESSORS)
    zoh_alignment: bool = setting(True, "bool")
    estimator: str = setting("iv", "choice", choices=ESTIMATORS)
    iv_max_iterations: int = setting(20, "int", minimum=1)
    iv_tolerance: float = setting(1e-7, "float", minimum=0.0, strict_minimum=True)
    min_samples_per_direction: int = setting(20, "int", minimum=1)
    max_condition_number: float = setting(1e4, "float", minimum=0.0, strict_minimum=True)
    warn_condition_number: float = setting(100.0, "float", minimum=0.0, strict_minimum=True)
    warn_relative_std: float = setting(0.05, "float", minimum=0.0, strict_minimum=True)
    min_samples: int = setting(20, "int", minimum=1)
