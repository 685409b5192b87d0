"""Which estimator recovers the LuGre bristle parameters sigma0, sigma1 from a presliding run?

Issue 10 ("Dynamic friction you can trust"), research part: the dynamic stage must estimate
sigma0 (V/mm) and sigma1 (V s/mm) from a closed-loop presliding run (docs/model.md,
"Beyond the dissertation: the presliding experiment"). A plain output error against a
noise-free replay is biased on logged data, because the process noise drives the bristles
through the LuGre nonlinearity and the encoder quantiser in the loop dithers the controller.
This script logs such runs with the workbench's twin (`simulate_closed_loop`) and compares:

  a    output error on u, noise-free replay of the logged r (no quantiser, no DAC, no noise);
  b1   replay with encoder quantiser + DAC and an ensemble of M noisy replays (process noise at
       the estimated level, common random numbers across candidates), the squared error on u and
       x averaged over the members;
  b2   the same ensemble, squared error of the data against the ensemble MEAN of u and x;
  c    prediction error: an EKF over (x, v, z, b) on the logged u -> encoder x, the process-noise
       level estimated jointly (maximum likelihood), b a random-walk offset for drift;
  d    indirect inference on the per-burst harmonics: the first and third harmonic of u and the
       first harmonic of the tracking error r - x per burst, data against the ensemble mean
       (quantiser, DAC, noise at the estimated level, common random numbers), each statistic
       weighted by its inverse ensemble variance.

  d0   the statistics of (d) against ONE noise-free replay (cheap; the start of (d)).

All with the other parameters at truth, and again with the static parameters perturbed by
realistic errors (`perturbed`). Each cost is minimised by a bounded Nelder-Mead in
(log sigma0, log sigma1): (a) after a 5 x 5 grid, (c) jointly with log q from (a)'s estimate,
(d0) from (a), and b1, b2, d from (d0) at the noise level q that the EKF's likelihood gives at
(d0)'s estimate (`fit_one`). The ensembles use common random numbers (one fixed N(0, 1) matrix).
On the noisy axis the Fisher information of estimator d's statistics (and of the EKF's
innovations, the whole record) gives a Cramer-Rao-style sd of sigma0, sigma1.

    python experiments/presliding_estimators.py [--seeds 5] [--members 16] [--json FILE] [--quick] [--sensitivity]

Seeded; 5 min on the shared 2-core machine at load ~3 (`--quick` 1-2 min, `--sensitivity` 2 min).
Prints a table (estimator x truth: mean +- sd of the relative
errors of sigma0 and sigma1 in %, ms per cost evaluation) that experiments/README.md records.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize, minimize_scalar

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _presliding_lib as lib  # noqa: E402

from mill_ident.model.params import Params, load_params  # noqa: E402
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRUTH_FILE = os.path.join(ROOT, "datasets", "thesis-x.truth.json")

SAMPLE_TIME_S = 1e-3
ENCODER_MM = 2e-5
DAC_BITS = 16
DAC_LSB_V = 20.0 / 2 ** DAC_BITS
U_SAT_V = 10.0
BURST_AMPLITUDES_UM = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
BURST_FREQUENCY_HZ = 2.0
BURST_CYCLES = 3
HOLD_S = 0.5
PID_POLE_RAD_S = 150.0  # triple pole of K/s^2 under PID: kp = 3w^2/K, ki = w^3/K, kd = 3w/K
DATA_SUBSTEPS = 8  # the logged runs; the estimators replay with 2 (the workbench default)
MODEL_SUBSTEPS = 2
SIGMA0_BOUNDS = (20.0, 2000.0)
SIGMA1_BOUNDS = (0.01, 5.0)
EKF_DRIFT_V_PER_SAMPLE = 2e-4  # random-walk std of the EKF's offset state b (generic, not the truth)
ENSEMBLE_SEED = 424242


@dataclass(frozen=True)
class Truth:
    name: str
    params: Params
    noise_v: float  # white process noise, V per sample
    drift_v: float  # random-walk drift, V (std reached at the end of the run)


def truths() -> list[Truth]:
    base = load_params(TRUTH_FILE)
    fr = base.friction

    def with_sigma(s0, s1):
        return base.with_(friction=replace(fr, sigma0=s0, sigma1=s1))

    return [Truth("thesis-x", base, 0.002, 0.0),
            Truth("X-like", with_sigma(300.0, 1.0), 0.002, 0.0),
            Truth("noisy", base, 0.010, 0.010)]


def perturbed(params: Params) -> Params:
    """Static-stage results with realistic errors (issue 10: the static map within ~0.5-2.6 %)."""
    fr, mo = params.friction, params.motor
    return params.with_(motor=replace(mo, K=mo.K * 1.005),
                        friction=replace(fr, a0=fr.a0 * 1.005, a1=fr.a1 * 0.995, v0=fr.v0 * 1.02,
                                         a2=fr.a2 * 1.02))


PERTURBATION_TEXT = "K +0.5 %, a0 +0.5 %, a1 -0.5 %, v0 +2 %, a2 +2 %"


# ------------------------------------------------------------------------------------------
# the experiment
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Experiment:
    r: np.ndarray  # mm
    burst_slices: tuple  # one slice per burst
    hold_slices: tuple
    kp: float
    ki: float
    kd: float


def experiment(K: float) -> Experiment:
    """Reference of the presliding protocol about x0 = 0 and the PID of the triple pole."""
    T = SAMPLE_TIME_S
    n_hold = int(round(HOLD_S / T))
    n_burst = int(round(BURST_CYCLES / BURST_FREQUENCY_HZ / T))
    parts = [np.zeros(n_hold)]
    bursts, holds = [], [slice(0, n_hold)]
    k = n_hold
    t = np.arange(n_burst) * T
    for a_um in BURST_AMPLITUDES_UM:
        parts.append(a_um * 1e-3 * np.sin(2 * np.pi * BURST_FREQUENCY_HZ * t))
        bursts.append(slice(k, k + n_burst))
        k += n_burst
        parts.append(np.zeros(n_hold))
        holds.append(slice(k, k + n_hold))
        k += n_hold
    w = PID_POLE_RAD_S
    return Experiment(np.concatenate(parts), tuple(bursts), tuple(holds), 3 * w * w / K, w ** 3 / K, 3 * w / K)


def log_run(truth: Truth, ex: Experiment, seed: int, *, noise_free: bool = False):
    """The rig's log (u V, encoder x mm) from the workbench twin."""
    n = ex.r.size
    rng = np.random.default_rng(seed)
    d = truth.noise_v * rng.standard_normal(n)
    if truth.drift_v > 0:
        d += np.cumsum(rng.standard_normal(n)) * truth.drift_v / math.sqrt(n)
    settings = LoopSettings(encoder_resolution=ENCODER_MM, dac_bits=DAC_BITS, substeps=DATA_SUBSTEPS)
    if noise_free:
        d = np.zeros(n)
        settings = LoopSettings(encoder_resolution=0.0, dac_bits=0, substeps=DATA_SUBSTEPS)
    res = simulate_closed_loop(truth.params, sample_time=SAMPLE_TIME_S, reference=ex.r, controller_type="pid",
                               kp=ex.kp, ki=ex.ki, kd=ex.kd, settings=settings, measurement_noise=None,
                               disturbance=d)
    return res.u.copy(), res.x_meas.copy()


