"""The plant's measured frequency response x/u from a closed-loop run with an excitation in r (issue 22).

In closed loop the noise that moves x also moves u (through the controller), so the open-loop
estimate S_ux / S_uu is biased towards -1/C. The reference r is independent of the noise, and

    G = S_rx / S_ru                         (mm/V; the joint input-output estimate)

is consistent: S_rx = G C S S_rr and S_ru = C S S_rr for any controller C (S = 1/(1 + G C)).

**Detrending.** A frf run is a jog at constant speed with the excitation on top: x and r carry
a ramp, u a constant level. r, x and u are all differenced (y[k+1] - y[k]): a common filter D
multiplies S_rx and S_ru by the same |D|^2, so G and both coherences are unchanged, and the
ramp becomes a constant that the per-segment mean removal takes out (y[k] - y[k-1] for each
analysed sample k: no sample is lost at the end).

**Segments.** When the excitation is periodic with a known period (``period_s``, the run's
``excitation.period_s`` by default; campaign-format.md, frf runs), the segments are consecutive whole periods from ``excitation.start_s`` with a
rectangular window: every excited line sits on a DFT bin, with no leakage, and since r is the
same in every period, S_rx / S_ru is the synchronous average mean(X_p) / mean(U_p). Otherwise
Welch segments (Hann window, no overlap, ``nperseg`` samples).

**Uncertainty** (Bendat & Piersol, *Random Data*, 4th ed., eq. 9.90-9.91 for the open-loop
H1 estimate: ε[|H|] = σ[φ] = sqrt(1 - γ²) / (|γ| sqrt(2 n_d)), γ² the coherence, n_d the
averages). For the ratio estimate the same reasoning gives, per frequency, with E = X - G U the
part of x that r does not explain referred to the plant input (E = -G d + n for a process
disturbance d and a measurement noise n, whatever the controller),

    var(G) = E|G_hat - G|^2 = S_rr S_ee / (n_d |S_ru|^2),    S_ee = n_d/(n_d - 1) mean_k |X_k - G_hat U_k|^2

(B&P's (1 - γ²)/γ² is here S_ee / (|G|^2 |S_ru|^2 / S_rr): the unexplained power over the
explained one), and for small errors (relative std below ~0.2) the relative error of |G| and
the phase error (rad) are each

    magnitude_std_relative = phase_std_rad = sqrt(var(G) / 2) / |G|.

Assumptions: the noise is stationary and Gaussian and independent of r, the segments' noise
independent (non-overlapping segments, longer than the loop's correlation time), the
deviation G_hat - G circular complex Gaussian (then |G_hat - G|^2 / var_hat ~ F(2, 2(n_d - 1)),
which `compare_frf` uses), the plant linear about the jog, and no leakage (exact for the
periodic segments; the Hann window's leakage is neglected). The noise's own correlation with
U_k adds a bias of order 1/n_d of var(G), neglected.

What is not stationary noise makes the variance an upper bound: the transient a noise-driven
state leaves at each segment's edges, and deterministic terms off the excitation's grid (the
ripple's sidebands at f +- n v/P) scatter the per-segment spectra, but their sum over
consecutive segments telescopes or cancels, so G's mean error shrinks faster than 1/n_d. On
the thesis-x twin's frf run the observed E|G - G_true|^2 is 0.07 of the reported variance at
1-5 Hz, 0.27 at 20-50 Hz and 0.92-0.99 from 100 Hz up (20 seeds,
experiments/frf_false_alarms.txt): the tests built on it are conservative at low frequency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from ..campaign.model import Excitation, Run
from ..errors import StageError
from ..units import U_SATURATION_WARN_FRACTION

#: Fewest segments (periods or Welch segments) the variance can be estimated from: S_ee has
#: 2 (n_d - 1) degrees of freedom, and below ~4 the F reference distribution has no variance.
MIN_AVERAGES = 4
#: A frequency is excited when S_rr there is at least this fraction of its largest value (40 dB).
EXCITATION_FLOOR = 1e-4
#: r has no excitation when the std of its differences is below this fraction of max |r| (float64
#: rounds r to ~1e-16 of it: seven decades of margin).
NO_EXCITATION_RELATIVE = 1e-9
#: Default transient left out at the start of the run, s (the jog's ramp and the loop settling).
TRANSIENT_S = 0.5


@dataclass(frozen=True, eq=False)
class MeasuredFrf:
    """The plant's measured response x/u (module docstring) on the DFT grid of one segment.

    Arrays are per frequency (``f_hz``, DC left out). ``reason`` is None when the run could be
    analysed, else why not (then the arrays are empty).
    """

    run: str
    f_hz: np.ndarray  # Hz
    response_mm_per_V: np.ndarray  # complex, mm/V: G = S_rx / S_ru
    variance_mm2_per_V2: np.ndarray  # E|G_hat - G|^2, (mm/V)^2
    coherence_rx: np.ndarray  # 1, r -> x
    coherence_ru: np.ndarray  # 1, r -> u
    excited: np.ndarray  # bool: r has excitation at this frequency
    n_averages: int  # segments averaged (n_d)
    periodic: bool  # whole-period segments (True) or Welch/Hann segments
    sample_time_s: float  # s
    speed_mm_s: float  # mm/s, the jog's mean speed over the analysed samples
    positions_mm: tuple[float, float] = (math.nan, math.nan)  # mm, x at the analysed span's first and last sample
    reason: str | None = None

    def crossed_positions_mm(self, count: int = 2001) -> np.ndarray:
        """``count`` positions evenly over `positions_mm` (mm): where the jog went, for `frf_model.model_frf`."""
        return np.linspace(*self.positions_mm, count)

    @property
    def usable(self) -> bool:
        """True when the run could be analysed."""
        return self.reason is None

    @property
    def noise_dof(self) -> int:
        """Degrees of freedom of the variance estimate, 2 (n_d - 1)."""
        return 2 * (self.n_averages - 1)

    @property
    def magnitude_std_relative(self) -> np.ndarray:
        """Standard relative error of |G| (1), sqrt(var / 2) / |G| (module docstring)."""
        return np.sqrt(self.variance_mm2_per_V2 / 2) / np.abs(self.response_mm_per_V)

    @property
    def phase_std_rad(self) -> np.ndarray:
        """Standard error of the phase of G (rad); equal to `magnitude_std_relative`."""
        return self.magnitude_std_relative

    @property
    def coherence(self) -> np.ndarray:
        """The smaller of the two coherences per frequency (1)."""
        return np.minimum(self.coherence_rx, self.coherence_ru)


def _unusable(run: str, sample_time_s: float, reason: str) -> MeasuredFrf:
    empty = np.zeros(0)
    return MeasuredFrf(run, empty, empty.astype(complex), empty, empty, empty, empty.astype(bool), 0, False,
                       sample_time_s, math.nan, reason=reason)


def _excitation(run: Run) -> Excitation | None:
    """The run's excitation table (campaign-format.md, frf runs), None when it has none."""
    excitation = run.excitation
    if excitation is not None and not isinstance(excitation, Excitation):
        raise StageError(f"{run.file}: excitation must be a campaign.Excitation, got {type(excitation).__name__}")
    return excitation


