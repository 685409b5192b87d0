"""Contours in R^3 (dissertation ch. 4): 3-D dog-bone, estimates, three-axis simulation, the r3 suite."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from mill_ident.cli import main
from mill_ident.contour import frames as fr
from mill_ident.contour import r3
from mill_ident.contour import r3_control as rc
from mill_ident.contour import r3_outputs
from mill_ident.contour import r3_simulate as rs
from mill_ident.contour.checks import r3_checks
from mill_ident.contour.feed import sample_reference
from mill_ident.contour.path import quintic_path
from mill_ident.contour.r3_cases import R3CaseSpec, r3_specs
from mill_ident.contour.r3_runs import run_r3_cases
from mill_ident.errors import ContourError
from mill_ident.schema.contour import read_contour, read_contour_signals


@pytest.fixture(scope="module")
def suite_results():
    return run_r3_cases(r3_specs(), seed=0, workers=2)


def _by(results, frame, controller, estimate):
    key = (frame, controller, estimate)
    return next(r for r in results if (r.spec.frame, r.spec.controller, r.spec.estimate) == key)


def test_dogbone_3d_knots():
    knots = r3.dogbone_3d_knots()
    assert knots.shape == (48, 3)
    assert np.max(np.abs(knots[:, 2])) == pytest.approx(r3.DOGBONE_3D_Z_AMPLITUDE_MM, abs=1e-3)
    path = r3.dogbone_3d()
    assert path.n_axes == 3 and path.closed
    assert path.length_mm == pytest.approx(149.62, abs=0.01)


def test_r3_path_from_csv(tmp_path):
    f = tmp_path / "helix.csv"
    th = np.linspace(0, 3 * np.pi, 20)
    f.write_text("x_mm,y_mm,z_mm\n" + "\n".join(f"{5 * np.cos(t):.4f},{5 * np.sin(t):.4f},{0.5 * t:.4f}" for t in th))
    path = r3.path_3d(str(f))
    assert path.n_axes == 3 and not path.closed
    planar = tmp_path / "flat.csv"
    planar.write_text("x_mm,y_mm\n0,0\n1,0\n1,1\n0,1\n")
    with pytest.raises(ContourError, match="flat.csv: the R\\^3 suite needs x_mm,y_mm,z_mm"):
        r3.path_3d(str(planar))
    with pytest.raises(ContourError, match="unknown R\\^3 path"):
        r3.path_3d("guitar")


def test_substitute_estimate_beats_the_linear_one_on_a_circle():
    # a circle R = 2 mm in a tilted plane; Q lags D by 30 um along the path and sits 1 um inside
    th = 2 * np.pi * np.arange(64) / 64
    rot, _ = np.linalg.qr(np.array([[1.0, 0.3, 0.2], [0.0, 1.0, 0.4], [0.2, -0.1, 1.0]]))
    path = quintic_path(np.c_[2 * np.cos(th), 2 * np.sin(th), np.zeros(64)] @ rot.T, closed=True)
    ref = sample_reference(path, 20.0, 5e-4)
    mf = fr.moving_frames(path, ref.path_param, "optimized")
    k = np.arange(600, 1000)
    lag_mm, inside_mm = 0.03, 1e-3
    behind = path.arc_to_param(ref.arc_mm[k] - lag_mm)
    centre = np.zeros(3)
    p = path.position(behind)
    q = p + inside_mm * (centre - p) / np.linalg.norm(centre - p, axis=1, keepdims=True)
    actual = ref.position_mm.copy()
    actual[k] = q
    lin = r3.normal_size(r3.linear_estimate(mf.frames, ref.position_mm, actual))[k]
    sub = r3.normal_size(r3.substitute_estimate(mf.frames, ref, actual))[k]
    # |QN| ~ 1 um + kappa lag^2 / 2 = 1.225 um; |PQ| ~ the exact 1 um
    assert np.median(lin) == pytest.approx(1e-3 + 0.5 * lag_mm ** 2 / 2, rel=0.02)
    assert np.max(np.abs(sub - inside_mm)) < 2e-5
    assert np.max(np.abs(lin - inside_mm)) > 10 * np.max(np.abs(sub - inside_mm))


def test_kernel_estimates_match_their_numpy_twins():
    path = r3.dogbone_3d()
    ref = sample_reference(path, 20.0, 5e-4)
    mf = fr.moving_frames(path, ref.path_param, "optimized")
    axes = rs.twin_axes_r3()
    for estimate in rc.ESTIMATES:
        run = rs.simulate_r3(axes, ref, mf, control=rc.R3ControlSettings("task-frame", estimate),
                             rng=np.random.default_rng(0))
        if estimate == "linear":
            twin = r3.linear_estimate(mf.frames, ref.position_mm, run.x_meas_mm)
        else:
            twin = r3.substitute_estimate(mf.frames, ref, run.x_meas_mm)
        np.testing.assert_allclose(run.estimate_mm, twin, atol=1e-12)
        assert np.max(np.abs(run.estimate_mm[:, 1:])) > 1e-4  # the run does have an error to estimate


def test_z_axis_preset_and_rig():
    z = rs.twin_z_axis()
    assert z.motor.K == 500.0
    x, _, _ = rs.twin_axes_r3()
    assert z.friction.a0 == pytest.approx(0.35 * x.friction.a0)
    rig = rs.R3Rig()
    assert rig.encoder_resolution_mm == (2e-5, 2e-5, 9e-5) and rig.u_saturation_V == 10.0


def test_sliding_gain_above_the_disturbance_derivative_bound():
    ref = sample_reference(r3.dogbone_3d(), 20.0, 5e-4)
    gains = rc.ISMCGains()
    for i, axis in enumerate(rs.twin_axes_r3()):
        bound = rc.disturbance_derivative_bound(axis, ref.position_mm[:, i], ref.velocity_mm_s[:, i],
                                                ref.acceleration_mm_s2[:, i])
        assert 10.0 < bound < gains.G_S[i]  # eq. 126


def test_table7_defaults():
    g = rc.TaskFrameGains()
    assert (g.k_pt, g.k_dt, g.k_pn, g.k_dn, g.k_pb, g.k_db) == (10000, 100, 150000, 500, 150000, 500)


def test_optimized_frame_cost_and_saturation(suite_results):
    tri = _by(suite_results, "trihedron", "task-frame", "linear")
    opt = _by(suite_results, "optimized", "task-frame", "linear")
    assert tri.frame_cost_max >= 1.0
    assert opt.frame_cost_max <= 1e-3
    assert opt.run.saturated_samples == 0
    assert tri.run.saturated_samples > 0
    # ch. 4.6.2: the trihedron's saturations hit all three axes, where the frame flips
    sat = tri.run.saturated
    assert np.all(np.max(np.abs(tri.run.u_V[sat]), axis=0) >= 10.0)
    flips = np.flatnonzero(tri.frames.cost > 1.0)
    for k in np.flatnonzero(sat):
        assert np.min(np.abs(flips - k)) <= 3
    # no spikes with the optimised frame: every axis within +-3.5 V
    assert np.max(np.abs(opt.run.u_V)) < 3.5
    for r in suite_results:
        if r.spec.frame == "optimized":
            assert r.run.saturated_samples == 0


def test_full_controller_cuts_the_max_contour_error_threefold(suite_results):
    plain = _by(suite_results, "optimized", "task-frame", "linear")
    full = _by(suite_results, "optimized", "task-frame+ismc", "substitute")
    assert plain.metrics.max_um / full.metrics.max_um >= 3.0
    assert full.metrics.max_um < 1.0  # ch. 4.6.3: below 1 um
    assert 0.5 < plain.metrics.max_um < 5.0
    checks = r3_checks(suite_results)
    assert len(checks) == 4 and all(c.passed for c in checks)


def test_bad_simulation_inputs():
    path = r3.dogbone_3d()
    ref = sample_reference(path, 20.0, 5e-4)
    mf = fr.moving_frames(path, ref.path_param, "optimized")
    axes = rs.twin_axes_r3()
    with pytest.raises(ContourError, match="three axes"):
        rs.simulate_r3(axes[:2], ref, mf)
    with pytest.raises(ContourError, match="frames: expected"):
        rs.simulate_r3(axes, ref, mf.frames[:-1])
    with pytest.raises(ContourError, match="R\\^3 rig runs every"):
        rs.simulate_r3(axes, sample_reference(path, 20.0, 1e-3), mf)
    with pytest.raises(ContourError, match="needs .* V on the"):
        fast = sample_reference(path, 400.0, 5e-4, max_acceleration_mm_s2=1e5, max_jerk_mm_s3=1e8)
        rs.simulate_r3(axes, fast, fr.moving_frames(path, fast.path_param, "optimized"))
    with pytest.raises(ContourError, match="unknown R\\^3 controller"):
        rc.R3ControlSettings("pid")
    with pytest.raises(ContourError, match="unknown contour-error estimate"):
        rc.R3ControlSettings("task-frame", "circular")
    with pytest.raises(ContourError, match="k_pn"):
        rc.TaskFrameGains(k_pn=-1.0)
    with pytest.raises(ContourError, match="unknown frame"):
        run_r3_cases([R3CaseSpec("frenet", "task-frame", "linear")])


def test_outputs_round_trip(suite_results, tmp_path):
    results = [r for r in suite_results if r.spec.estimate == "linear" and r.spec.controller == "task-frame"]
    axes = dict(zip(rs.AXES_R3, (("twin", p) for p in rs.twin_axes_r3())))
    doc = r3_outputs.r3_document(results, axes=axes, rig=rs.R3Rig(), gains=rc.TaskFrameGains(), ismc=rc.ISMCGains(),
                               seed=0, input_hashes={}, runtime={"wall_time_s": 1.0, "workers": 1})
    r3_outputs.write_r3_outputs(tmp_path, results, doc, figures=False)
    back = read_contour(tmp_path)
    assert [c.frame for c in back.cases] == ["trihedron", "optimized"]
    tri = back.cases[0]
    assert tri.controller == "task-frame" and tri.estimate == "linear"
    assert tri.frame_cost_max == pytest.approx(results[0].frame_cost_max)
    assert tri.saturated_samples == results[0].run.saturated_samples
    assert set(tri.u_max_V) == {"X", "Y", "Z"}
    raw = json.loads((tmp_path / "contour.json").read_text())
    assert raw["provenance"]["suite"] == "r3" and set(raw["axes"]) == {"X", "Y", "Z"}
    signals = read_contour_signals(tmp_path)
    s = signals[results[1].spec.id]
    np.testing.assert_allclose(s["frame_cost"], results[1].frames.cost)
    assert s["x_mm"].shape == (len(results[1].run.t_s), 3)


def test_same_seed_same_run():
    spec = r3_specs()[:1]
    a = run_r3_cases(spec, seed=3, workers=1)[0]
    b = run_r3_cases(spec, seed=3, workers=1)[0]
    c = run_r3_cases(spec, seed=4, workers=1)[0]
    assert np.array_equal(a.run.x_mm, b.run.x_mm)
    assert not np.array_equal(a.run.x_mm, c.run.x_mm)


@pytest.mark.parametrize("rows, match", [
    ("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,1,1\n", "fewer|at least 4"),
    ("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,0,0\n1,1,1\n0,1,2\n", "knots.csv: row 4: knot repeats"),
])
def test_cli_r3_bad_knots_nothing_written(tmp_path, rows, match):
    knots = tmp_path / "knots.csv"
    knots.write_text(rows)
    out = tmp_path / "out"
    missing = str(tmp_path / "missing.json")
    for args, message in ((["--path", str(knots)], match), (["--x", missing], "--x: .*not found")):
        result = CliRunner().invoke(main, ["contour", "--suite", "r3", *args, "--out", str(out)])
        assert result.exit_code == 2, result.output
        assert re.search(message, result.stderr), result.stderr
        assert not out.exists()


def test_cli_suite_r3(tmp_path):
    from click.testing import CliRunner

    from mill_ident.cli import main

    out = tmp_path / "r3"
    result = CliRunner().invoke(main, ["contour", "--suite", "r3", "--out", str(out), "--no-figures", "--jobs", "2"])
    assert result.exit_code == 0, result.output
    assert result.output.count("[ok]") == 4 and "[MISS]" not in result.output
    doc = read_contour(out)
    assert len(doc.cases) == 8 and doc.provenance["suite"] == "r3"
    full = doc.case("dogbone3d-20mm_s-optimized-task-frame+ismc-substitute")
    assert full.contour_error_um["max"] < 1.0 and full.saturated_samples == 0


def test_cli_suite_r3_bad_knots_exit_2(tmp_path):
    from click.testing import CliRunner

    from mill_ident.cli import main

    knots = tmp_path / "three.csv"
    knots.write_text("x_mm,y_mm,z_mm\n0,0,0\n1,0,0\n1,1,1\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["contour", "--suite", "r3", "--path", str(knots), "--out", str(out)])
    assert result.exit_code == 2
    assert result.output.strip().startswith("error:") and "at least 4" in result.output
    assert "Traceback" not in result.output
    assert not out.exists()
