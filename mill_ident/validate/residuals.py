"""Residual tests of a replayed run, in the sense of MATLAB's ``resid`` (issue 22, docs/adequacy.md).

The residual of a run is what the replay leaves over, e[k] = x_measured[k] - x_replayed[k] (mm).
For a closed-loop run this is also, up to its sign, the residual of the tracking error
((r - x_replayed) - (r - x_measured) = e) and, through the controller C, of the command
(u_measured - u_replayed = -C(q) e while no limit acts): one signal, and the test below
whitens it, so which of the three is tested changes nothing. The exogenous signal s is what
drove the run independently of the rig's noise: the reference r in closed loop, the logged
command u in open loop.

A correct model does not leave a white residual: the process noise passes through the plant
(open loop: twice integrated) or the closed loop, and the identified parameters differ from the
truth within their errors, which leaves a part of e that is a deterministic function of s and
that a long run can see. The test is built around both. It is the score test of the lagged
exogenous block in the regression

    e[k] = sum_i c_i z_i[k] + sum_{i=1..p} a_i e[k-i] + sum_{j=-M..M} b_j s[k-j] + w[k]      (1)

- z: the nuisance regressors, an intercept, a linear trend and, when given, the replay's
  sensitivities dx_replayed/dtheta to the identified parameters (`replay_sensitivities`) at lags
  0..`SENSITIVITY_LAGS`, free: what parameter errors can leave in e, whatever their size (or,
  with ``parameter_sd``, bounded at `PARAMETER_SD_FACTOR` standard deviations);
- the autoregression on e's own past (order p by BIC, 1..`AR_ORDER_MAX`, and its coefficients
  estimated with the s block in, so a sinusoidal model error is not absorbed into the noise
  model): the noise's colour, unit roots of an open-loop free run included. e, s and z are then
  prewhitened by A(q) = 1 - sum a_i q^-i and the test is made on the whitened regression;
- the s block at lags -M..M (as s[k+M] and its differences), reduced to the directions it spans
  beyond the nuisance, and to those carried by at least `PERSISTENCE_FRACTION` of the samples
  (a step's instant is one event: not tested; a sinusoid spans 2 directions, a broadband signal 21).

Null hypothesis: e is a stationary AR(p) noise (any colour) independent of s, plus what the
nuisance regressors span. The statistic is the score statistic of the r tested directions,

    T^2 = g' V^-1 g,   g = D' w,   V = batch-means covariance of g (b batches)            (2)

(w: the whitened residual less the nuisance, D: the directions), and T^2 (b - r) / (r (b - 1))
follows Hotelling's F(r, b - r) whatever the colour of the noise or of s. `residual_tests` sets
each run's size to ``family_significance`` (0.01) divided by the number of runs (Bonferroni).
A replay runs the rig as ideal (no DAC quantisation, no noise, whose dither changes a nonlinear
plant's mean response), so a correct model keeps a small deterministic trace of s that long runs
make significant (up to 4.5 % of the whitened residual on the twin): the test fires when T^2 is
significant and the s block explains at least `MIN_EXPLAINED_FRACTION` (5 %) of it.

For the plots, `ResidualTest` carries the cross-correlation of the whitened residual with the
identically filtered exogenous signal at lags -M..M, whose bound +-z/sqrt(n) (Bonferroni over
the lags) holds for white w whatever the colour of s (Bartlett), and the autocorrelation of e
(coloured by design) and of w.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import numpy as np

from ..errors import StageError
from ..model.params import Params
from ..schema import names
from .adequacy import Finding, Quantity
from ..model.replay import simulate_run
from ..model.simulate import LoopSettings
from ..units import SUBSTEPS_DEFAULT

def _stats():
    from scipy import stats  # imported on first use: scipy.signal and scipy.stats cost every CLI start ~1 s

    return stats


def _signal():
    from scipy import signal

    return signal


TEST_NAME = "residual_cross_correlation"
MAX_LAG_SAMPLES = 10  # M: lags -M..M of the exogenous signal
AR_ORDER_MAX = 20  # largest order of the residual's autoregression
SENSITIVITY_LAGS = 2  # lags 0..L of each parameter sensitivity among the nuisance regressors
RANK_TOLERANCE = 1e-6  # numerical rank only: a direction must keep 1e-12 of its energy beyond the nuisance
#: least share of the whitened residual's variance the exogenous block must explain for the test to
#: fire: a correct model's replay on the ideal rig keeps up to 1.8 % (matching twin) and 3.3 % (5x noise)
#: of it (DAC quantisation, the noise's dither on stick-slip), which long runs make significant
MIN_EXPLAINED_FRACTION = 0.05
FAMILY_SIGNIFICANCE = 0.01  # per campaign, all runs' residual tests together
BATCHES = 30  # batches of the score's variance (at least 4 rank + 10)
MIN_BATCH_SAMPLES = 50  # shortest batch: the innovations' serial correlation it must contain
#: least effective support 1 / sum(u^4) of a tested (unit) direction u, as a fraction of the samples:
#: a sinusoid's is 2/3, white noise's 1/3, a step's level after a trend 0.07, an impulse 1 / n
PERSISTENCE_FRACTION = 0.1
AUTO_LAGS = 40  # lags 0..AUTO_LAGS of the autocorrelations
MIN_SAMPLES = 200
#: (section, name) of the parameters a replay's plant uses (`model.simulate.simulated_friction`):
#: with a friction section, LuGre's (a3_dyn replaces a3 where the dynamic stage gave it); without,
#: the rigid stage's Coulomb and viscous terms
MOTOR_SENSITIVITIES = (("motor", "K"), ("motor", "offset"))
FRICTION_SENSITIVITIES = (("friction", "a0"), ("friction", "a1"), ("friction", "v0"), ("friction", "a2"),
                          ("friction", "sigma0"), ("friction", "sigma1"))
RIGID_SENSITIVITIES = (("motor", "f_c"), ("motor", "c_v"))
#: parameter errors allowed for with ``parameter_sd``, in the fit's standard deviations (a2 errs by 4.3 sd
#: on the matching twin)
PARAMETER_SD_FACTOR = 5.0
SENSITIVITY_RELATIVE_STEP = 0.01  # relative finite-difference step of a sensitivity
OFFSET_STEP_V = 1e-3  # V, the step of a parameter at 0 (the offset)
SENSITIVITY_SUBSTEPS = 1  # integration substeps of the sensitivity replays (validate's default: 2)


@dataclass(frozen=True, eq=False)
class ResidualTest:
    """The residual test of one replayed run (module docstring); ``passed`` None: not run (``reason``).

    statistic: T^2 of eq. 2 (1); threshold: its (1 - significance) quantile, r (b - 1) / (b - r)
    F(r, b - r) with r = rank, b - r = dof. The findings' statistic is explained_fraction against
    `share_threshold` (module docstring).
    explained_fraction: 1 - RSS_full / RSS_restricted, the part of the whitened residual's
    variance that the exogenous block explains (1).
    cross_correlation[i]: correlation of the whitened residual w[k] with the filtered exogenous
    signal at k - lags_samples[i] (positive lag: s leads e), bound +-cross_bound.
    autocorrelation_residual / autocorrelation_whitened: of e and of w at lags 0..AUTO_LAGS
    (auto_lags_samples), bound +-auto_bound (white noise).
    """

    run: str
    kind: str
    mode: str
    exogenous: str  # "r" (reference, closed loop) or "u" (command, open loop)
    statistic: float
    threshold: float
    p_value: float
    significance: float
    rank: int
    dof: int  # b - rank, b the batches of the score's variance
    ar_order: int
    n_samples: int
    nuisance: tuple[str, ...]  # parameters whose sensitivities were projected out (free)
    bounded: tuple[str, ...]  # parameters whose errors of PARAMETER_SD_FACTOR sd enter the covariance
    explained_fraction: float
    residual_rms_mm: float
    sample_time_s: float
    lags_samples: np.ndarray
    cross_correlation: np.ndarray
    cross_bound: float
    auto_lags_samples: np.ndarray
    autocorrelation_residual: np.ndarray
    autocorrelation_whitened: np.ndarray
    auto_bound: float
    reason: str = ""

    @property
    def significant(self) -> bool:
        """T^2 above its (1 - significance) quantile."""
        return bool(math.isfinite(self.statistic) and self.statistic > self.threshold)

    @property
    def share_threshold(self) -> float:
        """The explained share above which the test fires: MIN_EXPLAINED_FRACTION, or the share at
        which T^2 would reach its threshold along the observed direction (T^2 scales as the share)."""
        if not (math.isfinite(self.statistic) and self.statistic > 0):
            return math.nan
        return max(MIN_EXPLAINED_FRACTION, self.explained_fraction * self.threshold / self.statistic)

    @property
    def passed(self) -> bool | None:
        """False (fired) when T^2 is significant and the exogenous signal explains at least
        MIN_EXPLAINED_FRACTION of the whitened residual; True otherwise; None: not run."""
        if self.reason or not math.isfinite(self.statistic):
            return None
        return not (self.significant and self.explained_fraction >= MIN_EXPLAINED_FRACTION)

    def significant_lags(self) -> np.ndarray:
        """Lags (samples) whose cross-correlation exceeds its bound at the Bonferroni level over the lags."""
        if self.cross_correlation.size == 0:
            return np.zeros(0, dtype=int)
        z = _stats().norm.isf(self.significance / (2 * self.cross_correlation.size))
        return self.lags_samples[np.abs(self.cross_correlation) > z / math.sqrt(max(self.n_samples, 1))]

    def signals(self) -> dict[str, np.ndarray]:
        """The run's validate.h5 datasets of the report's residual plot (`names.VALIDATE_RESIDUAL_DATASETS`):
        the cross-correlation at lags -M..M and the whitened residual's autocorrelation at lags
        0..AUTO_LAGS (the series the test takes as white), each with its bound; none when not run."""
        if self.reason or self.cross_correlation.size == 0:
            return {}
        n_x, n_a = self.lags_samples.size, self.auto_lags_samples.size
        return {names.VALIDATE_RESID_LAGS: self.lags_samples.astype(float),
                names.VALIDATE_RESID_XCORR: self.cross_correlation,
                names.VALIDATE_RESID_XCORR_BOUND: np.full(n_x, float(self.cross_bound)),
                names.VALIDATE_RESID_ACORR_LAGS: self.auto_lags_samples.astype(float),
                names.VALIDATE_RESID_ACORR: self.autocorrelation_whitened,
                names.VALIDATE_RESID_ACORR_BOUND: np.full(n_a, float(self.auto_bound))}

    def findings(self) -> tuple[Finding, ...]:
        """One `Finding`: the test, this run, F and its threshold, and what it means."""
        share = self.explained_fraction if self.passed is not None else math.nan
        return (Finding(TEST_NAME, self.run, share, self.share_threshold, self.passed, self.message(),
                        self._quantities()),)

    def message(self) -> str:
        """One sentence for a person."""
        what = "reference" if self.exogenous == "r" else "command"
        if self.passed is None:
            return f"no residual test on {self.run}: {self.reason}"
        if self.passed and self.significant:
            return (f"the residual of {self.run} keeps a trace of the {what} that the noise and the parameters' "
                    f"errors do not explain, too small to be a model defect ({100 * self.explained_fraction:.1f} % "
                    f"of the whitened residual, under {100 * MIN_EXPLAINED_FRACTION:.0f} %)")
        if self.passed:
            return (f"the residual of {self.run} is independent of the {what} within the noise and the "
                    f"parameters' errors (T2 = {self.statistic:.1f} <= {self.threshold:.1f})")
        lags = self.significant_lags()
        where = (f"at lags {_lag_text(lags)} samples" if lags.size else "jointly over lags "
                 f"{-MAX_LAG_SAMPLES}..{MAX_LAG_SAMPLES}")
        return (f"the residual of {self.run} is correlated with the {what} {where}, beyond what the noise "
                f"and the parameters' errors explain ({100 * self.explained_fraction:.1f} % of the whitened "
                f"residual, T2 = {self.statistic:.1f} > {self.threshold:.1f}): the model misses a dynamic "
                f"the run excites (a delay, a mode, friction along the stroke?)")

    def _quantities(self) -> tuple[Quantity, ...]:
        return (Quantity("explained_fraction", self.explained_fraction, "1"),
                Quantity("T2", self.statistic, "1"), Quantity("T2_threshold", self.threshold, "1"),
                Quantity("p_value", self.p_value, "1"), Quantity("rank", float(self.rank), "1"),
                Quantity("ar_order", float(self.ar_order), "1"),
                Quantity("residual_rms", self.residual_rms_mm, "mm"))

    def __repr__(self) -> str:
        state = {True: "passed", False: "FIRED", None: "not run"}[self.passed]
        return (f"<ResidualTest {self.run} ({self.kind}, {self.exogenous}): {state}, F {self.statistic:.2f} "
                f"/ {self.threshold:.2f}, rank {self.rank}, AR({self.ar_order})>")


def _lag_text(lags: np.ndarray) -> str:
    """'1-3' for a run of lags, '-2, 4' otherwise."""
    lags = np.sort(lags)
    if lags.size > 1 and np.all(np.diff(lags) == 1):
        return f"{lags[0]} to {lags[-1]}"
    return ", ".join(str(int(v)) for v in lags)


# --- the regression of eq. 1 --------------------------------------------------------------

def _unit_columns(matrix: np.ndarray) -> np.ndarray:
    """``matrix`` with every non-zero column scaled to norm 1 and zero columns dropped."""
    norms = np.linalg.norm(matrix, axis=0)
    keep = norms > 0
    return matrix[:, keep] / norms[keep]


def _orth(matrix: np.ndarray, tolerance: float = 1e-10) -> np.ndarray:
    """Orthonormal basis of the span of ``matrix``'s unit-scaled columns, directions of singular
    value below ``tolerance`` dropped."""
    if matrix.shape[1] == 0:
        return matrix
    u, sv, _ = np.linalg.svd(_unit_columns(matrix), full_matrices=False)
    return u[:, sv > tolerance]


def _lagged(signal: np.ndarray, lags: Sequence[int], rows: np.ndarray) -> np.ndarray:
    """Columns signal[k - j] for j in ``lags``, k in ``rows`` (every k - j must be a sample)."""
    return np.column_stack([signal[rows - j] for j in lags])


def _exogenous_block(signal: np.ndarray, max_lag: int, rows: np.ndarray) -> np.ndarray:
    """A basis of the span of signal[k - j], j = -M..M, over ``rows``, unit columns: signal[k + M] and
    the differences signal[k - j] - signal[k - j - 1], j = -M..M-1. Differences measure what the
    lags add to each other on their own scale: a jog's ramp does not drown the excitation on it."""
    level = signal[rows + max_lag][:, None]
    if max_lag == 0:
        return _unit_columns(level)
    steps = np.diff(signal, prepend=signal[0])
    return _unit_columns(np.column_stack([level, _lagged(steps, range(-max_lag, max_lag), rows)]))