# ------------------------------------------------------------------------------------------
# replays
# ------------------------------------------------------------------------------------------
class Replay:
    """Closed-loop replays of the logged r with a candidate (sigma0, sigma1); counts evaluations."""

    def __init__(self, model: Params, ex: Experiment, substeps: int = None):
        self.substeps = MODEL_SUBSTEPS if substeps is None else substeps
        self.p, self.o, self.a, self.b, self.q = lib.plant_vector(model)
        self.ex = ex
        self.n = ex.r.size

    def plant(self, s0, s1):
        p = self.p.copy()
        p[lib.I_SIGMA0] = s0
        p[lib.I_SIGMA1] = s1
        return p

    def clean(self, s0, s1):
        u = np.empty(self.n)
        xm = np.empty(self.n)
        lib.pid_loop(self.plant(s0, s1), self.o, self.a, self.b, self.q, SAMPLE_TIME_S, self.substeps, 0.0,
                     self.ex.r, self.ex.kp, self.ex.ki, self.ex.kd, 0.0, 0.0, U_SAT_V, np.zeros(self.n), u, xm)
        return u, xm

    def ensemble(self, s0, s1, noise, scale):
        m = noise.shape[0]
        u = np.empty((m, self.n))
        xm = np.empty((m, self.n))
        lib.pid_ensemble(self.plant(s0, s1), self.o, self.a, self.b, self.q, SAMPLE_TIME_S, self.substeps, 0.0,
                         self.ex.r, self.ex.kp, self.ex.ki, self.ex.kd, ENCODER_MM, DAC_LSB_V, U_SAT_V,
                         noise, float(scale), u, xm)
        return u, xm


