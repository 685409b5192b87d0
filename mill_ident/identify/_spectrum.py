"""Spatial spectra of equal-distance resampled control signals and the search for ripple peaks.

Private helpers of the force-ripple stage (dissertation 2.3, Fig. 16; eq. 16). A signal
sampled every ``step_mm`` over a window of length L mm resolves spatial frequencies
1/L cycles/mm apart (one *bin*); everything here measures distances in bins of the
window the peak came from.

- `amplitude_spectrum`: Hann-windowed, zero-padded amplitude spectrum in V, scaled so
  that a sinusoid of amplitude A reads A at its peak.
- `significant_peaks`: the local maxima that stand above the local noise floor (median
  amplitude in a band around them) by a ratio, and above an absolute floor.
- `fundamental_frequency`: the largest spacing f1 such that the significant peaks (weighted
  by amplitude) sit near integer multiples of it (a harmonic sieve), which finds the ripple
  period even when the fundamental itself is weak or absent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Half-width (bins) inside which a peak must be the largest value. A Hann side lobe, 2.5
#: bins from the centre of its main lobe, then sees that lobe's flank and is dropped, while
#: two harmonics 3 bins apart (a window of three periods) both stay.
PEAK_ISOLATION_BINS = 1.5
#: Half-width (bins) around a peak left out of its noise-floor band: the Hann main lobe.
MAIN_LOBE_BINS = 2.5


@dataclass(frozen=True)
class SpectralPeak:
    """One local maximum of an amplitude spectrum.

    frequency_per_mm: interpolated peak position, cycles/mm. amplitude_V: peak amplitude.
    noise_floor_V: median amplitude in the band around it. ratio: amplitude / noise floor.
    resolution_per_mm: 1/L of the window it came from. source: run index, or -1 for the pooled spectrum.
    """

    frequency_per_mm: float
    amplitude_V: float
    noise_floor_V: float
    ratio: float
    resolution_per_mm: float
    source: int


def amplitude_spectrum(values: np.ndarray, step_mm: float, n_fft: int) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum (V) of equally spaced ``values`` (V) over spatial frequency (cycles/mm).

    A least-squares line is removed first (mean and slow drift), then a Hann window is
    applied and the signal zero-padded to ``n_fft`` points. Scaled by 2/sum(window) so a
    sinusoid of amplitude A reads A at its peak. Returns (frequency_per_mm, amplitude_V).
    """
    y = np.asarray(values, dtype=float)
    n = y.size
    s = np.arange(n) - 0.5 * (n - 1)
    y = y - y.mean()
    denom = float(np.dot(s, s))
    if denom > 0:
        y = y - s * (np.dot(s, y) / denom)
    window = np.hanning(n)
    spectrum = np.fft.rfft(y * window, n_fft)
    amplitude = 2.0 * np.abs(spectrum) / window.sum()
    return np.fft.rfftfreq(n_fft, step_mm), amplitude


def noise_floor(frequency: np.ndarray, amplitude: np.ndarray, at_per_mm: float, resolution_per_mm: float,
                band_bins: float) -> float:
    """Median amplitude (V) within ``band_bins`` bins of ``at_per_mm``, leaving out its main lobe."""
    width = band_bins * resolution_per_mm
    lo = int(np.searchsorted(frequency, at_per_mm - width))
    hi = int(np.searchsorted(frequency, at_per_mm + width, side="right"))
    f = frequency[lo:hi]
    distance = np.abs(f - at_per_mm) / resolution_per_mm
    band = (distance >= MAIN_LOBE_BINS) & (f > 0)
    if not band.any():
        return float(np.median(amplitude))
    return float(np.median(amplitude[lo:hi][band]))


def significant_peaks(frequency: np.ndarray, amplitude: np.ndarray, *, resolution_per_mm: float,
                      f_min_per_mm: float, f_max_per_mm: float, ratio: float, floor_V: float,
                      band_bins: float, source: int) -> list[SpectralPeak]:
    """Local maxima in [f_min, f_max] with amplitude > ratio * local median and > floor_V.

    A peak must be the largest value within `PEAK_ISOLATION_BINS` of it, which drops the
    side lobes of larger peaks. Its position is refined by a parabola through the three
    samples around the maximum.
    """
    df = float(frequency[1] - frequency[0])
    half = max(1, int(round(PEAK_ISOLATION_BINS * resolution_per_mm / df)))
    lo = max(1, int(np.searchsorted(frequency, f_min_per_mm)))
    hi = min(frequency.size - 1, int(np.searchsorted(frequency, f_max_per_mm, side="right")))
    peaks: list[SpectralPeak] = []
    if hi - lo < 3:
        return peaks
    a = amplitude
    inner = np.arange(lo, hi)
    is_max = (a[inner] >= a[inner - 1]) & (a[inner] > a[inner + 1])
    for k in inner[is_max]:
        k = int(k)
        if a[k] < a[max(0, k - half):k + half + 1].max():
            continue
        if a[k] <= floor_V:
            continue
        floor = noise_floor(frequency, a, frequency[k], resolution_per_mm, band_bins)
        if floor <= 0 or a[k] <= ratio * floor:
            continue
        f_peak, a_peak = _parabolic_peak(frequency, a, k)
        peaks.append(SpectralPeak(float(f_peak), float(a_peak), float(floor), float(a_peak / floor),
                                  float(resolution_per_mm), int(source)))
    return peaks


