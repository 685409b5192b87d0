"""The spectral shape of a campaign's process disturbance: octave-band gains on white noise.

The bootstrap (`mill_ident.identify.bootstrap`) re-makes a campaign with the disturbance d of
eq. 14. A white d at the level that matches the logged command residual in one band is right
for the twin, but not for a real rig: there the residual is mostly low-frequency (model
error, drift, position-dependent friction). On EMPS a white d of the same variance below
20 Hz has a sixteenth of the rig's power below 1 Hz and ten times its power above 50 Hz, and
its replicates scatter c_v, f_c and the offset by a quarter to a third of the Newey-West
standard deviations (experiments/README.md, "EMPS"). The shape below lets the replicates carry the
logged residual's spectrum instead:

- **Bands**: octaves down from the Nyquist frequency, f_N / 2^(k+1) .. f_N / 2^k, while a
  band holds at least `MIN_BINS` frequency bins of the Welch estimate; the lowest band reaches
  down to 0 Hz (`octave_edges`).
- **Gains**: one dimensionless amplitude gain per band; white noise xi (standard normal, one
  per sample) is shaped by multiplying its discrete Fourier transform by the gain of each
  bin's band (`shape_noise`), and the gains are normalised so that their mean square over
  the bins is 1 (`normalise`): the shaped noise keeps xi's per-sample variance, and the
  level q (V per sample) multiplies it. Gains all 1 are white noise.

The gains are fitted by matching band powers of the simulated against the logged command
residual (`band_powers`, Welch with the segment mean removed, so a constant load or offset
error does not count as noise); the bootstrap does the simulating. Only a band where the loop
passes d on to the command can be matched: above the loop's bandwidth the residual is the
encoder's quantisation, whatever d is there. A band where the simulated residual's squared
coherence with the simulated d is under `MIN_COHERENCE` (`band_coherence`) keeps the gain of
the nearest band that passes it (`fill_from_neighbours`): the spectrum is held level where
the data cannot see it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

#: Fewest Welch bins a band must hold (below it the band's power scatters too much).
MIN_BINS = 4
#: Fewest samples per Welch segment.
MIN_SEGMENT = 64
#: Fewest samples of a residual with a spectrum (`welch_segment`: two segments).
MIN_SAMPLES = 2 * MIN_SEGMENT
#: Squared coherence of d and the command residual below which a band's gain is not fitted.
MIN_COHERENCE = 0.5


def welch_segment(n_samples: int) -> int:
    """Samples per Welch segment of an n-sample residual: the largest power of 2 <= n/4 (>= `MIN_SEGMENT`)."""
    if n_samples < MIN_SAMPLES:
        raise ValueError(f"a noise spectrum needs at least {MIN_SAMPLES} samples, got {n_samples}")
    return max(MIN_SEGMENT, 2 ** int(math.floor(math.log2(n_samples / 4))))


def bin_width_hz(sample_time_s: float, n_samples: int) -> float:
    """Hz between the Welch bins of an n-sample residual (`welch_segment`)."""
    return 1.0 / (welch_segment(n_samples) * sample_time_s)


def octave_edges(nyquist_hz: float, bin_hz: float) -> np.ndarray:
    """Band edges (Hz, ascending, first 0, last ``nyquist_hz``) for Welch bins ``bin_hz`` apart (module docstring)."""
    if not (nyquist_hz > 0 and bin_hz > 0):
        raise ValueError("octave bands need a positive Nyquist frequency and bin width, "
                         f"got {nyquist_hz!r}, {bin_hz!r}")
    edges = [float(nyquist_hz)]
    while edges[-1] / 2 >= MIN_BINS * bin_hz:  # both halves of [0, edge] keep MIN_BINS bins
        edges.append(edges[-1] / 2)
    edges.append(0.0)
    return np.asarray(edges[::-1], dtype=float)


def band_powers(residual: np.ndarray, sample_time_s: float, edges_hz: np.ndarray) -> np.ndarray:
    """Power (V^2) of ``residual`` in each band of ``edges_hz``: Welch density summed over the band's bins.

    A bin at frequency f belongs to the band [edge_k, edge_k+1) (the Nyquist bin to the top band).
    """
    residual = np.asarray(residual, dtype=float)
    freq, density = signal.welch(residual, fs=1.0 / sample_time_s, nperseg=welch_segment(residual.size),
                                 detrend="constant")
    step = freq[1] - freq[0]
    index = np.clip(np.searchsorted(edges_hz, freq, side="right") - 1, 0, len(edges_hz) - 2)
    return np.bincount(index, weights=density * step, minlength=len(edges_hz) - 1)


def band_coherence(drive: np.ndarray, response: np.ndarray, sample_time_s: float,
                   edges_hz: np.ndarray) -> np.ndarray:
    """The share of ``response``'s power in each band that is linear in ``drive``: the squared
    coherence |S_dr|^2 / (S_dd S_rr) of each Welch bin, averaged over the band's bins weighted by
    the response's power. 1 where the response is the drive filtered, near 0 where something
    else (a quantiser) makes it; NaN for a band without power."""
    drive, response = np.asarray(drive, dtype=float), np.asarray(response, dtype=float)
    kw = {"fs": 1.0 / sample_time_s, "nperseg": welch_segment(drive.size), "detrend": "constant"}
    freq, cross = signal.csd(drive, response, **kw)
    _, auto_drive = signal.welch(drive, **kw)
    _, auto_response = signal.welch(response, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        coherence = np.where((auto_drive > 0) & (auto_response > 0),
                             np.abs(cross) ** 2 / (auto_drive * auto_response), 0.0)
    index = np.clip(np.searchsorted(edges_hz, freq, side="right") - 1, 0, len(edges_hz) - 2)
    k = len(edges_hz) - 1
    explained = np.bincount(index, weights=coherence * auto_response, minlength=k)
    total = np.bincount(index, weights=auto_response, minlength=k)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, explained / total, np.nan)


def fill_from_neighbours(gains: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``gains`` with every band not ``known`` given the gain of the nearest known band (the lower one
    on a tie); all ones when no band is known."""
    gains, known = np.asarray(gains, dtype=float), np.asarray(known, dtype=bool)
    if not known.any():
        return np.ones_like(gains)
    where = np.flatnonzero(known)
    out = gains.copy()
    for k in np.flatnonzero(~known):
        out[k] = gains[where[np.argmin(np.abs(where - k))]]
    return out


