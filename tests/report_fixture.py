"""A result folder for the report tests: params.json, validate.json, fit.h5, validate.h5.

`make_result_folder(path)` writes synthetic but plausible outputs of ``mill-ident fit`` and
``mill-ident validate`` for the dissertation's X axis (model.md), following the artifact
layout of the stage modules (identify/ripple.py, rigid.py, static.py, dynamic.py) and of
validate/outputs.py. Once the real pipeline lands this one function can instead run
``fit`` and ``validate`` on a twin campaign; the tests only use the folder it returns.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np

from mill_ident.model.params import FrictionParams, Harmonic, RippleParams

SAMPLE_TIME_S = 1e-3
PERIOD_MM = 31.93
ORDERS = (1, 2, 6)
HARMONICS = (Harmonic(1, 0.0, 0.10, 2.93), Harmonic(2, 0.0105, 0.0067, 3.70), Harmonic(6, 0.0049, 0.000685, 4.33))
FRICTION = FrictionParams(a0=0.16, a1=0.19, v0=2.0, a2=0.005, a3=0.0066, sigma0=120.0, sigma1=0.6,
                          a3_dyn=0.0066, vb=0.05)
K_MM_S2_V, C_V, F_C = 342.24, 0.005, 0.1666
RIPPLE_LOADS_V = (-1.2, -0.6, 0.0, 0.6, 1.2)
STATIC_SPEEDS = (-25.0, -20.0, -16.0, -12.0, -8.0, -5.0, -3.0, -2.0, -1.0, -0.5,
                 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 16.0, 20.0, 25.0)


def _spectrum(values: np.ndarray, step_mm: float) -> tuple[np.ndarray, np.ndarray]:
    y = values - values.mean()
    w = np.hanning(y.size)
    n_fft = 8 * y.size
    amp = 2.0 * np.abs(np.fft.rfft(y * w, n_fft)) / w.sum()
    f = np.fft.rfftfreq(n_fft, step_mm)
    keep = f <= 0.5
    return f[keep], amp[keep]


def _pso_history(rng: np.random.Generator, start: float, final: float, n: int) -> np.ndarray:
    it = np.arange(n)
    steps = np.exp(-it / (n / 12)) * (1 + 0.3 * rng.random(n))
    h = final + (start - final) * steps / steps[0]
    return np.minimum.accumulate(h)


def _fit_artifacts(rng: np.random.Generator) -> dict[str, np.ndarray]:
    art: dict[str, np.ndarray] = {}
    ripple = RippleParams(PERIOD_MM, HARMONICS)
    fitted = RippleParams(PERIOD_MM * 1.0004, tuple(Harmonic(h.order, h.a * 1.02, h.b * 0.99, h.phase + 0.01)
                                                    for h in HARMONICS))
    step_mm = 0.02
    nominal, amplitudes = [], []
    for i, load in enumerate(RIPPLE_LOADS_V):
        u_nom = load + float(FRICTION.steady_state(np.array(4.0)))
        x = 20.0 + np.arange(0.0, 3.5 * PERIOD_MM, step_mm)
        u = u_nom + ripple.force(x, u_nom) + rng.normal(0, 0.002, x.size)
        t = np.arange(0.0, (x[-1] - x[0]) / 4.0, SAMPLE_TIME_S)
        x_raw = x[0] + 4.0 * t
        art[f"ripple/{i}/x_mm"] = x
        art[f"ripple/{i}/u_V"] = u
        art[f"ripple/{i}/model_V"] = u_nom + fitted.force(x, u_nom)
        art[f"ripple/{i}/t_s"] = t
        art[f"ripple/{i}/u_raw_V"] = u_nom + ripple.force(x_raw, u_nom) + rng.normal(0, 0.004, t.size)
        f, a = _spectrum(u, step_mm)
        art[f"ripple/{i}/spectrum_frequency_per_mm"] = f
        art[f"ripple/{i}/spectrum_amplitude_V"] = a
        nominal.append(u_nom)
        amplitudes.append([(h.a * u_nom + h.b) + rng.normal(0, 2e-4) for h in HARMONICS])
    art["ripple/nominal_u_V"] = np.array(nominal)
    art["ripple/amplitude_V"] = np.array(amplitudes)  # signed, at the model's phase (ripple.py)
    art["ripple/amplitude_std_V"] = np.full((len(RIPPLE_LOADS_V), len(ORDERS)), 2e-4)
    art["ripple/orders"] = np.array(ORDERS, dtype=float)

    # rigid: open loop, negative direction (2.4), v[k+1] = p_d v[k] + theta3 (u[k] + f_c)
    t = np.arange(0.0, 3.0, SAMPLE_TIME_S)
    u = -(0.7 + 0.3 * np.sin(2 * np.pi * 0.5 * t))

    def rigid_velocity(k: float, c_v: float, f_c: float) -> np.ndarray:
        p_d = math.exp(-SAMPLE_TIME_S * k * c_v)
        theta3 = (1 - p_d) / c_v
        v = np.zeros(t.size)
        for n in range(t.size - 1):
            v[n + 1] = p_d * v[n] + theta3 * (u[n] + f_c)
        return v

    v_true = rigid_velocity(K_MM_S2_V, C_V, F_C)
    v_measured = v_true + rng.normal(0, 0.15, t.size)
    v_sim = rigid_velocity(K_MM_S2_V * 1.004, C_V * 1.01, F_C * 0.99)
    art["rigid/t_s"] = t
    art["rigid/v_measured_mm_s"] = v_measured
    art["rigid/v_simulated_mm_s"] = v_sim
    art["rigid/v_error_mm_s"] = v_measured - v_sim
    t_reg = t[50:-50:10]
    a_meas = np.gradient(v_true, SAMPLE_TIME_S)[50:-50:10]
    art["rigid/t_regression_s"] = t_reg
    art["rigid/a_measured_mm_s2"] = a_meas + rng.normal(0, 2.0, t_reg.size)
    art["rigid/a_predicted_mm_s2"] = a_meas

    # static map (eq. 37)
    speeds = np.array(STATIC_SPEEDS)
    art["static/speed_mm_s"] = speeds + rng.normal(0, 0.01, speeds.size)
    art["static/friction_V"] = FRICTION.steady_state(speeds) + rng.normal(0, 0.002, speeds.size)
    curve_v = np.linspace(-25.0, 25.0, 401)
    art["static/curve_speed_mm_s"] = curve_v
    art["static/curve_friction_V"] = FRICTION.steady_state(curve_v)
    art["static/residual_V"] = art["static/friction_V"] - FRICTION.steady_state(art["static/speed_mm_s"])
    art["static/pso_history"] = _pso_history(rng, 0.8, 8e-5, 200)

    # dynamic: slow small sinusoid, stick-slip (2.5.3)
    t = np.arange(0.0, 20.0, SAMPLE_TIME_S)
    u = 0.97 * (FRICTION.a0 + FRICTION.a1) * np.sin(2 * np.pi * 2.0 * t)

    def stick_slip(gain: float, asym: float) -> np.ndarray:
        excess = np.abs(u) - 0.3
        v = gain * np.sign(u) * np.clip(excess, 0, None) * np.where(u < 0, 1 - asym, 1.0)
        return np.cumsum(v) * SAMPLE_TIME_S

    art["dynamic/t_s"] = t
    art["dynamic/u_V"] = u
    art["dynamic/x_measured_mm"] = stick_slip(20.0, 0.05) + rng.normal(0, 2e-5, t.size)
    art["dynamic/x_simulated_mm"] = stick_slip(19.6, 0.052)
    art["dynamic/pso_history"] = _pso_history(rng, 3e-2, 4e-6, 120)
    return art


def _validate_artifacts(rng: np.random.Generator) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, np.ndarray]] = {}
    # step under P control (2.6.1): undamped oscillation at sqrt(K kp)
    kp = 0.5
    t = np.arange(0.0, 10.0, SAMPLE_TIME_S)
    r = np.where(t >= 0.5, -4.0, 0.0)
    tau = np.clip(t - 0.5, 0, None)
    omega = math.sqrt(K_MM_S2_V * kp)
    ideal = np.where(t >= 0.5, -4.0 + 4.0 * np.cos(omega * tau), 0.0)
    measured = np.where(t >= 0.5, -4.0 + 4.0 * np.exp(-0.010 * tau) * np.cos(0.996 * omega * tau), 0.0)
    replayed = np.where(t >= 0.5, -4.0 + 4.0 * np.exp(-0.007 * tau) * np.cos(0.998 * omega * tau), 0.0)
    measured = measured + rng.normal(0, 2e-4, t.size)
    comp = FRICTION.steady_state(np.gradient(measured, SAMPLE_TIME_S))
    out["step.csv"] = {"t_s": t, "r_mm": r, "x_measured_mm": measured, "x_replayed_mm": replayed,
                       "x_ideal_mm": ideal, "u_measured_V": kp * (r - measured) + comp,
                       "u_replayed_V": kp * (r - replayed) + comp}
    # tracking (2.6.2): compensation off for 25 s, on for 25 s
    t = np.arange(0.0, 50.0, SAMPLE_TIME_S)
    r = 5.0 * np.sin(2 * np.pi * 0.4 * t)
    v = np.gradient(r, SAMPLE_TIME_S)
    on = t >= 25.0
    friction = FRICTION.steady_state(v)
    ripple = RippleParams(PERIOD_MM, HARMONICS).force(r, friction)
    e_off = 0.012 * np.tanh(friction / 0.05) * np.exp(-np.abs(v) / 8) + 0.004 * ripple / 0.1
    e_measured = np.where(on, 0.0, e_off) + rng.normal(0, 6e-4, t.size)
    e_replayed = np.where(on, 0.0, 0.95 * e_off) + rng.normal(0, 3e-4, t.size)
    inertia = np.gradient(v, SAMPLE_TIME_S) / K_MM_S2_V
    u_ff = np.where(on, friction + ripple, 0.0)
    u_meas = inertia + friction + ripple + rng.normal(0, 0.01, t.size)
    u_rep = inertia + 0.98 * (friction + ripple)
    out["tracking.h5"] = {"t_s": t, "r_mm": r, "x_measured_mm": r - e_measured, "x_replayed_mm": r - e_replayed,
                          "u_measured_V": u_meas, "u_replayed_V": u_rep,
                          "u_comp_measured_V": u_ff, "u_comp_replayed_V": u_ff}
    return out


def _summary_rows() -> list[dict]:
    rows = []

    def row(file, kind, duration_s, travel_mm, speed, u, warnings=()):
        return {"file": file, "kind": kind, "samples": int(round(duration_s / SAMPLE_TIME_S)) + 1,
                "sample_time_ms": SAMPLE_TIME_S * 1e3, "duration_s": duration_s, "travel_mm": travel_mm,
                "speed_min_mm_s": speed[0], "speed_max_mm_s": speed[1], "u_min_V": u[0], "u_max_V": u[1],
                "warnings": list(warnings)}

    for i, load in enumerate(RIPPLE_LOADS_V):
        rows.append(row(f"ripple_load{i}.h5", "ripple", 31.0, 112.0, (0.0, 4.02), (load - 0.1, load + 0.5)))
    rows.append(row("rigid.csv", "rigid", 3.0, 301.5, (-159.8, 0.0), (-1.0, -0.4)))
    for s in STATIC_SPEEDS:
        name = f"static_{'n' if s < 0 else 'p'}{abs(s):g}".replace(".", "_") + ".h5"
        rows.append(row(name, "static", 8.0, abs(s) * 7.5, (min(0, s * 1.02), max(0, s * 1.02)),
                        (-0.3 if s < 0 else 0.1, 0.3 if s > 0 else -0.1)))
    rows.append(row("dynamic.csv", "dynamic", 20.0, 0.21, (-0.8, 0.8), (-0.34, 0.34),
                    ["travel 0.21 mm under 1 mm: is x in metres?"]))
    rows.append(row("step.csv", "step", 10.0, 8.0, (-52.4, 52.3), (-2.3, 2.2)))
    rows.append(row("tracking.h5", "tracking", 50.0, 200.0, (-12.6, 12.6), (-0.6, 0.6),
                    ["sample interval jitter up to 1.2 % of the median"]))
    return rows


def _params_json(name: str) -> dict:
    return {
        "schema": "mill-ident/params/1",
        "campaign": name,
        "motor": {"K": 343.6, "c_v": 0.00505, "f_c": 0.1650, "offset": 0.0},
        "ripple": {"period": 31.94, "harmonics": [
            {"order": h.order, "a": h.a * 1.02, "b": h.b * 0.99, "phase": h.phase + 0.01} for h in HARMONICS]},
        "friction": {"a0": 0.1612, "a1": 0.1887, "v0": 2.04, "a2": 0.00498, "a3": 0.0071,
                     "sigma0": 117.2, "sigma1": 0.62, "a3_dyn": 0.0068, "vb": 0.05},
        "uncertainty": {
            "motor": {"K": 1.9, "c_v": 4.1e-5, "f_c": 0.0021},
            "ripple": {"period": 0.012, "harmonics": [
                {"order": 1, "a": 0.0004, "b": 0.0006, "phase": 0.006},
                {"order": 2, "a": 0.0003, "b": 0.0004, "phase": 0.02},
                {"order": 6, "a": 0.0002, "b": 0.0002, "phase": 0.05}]},
            "friction": {"a0_V": 0.0011, "a1_V": 0.0023, "v0_mm_per_s": 0.06, "a2_V_s_per_mm": 6e-5, "a3_V": 0.0009},
        },
        "stages": {
            "ripple": {"status": "ok", "reason": "5 ripple runs"},
            "rigid": {"status": "ok", "reason": "1 rigid run (open loop)"},
            "static": {"status": "ok", "reason": "20 static runs"},
            "dynamic": {"status": "ok", "reason": "1 dynamic run"},
        },
        "provenance": {
            "tool": "mill-ident", "version": "0.1.0",
            "input_sha256": {r["file"]: f"{i:02d}" + "ab3f" * 15 + "9e" for i, r in enumerate(_summary_rows())},
            "campaign_toml_sha256": "5e" * 32,
            "seed": 7,
            "optimiser": {"static": {"method": "pso", "n_particles": 20, "max_iter": 200, "w": 0.72, "c1": 1.49,
                                     "c2": 1.49},
                          "dynamic": {"method": "pso", "n_particles": 20, "max_iter": 120, "w": 0.72, "c1": 1.49,
                                      "c2": 1.49}},
        },
        "diagnostics": {"ripple": {"residual_rms_V": 0.0021}, "rigid": {"relative_error_percent": 1.3}},
        "campaign_summary": _summary_rows(),
        "artifacts": "fit.h5",
    }


def _validate_json(name: str) -> dict:
    step = {"file": "step.csv", "kind": "step", "fit_percent": 93.1, "fit_signal": "x", "rmse_mm": 0.0871,
            "nrmse": 0.069, "max_error_mm": 0.241, "fit_x_percent": 93.1, "fit_e_percent": 92.4,
            "fit_u_percent": 88.0, "mode": "closed_loop", "compensation_source": "logged",
            "sample_time_s": SAMPLE_TIME_S, "n_samples": 10000,
            "step": {"kp_V_per_mm": 0.5, "motor_constant_mm_per_s2_V": 343.6, "step_time_s": 0.5,
                     "step_size_mm": -4.0,
                     "measured": {"frequency_hz": 2.073, "envelope_growth_per_cycle": -0.0048, "n_half_cycles": 38,
                                  "died_out": False},
                     "replayed": {"frequency_hz": 2.077, "envelope_growth_per_cycle": -0.0034, "n_half_cycles": 38,
                                  "died_out": False},
                     "frequency_error_replayed_vs_measured_percent": 0.19,
                     "envelope_ok": True, "frequency_ok": True},
            "notes": []}
    tracking = {"file": "tracking.h5", "kind": "tracking", "fit_percent": 81.7, "fit_signal": "e",
                "rmse_mm": 0.00103, "nrmse": 0.183, "max_error_mm": 0.0041, "fit_x_percent": 99.99,
                "fit_e_percent": 81.7, "fit_u_percent": 97.2, "mode": "closed_loop",
                "compensation_source": "logged", "sample_time_s": SAMPLE_TIME_S, "n_samples": 50000,
                "tracking": {"switch_time_s": 25.0, "settle_s": 0.25,
                             "measured": {"rms_before_mm": 0.0062, "max_before_mm": 0.0171, "rms_after_mm": 0.0006,
                                          "max_after_mm": 0.0024, "reduction_rms": 10.3, "reduction_max": 7.1},
                             "replayed": {"rms_before_mm": 0.0059, "max_before_mm": 0.0163, "rms_after_mm": 0.0003,
                                          "max_after_mm": 0.0012, "reduction_rms": 19.6, "reduction_max": 13.5},
                             "reduction_ratio_replayed_vs_measured": 1.9},
                "notes": []}
    return {"schema": "mill-ident/validate/1", "campaign": name, "runs": [step, tracking],
            "skipped": [], "summary": {"n_runs": 2, "min_fit_percent": 81.7, "worst_run": "tracking.h5"},
            "artifacts": "validate.h5", "provenance": {"params_sha256": "7c" * 32}}


def _write_h5(path: Path, datasets: dict[str, np.ndarray]) -> None:
    with h5py.File(path, "w") as h5:
        for name, value in datasets.items():
            h5.create_dataset(name, data=np.asarray(value, dtype=float))


def make_result_folder(path: str | Path, *, seed: int = 3, name: str = "thesis-x (synthetic)") -> Path:
    """Write params.json, validate.json, fit.h5 and validate.h5 into ``path``; returns ``path``."""
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    _write_h5(folder / "fit.h5", _fit_artifacts(rng))
    with h5py.File(folder / "validate.h5", "w") as h5:
        for group, datasets in _validate_artifacts(rng).items():
            g = h5.create_group(group)
            for key, value in datasets.items():
                g.create_dataset(key, data=np.asarray(value, dtype=float))
    (folder / "params.json").write_text(json.dumps(_params_json(name), indent=2), encoding="utf-8")
    (folder / "validate.json").write_text(json.dumps(_validate_json(name), indent=2), encoding="utf-8")
    return folder