def amplitude_near(frequency: np.ndarray, amplitude: np.ndarray, at_per_mm: float,
                   resolution_per_mm: float, band_bins: float) -> tuple[float, float]:
    """(largest amplitude within half a bin of ``at_per_mm``, local noise floor there), V."""
    near = np.abs(frequency - at_per_mm) <= 0.5 * resolution_per_mm
    if not near.any():
        k = int(np.argmin(np.abs(frequency - at_per_mm)))
        value = float(amplitude[k])
    else:
        value = float(amplitude[near].max())
    return value, noise_floor(frequency, amplitude, at_per_mm, resolution_per_mm, band_bins)


def _parabolic_peak(frequency: np.ndarray, amplitude: np.ndarray, k: int) -> tuple[float, float]:
    y0, y1, y2 = amplitude[k - 1], amplitude[k], amplitude[k + 1]
    curvature = y0 - 2.0 * y1 + y2
    if curvature >= 0:
        return float(frequency[k]), float(y1)
    delta = 0.5 * (y0 - y2) / curvature
    df = frequency[1] - frequency[0]
    return float(frequency[k] + delta * df), float(y1 - 0.25 * (y0 - y2) * delta)


@dataclass(frozen=True)
class Fundamental:
    """Result of the harmonic sieve.

    frequency_per_mm: f1 (cycles/mm). orders: per input peak its order n (peak near n f1), 0 if
    unexplained. explained_weight / total_weight: summed weight of the explained / of all peaks.
    candidates: number of f1 values tried.
    """

    frequency_per_mm: float
    orders: np.ndarray
    explained_weight: float
    total_weight: float
    candidates: int

    @property
    def explained(self) -> int:
        """Peaks placed on a harmonic order (order > 0)."""
        return int(np.count_nonzero(self.orders))


#: A candidate within this fraction of the total weight of the best one counts as explaining
#: as much: the largest such f1 wins (a stray weak peak must not halve the period).
TIE_FRACTION = 0.01


def fundamental_frequency(peak_frequency: np.ndarray, tolerance: np.ndarray, weight: np.ndarray, *,
                          f_low_per_mm: float, f_high_per_mm: float, max_order: int,
                          tie_fraction: float = TIE_FRACTION) -> Fundamental | None:
    """The largest f1 in [f_low, f_high] that puts the (weight of the) peaks on multiples n f1.

    Candidates are f_i/n for every peak i and order n in 1..max_order. For each, a sieve
    walks the peaks upward in frequency: a peak within its ``tolerance`` (cycles/mm) of a
    multiple joins, and f1 is re-estimated by least squares over the members (f_i = n_i f1),
    so the higher orders are predicted from the refined value. A candidate scores the summed
    ``weight`` (e.g. amplitude) of the peaks it explains. Among the candidates within
    ``tie_fraction`` of the total weight of the best score, the largest f1 wins: f1/2
    explains everything f1 explains, and f1 is the common spacing. Returns None when no
    candidate falls in the range.
    """
    f = np.asarray(peak_frequency, dtype=float)
    tol = np.asarray(tolerance, dtype=float)
    wt = np.asarray(weight, dtype=float)
    order_idx = np.argsort(f)
    f_sorted, tol_sorted, w_sorted = f[order_idx], tol[order_idx], wt[order_idx]
    results: list[tuple[float, float, np.ndarray]] = []
    seen: list[float] = []
    for fi in f:
        for n in range(1, max_order + 1):
            start = fi / n
            if not (f_low_per_mm <= start <= f_high_per_mm):
                continue
            if any(abs(start - s) <= 1e-9 * start for s in seen):
                continue
            seen.append(start)
            f1, members = _sieve(f_sorted, tol_sorted, start, max_order)
            if not (f_low_per_mm * (1 - 1e-6) <= f1 <= f_high_per_mm * (1 + 1e-6)):
                continue
            results.append((float(np.sum(w_sorted[members > 0])), f1, members))
    if not results:
        return None
    total = float(np.sum(wt))
    best = max(r[0] for r in results)
    score, f1, members = max((r for r in results if r[0] >= best - tie_fraction * total), key=lambda r: r[1])
    orders = np.zeros(f.size, dtype=int)
    orders[order_idx] = members
    return Fundamental(float(f1), orders, float(score), total, len(seen))


def _sieve(f_sorted: np.ndarray, tol_sorted: np.ndarray, f1: float,
           max_order: int) -> tuple[float, np.ndarray]:
    """Members (order per sorted peak, 0 if none) of the harmonic series started at f1, refined f1."""
    members = np.zeros(f_sorted.size, dtype=int)
    sum_nf = 0.0
    sum_nn = 0.0
    for i, fi in enumerate(f_sorted):
        n = int(round(fi / f1))
        if n < 1 or n > max_order:
            continue
        if abs(fi - n * f1) <= tol_sorted[i]:
            members[i] = n
            sum_nf += n * fi
            sum_nn += n * n
            f1 = sum_nf / sum_nn
    # a second pass with the refined f1: early members were matched on the rough start
    members[:] = 0
    for i, fi in enumerate(f_sorted):
        n = int(round(fi / f1))
        if 1 <= n <= max_order and abs(fi - n * f1) <= tol_sorted[i]:
            members[i] = n
    if members.any():
        n = members[members > 0].astype(float)
        f1 = float(np.dot(n, f_sorted[members > 0]) / np.dot(n, n))
    return f1, members
