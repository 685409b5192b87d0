"""Does the measured frequency response match the model's, and if not, what does the difference look like (issue 22)?

On the band where both coherences (r -> x, r -> u) are at least ``coherence_min`` (0.9), the
ratio H = G_measured / G_model (1, complex) is fitted by

    H(f) = g exp(-j 2 pi f tau) M(j 2 pi f),    M(s) = 1 - p s^2 / (s^2 + 2 zeta w s + w^2)

(g a gain error, tau a delay, M a structural mode: frequency w / 2 pi, damping zeta,
participation p; M = 1 without a mode), weighting each frequency by its measured variance
var(H) = var(G) / |G_model|^2 (`frf.MeasuredFrf`). A correct model has H = 1.

The statistics and their null distributions (the model correct, the measurement's errors
circular complex Gaussian and independent between frequencies: the DFT bins of whole periods,
or every second bin of Hann segments):

- **delay**: tau from the weighted least-squares fit of the phase, phase(H) = -2 pi f tau, with
  std(tau) from the weights. The statistic is how far |tau| lies beyond a tolerance
  (`DELAY_TOLERANCE_SAMPLES`, 0.2 samples) in standard errors, z = (|tau| - tol) / std(tau);
  when |tau| <= tol, P(z > `Z_CRITICAL`) <= ALPHA / 2 (tau normal). Fails when z > Z_CRITICAL.
- **gain**: ln g as the weighted mean of ln|H|; z = (|ln g| - ln(1 + tol)) / std(ln g) with the
  tolerance `GAIN_TOLERANCE` (1 %); the same threshold. The message gives g - 1 in percent and
  the K it implies (K_model g).

- **mode** (the shape left once gain and delay are fitted): the misfit
  J = sum_f |H - g e^(-j 2 pi f tau)|^2 / var(H). Each term is F(2, nu) under the null (nu =
  2 (n_d - 1), the variance's degrees of freedom), so J is approximated by c chi^2(m) with the
  mean and variance of the sum of n - 1 such terms (Satterthwaite; the two fitted parameters
  take one complex degree of freedom). Fails when J exceeds its 1 - `ALPHA` quantile; then
  M is fitted (scipy.optimize.least_squares, started from the best points of a grid over w and
  zeta, on which H is linear in p) and, when it brings J under its own threshold (n - 5/2
  terms), the finding names the mode; else it says the difference is none of the three. When a
  mode is found, gain and delay are read from the fit with the mode.

Each test has size `ALPHA` (1e-3); the three together at most 0.3 % (Bonferroni). Since the
measured variance is an upper bound at low frequency (`frf` module docstring), the sizes are
upper bounds too.

The tolerances are what a user would not act on, and what the model's own linearisation
leaves: the measurement resolves 0.0005 samples and 0.02 % of gain on the twin's frf run,
while the ripple (its command modulation a_n u sin th_n over a stretch that is not a whole
number of ripple periods) moves a correct model's gain by up to ~3e-4 (noise-free twin runs,
beyond the first-order average `frf_model.model_frf` takes out), i.e. one or two of its standard
errors, and a drive's current loop lags by about a tenth of a 1 ms sample.
"""

from __future__ import annotations

import math
from statistics import NormalDist
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from ..errors import StageError
from ..model.params import Params
from .adequacy import Finding, Quantity
from .frf import MeasuredFrf
from .frf_model import model_frf

#: Size of each test (false-alarm probability on a correct model).
ALPHA = 1e-3
#: Two-sided normal quantile of `ALPHA`: the delay and gain tests' threshold on z.
Z_CRITICAL = NormalDist().inv_cdf(1 - ALPHA / 2)  # 3.29 (the standard library's: no scipy.stats at import)
#: A delay (samples) and a relative gain error (1) smaller than these pass, however well resolved.
DELAY_TOLERANCE_SAMPLES = 0.2
GAIN_TOLERANCE = 0.01
#: Coherence (r -> x and r -> u) a frequency needs to be compared.
COHERENCE_MIN = 0.9
#: Fewest frequencies in the band for the comparison to run (the mode fit has 5 parameters).
MIN_LINES = 8
#: Lowest DFT bin of Hann segments that is compared (`_band_mask`).
HANN_FIRST_BIN = 3