def ensemble_noise(members: int, n: int) -> np.ndarray:
    """Common random numbers: one fixed N(0,1) matrix for every candidate of every fit."""
    return np.random.default_rng(ENSEMBLE_SEED).standard_normal((members, n))


# ------------------------------------------------------------------------------------------
# statistics of estimator d
# ------------------------------------------------------------------------------------------
def harmonic_basis(ex: Experiment):
    """Burst starts, burst length and the cos/sin tables of the 1st and 3rd harmonic of a burst."""
    starts = np.array([sl.start for sl in ex.burst_slices], dtype=np.int64)
    length = ex.burst_slices[0].stop - ex.burst_slices[0].start
    ph = 2 * np.pi * BURST_FREQUENCY_HZ * np.arange(length) * SAMPLE_TIME_S
    return starts, length, np.cos(ph), np.sin(ph), np.cos(3 * ph), np.sin(3 * ph)


def burst_stats(u, xm, ex: Experiment, basis) -> np.ndarray:
    """[u1c, u1s, u3c, u3s, e1c, e1s] per burst (V, V, V, V, mm, mm; e = r - x): (M, 6 * bursts)."""
    u = np.ascontiguousarray(np.atleast_2d(u))
    xm = np.ascontiguousarray(np.atleast_2d(xm))
    starts, length, c1, s1, c3, s3 = basis
    out = np.empty((u.shape[0], 6 * starts.size))
    lib.burst_harmonics(u, xm, ex.r, starts, length, c1, s1, c3, s3, out)
    return out


# ------------------------------------------------------------------------------------------
# estimators
# ------------------------------------------------------------------------------------------
class Counter:
    def __init__(self, f):
        self.f = f
        self.n = 0
        self.t = 0.0

    def __call__(self, th):
        t0 = time.perf_counter()
        s0, s1 = math.exp(th[0]), math.exp(th[1])
        if not (SIGMA0_BOUNDS[0] <= s0 <= SIGMA0_BOUNDS[1] and SIGMA1_BOUNDS[0] <= s1 <= SIGMA1_BOUNDS[1]):
            return 1e30
        val = self.f(s0, s1)
        self.n += 1
        self.t += time.perf_counter() - t0
        return val if np.isfinite(val) else 1e30

    @property
    def ms(self):
        return 1e3 * self.t / max(self.n, 1)


def nelder_mead(cost, start, step=(0.15, 0.4), xatol=2e-3, fatol=1e-6, maxfev=400):
    c = Counter(cost)
    th0 = np.log(np.asarray(start, dtype=float))
    simplex = np.array([th0, th0 + [step[0], 0.0], th0 + [0.0, step[1]]])
    res = minimize(c, th0, method="Nelder-Mead",
                   options=dict(initial_simplex=simplex, xatol=xatol, fatol=fatol, maxfev=maxfev))
    return math.exp(res.x[0]), math.exp(res.x[1]), c


def est_a(rep: Replay, u_d, xm_d, start):
    """(a) output error on u against the noise-free replay."""
    def cost(s0, s1):
        u, _ = rep.clean(s0, s1)
        return float(np.sum((u_d - u) ** 2))
    # the plain cost is rough: a coarse grid in log sigma1 first, then Nelder-Mead
    s0s = start[0] * np.array([0.6, 0.8, 1.0, 1.25, 1.6])
    s1s = start[1] * np.array([0.3, 0.6, 1.0, 1.6, 2.6])
    best = min(((cost(a, b), a, b) for a in s0s for b in s1s))
    return nelder_mead(cost, best[1:])


