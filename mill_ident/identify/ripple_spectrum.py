"""Ripple stage, step 3: the spectral search for the fundamental period and candidate orders.

Amplitude spectra of u along x (Hann window, Fig. 16) per jog and pooled; significant peaks
stand above ``peak_ratio`` times the median amplitude of the band around them and above
``min_amplitude_V``; the fundamental f1 = 1/P is the largest spacing that puts the
significant peaks of all runs on integer multiples; the candidate orders are the multiples
that carry a significant peak, limited to 1..max_order. The generic spectral helpers are in
`_spectrum`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import StageError
from ..limits import MAX_FFT_POINTS, check_count
from . import _spectrum as spec
from .ripple_grid import Jog
from .ripple_settings import RippleSettings


@dataclass
class SpectralSearch:
    """Step 3: spectra, significant peaks, the fundamental and the candidate orders."""

    frequency: np.ndarray  # cycles/mm, common to every run
    spectra: list[np.ndarray]  # amplitude V per run
    peaks: list[spec.SpectralPeak]
    fundamental: spec.Fundamental
    candidates: list[int]
    criterion: str

    @property
    def period_mm(self) -> float:
        """The spectral estimate of the fundamental period P, mm."""
        return 1.0 / self.fundamental.frequency_per_mm


def spectral_search(jogs: Sequence[Jog], settings: RippleSettings) -> SpectralSearch:
    """Step 3 on the resampled jogs (module docstring).

    Raises StageError when no peak is significant, when no fundamental explains the peaks
    within the allowed periods, when significant content lies at a period the windows do not
    cover ``min_periods`` times, or when the resampling step is too coarse for the orders.
    """
    step = settings.resample_step_mm
    length_min = min(j.length_mm for j in jogs)
    points = settings.zero_padding * max(j.x.size for j in jogs)
    check_count(points, MAX_FFT_POINTS, what=f"ripple stage: an FFT of zero_padding = {settings.zero_padding} x "
                f"{max(j.x.size for j in jogs)} resampled points", hint="use a smaller [ripple] zero_padding or a "
                "larger resample_step_mm")
    n_fft = 1 << int(math.ceil(math.log2(points)))
    spectra = [spec.amplitude_spectrum(j.u, step, n_fft)[1] for j in jogs]
    freq = np.fft.rfftfreq(n_fft, step)
    pooled = np.mean(spectra, axis=0)
    peak_kw = dict(f_max_per_mm=min(settings.max_frequency_per_mm, 0.4 / step), ratio=settings.peak_ratio,
                   floor_V=settings.min_amplitude_V, band_bins=settings.noise_band_bins)
    peaks: list[spec.SpectralPeak] = []
    for j, amp in zip(jogs, spectra):
        peaks += spec.significant_peaks(freq, amp, resolution_per_mm=j.resolution_per_mm,
                                        f_min_per_mm=1.5 * j.resolution_per_mm, source=j.index, **peak_kw)
    peaks += spec.significant_peaks(freq, pooled, resolution_per_mm=1.0 / length_min,
                                    f_min_per_mm=1.5 / length_min, source=-1, **peak_kw)
    criterion = (f"spectral peak > {settings.peak_ratio:g} x median amplitude within "
                 f"{settings.noise_band_bins:g} resolution bins (1/L) around it and > "
                 f"{settings.min_amplitude_V:g} V, in at least one run or in the mean spectrum; "
                 f"then in the final least-squares fit |a_n u + b_n| > {settings.significance_sigma:g} "
                 f"standard deviations at the nominal control of at least one run")
    if not peaks:
        raise StageError("ripple stage: no significant ripple found: no spectral peak of u along x "
                         f"passes the criterion ({criterion})")

    # the fundamental: at least min_periods periods in the shortest window, within the prior
    f_low = settings.min_periods / length_min
    f_high = peak_kw["f_max_per_mm"]
    prior = settings.period_range_mm
    if prior is not None:
        f_low, f_high = max(f_low, 1.0 / prior[1]), min(f_high, 1.0 / prior[0])
    shortest = min(jogs, key=lambda j: j.length_mm)
    if f_low >= f_high:
        raise StageError(f"ripple stage: the shortest steady window ({length_min:.4g} mm, run "
                         f"'{shortest.label}') covers fewer than {settings.min_periods:g} periods of "
                         f"every period allowed by period_range_mm={prior}")
    peak_f = np.array([p.frequency_per_mm for p in peaks])
    fund = spec.fundamental_frequency(peak_f, np.array([0.6 * p.resolution_per_mm for p in peaks]),
                                      np.array([p.amplitude_V for p in peaks]), f_low_per_mm=f_low,
                                      f_high_per_mm=f_high, max_order=settings.max_order)
    if fund is None:
        raise StageError(f"ripple stage: no fundamental period fits the significant peaks at "
                         f"{_fmt_freqs(peak_f)} cycles/mm within the periods "
                         f"{1 / f_high:.4g}..{1 / f_low:.4g} mm")
    too_long = [p for p, n in zip(peaks, fund.orders) if n == 0 and p.frequency_per_mm < f_low
                and (prior is None or p.frequency_per_mm >= 1.0 / prior[1])]
    if too_long:
        worst = max(too_long, key=lambda p: p.ratio)
        long_period = 1.0 / worst.frequency_per_mm
        raise StageError(f"ripple stage: significant content at a period of {long_period:.4g} mm "
                         f"({worst.amplitude_V:.3g} V, {worst.ratio:.3g} x the noise floor) is longer than "
                         f"1/{settings.min_periods:g} of the shortest steady window ({length_min:.4g} mm, "
                         f"{length_min / long_period:.3g} periods, run '{shortest.label}'): the runs cover "
                         f"fewer than {settings.min_periods:g} periods of it; use longer jogs (or state "
                         f"period_range_mm)")
    period = 1.0 / fund.frequency_per_mm
    for j in jogs:
        if j.length_mm < settings.min_periods * period:
            raise StageError(f"ripple stage: run '{j.label}' covers {j.length_mm / period:.3g} periods of "
                             f"{period:.4g} mm in steady state, fewer than {settings.min_periods:g} periods")
    candidates = sorted({int(n) for n in fund.orders if n > 0})
    if period / candidates[-1] < 8 * step:
        raise StageError(f"ripple stage: resample_step_mm={step} is not well below the shortest period "
                         f"of interest ({period / candidates[-1]:.3g} mm, order {candidates[-1]}); "
                         f"use a step below {period / candidates[-1] / 8:.3g} mm")
    return SpectralSearch(freq, spectra, peaks, fund, candidates, criterion)



def _fmt_freqs(f: np.ndarray) -> str:
    return ", ".join(f"{v:.4g}" for v in np.sort(f)[:12])

