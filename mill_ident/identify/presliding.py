"""The presliding run (model.md, "Beyond the dissertation: the presliding experiment"): its bursts,
their harmonics, and the indirect-inference cost of the bristle parameters on a replay ensemble.

A presliding run holds the axis at x0 under its logged controller while the reference r makes
small sinusoidal bursts about x0 (0.5 ... 50 µm, a few whole cycles each at ~2 Hz, holds
between them, compensation off). What the bristles do shows in the command u the controller
needs and in the tracking error e = r - x. Per burst b, over its N_b samples of whole cycles
at frequency f_b, the statistics are the first and third harmonic of u and the first of e,

    u1c_b = 2/N_b sum_k u_k cos(phi_k),   u1s_b = 2/N_b sum_k u_k sin(phi_k),
    u3c_b = 2/N_b sum_k u_k cos(3 phi_k), u3s_b = 2/N_b sum_k u_k sin(3 phi_k),          (V)
    e1c_b = 2/N_b sum_k e_k cos(phi_k),   e1s_b = 2/N_b sum_k e_k sin(phi_k),            (mm)

phi_k = 2 pi f_b (k - k_b) T. Over whole cycles a constant or a slow drift projects to ~0, and
the encoder's dither and the noise average out: these six numbers per burst are what the
bristles' stiffness sigma0 (the deflection per volt below breakaway) and damping sigma1 (the
phase of that deflection, the third harmonic of the hysteresis) decide.

The estimator (`PreslidingObjective`, experiments/README.md "Presliding estimator study",
estimator d) matches the data's statistics s_d to the mean s̄(theta) over M closed-loop
replays of the run: the logged r and controller, the encoder quantiser and DAC in the loop,
process noise of the estimated level q (V per sample; `estimate_noise`) from one fixed
standard-normal matrix shared by every candidate (common random numbers). Its cost is

    chi2(theta) = sum_i w_i (s_d,i - s̄_i(theta))^2,   w_i = 1 / var(s_i),

the variance of each statistic over an independent ensemble of one record (`statistic_spread`).
A noise-free replay would not do: the process noise drives the bristles through the LuGre
nonlinearity, so its mean effect is not zero, and the quantised loop dithers the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import StageError
from ..model.ensemble import closed_loop_ensemble, estimate_process_noise
from ..model.simulate import LoopSettings, PlantArrays
from ..units import U_SATURATION_V

#: The statistics of one burst, in order (u in V, e = r - x in mm).
BURST_STATISTICS = ("u1c", "u1s", "u3c", "u3s", "e1c", "e1s")
STATS_PER_BURST = len(BURST_STATISTICS)
#: Gaps in |r - x0| > tolerance of at most this many samples lie inside a burst (a sampled
#: sine lands on x0 at its zero crossings); longer ones are holds.
MERGE_GAP_SAMPLES = 3
#: A burst needs this many samples per cycle: its third harmonic must lie well below Nyquist.
MIN_SAMPLES_PER_CYCLE = 12
#: |r - x0| above this share of the largest excursion (and above 1 pm) counts as burst.
RELATIVE_TOLERANCE = 1e-6
ABSOLUTE_TOLERANCE_MM = 1e-9
#: Drift std (V per sample) a quick noise estimate holds fixed: a generic slow offset (the study's
#: value; it puts the white level within ~20 %, enough for a screening weight).
QUICK_DRIFT_STD_V = 2e-4


@dataclass(frozen=True)
class Burst:
    """One burst of a presliding run's reference.

    start: first sample (r at x0 there); length: samples over ``cycles`` whole cycles;
    amplitude_mm: amplitude of r - x0's first harmonic over them; frequency_hz: from the
    zero crossings of r - x0.
    """

    start: int
    length: int
    cycles: int
    amplitude_mm: float
    frequency_hz: float

    @property
    def stop(self) -> int:
        """One past the burst's last sample."""
        return self.start + self.length

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"start": self.start, "length": self.length, "cycles": self.cycles,
                "amplitude_mm": self.amplitude_mm, "frequency_hz": self.frequency_hz}


