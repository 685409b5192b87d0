"""Two-axis contour simulation: kernel vs its naive twin, PID poles, DSMCC stability and chatter, the suite targets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from contour_naive import naive_contour_loop
from mill_ident.contour import axes, shapes
from mill_ident.contour.dsmcc import DSMCCSettings, iqsm_eigenvalues, tangent_angles
from mill_ident.contour.metrics import contour_metrics, exact_contour_error_mm
from mill_ident.contour.pid import DISSERTATION_PID, pid_poles
from mill_ident.contour.simulate import ContourSettings, RigSettings, simulate_contour
from mill_ident.contour.cases import CaseSpec, suite_specs
from mill_ident.contour.checks import suite_checks
from mill_ident.contour.suite import run_cases
from mill_ident.errors import ContourError
from mill_ident.model.params import MotorParams, Params

X, Y = axes.twin_axis("X"), axes.twin_axis("Y")


@pytest.fixture(scope="module")
def circle():
    """The eq. 85 circle with its lead-in, 1 s, and its tangent angles."""
    ref = shapes.circle_reference(1e-3, lead_in=True, duration_s=1.0)
    return ref, tangent_angles(ref.tangent)


def _short(ref, n):
    from mill_ident.contour.feed import Reference

    return Reference(t_s=ref.t_s[:n], position_mm=ref.position_mm[:n], velocity_mm_s=ref.velocity_mm_s[:n],
                     acceleration_mm_s2=ref.acceleration_mm_s2[:n], path_param=ref.path_param[:n],
                     feed_mm_s=ref.feed_mm_s, sample_time_s=ref.sample_time_s, tangent=ref.tangent[:n], path=ref.path)


def _error_um(ref, run):
    return exact_contour_error_mm(ref.path, run.x_mm, ref.path_param) * 1e3


# --- the kernel against its naive twin -------------------------------------------------------------

@pytest.mark.parametrize("controller", ["pid", "dsmcc"])
@pytest.mark.parametrize("quantised", [False, True])
def test_kernel_matches_naive_twin(circle, controller, quantised):
    ref, ang = circle
    n = 260  # through the lead-in and onto the circle
    short = _short(ref, n)
    rig = RigSettings() if quantised else RigSettings(encoder_resolution_mm=0.0, dac_bits=0)
    settings = ContourSettings(rig=rig, dsmcc=DSMCCSettings(width=(0.05, 0.2)))  # exercise the switching too
    run = simulate_contour(X, Y, short, ang[:n], controller=controller, case="step", settings=settings,
                           rng=np.random.default_rng(3))
    x, xm, u = naive_contour_loop(X, Y, short, ang[:n], controller=controller, settings=settings,
                                  dist=run.disturbance_V)
    assert np.max(np.abs(run.x_mm - x)) < 1e-9
    assert np.max(np.abs(run.x_meas_mm - xm)) < 1e-9
    assert np.max(np.abs(run.u_V - u)) < 1e-6
    assert np.max(np.abs(u)) > 1.0  # the run does something


def test_payload_scales_the_plant_only(circle):
    ref, ang = circle
    n = 200
    short = _short(ref, n)
    settings = ContourSettings(rig=RigSettings(encoder_resolution_mm=0.0, dac_bits=0))
    run = simulate_contour(X, Y, short, ang[:n], controller="dsmcc", case="payload", settings=settings)
    m = axes.AXIS_MASS_KG["Y"]
    k_plant = [X.motor.K, Y.motor.K * m / (m + axes.PAYLOAD_KG)]
    x, _, u = naive_contour_loop(X, Y, short, ang[:n], controller="dsmcc", settings=settings,
                                 dist=np.zeros((n, 2)), k_plant=k_plant)
    assert np.max(np.abs(run.x_mm - x)) < 1e-9
    assert k_plant[1] == pytest.approx(341.7 * 0.8, rel=1e-12)


def test_step_disturbance_is_3V_on_x_between_t1_and_t2(circle):
    ref, ang = circle
    run = simulate_contour(X, Y, ref, ang, controller="pid", case="step")
    d = run.disturbance_V
    on = (ref.t_s >= 0.083) & (ref.t_s < 0.75)
    assert np.all(d[on, 0] == -3.0) and np.all(d[~on, 0] == 0.0) and np.all(d[:, 1] == 0.0)
    assert 3.0 == pytest.approx(1.05 / 0.35)


# --- PID -------------------------------------------------------------------------------------------

def test_pid_gains_give_the_stated_poles():
    px = pid_poles(DISSERTATION_PID["X"], axes.TWIN_K["X"])
    py = pid_poles(DISSERTATION_PID["Y"], axes.TWIN_K["Y"])
    assert px.natural_frequency_rad_s == pytest.approx(346, abs=2)
    assert py.natural_frequency_rad_s == pytest.approx(369, abs=2)
    assert px.damping == pytest.approx(0.72, abs=0.01)
    assert py.damping == pytest.approx(0.74, abs=0.01)
    # the third, integral pole is slow and real
    assert min(abs(p) for p in px.poles) < 1.0


# --- DSMCC -----------------------------------------------------------------------------------------

def test_iqsm_is_stable_eq76():
    ev = iqsm_eigenvalues(DSMCCSettings())
    assert np.all(np.abs(ev) < 1)
    assert sorted(ev.real) == pytest.approx([0.6, 0.8])
    with pytest.raises(ContourError, match="c1p"):
        DSMCCSettings(c1p=(0.8, 1.2))
    with pytest.raises(ContourError, match="eq. 47"):
        DSMCCSettings().check_period(3e-3)  # 1 - 400 * 0.003 < 0


def test_reaching_law_holds_on_the_nominal_model():
    """On a pure double integrator (the DSMCC's model (52): no friction, ripple, noise or
    quantisation), a straight reference at 2 mm/s (R_a = 0, so eq. 55 is exact) started 5 um
    off the path: s obeys the reaching law exactly (eq. 78), s(k+1) = (1 - q T) s(k) - eta T
    sign(s(k)), i.e. x0.8 tangential and x0.6 normal per sample."""
    from mill_ident.contour.feed import Reference

    ideal = [Params(campaign=a.campaign, motor=MotorParams(K=a.motor.K, c_v=0.0, f_c=0.0)) for a in (X, Y)]
    n, T, alpha = 300, 1e-3, 0.6
    t = np.arange(n) * T
    direction = np.array([np.cos(alpha), np.sin(alpha)])
    normal = np.array([-np.sin(alpha), np.cos(alpha)])  # n = b x t (eq. 61)
    pos = 2.0 * t[:, None] * direction - 0.005 * normal * (t > 0)[:, None]
    ref = Reference(t_s=t, position_mm=pos, velocity_mm_s=np.tile(2.0 * direction, (n, 1)),
                    acceleration_mm_s2=np.zeros((n, 2)), path_param=2.0 * t, feed_mm_s=2.0, sample_time_s=T)
    settings = ContourSettings(rig=RigSettings(encoder_resolution_mm=0.0, dac_bits=0, process_noise_V=0.0))
    for eta in ((0.0, 0.0), (0.0, 3.0)):
        ds = DSMCCSettings(eta=eta, lowpass_hz=np.inf)
        run = simulate_contour(*ideal, ref, np.full(n, alpha), controller="dsmcc",
                               settings=replace(settings, dsmcc=ds))
        assert run.saturated_samples == 0
        s = run.s_mm_s
        predicted = (1 - np.array(ds.q) * T) * s[1:-1] - np.array(eta) * T * np.sign(s[1:-1])
        assert abs(s[1, 1]) > 1.0  # 5 um normal error: s_n ~ C1 e ~ 2 mm/s
        assert np.max(np.abs(s[2:] - predicted)) < 1e-6 * np.max(np.abs(s[1]))
        if eta == (0.0, 0.0):
            # the surface is reached geometrically, the contour error with it (eq. 76)
            e_n = (run.reference_mm - run.x_mm) @ normal
            assert abs(e_n[1]) > 4e-3 and abs(e_n[120]) < 1e-8


def _hf_rms_V(u, dt=1e-3, f0_hz=200.0):
    """RMS (V) of the part of u above f0 (per axis), by FFT."""
    u = u - u.mean(axis=0)
    spec = np.fft.rfft(u, axis=0)
    f = np.fft.rfftfreq(len(u), dt)
    return np.sqrt(2 * np.sum(np.abs(spec[f >= f0_hz]) ** 2, axis=0)) / len(u)


def test_lowpass_keeps_the_control_free_of_chatter(circle):
    ref, ang = circle
    win = ref.t_s >= 0

    def hf(ds):
        run = simulate_contour(X, Y, ref, ang, controller="dsmcc", settings=ContourSettings(dsmcc=ds),
                               rng=np.random.default_rng(0))
        return _hf_rms_V(run.u_V[win])

    default = hf(DSMCCSettings())
    # the defaults: < 0.25 V rms above 200 Hz on each axis (2.5 % of the drive's range)
    assert np.all(default < 0.25)
    # a switching gain large enough to chatter (width 1 mm/s: ~5 V on X) -- the low pass cuts it
    raw = hf(DSMCCSettings(width=(0.0, 1.0), lowpass_hz=np.inf))
    filtered = hf(DSMCCSettings(width=(0.0, 1.0)))
    assert np.all(raw > 2.0)
    assert np.all(filtered < raw / 2)


def test_tangent_angles_refuse_a_vanishing_tangent():
    with pytest.raises(ContourError, match="sample 1"):
        tangent_angles(np.array([[1.0, 0.0], [0.0, 0.0]]))


# --- metrics ---------------------------------------------------------------------------------------

def test_metrics_are_max_abs_mean_and_std():
    m = contour_metrics(np.array([1e-3, -3e-3, 2e-3]))
    assert (m.max_um, m.mean_um, m.std_um) == pytest.approx((3.0, 0.0, np.std([1, -3, 2])))


def test_exact_error_on_the_circle_is_the_radius_error(circle):
    ref, _ = circle
    pts = ref.position_mm * 1.0
    centre = np.array([0.0, -2.0])
    pts = centre + (pts - centre) * (1 + 0.001 / 2.0)  # 1 um outside
    e = exact_contour_error_mm(ref.path, pts, ref.path_param)
    assert np.allclose(np.abs(e), 1e-3, atol=1e-9)


# --- the done-when targets (seeded) ----------------------------------------------------------------

def test_circle_targets(circle):
    specs = [CaseSpec("circle", None, c, k) for c in ("nominal", "payload", "step") for k in ("pid", "dsmcc")]
    results = run_cases(specs, X, Y, seed=0, workers=2)
    checks = {c.name: c for c in suite_checks(results)}
    assert len(checks) == 4
    for c in checks.values():
        assert c.passed, c.text
    by = {(r.spec.case, r.spec.controller): r.metrics for r in results}
    # the PID's error is the radial growth of an ellipse ~ a / (K kp): 5-8 um, as fig. 38's 7.95
    assert 5.0 < by["nominal", "pid"].max_um < 8.0
    assert by["payload", "pid"].max_um > 1.1 * by["nominal", "pid"].max_um


@pytest.mark.slow
def test_dissertation_suite_targets():
    results = run_cases(suite_specs("dissertation"), X, Y, seed=0, workers=2)
    checks = suite_checks(results)
    assert len(checks) == 8
    failed = [c.text for c in checks if not c.passed]
    assert not failed, failed
    assert all(r.run.saturated_samples == 0 for r in results)