@dataclass(frozen=True)
class ModeFit:
    """A structural mode M(s) = 1 - p s^2/(s^2 + 2 zeta w s + w^2) fitted to H, with standard errors."""

    frequency_hz: float  # Hz, w / 2 pi
    frequency_std_hz: float
    damping: float  # 1, zeta
    damping_std: float
    participation: float  # 1, p (> 0: resonance then anti-resonance)
    participation_std: float

    @property
    def antiresonance_hz(self) -> float:
        """Hz: w / sqrt(1 - p), the zero of M."""
        return self.frequency_hz / math.sqrt(1 - self.participation) if self.participation < 1 else math.nan


@dataclass(frozen=True, eq=False)
class FrfComparison:
    """The measured response against the model's on the compared band (module docstring).

    ``reason`` is None when the comparison ran, else why it could not (then the fit fields are nan).
    """

    run: str
    f_hz: np.ndarray  # Hz, the compared band's frequencies
    ratio: np.ndarray  # 1, complex H = G_measured / G_model
    ratio_std: np.ndarray  # 1, sqrt(var(H)): the complex standard error of H
    model_K: float  # mm/(s^2 V), the model's K (nan when the model was given as a response)
    sample_time_s: float  # s
    noise_dof: int  # nu, degrees of freedom of var(H)
    gain: float  # 1, g
    gain_std: float  # 1, std of g
    delay_s: float  # s, tau
    delay_std_s: float  # s
    misfit: float  # 1, J without a mode
    misfit_threshold: float  # 1, its 1 - ALPHA quantile
    mode: ModeFit | None  # the mode that explains the misfit, None when none is needed or none fits
    misfit_with_mode: float  # 1, J with the fitted mode (nan when no mode was fitted)
    misfit_with_mode_threshold: float  # 1
    reason: str | None = None

    @property
    def delay_samples(self) -> float:
        """tau in samples."""
        return self.delay_s / self.sample_time_s

    @property
    def worst_hz(self) -> float:
        """Hz: where |H - 1| is largest against its standard error."""
        if not self.f_hz.size:
            return math.nan
        return float(self.f_hz[np.argmax(np.abs(self.ratio - 1) / self.ratio_std)])

    def findings(self) -> tuple[Finding, ...]:
        """The delay, gain and mode findings (`module docstring`); one finding ``frf`` not run when ``reason``."""
        if self.reason is not None:
            return (Finding("frf", self.run, math.nan, math.nan, None, f"no frequency response: {self.reason}"),)
        return (self._delay_finding(), self._gain_finding(), self._mode_finding())

    def _band(self) -> str:
        return f"{self.f_hz[0]:.3g}-{self.f_hz[-1]:.3g} Hz"

    def _delay_finding(self) -> Finding:
        samples, ms, std = self.delay_samples, 1e3 * self.delay_s, self.delay_std_s / self.sample_time_s
        z = (abs(samples) - DELAY_TOLERANCE_SAMPLES) / std
        q = (Quantity("delay", samples, "samples"), Quantity("delay_time", ms, "ms"),
             Quantity("delay_std", std, "samples"), Quantity("delay_tolerance", DELAY_TOLERANCE_SAMPLES, "samples"))
        if z <= Z_CRITICAL:
            message = f"no delay beyond the model's: {samples:+.3f} ± {std:.3f} samples over {self._band()} " \
                      f"(tolerance {DELAY_TOLERANCE_SAMPLES:g})"
        elif samples > 0:
            message = f"the drive applies the command {samples:.1f} sample{'s' if abs(samples) >= 1.05 else ''} " \
                      f"({ms:.1f} ms) late"
        else:
            message = f"the response leads the model's by {-samples:.1f} samples ({-ms:.1f} ms): the model has a " \
                      f"delay the rig does not"
        return Finding("frf.delay", self.run, z, Z_CRITICAL, z <= Z_CRITICAL, message, q)

    def _gain_finding(self) -> Finding:
        z = (abs(math.log(self.gain)) - math.log1p(GAIN_TOLERANCE)) / (self.gain_std / self.gain)
        percent = 100 * (self.gain - 1)
        q = [Quantity("gain_error", percent, "%"), Quantity("gain_error_std", 100 * self.gain_std, "%"),
             Quantity("gain_tolerance", 100 * GAIN_TOLERANCE, "%")]
        if math.isfinite(self.model_K):
            q.append(Quantity("K_implied", self.model_K * self.gain, "mm/(s^2 V)"))
        if z <= Z_CRITICAL:
            message = f"the gain matches the model's: {percent:+.2f} ± {100 * self.gain_std:.2f} % over " \
                      f"{self._band()} (tolerance {100 * GAIN_TOLERANCE:g} %)"
        else:
            side = "above" if percent > 0 else "below"
            implied = (f": the data imply K = {self.model_K * self.gain:.4g} mm/(s^2 V) against the model's "
                       f"{self.model_K:.4g}" if math.isfinite(self.model_K) else "")
            message = f"the gain is {abs(percent):.1f} % {side} the model's{implied}"
        return Finding("frf.gain", self.run, z, Z_CRITICAL, z <= Z_CRITICAL, message, tuple(q))

    def _mode_finding(self) -> Finding:
        passed = self.misfit <= self.misfit_threshold
        if passed:
            return Finding("frf.mode", self.run, self.misfit, self.misfit_threshold, True,
                           f"no resonance: once gain and delay are fitted, the response matches the model's shape "
                           f"over {self._band()}")
        m = self.mode
        if m is None:
            return Finding("frf.mode", self.run, self.misfit, self.misfit_threshold, False,
                           f"the response differs from the model's beyond its uncertainty (most at "
                           f"{self.worst_hz:.3g} Hz) in a way that neither a delay, a gain nor one mode explains")
        kind = "a resonance" if m.participation > 0 else "an anti-resonance"
        other = "an anti-resonance" if m.participation > 0 else "a resonance"
        message = (f"{kind} at {m.frequency_hz:.3g} Hz, zeta ~ {m.damping:.2g}, that the rigid model does not have "
                   f"(participation {100 * abs(m.participation):.2g} %, {other} at {m.antiresonance_hz:.3g} Hz)")
        q = (Quantity("mode_frequency", m.frequency_hz, "Hz"), Quantity("mode_damping", m.damping, "1"),
             Quantity("mode_participation", m.participation, "1"),
             Quantity("antiresonance_frequency", m.antiresonance_hz, "Hz"))
        return Finding("frf.mode", self.run, self.misfit, self.misfit_threshold, False, message, q)