def hold_point(reference_mm: np.ndarray) -> float:
    """The point x0 (mm) the run holds: the median of r (the holds outweigh any burst's sign)."""
    return float(np.median(reference_mm))


def find_bursts(reference_mm: np.ndarray, sample_time_s: float, *, where: str = "presliding run",
                encoder_resolution_mm: float = 0.0) -> tuple[Burst, ...]:
    """The bursts of a presliding reference: maximal stretches where r leaves x0 (`hold_point`).

    A stretch is where |r - x0| exceeds a tiny tolerance (1e-6 of the largest excursion, at
    least 1 pm), gaps of up to `MERGE_GAP_SAMPLES` closed; the burst starts at the sample
    before it (r at x0). Its frequency comes from the zero crossings of r - x0 inside it
    (linearly interpolated; a half-period apart), or, with a single crossing, from its
    duration as one cycle. It is cut to its whole cycles from its start.

    Raises StageError (naming ``where``) when r holds still, when no stretch has a whole cycle
    of at least `MIN_SAMPLES_PER_CYCLE` samples, or when every burst's amplitude is within one
    encoder count (the rig then sees no motion to compare). Bursts that are too short or
    within one count are left out.
    """
    r = np.asarray(reference_mm, dtype=float)
    if r.ndim != 1 or r.size < 4 or not np.all(np.isfinite(r)):
        raise StageError(f"{where}: the reference r must be a finite 1-D array of at least 4 samples")
    x0 = hold_point(r)
    d = r - x0
    peak = float(np.max(np.abs(d)))
    if not peak > ABSOLUTE_TOLERANCE_MM:
        raise StageError(f"{where}: the reference r never leaves the hold point x0 = {x0:g} mm: the run has no "
                         f"bursts (model.md, the presliding experiment)")
    active = np.abs(d) > max(ABSOLUTE_TOLERANCE_MM, RELATIVE_TOLERANCE * peak)
    idx = np.flatnonzero(active)
    breaks = np.flatnonzero(np.diff(idx) > MERGE_GAP_SAMPLES + 1)
    firsts = np.concatenate(([idx[0]], idx[breaks + 1]))
    lasts = np.concatenate((idx[breaks], [idx[-1]]))
    bursts = []
    for a, b in zip(firsts, lasts):
        start = max(int(a) - 1, 0)
        stop = min(int(b) + 2, r.size)  # the sample after the last active one, where r is back at x0
        seg = d[start:stop]
        # sign changes between consecutive samples off x0 (a sampled sine can land on x0 exactly)
        off = np.flatnonzero(active[start:stop])
        k1, k2 = off[:-1], off[1:]
        change = np.sign(seg[k1]) != np.sign(seg[k2])
        k1, k2 = k1[change], k2[change]
        crossings = k1 + seg[k1] / (seg[k1] - seg[k2]) * (k2 - k1)  # fractional sample of each crossing
        duration = float(b + 1 - start)  # samples from the start's zero to the sample after the last one off x0
        if crossings.size >= 2:
            frequency = (crossings.size - 1) / (2.0 * (crossings[-1] - crossings[0]) * sample_time_s)
        else:  # one cycle (or less): its ends are the zeros
            frequency = 1.0 / (duration * sample_time_s) if crossings.size == 1 else 0.0
        if not frequency > 0:
            continue
        span = duration * frequency * sample_time_s  # cycles from the start
        cycles = int(round(span)) if abs(span - round(span)) < 0.25 else int(math.floor(span))
        if cycles < 1:
            continue
        length = int(round(cycles / (frequency * sample_time_s)))
        if length / cycles < MIN_SAMPLES_PER_CYCLE or start + length > r.size:
            continue
        phase = 2 * math.pi * frequency * np.arange(length) * sample_time_s
        window = d[start:start + length]
        amplitude = 2.0 / length * math.hypot(float(window @ np.cos(phase)), float(window @ np.sin(phase)))
        if amplitude <= encoder_resolution_mm:
            continue
        bursts.append(Burst(start, length, int(cycles), float(amplitude), float(frequency)))
    if not bursts:
        raise StageError(f"{where}: no burst of r about x0 = {x0:g} mm has a whole cycle of at least "
                         f"{MIN_SAMPLES_PER_CYCLE} samples and an amplitude above one encoder count "
                         f"({encoder_resolution_mm:g} mm); the run cannot show the bristles")
    return tuple(bursts)