def est_b(rep: Replay, u_d, xm_d, start, noise, scale, *, mean_first: bool, su: float, sx: float):
    """(b1) member-averaged squared error, (b2) squared error against the ensemble mean; on u and x."""
    def cost(s0, s1):
        u, xm = rep.ensemble(s0, s1, noise, scale)
        if mean_first:
            return float(np.sum((u_d - u.mean(0)) ** 2) / su ** 2 + np.sum((xm_d - xm.mean(0)) ** 2) / sx ** 2)
        return float(np.mean(np.sum((u_d[None] - u) ** 2, 1)) / su ** 2
                     + np.mean(np.sum((xm_d[None] - xm) ** 2, 1)) / sx ** 2)
    return nelder_mead(cost, start, step=(0.05, 0.15), xatol=3e-3, fatol=0.5)


def est_d(rep: Replay, u_d, xm_d, start, noise, scale, basis, weights):
    """(d) per-burst harmonics of the data against the ensemble mean, inverse-variance weighted."""
    s_d = burst_stats(u_d, xm_d, rep.ex, basis)[0]

    def cost(s0, s1):
        u, xm = rep.ensemble(s0, s1, noise, scale)
        s_m = burst_stats(u, xm, rep.ex, basis).mean(0)
        return float(np.sum(weights * (s_d - s_m) ** 2))
    # the cost is a chi-square in units of one record's variance: 0.02 is far below resolution
    return nelder_mead(cost, start, step=(0.05, 0.15), xatol=3e-3, fatol=0.02)


def est_d0(rep: Replay, u_d, xm_d, start, basis, weights):
    """(d0) the harmonics of (d) against ONE noise-free replay (no quantiser, DAC, noise)."""
    s_d = burst_stats(u_d, xm_d, rep.ex, basis)[0]

    def cost(s0, s1):
        u, xm = rep.clean(s0, s1)
        return float(np.sum(weights * (s_d - burst_stats(u, xm, rep.ex, basis)[0]) ** 2))
    return nelder_mead(cost, start, xatol=3e-3, fatol=0.02)


def ekf_cost(rep: Replay, u_d, xm_d, s0, s1, q):
    inn = np.empty(u_d.size)
    return lib.ekf_nll(rep.plant(s0, s1), rep.o, rep.a, rep.b, rep.q, SAMPLE_TIME_S, rep.substeps, 0.0,
                       u_d, xm_d, q, EKF_DRIFT_V_PER_SAMPLE, ENCODER_MM ** 2 / 12.0, inn), inn


def est_noise_ekf(rep, u_d, xm_d, s0, s1):
    """Process-noise std (V per sample) by maximum likelihood of the EKF at fixed (sigma0, sigma1)."""
    r = minimize_scalar(lambda lq: ekf_cost(rep, u_d, xm_d, s0, s1, math.exp(lq))[0],
                        bounds=(math.log(2e-4), math.log(0.1)), method="bounded", options=dict(xatol=0.01))
    return math.exp(r.x)


def est_c(rep: Replay, u_d, xm_d, start, q0):
    """(c) EKF prediction error, (log sigma0, log sigma1, log q) jointly by Nelder-Mead."""
    n_eval = [0, 0.0]

    def f(th):
        t0 = time.perf_counter()
        s0, s1, q = np.exp(th)
        if not (SIGMA0_BOUNDS[0] <= s0 <= SIGMA0_BOUNDS[1] and SIGMA1_BOUNDS[0] <= s1 <= SIGMA1_BOUNDS[1]):
            return 1e30
        v = ekf_cost(rep, u_d, xm_d, s0, s1, q)[0]
        n_eval[0] += 1
        n_eval[1] += time.perf_counter() - t0
        return v
    th0 = np.log([start[0], start[1], q0])
    simplex = np.array([th0, th0 + [0.05, 0, 0], th0 + [0, 0.15, 0], th0 + [0, 0, 0.2]])
    res = minimize(f, th0, method="Nelder-Mead", options=dict(initial_simplex=simplex, xatol=1e-3,
                                                               fatol=1e-3, maxfev=400))
    s0, s1, q = np.exp(res.x)
    return s0, s1, q, n_eval[0], 1e3 * n_eval[1] / max(n_eval[0], 1)


