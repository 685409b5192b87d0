"""Force-ripple stage (dissertation 2.3, eq. 16-17): simulate jogs on a known truth, fit, compare.

Each truth is simulated once (module-scoped fixtures): constant-speed jogs of r = x0 + v t
under a PID with a triple pole at -60 rad/s, one constant load per run as a disturbance,
LuGre friction, 16-bit DAC, 2e-5 mm encoder, seeded measurement and process noise, and
3.5 periods of steady travel after a 3 s settle.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mill_ident.campaign.model import ControllerSpec, Run
from mill_ident.errors import StageError
from mill_ident.identify import _spectrum as spec
from mill_ident.identify.ripple import fit_ripple, ripple_function_error
from mill_ident.identify.ripple_settings import RippleSettings
from mill_ident.model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop

K = 342.24  # mm/(s^2 V)
POLE = 60.0  # rad/s, triple closed-loop pole of the jog controller
THESIS_HARMONICS = ((1, 0.0, 0.10, 2.93), (2, 0.0105, 0.0067, 3.70), (6, 0.0049, 0.000685, 4.33))
#: friction of model.md's default axis; F_ss(4 mm/s) = 0.16 + 0.19 e^-4 + 0.005 * 4
FRICTION = FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066, sigma0=120.0, sigma1=0.6)
FRICTION_AT_4 = 0.16 + 0.19 * math.exp(-4.0) + 0.005 * 4.0

PERIOD_TOL = 5e-4  # relative (0.05 %)
FUNCTION_TOL = 0.05  # ripple_function_error


def _truth(period: float, harmonics) -> Params:
    return Params(motor=MotorParams(K=K, c_v=0.005, f_c=0.17),
                  ripple=RippleParams(period, tuple(Harmonic(*h) for h in harmonics)),
                  friction=FRICTION)


def _jogs(truth: Params, *, loads=(0.0, 0.5, 1.0, 1.5), sample_time=1e-3, speed=4.0, seed=0,
          process_noise=0.002, measurement_noise=1e-5, x0s=None, periods=3.5, settle_s=3.0,
          stop_s=0.0) -> list[Run]:
    """Constant-speed jogs, one per load (V), as a rig logs them; ``stop_s`` at rest at the end."""
    rng = np.random.default_rng(seed)
    kp, ki, kd = 3 * POLE ** 2 / K, POLE ** 3 / K, 3 * POLE / K
    travel_s = periods * truth.ripple.period / abs(speed) + settle_s
    n = int(round((travel_s + stop_s) / sample_time))
    t = np.arange(n) * sample_time
    runs = []
    for i, load in enumerate(loads):
        x0 = 0.0 if x0s is None else x0s[i]
        r = x0 + speed * np.minimum(t, travel_s)
        res = simulate_closed_loop(
            truth, sample_time=sample_time, reference=r, controller_type="pid", kp=kp, ki=ki, kd=kd,
            settings=LoopSettings(encoder_resolution=2e-5), x0=x0,
            measurement_noise=measurement_noise * rng.standard_normal(n),
            disturbance=load + process_noise * rng.standard_normal(n))
        runs.append(Run(file=f"ripple_{i}.csv", kind="ripple", t=t, u=res.u, x=res.x_meas, r=r,
                        speed=speed, load=f"{load:+.2f} V", controller=ControllerSpec("pid", kp, ki, kd),
                        label=f"load {load:+.2f} V"))
    return runs


def _by_order(ripple: RippleParams) -> dict[int, Harmonic]:
    return {h.order: h for h in ripple.harmonics}


def _phase_error(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# --- fixtures: one simulation per truth ----------------------------------------------------

@pytest.fixture(scope="module")
def thesis():
    truth = _truth(31.93, THESIS_HARMONICS)
    runs = _jogs(truth, seed=1)
    return truth, runs, fit_ripple(runs)


@pytest.fixture(scope="module")
def p24():
    """P 24 mm, orders {1, 3, 5}, negative jogs that end with a 1.5 s stop; g_3 = 0.02 u + 0.004
    changes sign across the loads."""
    truth = _truth(24.0, ((1, 0.002, 0.05, 1.0), (3, 0.02, 0.004, 2.0), (5, 0.003, 0.002, 5.5)))
    runs = _jogs(truth, loads=(-1.2, -0.4, 0.4, 1.2), speed=-4.0, seed=2, x0s=(40.0, 55.0, 70.0, 85.0),
                 stop_s=1.5)
    return truth, runs, fit_ripple(runs)


@pytest.fixture(scope="module")
def even_runs():
    """Orders {2, 4} only: no fundamental in the data."""
    truth = _truth(31.93, ((2, 0.008, 0.03, 0.5), (4, 0.004, 0.006, 4.0)))
    return truth, _jogs(truth, seed=3)


@pytest.fixture(scope="module", params=[0.5e-3, 2e-3], ids=["T0.5ms", "T2ms"])
def sampled(request):
    truth = _truth(31.93, THESIS_HARMONICS)
    runs = _jogs(truth, sample_time=request.param, seed=4)
    return truth, runs, fit_ripple(runs)


# --- the dissertation's axis ----------------------------------------------------------------

def test_thesis_orders_period_and_function(thesis):
    truth, _, res = thesis
    assert res.orders == (1, 2, 6)
    assert res.ripple.period == pytest.approx(31.93, rel=PERIOD_TOL)
    assert ripple_function_error(res.ripple, truth) < FUNCTION_TOL
    assert res.success


def test_thesis_parameters(thesis):
    _, _, res = thesis
    h = _by_order(res.ripple)
    assert abs(h[1].a) < 2e-3
    assert h[1].b == pytest.approx(0.10, rel=0.01)
    assert h[2].a == pytest.approx(0.0105, rel=0.05)
    assert h[2].b == pytest.approx(0.0067, rel=0.05)
    assert h[6].a == pytest.approx(0.0049, rel=0.05)
    assert h[6].b == pytest.approx(0.000685, rel=0.2)
    assert _phase_error(h[1].phase, 2.93) < 0.01
    assert _phase_error(h[2].phase, 3.70) < 0.01
    assert _phase_error(h[6].phase, 4.33) < 0.05


def test_result_shape_and_apply(thesis):
    """The plain-name params mirror the typed view; apply puts the model into a Params."""
    _, _, res = thesis
    assert res.stage == "ripple" and res.success and res.nit >= 2 and res.nfev >= res.nit
    assert res.params["period"] == res.ripple.period
    assert [h["order"] for h in res.params["harmonics"]] == list(res.orders)
    for h, hp in zip(res.params["harmonics"], res.ripple.harmonics):
        assert (h["a"], h["b"], h["phase"]) == (hp.a, hp.b, hp.phase)
    assert set(res.uncertainty) == {"period", "harmonics"}
    applied = res.apply(Params(campaign="c", motor=MotorParams(K=K, c_v=0.005, f_c=0.17)))
    assert applied.ripple is res.ripple and applied.motor.K == K and applied.campaign == "c"
    # the jogs fitted, by label, in Table 1's order (what the warnings compare with the runs given)
    assert res.runs_used == ("load +0.00 V", "load +0.50 V", "load +1.00 V", "load +1.50 V")
    assert res.runs_used == tuple(row.label for row in res.table) == tuple(r["label"] for r in res.diagnostics["runs"])


def test_unconverged_least_squares_is_not_a_success(thesis):
    """A fit that stops on its evaluation budget is reported, not passed off as converged."""
    _, runs, res = thesis
    starved = fit_ripple(runs, settings=RippleSettings(max_nfev=2))
    assert not starved.success
    assert starved.message.startswith("not converged: shared-phase fit:")
    assert "maximum number of function evaluations" in starved.message
    assert res.success and "not converged" not in res.message


def test_sign_convention(thesis, p24):
    for _, _, res in (thesis, p24):
        for h in res.ripple.harmonics:
            assert h.b >= 0.0
            assert 0.0 <= h.phase < 2 * math.pi


def test_uncertainty_covers_the_error(thesis):
    truth, _, res = thesis
    unc = res.uncertainty
    assert 0 < unc["period"] < 0.01
    assert abs(res.ripple.period - truth.ripple.period) < 5 * unc["period"]
    true = _by_order(truth.ripple)
    for h, std in zip(res.ripple.harmonics, unc["harmonics"]):
        assert std["order"] == h.order
        for key in ("a", "b", "phase"):
            assert math.isfinite(std[key]) and std[key] > 0
        assert abs(h.a - true[h.order].a) < 5 * std["a"]
        assert abs(h.b - true[h.order].b) < 5 * std["b"]
        assert _phase_error(h.phase, true[h.order].phase) < 5 * std["phase"]


def test_table_one(thesis):
    truth, runs, res = thesis
    assert len(res.table) == len(runs)
    true = _by_order(truth.ripple)
    for row, load in zip(res.table, (0.0, 0.5, 1.0, 1.5)):
        assert row.load == f"{load:+.2f} V"
        # the mean over whole periods is the load plus steady friction (and a tiny a_n b_n / 2)
        assert row.nominal_control_V == pytest.approx(load + FRICTION_AT_4, abs=3e-3)
        assert row.period_mm == pytest.approx(31.93, rel=2e-3)
        assert row.periods_covered >= 3.0
        assert row.speed_mm_s == pytest.approx(4.0, rel=1e-3)
        for n in (1, 2, 6):
            g_true = true[n].a * row.nominal_control_V + true[n].b
            assert row.signed_amplitude_V[n] == pytest.approx(g_true, abs=0.03 * abs(g_true) + 2e-4)
            assert row.amplitude_V[n] == pytest.approx(abs(g_true), abs=0.03 * abs(g_true) + 2e-4)
        assert _phase_error(row.phase_rad[1], 2.93) < 0.02
        assert 0 < row.residual_rms_V < 0.03
    assert [r["label"] for r in res.diagnostics["runs"]] == [row.label for row in res.table]


def test_artifacts(thesis):
    _, runs, res = thesis
    art = res.artifacts
    assert art["ripple/orders"].tolist() == [1.0, 2.0, 6.0]
    assert art["ripple/amplitude_V"].shape == (4, 3)
    assert art["ripple/nominal_u_V"].shape == (4,)
    f1 = 1.0 / res.ripple.period
    for i, run in enumerate(runs):
        x, u, model = art[f"ripple/{i}/x_mm"], art[f"ripple/{i}/u_V"], art[f"ripple/{i}/model_V"]
        assert x.shape == u.shape == model.shape
        step = np.diff(x)
        assert np.all(step > 0) and np.median(step) == pytest.approx(0.02, rel=0.05)
        # the model explains the ripple: what is left is a small part of u's variation
        assert np.std(u - model) < 0.1 * np.std(u)
        t, u_raw = art[f"ripple/{i}/t_s"], art[f"ripple/{i}/u_raw_V"]
        assert t.shape == u_raw.shape and t.size <= 5000
        assert t[0] == run.t[0] and t[-1] <= run.t[-1]
        freq, amp = art[f"ripple/{i}/spectrum_frequency_per_mm"], art[f"ripple/{i}/spectrum_amplitude_V"]
        assert freq.shape == amp.shape
        k = int(np.argmax(amp))
        assert freq[k] == pytest.approx(f1, rel=0.02)
        assert amp[k] == pytest.approx(0.10, rel=0.05)
    for key, value in art.items():
        assert isinstance(value, np.ndarray) and value.dtype == float, key


def test_diagnostics(thesis):
    _, _, res = thesis
    d = res.diagnostics
    assert "median" in d["criterion"] and "standard deviations" in d["criterion"]
    assert d["orders"] == [1, 2, 6]
    considered = {e["order"]: e for e in d["orders_considered"]}
    assert sorted(considered) == list(range(1, 13))
    for n in (1, 2, 6):
        assert considered[n]["kept"] and considered[n]["spectral_ratio"] > 6
        assert considered[n]["least_squares_sigma"] > 4
    rejected = {e["order"] for e in d["orders_rejected"]}
    assert rejected == set(range(1, 13)) - {1, 2, 6}
    assert set(d["residual_rms_V"]) == {row.label for row in res.table}
    assert not d["amplitude_slope_fixed_zero"]
    import json
    json.dumps(d)  # serialisable as it stands


# --- other axes -----------------------------------------------------------------------------

def test_p24_odd_orders_negative_direction(p24):
    truth, _, res = p24
    assert res.orders == (1, 3, 5)
    assert res.ripple.period == pytest.approx(24.0, rel=PERIOD_TOL)
    assert ripple_function_error(res.ripple, truth) < FUNCTION_TOL
    travel_end_s = 3.5 * 24.0 / 4.0 + 3.0
    for row in res.table:
        assert row.speed_mm_s == pytest.approx(-4.0, rel=1e-3)
        # the window skips the start transient and stops before the axis does
        assert 1.0 <= row.window_s[0] < 1.5
        assert travel_end_s - 0.5 < row.window_s[1] < travel_end_s


def test_p24_amplitude_changes_sign_across_loads(p24):
    _, _, res = p24
    k = list(res.orders).index(3)
    signed = res.artifacts["ripple/amplitude_V"][:, k]
    nominal = res.artifacts["ripple/nominal_u_V"]
    assert signed.min() < 0 < signed.max()
    g3 = _by_order(res.ripple)[3]
    assert g3.a == pytest.approx(0.02, rel=0.05)
    assert g3.b == pytest.approx(0.004, rel=0.2)
    # the per-run points lie on the fitted line (Fig. 17)
    np.testing.assert_allclose(signed, g3.a * nominal + g3.b, atol=5e-4)


def test_p24_product_term_rejected_by_least_squares(p24):
    """a_3 u carries the order-1 ripple of u, so u shows a peak at order 4 (3 + 1) that the
    commanded-u amplitude explains: the spectrum proposes it, the final fit drops it."""
    _, _, res = p24
    d = res.diagnostics
    assert 4 in d["orders_candidate"]
    nls = [e for e in d["orders_rejected"] if e["stage"] == "least squares"]
    assert [e["order"] for e in nls] == [4]
    assert nls[0]["significance_sigma"] < 4


def test_even_orders_with_period_prior(even_runs):
    truth, runs = even_runs
    res = fit_ripple(runs, settings=RippleSettings(period_range_mm=(25.0, 36.0)))
    assert res.orders == (2, 4)
    assert res.ripple.period == pytest.approx(31.93, rel=PERIOD_TOL)
    assert ripple_function_error(res.ripple, truth) < FUNCTION_TOL


def test_even_orders_without_prior_give_the_half_period(even_runs):
    """Without a prior the largest common spacing wins: the same function at P/2, orders {1, 2}."""
    truth, runs = even_runs
    res = fit_ripple(runs)
    assert res.orders == (1, 2)
    assert res.ripple.period == pytest.approx(31.93 / 2, rel=PERIOD_TOL)
    assert ripple_function_error(res.ripple, truth) < FUNCTION_TOL


def test_sample_times(sampled):
    truth, _, res = sampled
    assert res.orders == (1, 2, 6)
    assert res.ripple.period == pytest.approx(31.93, rel=PERIOD_TOL)
    assert ripple_function_error(res.ripple, truth) < FUNCTION_TOL
    h = _by_order(res.ripple)
    assert _phase_error(h[1].phase, 2.93) < 5 * res.uncertainty["harmonics"][0]["phase"]


def test_more_noise():
    truth = _truth(31.93, THESIS_HARMONICS)
    runs = _jogs(truth, seed=5, process_noise=0.02, measurement_noise=1e-4)
    res = fit_ripple(runs)
    assert res.orders == (1, 2, 6)
    assert res.ripple.period == pytest.approx(31.93, rel=PERIOD_TOL)
    assert ripple_function_error(res.ripple, truth) < FUNCTION_TOL
    assert max(res.diagnostics["noise_rms_V"].values()) > 2 * 0.004  # really noisier than the default


def test_single_run_has_no_amplitude_slope():
    truth = _truth(31.93, THESIS_HARMONICS)
    runs = _jogs(truth, loads=(0.8,), seed=6)
    res = fit_ripple(runs)
    assert res.orders == (1, 2, 6)
    assert res.diagnostics["amplitude_slope_fixed_zero"]
    u_nom = res.table[0].nominal_control_V
    true = _by_order(truth.ripple)
    for h in res.ripple.harmonics:
        assert h.a == 0.0
        assert h.b == pytest.approx(abs(true[h.order].a * u_nom + true[h.order].b), rel=0.05)


# --- refusals -------------------------------------------------------------------------------

def test_no_ripple_runs(thesis):
    _, runs, _ = thesis
    with pytest.raises(StageError, match="no 'ripple' runs"):
        fit_ripple([])
    with pytest.raises(StageError, match="no 'ripple' runs"):
        fit_ripple([replace(r, kind="static") for r in runs])


def test_too_short_for_three_periods(thesis):
    _, runs, _ = thesis
    n = int(0.7 * runs[0].t.size)  # about 2.3 periods of steady travel
    short = [replace(r, t=r.t[:n], u=r.u[:n], x=r.x[:n], r=r.r[:n]) for r in runs]
    with pytest.raises(StageError, match="fewer than 3 periods"):
        fit_ripple(short)


def test_nothing_significant():
    truth = _truth(31.93, ())
    runs = _jogs(truth, loads=(0.0, 1.0), seed=8, periods=3.5)
    with pytest.raises(StageError, match="no significant ripple"):
        fit_ripple(runs)


@pytest.mark.parametrize("changes", [dict(max_order=0), dict(resample_step_mm=-1.0),
                                     dict(period_range_mm=(30.0, 20.0)), dict(peak_ratio=float("nan")),
                                     dict(min_amplitude_V=-1.0), dict(max_nfev=0)])
def test_bad_settings(changes):
    (name,) = changes
    with pytest.raises(StageError, match=f"RippleSettings: {name} must"):
        RippleSettings(**changes)


# --- the metric and the spectral helpers ------------------------------------------------------

def test_ripple_function_error_metric():
    truth = _truth(31.93, THESIS_HARMONICS).ripple
    assert ripple_function_error(truth, truth) == 0.0
    flipped = RippleParams(truth.period, tuple(Harmonic(h.order, -h.a, -h.b, h.phase + math.pi)
                                               for h in truth.harmonics))
    assert ripple_function_error(flipped, truth) < 1e-12
    scaled = RippleParams(truth.period, tuple(Harmonic(h.order, 1.1 * h.a, 1.1 * h.b, h.phase)
                                              for h in truth.harmonics))
    assert ripple_function_error(scaled, truth) == pytest.approx(0.1, rel=1e-9)
    assert ripple_function_error(None, truth) == 1.0
    assert ripple_function_error(Params(ripple=truth), Params(ripple=truth)) == 0.0
    with pytest.raises(StageError):
        ripple_function_error(truth, RippleParams(31.93, ()))


def test_amplitude_spectrum_reads_amplitudes():
    step = 0.02
    x = np.arange(6000) * step  # 120 mm
    u = 0.3 + 0.05 * np.sin(2 * np.pi * x / 30.0 + 1.0) + 0.004 * np.sin(2 * np.pi * 5 * x / 30.0)
    freq, amp = spec.amplitude_spectrum(u, step, 1 << 16)
    peaks = spec.significant_peaks(freq, amp + 1e-6, resolution_per_mm=1 / 120.0, f_min_per_mm=1.5 / 120,
                                   f_max_per_mm=2.0, ratio=6.0, floor_V=1e-4, band_bins=25.0, source=0)
    found = sorted((p.frequency_per_mm, p.amplitude_V) for p in peaks)
    assert len(found) == 2
    assert found[0][0] == pytest.approx(1 / 30.0, rel=2e-3) and found[0][1] == pytest.approx(0.05, rel=0.02)
    assert found[1][0] == pytest.approx(5 / 30.0, rel=2e-3) and found[1][1] == pytest.approx(0.004, rel=0.05)


def test_fundamental_is_the_largest_common_spacing():
    f = 1 / 31.93
    tol = np.full(4, 0.6 / 110.0)
    kw = dict(f_low_per_mm=0.01, f_high_per_mm=5.0, max_order=12)
    # orders 2 and 4 only: the largest spacing is 2 f; a prior on the period gives f
    res = spec.fundamental_frequency(np.array([2 * f, 4 * f]), tol[:2], np.array([0.03, 0.006]), **kw)
    assert res.frequency_per_mm == pytest.approx(2 * f, rel=1e-9)
    res = spec.fundamental_frequency(np.array([2 * f, 4 * f]), tol[:2], np.array([0.03, 0.006]),
                                     f_low_per_mm=1 / 36, f_high_per_mm=1 / 25, max_order=12)
    assert res.frequency_per_mm == pytest.approx(f, rel=1e-9) and res.orders.tolist() == [2, 4]
    # a weak fundamental with orders 2 and 6 (slightly off, as measured peaks are)
    peaks = np.array([f * 1.002, 2 * f * 0.999, 6 * f * 1.0005])
    res = spec.fundamental_frequency(peaks, tol[:3], np.array([0.002, 0.03, 0.01]), **kw)
    assert res.orders.tolist() == [1, 2, 6] and res.explained == 3
    assert res.frequency_per_mm == pytest.approx(f, rel=2e-3)
    # an order above max_order stays unexplained rather than halving the fundamental's weight
    peaks = np.array([f, 2 * f, 6 * f, 14 * f])
    res = spec.fundamental_frequency(peaks, tol, np.array([0.1, 0.02, 0.008, 0.003]), **kw)
    assert res.frequency_per_mm == pytest.approx(f, rel=1e-9)
    assert res.orders.tolist() == [1, 2, 6, 0]
