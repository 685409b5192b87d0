"""Closed-loop ensembles and the process-noise level of a logged run (model.md eq. 14, 29, 38; public).

- `closed_loop_ensemble`: P candidate parameter sets (particles) x M noise realisations
  (members) of one closed-loop run, as the rig executes it (controller, ZOH, encoder quantiser,
  DAC, saturation, process noise), in one parallel kernel (`_ensemble_kernels`). Member m of
  particle p equals `simulate.simulate_closed_loop` of that plant with
  ``disturbance = noise_std_V * noise[m]`` bit for bit, and results do not depend on the
  number of threads. Common random numbers: the caller passes one fixed ``noise`` matrix for
  every candidate, so differences between candidates are not noise.
- `process_noise_nll`, `estimate_process_noise`: the negative log-likelihood of a logged run
  (u V -> encoder x mm) under white process noise d (eq. 14) and a random-walk offset b, by an
  extended Kalman filter over (x, v, z, b) (`_ekf_kernels`), and its maximiser in the noise level.

Units: x mm, v mm/s, z mm, u and forces V, t s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from ..errors import StageError
from ..units import CONTROLLER_CODES, SUBSTEPS_DEFAULT, U_SATURATION_V
from ._ekf_kernels import _ekf_nll
from ._ensemble_kernels import _closed_loop_ensemble
from .params import Params
from .simulate import (LoopSettings, PlantArrays, _slots, as_plant, check_count, check_finite, check_loop_arguments,
                       check_positive, check_signal)

__all__ = ["EnsembleResult", "NoiseEstimate", "closed_loop_ensemble", "process_noise_nll",
           "estimate_process_noise", "NOISE_STD_BOUNDS_V", "DRIFT_STD_BOUNDS_V"]

#: Search interval of `estimate_process_noise`, V per sample: the white process noise std ...
NOISE_STD_BOUNDS_V = (2e-4, 0.1)
#: ... and the random-walk std of the offset b (1e-3 V per sample walks 0.1 V in 10^4 samples).
DRIFT_STD_BOUNDS_V = (1e-6, 1e-3)
#: Spacing of the search's starting grid, decades.
GRID_STEP_DECADES = 0.25
#: Tolerance of the search in log(level): 1 %.
SEARCH_LOG_XATOL = 0.01
#: Measurement std used when the encoder has no resolution (mm): keeps the innovation variance > 0.
MEASUREMENT_FLOOR_MM = 1e-7

#: Controller types an ensemble runs: every closed-loop type of campaign-format.md ("none" has no loop).
ENSEMBLE_CONTROLLERS = tuple(c for c in CONTROLLER_CODES if c != "none")


@dataclass(frozen=True, eq=False)
class EnsembleResult:
    """P particles x M members of a closed-loop run, sample by sample."""

    u_V: np.ndarray  # (P, M, n) command sent to the drive (after DAC and saturation), V
    x_measured_mm: np.ndarray  # (P, M, n) encoder reading, mm


@dataclass(frozen=True)
class NoiseEstimate:
    """The process-noise level of a run by maximum likelihood (`estimate_process_noise`)."""

    noise_std_V: float  # white process noise d, std per sample, V
    drift_std_V: float  # random-walk std of the offset b per sample, V (estimated, or as fixed by the caller)
    nll: float  # negative log-likelihood at the estimate (constants dropped)


def closed_loop_ensemble(plant: Params | PlantArrays, *, sample_time_s: float, reference_mm: np.ndarray,
                         controller_type: str, kp: float = 0.0, ki: float = 0.0, kd: float = 0.0,
                         kv: float = 0.0, positions: np.ndarray, parameters: tuple[str, ...],
                         noise: np.ndarray, noise_std_V: float, rig: LoopSettings, x0_mm: float,
                         v0_mm_s: float = 0.0, z0_mm: float = 0.0) -> EnsembleResult:
    """Closed-loop runs of every particle under every noise member (eq. 14, 38; campaign-format.md controllers).

    plant: the parameter set (or `plant_arrays` of it); particle p replaces the plant slots
        ``parameters`` (names from `PLANT_NAMES`, e.g. ("sigma0", "sigma1", "a3")) by
        ``positions[p]`` (positions (P, len(parameters)), finite).
    reference_mm: r per sample (n,); controller_type, kp, ki, kd, kv: the run's controller (gains
        in the units of units.CONTROLLER_GAINS; no feedforward, no open-loop command).
    noise: (M, n) standard normal numbers; member m's process disturbance (V per sample) is
        ``noise_std_V * noise[m]`` (noise_std_V >= 0).
    rig: encoder resolution, DAC, saturation and sub-steps of the simulated loop.
    x0_mm, v0_mm_s, z0_mm: the true state at the first sample.

    Returns u_V and x_measured_mm, each (P, M, n) float64. Raises StageError for an unknown or
    open-loop controller type, mismatched shapes or non-finite values.
    """
    r, sample_time_s, (kp, ki, kd, kv), (x0_mm, v0_mm_s, z0_mm) = check_loop_arguments(
        controller=(controller_type, ENSEMBLE_CONTROLLERS, "closed_loop_ensemble cannot run"), settings=("rig", rig),
        reference=("reference_mm", reference_mm), sample_time=("sample_time_s", sample_time_s), gains=(kp, ki, kd, kv),
        state=(("x0_mm", x0_mm), ("v0_mm_s", v0_mm_s), ("z0_mm", z0_mm)))
    n = r.size
    noise_std_V = check_finite("noise_std_V", noise_std_V)
    if noise_std_V < 0:
        raise StageError(f"noise_std_V must be >= 0 V, got {noise_std_V!r}")
    index = _slots(tuple(parameters))
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != index.size or pos.shape[0] < 1:
        raise StageError(f"positions must have shape (P >= 1, {index.size}) for parameters {tuple(parameters)}, "
                         f"got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise StageError("positions must be finite")
    eps = np.ascontiguousarray(noise, dtype=np.float64)
    if eps.ndim != 2 or eps.shape[1] != n or eps.shape[0] < 1:
        raise StageError(f"noise must have shape (M >= 1, {n}) for a reference of {n} samples, got {eps.shape}")
    if not np.all(np.isfinite(eps)):
        raise StageError("noise must be finite")
    pa = as_plant(plant)
    u_out = np.empty((pos.shape[0], eps.shape[0], n))
    xm_out = np.empty((pos.shape[0], eps.shape[0], n))
    _closed_loop_ensemble(sample_time_s, int(rig.substeps), pa.plant, pa.orders, pa.ha, pa.hb, pa.hq,
                          x0_mm, v0_mm_s, z0_mm, CONTROLLER_CODES[controller_type], kp, ki, kd, kv, r,
                          float(rig.encoder_resolution), float(rig.dac_lsb), float(rig.u_saturation),
                          pos, index, eps, noise_std_V, u_out, xm_out)
    return EnsembleResult(u_V=u_out, x_measured_mm=xm_out)


def _measurement_variance(encoder_resolution_mm: float) -> float:
    resolution = check_finite("encoder_resolution_mm", encoder_resolution_mm)
    if resolution < 0:
        raise StageError(f"encoder_resolution_mm must be >= 0 mm, got {resolution!r}")
    return resolution * resolution / 12.0 if resolution > 0 else MEASUREMENT_FLOOR_MM ** 2


def _ekf_inputs(u_V, x_measured_mm, sample_time_s, x0_mm, v0_mm_s, substeps, u_saturation_V):
    u = check_signal("u_V", u_V)
    y = check_signal("x_measured_mm", x_measured_mm, u.size)
    return (u, y, check_positive("sample_time_s", sample_time_s), check_finite("x0_mm", x0_mm),
            check_finite("v0_mm_s", v0_mm_s), check_count("substeps", substeps, 1),
            check_positive("u_saturation_V", u_saturation_V))


def _nll(pa, u, y, dt, x0, v0, substeps, u_sat, noise_std, drift_std, r_var):
    innovations = np.empty(u.size)
    value = float(_ekf_nll(dt, substeps, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq, x0, v0, u, y, noise_std,
                           drift_std, r_var, u_sat, innovations))
    return value if math.isfinite(value) else math.inf


def process_noise_nll(plant: Params | PlantArrays, *, sample_time_s: float, u_V: np.ndarray,
                      x_measured_mm: np.ndarray, noise_std_V: float, drift_std_V: float,
                      encoder_resolution_mm: float, x0_mm: float, v0_mm_s: float = 0.0,
                      substeps: int = SUBSTEPS_DEFAULT, u_saturation_V: float = U_SATURATION_V) -> float:
    """Negative log-likelihood of a logged run under process noise (EKF over x, v, z, b; eq. 14, 29, 38).

    sum_k (log S_k + e_k^2 / S_k) over the innovations e_k of the encoder reading x_measured_mm
    (mm) given the logged command u_V (V, held over each sample of sample_time_s s), constants
    dropped. Noise model: white disturbance d of std noise_std_V (V per sample), an offset b
    walking randomly with std drift_std_V (V per sample), encoder error of variance
    encoder_resolution_mm^2 / 12 (quantisation). x0_mm, v0_mm_s: the state at the first sample
    (z and b start at 0). Returns +inf where the filter fails (non-finite). Raises StageError for
    bad arguments.
    """
    u, y, dt, x0, v0, substeps, u_sat = _ekf_inputs(u_V, x_measured_mm, sample_time_s, x0_mm, v0_mm_s,
                                                    substeps, u_saturation_V)
    noise_std_V, drift_std_V = check_finite("noise_std_V", noise_std_V), check_finite("drift_std_V", drift_std_V)
    if noise_std_V < 0 or drift_std_V < 0:
        raise StageError(f"noise_std_V and drift_std_V must be >= 0 V, got {noise_std_V!r}, {drift_std_V!r}")
    return _nll(as_plant(plant), u, y, dt, x0, v0, substeps, u_sat, noise_std_V, drift_std_V,
                _measurement_variance(encoder_resolution_mm))


def estimate_process_noise(plant: Params | PlantArrays, *, sample_time_s: float, u_V: np.ndarray,
                           x_measured_mm: np.ndarray, encoder_resolution_mm: float, x0_mm: float,
                           v0_mm_s: float = 0.0, drift_std_V: float | None = None,
                           substeps: int = SUBSTEPS_DEFAULT, u_saturation_V: float = U_SATURATION_V) -> NoiseEstimate:
    """The white process-noise std (V per sample) of a logged run by maximum likelihood (`process_noise_nll`).

    The drift std (V per sample) is estimated jointly unless ``drift_std_V`` fixes it: the offset b
    must be free to take what drift there is (else the drift inflates the white level), and no
    more (a too loose b absorbs the low-frequency part of the white noise and biases its level
    low). On twin presliding runs a drift fixed at 2e-4 V gave the level -20 %, one fixed at
    3e-5 V +130 % on a drifting rig; estimated jointly, within 6 % on all 15. The likelihood is rough (the filter
    linearises the bristle's kink at v = 0), so the search is a grid in log space, a quarter
    decade apart over `NOISE_STD_BOUNDS_V` x `DRIFT_STD_BOUNDS_V` (a fixed drift: the noise axis
    only), then Nelder-Mead (Brent with a fixed drift) from the best grid point to 1 % in each
    level. About 200 filter passes (30 with a fixed drift), ~2 s on a 15 s run at 1 kHz. Other
    arguments as `process_noise_nll`.
    """
    u, y, dt, x0, v0, substeps, u_sat = _ekf_inputs(u_V, x_measured_mm, sample_time_s, x0_mm, v0_mm_s,
                                                    substeps, u_saturation_V)
    if drift_std_V is not None:
        drift_std_V = check_finite("drift_std_V", drift_std_V)
        if drift_std_V < 0:
            raise StageError(f"drift_std_V must be >= 0 V, got {drift_std_V!r}")
    pa = as_plant(plant)
    r_var = _measurement_variance(encoder_resolution_mm)
    log_q_bounds = tuple(math.log(b) for b in NOISE_STD_BOUNDS_V)
    log_d_bounds = tuple(math.log(b) for b in DRIFT_STD_BOUNDS_V)

    def nll(log_q: float, log_d: float | None) -> float:
        if not log_q_bounds[0] <= log_q <= log_q_bounds[1]:
            return math.inf
        if log_d is None:
            drift = drift_std_V
        elif log_d_bounds[0] <= log_d <= log_d_bounds[1]:
            drift = math.exp(log_d)
        else:
            return math.inf
        return _nll(pa, u, y, dt, x0, v0, substeps, u_sat, math.exp(log_q), drift, r_var)

    q_grid = _log_grid(*log_q_bounds)
    if drift_std_V is not None:
        values = [nll(lq, None) for lq in q_grid]
        best = int(np.argmin(values))
        lo, hi = q_grid[max(best - 1, 0)], q_grid[min(best + 1, q_grid.size - 1)]
        found = minimize_scalar(lambda lq: nll(lq, None), bounds=(lo, hi), method="bounded",
                                options=dict(xatol=SEARCH_LOG_XATOL))
        log_q, value = float(found.x), float(found.fun)
        if values[best] < value:
            log_q, value = float(q_grid[best]), float(values[best])
        return NoiseEstimate(noise_std_V=math.exp(log_q), drift_std_V=drift_std_V, nll=value)
    d_grid = _log_grid(*log_d_bounds)
    values = np.array([[nll(lq, ld) for ld in d_grid] for lq in q_grid])
    i, j = np.unravel_index(int(np.argmin(values)), values.shape)
    start = np.array([q_grid[i], d_grid[j]])
    step = GRID_STEP_DECADES * math.log(10.0) / 2
    found = minimize(lambda th: nll(th[0], th[1]), start, method="Nelder-Mead",
                     options=dict(initial_simplex=[start, start + [step, 0.0], start + [0.0, step]],
                                  xatol=SEARCH_LOG_XATOL, fatol=1e-3, maxfev=200))
    log_q, log_d, value = float(found.x[0]), float(found.x[1]), float(found.fun)
    if values[i, j] < value:
        log_q, log_d, value = float(q_grid[i]), float(d_grid[j]), float(values[i, j])
    return NoiseEstimate(noise_std_V=math.exp(log_q), drift_std_V=math.exp(log_d), nll=value)


def _log_grid(lo: float, hi: float) -> np.ndarray:
    """Points from lo to hi (natural logs) about `GRID_STEP_DECADES` apart, both ends included."""
    count = max(2, int(math.ceil((hi - lo) / (GRID_STEP_DECADES * math.log(10.0)))) + 1)
    return np.linspace(lo, hi, count)