def bin_gains(edges_hz: np.ndarray, gains: np.ndarray, sample_time_s: float, n_samples: int) -> np.ndarray:
    """The gain of every rfft bin of an n-sample record: its band's gain (bins above the top edge: the top band's)."""
    freq = np.fft.rfftfreq(n_samples, sample_time_s)
    index = np.clip(np.searchsorted(edges_hz, freq, side="right") - 1, 0, len(gains) - 1)
    return np.asarray(gains, dtype=float)[index]


def normalise(edges_hz: np.ndarray, gains: np.ndarray, sample_time_s: float, n_samples: int) \
        -> tuple[np.ndarray, float]:
    """(gains / r, r) with r the root mean square of the bin gains of an n-sample record (module docstring)."""
    rms = float(np.sqrt(np.mean(bin_gains(edges_hz, gains, sample_time_s, n_samples) ** 2)))
    if not rms > 0:
        raise ValueError("noise band gains must not all be 0")
    return np.asarray(gains, dtype=float) / rms, rms


def shape_noise(xi: np.ndarray, sample_time_s: float, edges_hz: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """White noise ``xi`` shaped by the band ``gains`` (rfft, gain per bin, inverse rfft; module docstring).

    With gains normalised (`normalise`) the result has xi's variance in expectation; gains all
    1 return xi (to rounding).
    """
    xi = np.asarray(xi, dtype=float)
    spectrum = np.fft.rfft(xi) * bin_gains(edges_hz, gains, sample_time_s, xi.size)
    return np.fft.irfft(spectrum, n=xi.size)
