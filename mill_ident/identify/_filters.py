"""Zero-phase filtering, derivatives and decimation shared by the identification stages.

The recipe is the one of inverse-dynamic-model identification (IDIM, Gautier's "parallel
filtering", used by the EMPS benchmark): a zero-phase Butterworth low-pass on the measured
signals, velocity and acceleration by central differences of the filtered position, then
every regression column through the same zero-phase anti-alias filter and down-sampling.
Because the same linear filter acts on both sides of a linear-in-parameters equation, the
equation still holds between the filtered signals, while the measurement noise above the
cut-off is removed.

All functions take plain arrays and a sample time in s and raise `StageError` for inputs
they cannot handle (too short, bad settings).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ..errors import StageError

#: Largest single-stage factor for scipy's IIR decimation (its docs advise staging above 13).
_MAX_IIR_STAGE = 13


def effective_cutoff_hz(sample_time_s: float, cutoff_hz: float, *,
                        max_fraction_of_nyquist: float = 0.4) -> float:
    """The low-pass cut-off actually used, Hz: ``cutoff_hz`` capped at a fraction of Nyquist."""
    if not sample_time_s > 0:
        raise StageError(f"sample time must be > 0 s, got {sample_time_s}")
    if not cutoff_hz > 0:
        raise StageError(f"cut-off must be > 0 Hz, got {cutoff_hz}")
    if not 0 < max_fraction_of_nyquist < 1:
        raise StageError(f"max_fraction_of_nyquist must be in (0, 1), got {max_fraction_of_nyquist}")
    nyquist_hz = 0.5 / sample_time_s
    return float(min(cutoff_hz, max_fraction_of_nyquist * nyquist_hz))


def butter_lowpass(sample_time_s: float, cutoff_hz: float, order: int = 4, *,
                   max_fraction_of_nyquist: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Butterworth low-pass (b, a) for ``sample_time_s``; cut-off capped as in `effective_cutoff_hz`."""
    if order < 1:
        raise StageError(f"filter order must be >= 1, got {order}")
    fc = effective_cutoff_hz(sample_time_s, cutoff_hz, max_fraction_of_nyquist=max_fraction_of_nyquist)
    b, a = signal.butter(int(order), fc * 2.0 * sample_time_s)
    return b, a


def lowpass_zero_phase(y: np.ndarray, sample_time_s: float, cutoff_hz: float, order: int = 4, *,
                       max_fraction_of_nyquist: float = 0.4) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``y`` (`scipy.signal.filtfilt`, odd padding).

    The magnitude response is the Butterworth's squared; the phase is zero, so filtered
    signals stay aligned with the unfiltered ones.
    """
    y = np.asarray(y, dtype=np.float64)
    b, a = butter_lowpass(sample_time_s, cutoff_hz, order, max_fraction_of_nyquist=max_fraction_of_nyquist)
    padlen = 3 * max(len(a), len(b))
    if y.size <= padlen:
        raise StageError(f"signal of {y.size} samples is too short to filter (needs more than {padlen})")
    return signal.filtfilt(b, a, y)


def central_difference(y: np.ndarray, sample_time_s: float) -> np.ndarray:
    """dy/dt by central differences (y[k+1] - y[k-1]) / 2T; one-sided at both ends."""
    y = np.asarray(y, dtype=np.float64)
    if y.size < 3:
        raise StageError(f"need at least 3 samples to differentiate, got {y.size}")
    return np.gradient(y, sample_time_s)


def filtered_derivatives(x: np.ndarray, sample_time_s: float, cutoff_hz: float, order: int = 4, *,
                         max_fraction_of_nyquist: float = 0.4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_f, v, a): the zero-phase low-passed ``x``, its velocity and acceleration (per s, per s^2)."""
    x_f = lowpass_zero_phase(x, sample_time_s, cutoff_hz, order, max_fraction_of_nyquist=max_fraction_of_nyquist)
    v = central_difference(x_f, sample_time_s)
    a = central_difference(v, sample_time_s)
    return x_f, v, a


def decimation_factor(sample_time_s: float, target_rate_hz: float) -> int:
    """Integer down-sampling factor that brings ``1/sample_time_s`` closest to ``target_rate_hz``, >= 1."""
    if not sample_time_s > 0:
        raise StageError(f"sample time must be > 0 s, got {sample_time_s}")
    if not target_rate_hz > 0:
        raise StageError(f"decimated rate must be > 0 Hz, got {target_rate_hz}")
    return max(1, int(round(1.0 / (sample_time_s * target_rate_hz))))


def _stages(factor: int) -> list[int]:
    """Split ``factor`` into stages of at most 13 where its prime factors allow it."""
    stages: list[int] = []
    rest = factor
    while rest > 1:
        for q in range(min(rest, _MAX_IIR_STAGE), 1, -1):
            if rest % q == 0:
                stages.append(q)
                rest //= q
                break
        else:  # a prime factor above 13: one FIR stage for the rest
            stages.append(rest)
            rest = 1
    return stages


def decimate_zero_phase(y: np.ndarray, factor: int) -> np.ndarray:
    """Anti-alias low-pass (zero phase) and keep every ``factor``-th sample, starting at sample 0.

    The filter of `scipy.signal.decimate` (Chebyshev type I, order 8, 0.05 dB ripple, cut-off
    0.8 of the new Nyquist), in second-order sections forward and backward, but scaled to unit gain at DC:
    scipy's has 0.994 (0.989 both ways), which would shrink every filtered column against a
    regression's constant column by 1.1 %. Factors above 13 go in several stages (a
    unit-gain FIR for a prime factor above 13). Output sample j is aligned with input
    sample ``j*factor``.
    """
    y = np.asarray(y, dtype=np.float64)
    if factor < 1:
        raise StageError(f"decimation factor must be >= 1, got {factor}")
    out = y.copy()
    for q in _stages(int(factor)):
        if q <= _MAX_IIR_STAGE:
            sos = signal.cheby1(8, 0.05, 0.8 / q, output="sos")
            dc_gain = np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))
            sos[0, :3] /= dc_gain
            padlen = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
            if out.size <= padlen:
                raise StageError(f"signal of {out.size} samples is too short to decimate by {q} "
                                 f"(needs more than {padlen})")
            out = signal.sosfiltfilt(sos, out)[::q]
        else:
            b = signal.firwin(20 * q + 1, 1.0 / q, window="hamming")
            if out.size <= 3 * b.size:
                raise StageError(f"signal of {out.size} samples is too short to decimate by {q} "
                                 f"(needs more than {3 * b.size})")
            out = signal.filtfilt(b, [1.0], out)[::q]
    return out


def edge_samples(edge_time_s: float, sample_time_s: float) -> int:
    """Samples to drop at each end for ``edge_time_s`` of filter start-up, rounded up."""
    if edge_time_s < 0:
        raise StageError(f"edge time must be >= 0 s, got {edge_time_s}")
    return int(math.ceil(edge_time_s / sample_time_s - 1e-9))