def misfit_threshold(n_terms: float, noise_dof: int, alpha: float = ALPHA) -> float:
    """The 1 - alpha quantile of a sum of ``n_terms`` independent F(2, nu) terms (nu = ``noise_dof`` > 4):
    c chi^2(m) with the sum's mean n nu/(nu - 2) and variance n nu^3/((nu - 2)^2 (nu - 4)) (Satterthwaite)."""
    nu = float(noise_dof)
    if not nu > 4:
        raise StageError(f"the misfit's reference distribution needs more than 4 noise degrees of freedom, got {nu}")
    mean = n_terms * nu / (nu - 2)
    var = n_terms * nu ** 3 / ((nu - 2) ** 2 * (nu - 4))
    c, m = var / (2 * mean), 2 * mean ** 2 / var
    from scipy import stats  # on first use: scipy.stats costs every CLI start ~0.4 s

    return float(c * stats.chi2.isf(alpha, m))


def _not_run(measured: MeasuredFrf, reason: str, model_K: float) -> FrfComparison:
    empty = np.zeros(0)
    nan = math.nan
    return FrfComparison(measured.run, empty, empty.astype(complex), empty, model_K, measured.sample_time_s,
                         measured.noise_dof, nan, nan, nan, nan, nan, nan, None, nan, nan, reason)


def _band_mask(measured: MeasuredFrf, coherence_min: float) -> np.ndarray:
    """Excited frequencies where both coherences reach ``coherence_min``. Of Hann segments, every second
    bin (adjacent bins' noise is correlated -2/3, bins two apart 1/6) from the third on: the window's
    main lobe is +-2 bins wide, and the lowest bins hold the leakage of whatever is slower than a
    segment (the ripple at v/P, the jog's leftover trend)."""
    band = measured.excited & (measured.coherence_rx >= coherence_min) & (measured.coherence_ru >= coherence_min)
    if not measured.periodic:
        band &= np.arange(1, band.size + 1) >= HANN_FIRST_BIN  # f_hz[i] is bin i + 1
        keep = np.zeros(band.size, dtype=bool)
        keep[np.flatnonzero(band)[::2]] = True
        band &= keep
    return band


