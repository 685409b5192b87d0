"""Settings of the interval step (`bootstrap.compute_intervals`), apart from the bootstrap so
that building them (and a `FitConfig`) imports neither numba nor scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

from ._settings import CheckedSettings, setting

#: What `IntervalSettings.method` may be.
INTERVAL_METHODS = ("bootstrap", "delta", "none")
#: What `IntervalSettings.noise_spectrum` may be.
NOISE_SPECTRA = ("shaped", "white")
#: Fewest replicates a bootstrap accepts (and fewest that must succeed for its intervals).
MIN_REPLICATES = 5


@dataclass(frozen=True)
class IntervalSettings(CheckedSettings):
    """The ``[intervals]`` table of a fit config.

    method: "bootstrap" (default: `bootstrap.bootstrap`, then `intervals.bootstrap_interval`), "delta"
        (no bootstrap: the stages' own intervals, and point ± 1.96 sd for every other
        parameter with a standard deviation) or "none" (no interval step: only what the
        stages state themselves). See `bootstrap.compute_intervals`.
    replicates: bootstrap replicates, >= 5 (experiments/README.md, "Interval coverage", has
        the cost and the coverage of the default 20).
    workers: threads running replicates side by side, >= 1; None: every core. The result
        does not depend on it.
    ripple: re-fit the ripple stage in every replicate too (else its point result is reused).
    warm_start: start each replicate's dynamic stage at the point estimate instead of
        running its swarm: 40 % cheaper, but the replicates then stay near the point and
        understate the spread of sigma0, sigma1 and a3_dyn by 25-40 % (experiments/README.md,
        "Interval coverage"), so it is off by default.
    fixed_noise: fix the process-noise level of each replicate's dynamic stage at the point
        fit's estimate (`bootstrap.replicate_config`); false lets every replicate estimate it as the point
        fit did (the exact point procedure: about twice the cost, sigma intervals up to 20 %
        narrower, a3_dyn's a third as wide).
    noise_band_hz: Hz, the band below which the white noise level is first measured (the
        `bootstrap` module docstring, step 1).
    noise_spectrum: "shaped" (default: the replicates' disturbance has the logged residual's
        octave-band spectrum, `noise_shape`) or "white" (the white level alone, as the twin's).
    """

    method: str = setting("bootstrap", "choice", choices=INTERVAL_METHODS)
    replicates: int = setting(20, "int", minimum=MIN_REPLICATES)
    workers: int | None = setting(None, "int", optional=True, minimum=1)
    ripple: bool = setting(False, "bool")
    warm_start: bool = setting(False, "bool")
    fixed_noise: bool = setting(True, "bool")
    noise_band_hz: float = setting(20.0, "float", minimum=0.0, strict_minimum=True)
    noise_spectrum: str = setting("shaped", "choice", choices=NOISE_SPECTRA)