def _residualise(basis: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``matrix`` less its projection on the orthonormal ``basis``."""
    return matrix - basis @ (basis.T @ matrix) if basis.shape[1] else matrix


def _ar_order_bic(y: np.ndarray, own_lags: np.ndarray, n_fixed: int) -> int:
    """AR order p in 1..own_lags.shape[1] minimising BIC of y on own_lags[:, :p] (nested QR).

    ``y`` and ``own_lags`` come with the other ``n_fixed`` regressors of the full model of eq. 1
    (nuisance and exogenous block) already projected out.
    """
    q, _ = np.linalg.qr(own_lags)
    rss = y @ y - np.cumsum((q.T @ y) ** 2)
    n = y.size
    orders = np.arange(1, own_lags.shape[1] + 1)
    bic = n * np.log(np.maximum(rss, np.finfo(float).tiny) / n) + (orders + n_fixed) * math.log(n)
    return int(orders[np.argmin(bic)])


@dataclass(frozen=True)
class _Regression:
    statistic: float
    rank: int
    dof: int
    ar_order: int
    explained_fraction: float
    whitened: np.ndarray  # w over the rows, restricted fit (no exogenous block)
    ar_polynomial: np.ndarray  # [1, -a_1, ..., -a_p]
    localised: int  # directions of the exogenous block left out as single events
    exogenous_whitened: np.ndarray  # A(q) s, all samples


def _regression(e: np.ndarray, s: np.ndarray, nuisance: np.ndarray, rows: np.ndarray, max_lag: int,
                ar_order_max: int, parameter_errors: np.ndarray | None = None) -> _Regression:
    """Eq. 1 over ``rows`` (``e``, ``s``, ``nuisance`` and ``parameter_errors`` over all samples).

    Pass 1 chooses the AR order p by BIC and estimates A(q) = 1 - sum a_i q^-i in the full model
    (the exogenous block in, so A does not absorb what s explains); every block is first freed of
    the nuisance (Frisch-Waugh-Lovell). Pass 2 prewhitens e, s and the nuisance with A and tests
    the exogenous block of the whitened regression (2).
    """
    base = _orth(nuisance[rows])
    y0 = _residualise(base, e[rows])
    own0 = _residualise(base, _lagged(e, range(1, ar_order_max + 1), rows))
    _, sv, vt = np.linalg.svd(_residualise(base, _exogenous_block(s, max_lag, rows)), full_matrices=False)
    spans = vt[sv > RANK_TOLERANCE].T  # the combinations of s's lags the signal spans beyond the nuisance
    exo_basis = _orth(_residualise(base, _exogenous_block(s, max_lag, rows) @ spans))
    p = _ar_order_bic(_residualise(exo_basis, y0), _residualise(exo_basis, own0),
                      base.shape[1] + exo_basis.shape[1])
    coef = np.linalg.lstsq(np.column_stack([own0[:, :p], exo_basis]), y0, rcond=None)[0][:p]
    polynomial = np.r_[1.0, -coef]

    def whiten(x: np.ndarray) -> np.ndarray:
        return _signal().lfilter(polynomial, [1.0], x, axis=0)

    base = _orth(whiten(nuisance)[rows])
    whitened = _residualise(base, whiten(e)[rows])
    s_white = whiten(s)
    # the same combinations of the whitened signal's lags, each of norm 1 before the (whitened)
    # nuisance is taken out, so what the nuisance leaves of it is measured against RANK_TOLERANCE
    white_span = _unit_columns(_exogenous_block(s_white, max_lag, rows) @ spans)
    u, sv, _ = np.linalg.svd(_residualise(base, white_span), full_matrices=False)
    directions = u[:, sv > RANK_TOLERANCE]
    # a direction carried by a few samples (the instant of a step) is one event: its noise cannot be
    # told from a model error, so only the directions the run repeats are tested
    spanned = directions.shape[1]
    directions = directions[:, 1.0 / np.sum(directions ** 4, axis=0) >= PERSISTENCE_FRACTION * rows.size]
    rank = directions.shape[1]
    score = directions.T @ whitened
    rss_restricted = float(whitened @ whitened)
    # eq. 2: the score statistic, the score's variance estimated from the whitened residual itself
    # by batch means: innovations whose size varies over the run (a stick-slip event) or that keep
    # some serial correlation shorter than a batch weigh in where they occur instead of as the
    # run's mean variance
    covariance, batches = _batch_covariance(directions * whitened[:, None], rank)
    if parameter_errors is not None and rank:
        # what parameter errors of their allowed size leave in the score: each column (a sensitivity
        # times PARAMETER_SD_FACTOR standard deviations) whitened like e and projected
        gain = directions.T @ _residualise(base, whiten(parameter_errors)[rows])
        covariance = covariance + gain @ gain.T
    statistic = float(score @ np.linalg.solve(covariance, score)) if rank else math.nan
    fraction = float(score @ score) / rss_restricted if rss_restricted > 0 else math.nan
    return _Regression(statistic, rank, batches - rank if rank else 0, p, fraction, whitened, polynomial,
                       spanned - rank, s_white)


def _batch_covariance(scores: np.ndarray, rank: int) -> tuple[np.ndarray, int]:
    """Covariance of the column sums of ``scores`` (n x r) by batch means, and the number of batches b.

    The rows are cut into b contiguous batches (max(BATCHES, 4 r + 10), fewer when a batch would be
    shorter than MIN_BATCH_SAMPLES); with batch sums G_j, the estimate is b * cov_j(G_j) (1/(b-1)).
    """
    n = scores.shape[0]
    batches = max(min(max(BATCHES, 4 * rank + 10), n // MIN_BATCH_SAMPLES), rank + 2)
    edges = np.linspace(0, n, batches + 1).astype(int)
    sums = np.add.reduceat(scores, edges[:-1], axis=0)
    return batches * np.atleast_2d(np.cov(sums, rowvar=False)), batches


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else 0.0


def _autocorrelation(x: np.ndarray, lags: int) -> np.ndarray:
    """Sample autocorrelation of x at lags 0..lags (biased estimate, as ``resid``)."""
    x = x - x.mean()
    full = _signal().correlate(x, x, mode="full", method="fft")[x.size - 1: x.size + lags]
    return full / full[0] if full[0] > 0 else np.zeros(lags + 1)


# --- the test ----------------------------------------------------------------------------

def _not_run(replay, run: str, kind: str, exogenous: str, significance: float, reason: str) -> ResidualTest:
    empty = np.zeros(0)
    return ResidualTest(run=run, kind=kind, mode=replay.mode, exogenous=exogenous, statistic=math.nan,
                        threshold=math.nan, p_value=math.nan, significance=significance, rank=0, dof=0,
                        ar_order=0, n_samples=0, nuisance=(), bounded=(), explained_fraction=math.nan,
                        residual_rms_mm=math.nan, sample_time_s=float(replay.sample_time),
                        lags_samples=np.zeros(0, dtype=int), cross_correlation=empty, cross_bound=math.nan,
                        auto_lags_samples=np.zeros(0, dtype=int), autocorrelation_residual=empty,
                        autocorrelation_whitened=empty, auto_bound=math.nan, reason=reason)


def _shifted(column: np.ndarray, lag: int) -> np.ndarray:
    """column[k - lag] (zeros before the start)."""
    return np.r_[np.zeros(lag), column[:column.size - lag]] if lag else column


def _nuisance(sensitivities: Mapping[str, np.ndarray], parameter_sd: Mapping[str, float], n_total: int,
              scale: float) -> tuple[np.ndarray, np.ndarray | None, tuple[str, ...], tuple[str, ...]]:
    """The nuisance regressors over all samples (intercept, trend, each sensitivity without a
    standard deviation at lags 0..SENSITIVITY_LAGS), the parameter-error columns (sensitivity x
    PARAMETER_SD_FACTOR x sd / ``scale``; None when none) and the names of each kind."""
    columns = [np.ones(n_total), np.linspace(-1.0, 1.0, n_total)]
    errors, free, bounded = [], [], []
    for name, column in sensitivities.items():
        column = np.asarray(column, dtype=float)
        if column.shape != (n_total,):
            raise StageError(f"sensitivity {name!r}: expected {n_total} samples, got shape {column.shape}")
        if not np.all(np.isfinite(column)) or not np.any(column):
            continue
        sd = parameter_sd.get(name)
        if sd is not None and math.isfinite(sd) and sd > 0:
            errors.append(column * (PARAMETER_SD_FACTOR * sd / scale))
            bounded.append(name)
        else:
            columns += [_shifted(column, lag) for lag in range(SENSITIVITY_LAGS + 1)]
            free.append(name)
    return (np.column_stack(columns), np.column_stack(errors) if errors else None, tuple(free), tuple(bounded))


def _why_not(e: np.ndarray, s: np.ndarray | None, rows: np.ndarray, needed: int, what: str) -> str:
    """Why the test cannot judge this residual and exogenous signal ("" when it can)."""
    if s is None:
        return "a closed-loop run without a logged reference"
    if rows.size < MIN_SAMPLES:
        return f"{e.size} samples, the test needs {needed}"
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(s))):
        return "the replay or the log is not finite"
    if np.std(s) == 0:
        return f"the {what} is constant: nothing drove the run"
    if np.std(e) == 0:
        return "the residual is zero: nothing is left over"
    return ""


def residual_test(replay, *, run: str = "", kind: str = "", sensitivities: Mapping[str, np.ndarray] | None = None,
                  parameter_sd: Mapping[str, float] | None = None, significance: float = FAMILY_SIGNIFICANCE,
                  max_lag_samples: int = MAX_LAG_SAMPLES, ar_order_max: int = AR_ORDER_MAX) -> ResidualTest:
    """The residual test of one `replay.Replay` (module docstring: eq. 1, 2 and the null distribution).

    replay: the replayed run (residual x_measured - x_replayed, mm; exogenous r in closed loop,
    u_measured in open loop). run, kind: the run's file and kind, for the findings.
    sensitivities: dx_replayed/dtheta per parameter name (mm per unit of theta, one value per
    sample; `replay_sensitivities`): what parameter errors can leave in the residual.
    parameter_sd: standard deviation per parameter name (params.json's ``uncertainty``): a
    sensitivity with one enters the statistic's covariance as errors of PARAMETER_SD_FACTOR
    standard deviations; one without is a free nuisance regressor (projected out). None: only the
    intercept and trend are nuisance. significance: the size of T^2 on this run (the Bonferroni
    share of the campaign's, `residual_tests`). max_lag_samples: M. ar_order_max: the
    autoregression's largest order. A run the test cannot judge (too short, a constant exogenous
    signal, a diverged replay, a zero residual, an exogenous signal that is one event or that the
    parameters' traces span) gives ``passed`` None and the reason.
    """
    if not 0 < significance < 1:
        raise StageError(f"residual test of {run or 'a run'}: significance must be in (0, 1), got {significance}")
    if max_lag_samples < 0 or ar_order_max < 1:
        raise StageError(f"residual test of {run or 'a run'}: needs max_lag_samples >= 0 and ar_order_max >= 1, "
                         f"got {max_lag_samples}, {ar_order_max}")
    closed = replay.mode == "closed_loop"
    exogenous, what = ("r", "reference") if closed else ("u", "command")
    s = replay.r if closed else replay.u_measured
    e = np.asarray(replay.x_measured, dtype=float) - np.asarray(replay.x_replayed, dtype=float)
    start = max(ar_order_max, max_lag_samples, SENSITIVITY_LAGS)
    rows = np.arange(start, e.size - max_lag_samples)
    reason = _why_not(e, None if s is None else np.asarray(s, dtype=float), rows,
                      MIN_SAMPLES + start + max_lag_samples, what)
    if reason:
        return _not_run(replay, run, kind, exogenous, significance, reason)
    s = np.asarray(s, dtype=float)
    scale_e = float(np.std(e))
    nuisance, errors, free, bounded = _nuisance(sensitivities or {}, parameter_sd or {}, e.size, scale_e)
    fit = _regression((e - e.mean()) / scale_e, (s - s.mean()) / np.std(s), nuisance, rows, max_lag_samples,
                      ar_order_max, errors)
    if fit.rank == 0 and fit.localised:
        return _not_run(replay, run, kind, exogenous, significance,
                        f"what the {what} adds beyond the parameters' traces is one event (a step, a switch) "
                        f"that the run does not repeat: no test can tell its noise from a model error")
    if fit.rank == 0:
        return _not_run(replay, run, kind, exogenous, significance,
                        f"the {what} spans nothing beyond the parameters' traces and the residual's own past: "
                        f"any parameter change explains what it excites")
    return _result(replay, run, kind, exogenous, significance, fit, e, rows, max_lag_samples, free, bounded)


def _result(replay, run: str, kind: str, exogenous: str, significance: float, fit: _Regression, e: np.ndarray,
            rows: np.ndarray, max_lag: int, free: tuple[str, ...], bounded: tuple[str, ...]) -> ResidualTest:
    """The `ResidualTest` of a regression: T^2's Hotelling threshold, the correlations for the plots."""
    # Hotelling: T^2 (b - r) / (r (b - 1)) ~ F(r, b - r) with b = dof + rank batches
    batches = fit.dof + fit.rank
    scale = fit.rank * (batches - 1) / fit.dof
    lags = np.arange(-max_lag, max_lag + 1)
    filtered = fit.exogenous_whitened
    cross = np.array([_correlation(fit.whitened, filtered[rows - lag] - filtered[rows - lag].mean())
                      for lag in lags])
    n = rows.size
    auto_lags = min(AUTO_LAGS, n - 1)
    return ResidualTest(
        run=run, kind=kind, mode=replay.mode, exogenous=exogenous, statistic=float(fit.statistic),
        threshold=float(scale * _stats().f.isf(significance, fit.rank, fit.dof)),
        p_value=float(_stats().f.sf(fit.statistic / scale, fit.rank, fit.dof)), significance=significance,
        rank=fit.rank, dof=fit.dof, ar_order=fit.ar_order, n_samples=n, nuisance=free, bounded=bounded,
        explained_fraction=fit.explained_fraction, residual_rms_mm=float(np.sqrt(np.mean(e ** 2))),
        sample_time_s=float(replay.sample_time), lags_samples=lags, cross_correlation=cross,
        cross_bound=float(_stats().norm.isf(significance / (2 * lags.size)) / math.sqrt(n)),
        auto_lags_samples=np.arange(auto_lags + 1), autocorrelation_residual=_autocorrelation(e, auto_lags),
        autocorrelation_whitened=_autocorrelation(fit.whitened, auto_lags),
        auto_bound=float(_stats().norm.isf(significance / (2 * max(auto_lags, 1))) / math.sqrt(n)))


# --- parameter sensitivities and the campaign ----------------------------------------------

def sensitivity_parameters(params: Params) -> tuple[tuple[str, str], ...]:
    """The (section, name) of the parameters ``params``' replays depend on (`MOTOR_SENSITIVITIES` ...);
    the ripple's few-percent force terms are left out."""
    if params.friction is None:
        return MOTOR_SENSITIVITIES + RIGID_SENSITIVITIES
    asymmetry = ("friction", "a3_dyn") if params.friction.a3_dyn is not None else ("friction", "a3")
    return MOTOR_SENSITIVITIES + FRICTION_SENSITIVITIES + (asymmetry,)


def replay_sensitivities(run, params: Params, *, parameters: Sequence[tuple[str, str]] | None = None,
                         relative_step: float = SENSITIVITY_RELATIVE_STEP,
                         substeps: int | None = None) -> dict[str, np.ndarray]:
    """dx_replayed/dtheta of ``run`` replayed on ``params`` (mm per unit of theta), one array per
    parameter of ``parameters`` (None: `sensitivity_parameters`).

    Forward differences over a step of ``relative_step`` |theta| (`OFFSET_STEP_V` for a parameter
    at 0): a secant over the size of error a fit leaves, not a derivative. The replays see no
    encoder (its quantisation would make the differences steps). Parameters absent from
    ``params`` (None, or no such section) are left out, and so is one that moves nothing.
    """
    rig = LoopSettings(encoder_resolution=0.0, dac_bits=0, substeps=SUBSTEPS_DEFAULT if substeps is None else substeps)
    parameters = sensitivity_parameters(params) if parameters is None else parameters
    base = simulate_run(run, params, rig=rig).x
    out: dict[str, np.ndarray] = {}
    for section, name in parameters:
        part = getattr(params, section, None)
        value = getattr(part, name, None) if part is not None else None
        if value is None:
            continue
        step = relative_step * abs(value) if value != 0 else OFFSET_STEP_V
        moved = params.with_(**{section: replace(part, **{name: value + step})})
        column = (simulate_run(run, moved, rig=rig).x - base) / step
        if np.all(np.isfinite(column)) and np.any(column):
            out[name] = column
    return out


def residual_tests(validation, campaign, params: Params, *,
                   uncertainty: Mapping[str, Mapping[str, float]] | None = None,
                   family_significance: float = FAMILY_SIGNIFICANCE,
                   sensitivities: bool = True) -> tuple[ResidualTest, ...]:
    """`residual_test` on every run of a `replay.ValidationResult` (or a sequence of its runs).

    Each run is tested at ``family_significance`` divided by the number of runs (so a correct
    model's campaign fires with probability at most ``family_significance``), with the
    parameters' sensitivities (``sensitivities``) from ``campaign``'s runs replayed on ``params``
    and their standard deviations from ``uncertainty`` (params.json's block, {section: {name:
    sd}}; `schema.FitDocument.uncertainty`; None: every sensitivity is a free nuisance).
    """
    if not 0 < family_significance < 1:
        raise StageError(f"family_significance must be in (0, 1), got {family_significance}")
    by_file = {run.file: run for run in campaign.runs}
    sd: dict[str, float] = {}
    for section, name in sensitivity_parameters(params):
        value = (uncertainty or {}).get(section, {}).get(name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            sd[name] = float(value)
    validated = tuple(getattr(validation, "runs", validation))
    share = family_significance / max(len(validated), 1)
    out = []
    for rv in validated:
        sens = replay_sensitivities(by_file[rv.file], params, substeps=SENSITIVITY_SUBSTEPS) if sensitivities else None
        out.append(residual_test(rv.replay, run=rv.file, kind=rv.kind, sensitivities=sens, parameter_sd=sd,
                                 significance=share))
    return tuple(out)