def compare_frf(measured: MeasuredFrf, model: Params | np.ndarray, *, coherence_min: float = COHERENCE_MIN,
                alpha: float = ALPHA, response_mm_per_V: np.ndarray | None = None) -> FrfComparison:
    """The measured response against the model's (module docstring).

    model: the identified parameters (its `frf_model.model_frf` at the measured jog's speed, with
    the ripple averaged over the positions it crossed), or its response (mm/V, complex) on
    ``measured.f_hz``. response_mm_per_V: with parameters, their response when the caller has
    already computed it (then the findings still name the K the data imply). coherence_min: 1,
    the band's floor.
    """
    if not 0 < coherence_min < 1:
        raise StageError(f"coherence_min must lie in (0, 1), got {coherence_min!r}")
    model_K = float(model.motor.K) if isinstance(model, Params) and model.motor is not None else math.nan
    if measured.reason is not None:
        return _not_run(measured, measured.reason, model_K)
    if isinstance(model, Params) and response_mm_per_V is not None:
        g_model = np.asarray(response_mm_per_V, dtype=complex)
        if g_model.shape != measured.f_hz.shape:
            raise StageError(f"the model's response has shape {g_model.shape}, the measured {measured.f_hz.shape}")
    elif isinstance(model, Params):
        g_model = model_frf(model, measured.f_hz, measured.sample_time_s, measured.speed_mm_s,
                            positions_mm=measured.crossed_positions_mm())
    else:
        g_model = np.asarray(model, dtype=complex)
        if g_model.shape != measured.f_hz.shape:
            raise StageError(f"the model's response has shape {g_model.shape}, the measured {measured.f_hz.shape}")
    band = _band_mask(measured, coherence_min)
    if np.count_nonzero(band) < MIN_LINES:
        return _not_run(measured, f"only {np.count_nonzero(band)} excited frequencies have a coherence of "
                                  f"{coherence_min:g} or more, at least {MIN_LINES} needed", model_K)
    f = measured.f_hz[band]
    ratio = measured.response_mm_per_V[band] / g_model[band]
    ratio_std = np.sqrt(measured.variance_mm2_per_V2[band]) / np.abs(g_model[band])
    return _fit(measured, f, ratio, ratio_std, model_K, alpha)


def _gain_delay(f: np.ndarray, ratio: np.ndarray, ratio_std: np.ndarray) -> tuple[float, float, float, float]:
    """(g, std g, tau s, std tau s) by weighted least squares on ln|H| and the unwrapped phase of H."""
    weight = 2 / ratio_std ** 2 * np.abs(ratio) ** 2  # 1 / var of ln|H| and of phase(H)
    log_gain = float(np.sum(weight * np.log(np.abs(ratio))) / np.sum(weight))
    log_gain_std = float(1 / np.sqrt(np.sum(weight)))
    omega = 2 * np.pi * f
    phase = np.unwrap(np.angle(ratio))
    tau = float(-np.sum(weight * omega * phase) / np.sum(weight * omega ** 2))
    tau_std = float(1 / np.sqrt(np.sum(weight * omega ** 2)))
    gain = math.exp(log_gain)
    return gain, gain * log_gain_std, tau, tau_std


def _fit(measured: MeasuredFrf, f, ratio, ratio_std, model_K: float, alpha: float) -> FrfComparison:
    """Gain and delay, the misfit test, and the mode fit when the misfit asks for one."""
    nu = measured.noise_dof
    gain, gain_std, tau, tau_std = _gain_delay(f, ratio, ratio_std)
    misfit = float(np.sum(np.abs(ratio - gain * np.exp(-2j * np.pi * f * tau)) ** 2 / ratio_std ** 2))
    threshold = misfit_threshold(f.size - 1, nu, alpha)
    mode, misfit_mode, threshold_mode = None, math.nan, math.nan
    if misfit > threshold:
        fitted = fit_mode(f, ratio, ratio_std, gain, tau)
        threshold_mode = misfit_threshold(f.size - 2.5, nu, alpha)
        if fitted is not None:
            mode_fit, misfit_mode, (gain_m, gain_m_std, tau_m, tau_m_std) = fitted
            if misfit_mode <= threshold_mode:
                mode, gain, gain_std, tau, tau_std = mode_fit, gain_m, gain_m_std, tau_m, tau_m_std
    return FrfComparison(measured.run, f, ratio, ratio_std, model_K, measured.sample_time_s, nu, gain, gain_std,
                         tau, tau_std, misfit, threshold, mode, misfit_mode, threshold_mode)