@dataclass(frozen=True, eq=False)
class BurstBasis:
    """The projections of `burst_statistics`: u on cos/sin of phi and 3 phi, e on cos/sin of phi.

    u_matrix: (n, 4 B) with columns [cos phi, sin phi, cos 3phi, sin 3phi] * 2/N_b per burst,
    zero outside it; e_matrix: (n, 2 B) likewise [cos phi, sin phi]; n the run's samples.
    """

    bursts: tuple[Burst, ...]
    n_samples: int
    sample_time_s: float
    u_matrix: np.ndarray
    e_matrix: np.ndarray

    @property
    def n_stats(self) -> int:
        """Statistics per record: 6 per burst."""
        return STATS_PER_BURST * len(self.bursts)

    def labels(self) -> tuple[str, ...]:
        """``"b0.u1c"``, ... in the order of `burst_statistics`."""
        return tuple(f"b{j}.{s}" for j in range(len(self.bursts)) for s in BURST_STATISTICS)


def burst_basis(bursts: tuple[Burst, ...], n_samples: int, sample_time_s: float) -> BurstBasis:
    """The `BurstBasis` of ``bursts`` on a run of ``n_samples`` samples, T = ``sample_time_s``."""
    if not bursts:
        raise StageError("a burst basis needs at least one burst")
    count = len(bursts)
    mu = np.zeros((n_samples, 4 * count))
    me = np.zeros((n_samples, 2 * count))
    for j, b in enumerate(bursts):
        if b.start < 0 or b.stop > n_samples:
            raise StageError(f"burst {j} (samples {b.start}..{b.stop}) lies outside the run's {n_samples} samples")
        phase = 2 * math.pi * b.frequency_hz * np.arange(b.length) * sample_time_s
        scale = 2.0 / b.length
        rows = slice(b.start, b.stop)
        mu[rows, 4 * j] = scale * np.cos(phase)
        mu[rows, 4 * j + 1] = scale * np.sin(phase)
        mu[rows, 4 * j + 2] = scale * np.cos(3 * phase)
        mu[rows, 4 * j + 3] = scale * np.sin(3 * phase)
        me[rows, 2 * j] = mu[rows, 4 * j]
        me[rows, 2 * j + 1] = mu[rows, 4 * j + 1]
    return BurstBasis(tuple(bursts), int(n_samples), float(sample_time_s), mu, me)


def burst_statistics(u_V: np.ndarray, x_measured_mm: np.ndarray, reference_mm: np.ndarray,
                     basis: BurstBasis) -> np.ndarray:
    """Per-burst harmonics [u1c, u1s, u3c, u3s (V), e1c, e1s (mm)] of records (..., n): (..., 6 B).

    e = r - x_measured; ``reference_mm`` (n,) is shared by every record. Burst b's six
    numbers sit at [6 b, 6 b + 6).
    """
    u = np.asarray(u_V, dtype=float)
    x = np.asarray(x_measured_mm, dtype=float)
    r = np.asarray(reference_mm, dtype=float)
    n = basis.n_samples
    if u.shape[-1] != n or x.shape != u.shape or r.shape != (n,):
        raise StageError(f"burst statistics: u {u.shape}, x {x.shape} and r {r.shape} must end in the basis' "
                         f"{n} samples")
    count = len(basis.bursts)
    su = (u @ basis.u_matrix).reshape(u.shape[:-1] + (count, 4))
    se = ((r @ basis.e_matrix) - x @ basis.e_matrix).reshape(u.shape[:-1] + (count, 2))
    return np.concatenate((su, se), axis=-1).reshape(u.shape[:-1] + (STATS_PER_BURST * count,))