# ------------------------------------------------------------------------------------------
# study
# ------------------------------------------------------------------------------------------
def stat_weights(rep, s0, s1, q, members=64):
    """Inverse variance of each burst statistic over an independent ensemble at (s0, s1, q)."""
    noise = np.random.default_rng(ENSEMBLE_SEED + 1).standard_normal((members, rep.n))
    u, xm = rep.ensemble(s0, s1, noise, q)
    st = burst_stats(u, xm, rep.ex, harmonic_basis(rep.ex))
    return 1.0 / st.var(0, ddof=1)


def fit_one(truth: Truth, model: Params, ex: Experiment, seed: int, members: int, estimators, log):
    """All requested estimators on one logged run; returns {name: (sigma0, sigma1, evals, ms/eval, extra)}.

    Order of the recommended pipeline: (a) on a coarse grid + Nelder-Mead; the noise level q0 by
    EKF maximum likelihood there; (d0) from (a); q by EKF maximum likelihood at (d0); then every
    ensemble estimator (b1, b2, d, dM) from (d0)'s estimate at q. (c) starts from (a) on its own.
    """
    rep = Replay(model, ex)
    u_d, xm_d = log_run(truth, ex, seed)
    basis = harmonic_basis(ex)
    out = {}
    s0a, s1a, c = est_a(rep, u_d, xm_d, (150.0, 0.4))
    out["a"] = (s0a, s1a, c.n, c.ms, {})
    q0 = est_noise_ekf(rep, u_d, xm_d, s0a, s1a)
    s0z, s1z, c = est_d0(rep, u_d, xm_d, (s0a, s1a), basis, stat_weights(rep, s0a, s1a, q0))
    out["d0"] = (s0z, s1z, c.n, c.ms, {})
    q = est_noise_ekf(rep, u_d, xm_d, s0z, s1z)
    start = (s0z, s1z)
    if "c" in estimators:
        s0c, s1c, qc, nc, msc = est_c(rep, u_d, xm_d, (s0a, s1a), q0)
        out["c"] = (s0c, s1c, nc, msc, {"q_V": qc})
    noise = ensemble_noise(members, rep.n)
    if "b1" in estimators or "b2" in estimators:
        u, xm = rep.ensemble(s0z, s1z, noise, q)
        su = float(np.std(u - u.mean(0)))
        sx = float(np.std(xm - xm.mean(0)))
        for name, mf in (("b1", False), ("b2", True)):
            if name in estimators:
                nb = noise[: max(members // 2, 4)] if name == "b1" else noise
                s0, s1, c = est_b(rep, u_d, xm_d, start, nb, q, mean_first=mf, su=su, sx=sx)
                out[name] = (s0, s1, c.n, c.ms, {"M": nb.shape[0]})
    wts = stat_weights(rep, s0z, s1z, q)
    for e in estimators:
        if e == "d" or (e.startswith("d") and e[1:].isdigit() and e != "d0"):
            m = members if e == "d" else int(e[1:])
            s0, s1, c = est_d(rep, u_d, xm_d, start, ensemble_noise(m, rep.n), q, basis, wts)
            out[e] = (s0, s1, c.n, c.ms, {"M": m, "q_V": q})
    fr = truth.params.friction
    log("  seed %d: " % seed + "  ".join(
        "%s %+6.2f%% %+7.2f%%" % (k, 100 * (v[0] / fr.sigma0 - 1), 100 * (v[1] / fr.sigma1 - 1))
        for k, v in out.items() if k in estimators)
        + "  q %.4f (truth %.4f)" % (q, truth.noise_v))
    return {k: v for k, v in out.items() if k in estimators}


def sensitivity(tl, ex, members, log, seeds=(1, 2)):
    """Estimator d with the noise level off by x0.5 and x2, and with 4 replay sub-steps instead of 2."""
    out = {}
    for t in tl:
        fr = t.params.friction
        for seed in seeds:
            u_d, xm_d = log_run(t, ex, seed)
            basis = harmonic_basis(ex)
            for label, qf, sub in (("q x0.5", 0.5, None), ("q x1", 1.0, None), ("q x2", 2.0, None),
                                   ("4 sub-steps", 1.0, 4)):
                rep = Replay(t.params, ex, sub)
                q = t.noise_v * qf
                s0, s1, _ = est_d(rep, u_d, xm_d, (fr.sigma0 * 0.97, fr.sigma1 * 0.9), ensemble_noise(members, rep.n),
                                  q, basis, stat_weights(rep, fr.sigma0, fr.sigma1, q))
                e = (100 * (s0 / fr.sigma0 - 1), 100 * (s1 / fr.sigma1 - 1))
                out.setdefault(f"{t.name}|{label}", []).append(e)
        log(f"  {t.name}: " + "; ".join(
            f"{k.split('|')[1]}: s0 {np.mean([e[0] for e in v]):+.2f} %, s1 {np.mean([e[1] for e in v]):+.2f} %"
            for k, v in out.items() if k.startswith(t.name + "|")))
    return out


def fisher_d(truth, ex, members=64, rel=0.02):
    """Cramer-Rao-style sd of estimator d at the truth: sandwich of its diagonal weighting.

    J = d(ensemble-mean stats)/d(log sigma0, log sigma1) by central differences with common
    random numbers; Sigma = covariance of one record's stats over the ensemble. Returns the
    relative sd of (sigma0, sigma1) for the diagonal weighting actually used, scaled by
    (1 + 1/M_fit) later, and for the optimal (full Sigma^-1, shrunk) weighting.
    """
    rep = Replay(truth.params, ex)
    fr = truth.params.friction
    basis = harmonic_basis(ex)
    noise = np.random.default_rng(ENSEMBLE_SEED + 2).standard_normal((members, rep.n))

    def mean_stats(s0, s1):
        u, xm = rep.ensemble(s0, s1, noise, truth.noise_v)
        return burst_stats(u, xm, ex, basis)

    st = mean_stats(fr.sigma0, fr.sigma1)
    sig = np.cov(st.T)
    J = np.empty((st.shape[1], 2))
    for j, (f0, f1) in enumerate(((1 + rel, 1.0), (1.0, 1 + rel))):
        hi = mean_stats(fr.sigma0 * f0, fr.sigma1 * f1).mean(0)
        lo = mean_stats(fr.sigma0 / f0, fr.sigma1 / f1).mean(0)
        J[:, j] = (hi - lo) / (2 * math.log(1 + rel))
    W = np.diag(1.0 / np.diag(sig))
    A = np.linalg.inv(J.T @ W @ J)
    cov_diag = A @ (J.T @ W @ sig @ W @ J) @ A
    sig_shrunk = 0.8 * sig + 0.2 * np.diag(np.diag(sig))
    cov_opt = np.linalg.inv(J.T @ np.linalg.solve(sig_shrunk, J))
    return np.sqrt(np.diag(cov_diag)), np.sqrt(np.diag(cov_opt))


def fisher_ekf(truth, ex, seed, rel=0.01):
    """Whole-record bound: Fisher information of the EKF innovations, sum_k grad(e_k/sqrt(S_k))^2."""
    rep = Replay(truth.params, ex)
    fr = truth.params.friction
    u_d, xm_d = log_run(truth, ex, seed)
    J = []
    for f0, f1 in ((1 + rel, 1.0), (1.0, 1 + rel)):
        _, hi = ekf_cost(rep, u_d, xm_d, fr.sigma0 * f0, fr.sigma1 * f1, truth.noise_v)
        _, lo = ekf_cost(rep, u_d, xm_d, fr.sigma0 / f0, fr.sigma1 / f1, truth.noise_v)
        J.append((hi - lo) / (2 * math.log(1 + rel)))
    J = np.array(J).T
    return np.sqrt(np.diag(np.linalg.inv(J.T @ J)))


def bench_costs(truth, ex, members, repeats=7):
    """Best-of-``repeats`` wall time (ms) of one cost evaluation of each estimator, on 2 threads."""
    rep = Replay(truth.params, ex)
    fr = truth.params.friction
    u_d, xm_d = log_run(truth, ex, 1)
    basis = harmonic_basis(ex)
    wts = stat_weights(rep, fr.sigma0, fr.sigma1, truth.noise_v)
    s_d = burst_stats(u_d, xm_d, ex, basis)[0]
    noise = ensemble_noise(members, rep.n)
    half = noise[: max(members // 2, 4)]
    n4, n32 = ensemble_noise(4, rep.n), ensemble_noise(32, rep.n)

    def a():
        u, _ = rep.clean(fr.sigma0, fr.sigma1)
        return np.sum((u_d - u) ** 2)

    def b(nz, mean_first):
        u, xm = rep.ensemble(fr.sigma0, fr.sigma1, nz, truth.noise_v)
        return np.sum((u_d - u.mean(0)) ** 2) if mean_first else np.mean(np.sum((u_d[None] - u) ** 2, 1))

    def d(nz):
        u, xm = rep.ensemble(fr.sigma0, fr.sigma1, nz, truth.noise_v)
        return np.sum(wts * (s_d - burst_stats(u, xm, ex, basis).mean(0)) ** 2)

    def d0():
        u, xm = rep.clean(fr.sigma0, fr.sigma1)
        return np.sum(wts * (s_d - burst_stats(u, xm, ex, basis)[0]) ** 2)

    fns = {"a": a, "b1": lambda: b(half, False), "b2": lambda: b(noise, True),
           "c": lambda: ekf_cost(rep, u_d, xm_d, fr.sigma0, fr.sigma1, truth.noise_v)[0],
           "d0": d0, "d": lambda: d(noise), "d4": lambda: d(n4), "d32": lambda: d(n32)}
    out = {}
    for k, f in fns.items():
        f()
        best = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            best = min(best, time.perf_counter() - t0)
        out[k] = 1e3 * best
    return out


def summarise(rows, truth_list):
    table = {}
    for (tname, scen, est), vals in rows.items():
        fr = next(t for t in truth_list if t.name == tname).params.friction
        e0 = np.array([100 * (v[0] / fr.sigma0 - 1) for v in vals])
        e1 = np.array([100 * (v[1] / fr.sigma1 - 1) for v in vals])
        ms = float(np.mean([v[3] for v in vals]))
        ev = float(np.mean([v[2] for v in vals]))
        table[(tname, scen, est)] = dict(sigma0_err_pct_mean=float(e0.mean()), sigma0_err_pct_sd=float(e0.std(ddof=1)),
                                          sigma1_err_pct_mean=float(e1.mean()), sigma1_err_pct_sd=float(e1.std(ddof=1)),
                                          ms_per_eval=ms, evals=ev, n=len(vals))
    return table


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--members", type=int, default=16, help="ensemble size M of b2 and d (b1: M/2)")
    ap.add_argument("--json", help="write every number to this file")
    ap.add_argument("--quick", action="store_true", help="2 seeds, no perturbed scenario, no bounds")
    ap.add_argument("--sensitivity", action="store_true",
                    help="only: estimator d with the noise level x0.5 / x2 and with 4 sub-steps (seeds 1, 2)")
    args = ap.parse_args(argv)
    seeds = range(1, (2 if args.quick else args.seeds) + 1)
    t_start = time.perf_counter()
    log = lambda s: print(s, flush=True)  # noqa: E731
    tl = truths()
    ex = experiment(tl[0].params.motor.K)
    w = PID_POLE_RAD_S
    log(f"presliding run: {ex.r.size} samples at T = {SAMPLE_TIME_S * 1e3:g} ms, bursts "
        f"{', '.join(f'{a:g}' for a in BURST_AMPLITUDES_UM)} um x {BURST_CYCLES} cycles at {BURST_FREQUENCY_HZ:g} Hz, "
        f"holds {HOLD_S:g} s; PID triple pole {w:g} rad/s (kp {ex.kp:.1f} V/mm, ki {ex.ki:.0f} V/(mm s), "
        f"kd {ex.kd:.3f} V s/mm); encoder {ENCODER_MM * 1e6:g} nm, DAC {DAC_BITS} bit; data {DATA_SUBSTEPS} sub-steps, "
        f"replays {MODEL_SUBSTEPS}; M = {args.members}")
    # noise-free sanity check of (a): the experiment determines sigma0, sigma1
    for t in tl[:2]:
        rep = Replay(t.params, ex)
        u0, x0 = log_run(t, ex, 0, noise_free=True)
        s0, s1, _ = est_a(rep, u0, x0, (150.0, 0.4))
        log(f"noise-free data, {t.name}: (a) sigma0 {100 * (s0 / t.params.friction.sigma0 - 1):+.3f} %, "
            f"sigma1 {100 * (s1 / t.params.friction.sigma1 - 1):+.3f} %")
    if args.sensitivity:
        log("estimator d (true noise level scaled; started at sigma0 -3 %, sigma1 -10 %), mean error over seeds 1, 2:")
        sens = sensitivity(tl, ex, args.members, log)
        if args.json:
            with open(args.json, "w", encoding="utf-8") as fh:
                json.dump({k: [dict(sigma0_err_pct=e[0], sigma1_err_pct=e[1]) for e in v] for k, v in sens.items()},
                          fh, indent=1)
        return
    bench = bench_costs(tl[0], ex, args.members)
    log("ms per cost evaluation (best of 7, 2 threads, thesis-x): "
        + ", ".join(f"{k} {v:.1f}" for k, v in bench.items()))
    rows = {}
    scenarios = [("truth", ("a", "b1", "b2", "c", "d0", "d"))]
    if not args.quick:
        scenarios.append(("perturbed", ("a", "c", "d0", "d")))
        scenarios.append(("M-study", ("d4", "d32")))
    for scen, ests in scenarios:
        for t in (tl if scen != "M-study" else tl[2:]):
            model = perturbed(t.params) if scen == "perturbed" else t.params
            log(f"{t.name}, {scen}" + (f" ({PERTURBATION_TEXT})" if scen == "perturbed" else ""))
            for seed in seeds:
                out = fit_one(t, model, ex, seed, args.members, ests, log)
                for k, v in out.items():
                    rows.setdefault((t.name, scen, k), []).append(v)
    table = summarise(rows, tl)
    log(f"\nestimator x truth: error of sigma0 and sigma1 in % (mean +- sd over {len(seeds)} seeds), "
        "ms per cost evaluation")
    for scen, ests in scenarios:
        log(f"[{scen}]")
        tcols = [t for t in tl if (t.name, scen, ests[0]) in table]
        log("%-4s " % "" + "".join("| %-40s" % t.name for t in tcols))
        for e in ests:
            cells = []
            for t in tcols:
                r = table[(t.name, scen, e)]
                cells.append("| s0 %+5.1f+-%-4.1f s1 %+6.1f+-%-5.1f %5.1f ms" % (
                    r["sigma0_err_pct_mean"], r["sigma0_err_pct_sd"], r["sigma1_err_pct_mean"],
                    r["sigma1_err_pct_sd"], bench.get(e, r["ms_per_eval"])))
            log("%-4s " % e + "".join("%-42s" % c for c in cells))
    bounds = {}
    if not args.quick:
        noisy = tl[2]
        sd_diag, sd_opt = fisher_d(noisy, ex)
        fM = math.sqrt(1 + 1 / args.members)
        sd_ekf = fisher_ekf(noisy, ex, 1)
        bounds = dict(d_diag_weight_sd_pct=(100 * sd_diag * fM).tolist(), d_optimal_weight_sd_pct=(100 * sd_opt * fM).tolist(),
                      ekf_record_sd_pct=(100 * sd_ekf).tolist())
        log(f"\nCramer-Rao-style sd on the noisy axis (5x noise), relative, sigma0 / sigma1:")
        log(f"  estimator d, its diagonal weighting, M = {args.members}: {100 * sd_diag[0] * fM:.2f} % / {100 * sd_diag[1] * fM:.2f} %")
        log(f"  estimator d, optimal weighting (shrunk covariance):   {100 * sd_opt[0] * fM:.2f} % / {100 * sd_opt[1] * fM:.2f} %")
        log(f"  EKF innovations, whole record (seed 1):               {100 * sd_ekf[0]:.2f} % / {100 * sd_ekf[1]:.2f} %")
    wall = time.perf_counter() - t_start
    log(f"\nwall time {wall:.0f} s; load average {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(dict(table={"|".join(k): v for k, v in table.items()},
                           runs={"|".join(k): [dict(sigma0_V_per_mm=v[0], sigma1_V_s_per_mm=v[1], evals=v[2],
                                                    ms_per_eval=v[3], **v[4]) for v in vals]
                                 for k, vals in rows.items()},
                           bounds=bounds, wall_s=wall, bench_ms_per_eval=bench, members=args.members, seeds=list(seeds)), fh, indent=1)


if __name__ == "__main__":
    main()