def mode_ratio(f_hz: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """H(f) = g e^(-j 2 pi f tau) M(j 2 pi f) for theta = (ln g, tau s, p, ln zeta, ln w rad/s)."""
    log_gain, tau, p, log_zeta, log_w = theta
    s = 2j * np.pi * f_hz
    w, zeta = np.exp(log_w), np.exp(log_zeta)
    return np.exp(log_gain - s * tau) * (1 - p * s ** 2 / (s ** 2 + 2 * zeta * w * s + w ** 2))


def _mode_starts(f: np.ndarray, ratio: np.ndarray, ratio_std: np.ndarray, h0: np.ndarray) -> np.ndarray:
    """Starting points (p, zeta, w rad/s) for the mode fit: on a grid of w (80 log-spaced over the band)
    and zeta (0.005-0.2), H = h0 (1 - p m(s)) with m = s^2/(s^2 + 2 zeta w s + w^2) is linear in p; its
    weighted least-squares p and misfit in closed form; the two best grid points."""
    s = 2j * np.pi * f
    w = 2 * np.pi * np.geomspace(f[0], f[-1], 80)[:, None, None]
    zeta = np.array([0.005, 0.01, 0.02, 0.05, 0.1, 0.2])[None, :, None]
    a = h0 * s ** 2 / (s ** 2 + 2 * zeta * w * s + w ** 2) / ratio_std  # d(residual)/dp, per unit std
    b = (ratio - h0) / ratio_std
    p = -np.sum(np.real(np.conj(a) * b), axis=-1) / np.sum(np.abs(a) ** 2, axis=-1)
    misfit = np.sum(np.abs(b + p[..., None] * a) ** 2, axis=-1)
    best = np.argsort(misfit, axis=None)[:2]
    iw, iz = np.unravel_index(best, misfit.shape)
    return np.column_stack([np.clip(p[iw, iz], -0.85, 0.85), zeta[0, iz, 0], w[iw, 0, 0]])


def fit_mode(f: np.ndarray, ratio: np.ndarray, ratio_std: np.ndarray, gain: float, tau: float):
    """H = g e^(-j 2 pi f tau) M(j 2 pi f) fitted by least squares from the `_mode_starts` (g and tau
    from the fit without a mode): (ModeFit, its misfit J, (g, std g, tau, std tau)), or None if no
    fit converged."""
    bounds = ([-1.0, -0.1, -0.9, math.log(1e-3), math.log(2 * np.pi * f[0] / 2)],
              [1.0, 0.1, 0.9, 0.0, math.log(2 * np.pi * f[-1] * 2)])

    def residual(theta):
        e = (ratio - mode_ratio(f, theta)) / ratio_std
        return np.concatenate([e.real, e.imag])

    best = None
    for p0, zeta0, w0 in _mode_starts(f, ratio, ratio_std, gain * np.exp(-2j * np.pi * f * tau)):
        x0 = np.clip([math.log(gain), tau, p0, math.log(zeta0), math.log(w0)], bounds[0], bounds[1])
        sol = optimize.least_squares(residual, x0, bounds=bounds, x_scale=[0.01, 1e-4, 0.01, 0.5, 0.05])
        if sol.success and (best is None or sol.cost < best.cost):
            best = sol
    if best is None:
        return None
    return _mode_result(best)


def _mode_result(sol):
    """ModeFit and gain/delay with standard errors from the Jacobian (residuals in units of their std)."""
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac)
    except np.linalg.LinAlgError:
        return None
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    log_gain, tau, p, log_zeta, log_w = sol.x
    w, zeta = math.exp(log_w), math.exp(log_zeta)
    mode = ModeFit(w / (2 * math.pi), float(w * std[4] / (2 * math.pi)), zeta, float(zeta * std[3]), float(p),
                   float(std[2]))
    gain = math.exp(log_gain)
    misfit = float(2 * sol.cost)
    return mode, misfit, (gain, gain * float(std[0]), float(tau), float(std[1]))