def _segment_samples(run: Run, period_s: float | None, nperseg: int | None, dt: float) -> tuple[int, bool]:
    if period_s is not None:
        if isinstance(period_s, bool) or not isinstance(period_s, (int, float)) or not period_s > 0:
            raise StageError(f"{run.file}: the excitation period must be a number > 0 (s), got {period_s!r}")
        samples = period_s / dt
        if abs(samples - round(samples)) > 1e-3 * samples:
            raise StageError(f"{run.file}: the excitation period {period_s} s is not a whole number of samples "
                             f"({samples:.4f} of {dt} s)")
        return int(round(samples)), True
    if nperseg is not None:
        if isinstance(nperseg, bool) or not isinstance(nperseg, int) or nperseg < 16:
            raise StageError(f"nperseg must be an integer >= 16 samples, got {nperseg!r}")
        return nperseg, False
    return 0, False


def _window(run: Run, start_s: float, segment: int) -> tuple[slice, int]:
    """Samples analysed: whole segments from ``start_s`` (s after t[0]), from sample 1 at the earliest
    (the difference y[k] - y[k-1] needs the sample before)."""
    n = run.n_samples
    start = max(int(math.ceil(start_s / run.sample_time - 1e-6)), 1)
    if segment == 0:  # Welch default: 8 segments, a power of two
        segment = max(16, 2 ** int(math.floor(math.log2(max((n - start) / 8, 1)))))
    count = max(n - start, 0) // segment
    return slice(start, start + count * segment), segment