@dataclass(frozen=True, eq=False)
class PreslidingObjective:
    """The indirect-inference cost of one presliding run over candidate plant parameters.

    ``objective(positions (m, p)) -> chi2 (m,)``; positions set the plant slots ``parameters``
    (names of `mill_ident.model.simulate.PlantArrays`, e.g. ("sigma0", "sigma1", "a3")).
    `residuals` gives sqrt(w) (s_d - s̄(theta)) (m, 6 B) for least squares. A candidate whose
    replay diverges costs +inf (its residuals are +inf).
    """

    file: str
    plant: PlantArrays
    parameters: tuple[str, ...]
    sample_time_s: float
    reference_mm: np.ndarray
    controller_type: str
    gains: dict[str, float]  # kp, ki, kd, kv in units.CONTROLLER_GAINS
    rig: LoopSettings
    x0_mm: float
    basis: BurstBasis
    data_stats: np.ndarray  # (6 B,) of the logged u and x
    noise: np.ndarray  # (M, n) standard normal, common to every candidate
    noise_std_V: float
    weights: np.ndarray  # (6 B,) 1 / var of each statistic

    @property
    def members(self) -> int:
        """Ensemble size M."""
        return int(self.noise.shape[0])

    def replay(self, positions: np.ndarray, noise: np.ndarray | None = None,
               noise_std_V: float | None = None, rig: LoopSettings | None = None):
        """`closed_loop_ensemble` of every position (m, p) over ``noise`` (default: the common one)."""
        pos = np.ascontiguousarray(np.atleast_2d(positions), dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != len(self.parameters):
            raise StageError(f"{self.file}: positions must have shape (m, {len(self.parameters)}), got {pos.shape}")
        return closed_loop_ensemble(
            self.plant, sample_time_s=self.sample_time_s, reference_mm=self.reference_mm,
            controller_type=self.controller_type, **self.gains, positions=pos, parameters=self.parameters,
            noise=self.noise if noise is None else noise,
            noise_std_V=self.noise_std_V if noise_std_V is None else noise_std_V,
            rig=self.rig if rig is None else rig, x0_mm=self.x0_mm)

    def statistics(self, positions: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Per-member statistics (m, M, 6 B) at each position."""
        ens = self.replay(positions, noise)
        return burst_statistics(ens.u_V, ens.x_measured_mm, self.reference_mm, self.basis)

    def residuals(self, positions: np.ndarray) -> np.ndarray:
        """sqrt(w) (s_d - s̄) per position, (m, 6 B); rows of +inf where a replay diverged."""
        mean = self.statistics(positions).mean(axis=1)
        res = np.sqrt(self.weights) * (self.data_stats - mean)
        res[~np.all(np.isfinite(res), axis=1)] = np.inf
        return res

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        res = self.residuals(positions)
        return np.sum(res * res, axis=1)

    def with_(self, **changes: Any) -> "PreslidingObjective":
        """A copy with fields replaced (noise level, weights, noise, plant ...)."""
        return replace(self, **changes)


def statistic_spread(objective: PreslidingObjective, theta: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Statistics of independent records at theta: (M', 6 B), one row per row of ``noise`` (M', n).

    Their variance per column is one record's variance (the weights' denominators), their
    covariance the meat of the sandwich covariance.
    """
    return objective.statistics(np.asarray(theta, dtype=float)[None, :], noise)[0]


def estimate_noise(plant: PlantArrays, *, u_V: np.ndarray, x_measured_mm: np.ndarray, sample_time_s: float,
                   encoder_resolution_mm: float, x0_mm: float, drift_std_V: float | None = None,
                   u_saturation_V: float = U_SATURATION_V):
    """Process-noise level of a logged run by `mill_ident.model.ensemble.estimate_process_noise`
    (EKF maximum likelihood over (x, v, z, b) on the logged u -> encoder x): a `NoiseEstimate`.

    drift_std_V: the random-walk std of the offset b (V per sample) held fixed (a quick
    estimate); None estimates it jointly with the white level. u_saturation_V: the drive's
    limit, V (the run's u_limit; default units.U_SATURATION_V)."""
    return estimate_process_noise(plant, sample_time_s=sample_time_s, u_V=np.ascontiguousarray(u_V, dtype=float),
                                  x_measured_mm=np.ascontiguousarray(x_measured_mm, dtype=float),
                                  encoder_resolution_mm=float(encoder_resolution_mm), x0_mm=float(x0_mm),
                                  drift_std_V=drift_std_V, u_saturation_V=float(u_saturation_V))
