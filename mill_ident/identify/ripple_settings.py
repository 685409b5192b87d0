"""Settings of the ripple stage (`fit_ripple`), apart from the stage so that building them
imports neither numba nor scipy, and so that the ripple stage's step modules (`ripple_grid`,
`ripple_spectrum`, `ripple_lsq`) read them without importing `ripple`.
"""

from __future__ import annotations

from dataclasses import dataclass

from ._settings import CheckedSettings, InvalidSetting, setting
from ._spectrum import MAIN_LOBE_BINS
from ._steady import SteadySettings


@dataclass(frozen=True)
class RippleSettings(CheckedSettings):
    """Numerical choices of the ripple stage (units in the names).

    max_order: highest harmonic order considered (orders 1..max_order).
    resample_step_mm: bin width of the equal-distance resampling; well below the shortest
        period of interest (P / max_order).
    steady: how the steady-speed window of a jog is found; ``skip_s`` always skipped.
    min_periods: a steady window must cover at least this many fundamental periods.
    period_range_mm: optional (min, max) prior on the fundamental period P, e.g. from the
        motor's pole pitch. Without it the fundamental is the largest common spacing of the
        peaks, so a ripple with only even orders is reported at P/2.
    peak_ratio: a spectral peak is significant above this multiple of the median amplitude
        within ``noise_band_bins`` resolution bins (1/L) around it ...
    min_amplitude_V: ... and above this absolute floor (about one 16-bit DAC step over ±10 V).
    significance_sigma: final-fit amplitude, in standard deviations, for an order to be kept.
    zero_padding: FFT length as a multiple of the longest resampled window.
    max_frequency_per_mm: highest spatial frequency searched for peaks.
    min_control_spread_V: below this spread of the runs' nominal controls (or with one
        run) the amplitude slopes a_n are fixed at 0.
    max_raw_points: decimation limit of the raw time series kept for the figures.
    max_nfev: residual evaluations allowed to each nonlinear least-squares fit; None: scipy's
        default (100 x the number of parameters). A fit that stops on it has not converged,
        and the result says so (``success`` False).
    """

    max_order: int = setting(12, "int", minimum=1, maximum=200)
    # below 10 nm a bin holds no encoder count (issue 15: 1e-9 mm asked for 891 GiB)
    resample_step_mm: float = setting(0.02, "float", minimum=1e-5)
    steady: SteadySettings = setting(SteadySettings(skip_s=1.0), "type", kind=SteadySettings)
    min_periods: float = setting(3.0, "float", minimum=0.0, strict_minimum=True)
    period_range_mm: tuple[float, float] | None = setting(None, "interval", optional=True, minimum=0.0,
                                                          strict_minimum=True)
    peak_ratio: float = setting(6.0, "float", minimum=0.0, strict_minimum=True)
    noise_band_bins: float = setting(25.0, "float", minimum=0.0, strict_minimum=True)  # > MAIN_LOBE_BINS + 2 too
    min_amplitude_V: float = setting(3e-4, "float", minimum=0.0)
    significance_sigma: float = setting(4.0, "float", minimum=0.0, strict_minimum=True)
    zero_padding: int = setting(8, "int", minimum=1, maximum=64)
    max_frequency_per_mm: float = setting(5.0, "float", minimum=0.0, strict_minimum=True)
    min_control_spread_V: float = setting(0.05, "float", minimum=0.0)
    max_raw_points: int = setting(5000, "int", minimum=10)

    max_nfev: int | None = setting(None, "int", optional=True, minimum=1)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.noise_band_bins <= MAIN_LOBE_BINS + 2:
            raise InvalidSetting(type(self).__name__, "noise_band_bins", f"must exceed {MAIN_LOBE_BINS + 2}, "
                                                                         f"got {self.noise_band_bins!r}")