def measure_frf(run: Run, *, period_s: float | None = None, transient_s: float | None = None,
                nperseg: int | None = None, excitation_floor: float = EXCITATION_FLOOR) -> MeasuredFrf:
    """The plant's response x/u (mm/V) from a closed-loop ``run`` with an excitation in r (module docstring).

    period_s: the excitation's period, s (default: the run's ``excitation.period_s``; None there
    too: not periodic, Welch segments of ``nperseg`` samples, default an eighth of the run).
    transient_s: s after the first sample left out (default: the run's ``excitation.start_s``,
    else `TRANSIENT_S`). Raises StageError when the run has no reference or the arguments are
    wrong; a run that cannot be analysed (excitation on the command, none at all, too short,
    saturated) gives a MeasuredFrf whose ``reason`` says why.
    """
    if run.r is None:
        raise StageError(f"{run.file}: a frequency response needs the reference r (a closed-loop run with "
                         f"an excitation in r); this run has no r column")
    excitation = _excitation(run)
    if transient_s is None:
        transient_s = excitation.start_s - float(run.t[0]) if excitation is not None and \
            excitation.start_s is not None else TRANSIENT_S
    if not (isinstance(transient_s, (int, float)) and math.isfinite(transient_s) and transient_s >= 0):
        raise StageError(f"transient_s must be a number >= 0 (s), got {transient_s!r}")
    dt = run.sample_time
    if excitation is not None and excitation.added_to != "reference":
        return _unusable(run.file, dt, f"the excitation was added to the {excitation.added_to}, which is not "
                                       f"logged apart from the feedback: the closed-loop estimate needs it in r")
    if period_s is None and excitation is not None:
        period_s = excitation.period_s
    segment, periodic = _segment_samples(run, period_s, nperseg, dt)
    window, segment = _window(run, transient_s, segment)
    n_averages = (window.stop - window.start) // segment
    if n_averages < MIN_AVERAGES:
        return _unusable(run.file, dt, f"too short: {n_averages} whole segments of {segment * dt:g} s after the "
                                       f"first {transient_s:g} s, at least {MIN_AVERAGES} needed")
    limit = run.drive_limit * U_SATURATION_WARN_FRACTION
    if np.any(np.abs(run.u[window]) >= limit):
        return _unusable(run.file, dt, f"saturated: |u| reaches the drive limit {run.drive_limit:g} in the "
                                       f"analysed samples, where the plant is not linear")
    before = slice(window.start - 1, window.stop - 1)
    r, x, u = (a[window] - a[before] for a in (run.r, run.x, run.u))
    if not np.std(r) > NO_EXCITATION_RELATIVE * max(float(np.max(np.abs(run.r[window]))), 1.0):
        return _unusable(run.file, dt, "no excitation: the reference is a ramp (or constant) in the analysed "
                                       "samples, with nothing added to it")
    last = window.stop - 1
    positions = (float(run.x[window.start]), float(run.x[last]))
    speed = (positions[1] - positions[0]) / float(run.t[last] - run.t[window.start])
    return _spectra(run, (r, x, u), segment, periodic, n_averages, excitation_floor, speed, positions)


def _spectra(run: Run, signals, segment: int, periodic: bool, n_averages: int, excitation_floor: float,
             speed_mm_s: float, positions_mm: tuple[float, float]) -> MeasuredFrf:
    """G, its variance and the coherences from the cross-spectra (module docstring)."""
    r, x, u = signals
    dt = run.sample_time
    kw = dict(fs=1.0 / dt, window="boxcar" if periodic else "hann", nperseg=segment, noverlap=0,
              detrend="constant", scaling="spectrum")
    from scipy import signal  # on first use: scipy.signal costs every CLI start ~1 s

    f, s_rr = signal.csd(r, r, **kw)
    s_rx, s_ru = (signal.csd(r, y, **kw)[1] for y in (x, u))
    s_xx, s_uu, s_xu = (signal.csd(a, b, **kw)[1] for a, b in ((x, x), (u, u), (x, u)))
    s_rr = s_rr.real
    keep = (f > 0) & (f < 0.5 / dt)  # DC and Nyquist left out
    f, s_rr, s_rx, s_ru, s_xx, s_uu, s_xu = (a[keep] for a in (f, s_rr, s_rx, s_ru, s_xx, s_uu, s_xu))
    peak = float(np.max(s_rr)) if s_rr.size else 0.0
    excited = s_rr >= excitation_floor * peak
    with np.errstate(divide="ignore", invalid="ignore"):
        g = s_rx / s_ru
        # S_ee = mean |X - G U|^2 = S_xx - 2 Re(G S_xu) + |G|^2 S_uu, with S_xu = mean conj(X) U
        s_ee = (s_xx.real - 2 * np.real(g * s_xu) + np.abs(g) ** 2 * s_uu.real) * n_averages / (n_averages - 1)
        variance = s_rr * np.maximum(s_ee, 0.0) / (n_averages * np.abs(s_ru) ** 2)
        coh_rx = np.abs(s_rx) ** 2 / (s_rr * s_xx.real)
        coh_ru = np.abs(s_ru) ** 2 / (s_rr * s_uu.real)
    bad = ~excited | ~np.isfinite(g) | ~np.isfinite(variance)
    g, variance = np.where(bad, np.nan, g), np.where(bad, np.nan, variance)
    coh_rx, coh_ru = np.where(bad, 0.0, coh_rx), np.where(bad, 0.0, coh_ru)
    return MeasuredFrf(run.file, f, g, variance, coh_rx, coh_ru, excited & ~bad, n_averages, periodic, dt,
                       speed_mm_s, positions_mm)
