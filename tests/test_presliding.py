"""The presliding run (model.md, "the presliding experiment"): what the twin logs, its physics,
and the campaign errors a bad one gets, through the CLI."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import csv_lines, entry_for, write_manifest
from mill_ident.twin import campaign_runs, preset
from mill_ident.twin.experiments import presliding_reference, presliding_run
from mill_ident.twin.rig import pid_gains

AMPLITUDES_MM = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05)


@pytest.fixture(scope="module")
def thesis():
    """The thesis-x preset's campaign (seed 3): truth, config, its presliding run and the rig."""
    truth, cfg = preset("thesis-x")
    manifest, runs, rig = campaign_runs(truth, seed=3, config=cfg)
    (presliding,) = [(e, c) for e, c in runs if e["kind"] == "presliding"]
    return truth, cfg, presliding, rig, runs


def _bursts(r: np.ndarray, x0: float, min_hold: int = 100) -> list[slice]:
    """The bursts between holds (runs of at least ``min_hold`` samples with r exactly x0); each
    starts on the hold's last sample, where its sine is 0."""
    at_rest = np.r_[False, r == x0, False]
    edges = np.flatnonzero(np.diff(at_rest.astype(int)))
    holds = [(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_hold]
    return [slice(stop - 1, start) for (_, stop), (start, _) in zip(holds[:-1], holds[1:])]


def test_defaults_are_model_md_protocol():
    _, cfg = preset("thesis-x")
    assert cfg.presliding_amplitudes == AMPLITUDES_MM
    assert (cfg.presliding_frequency, cfg.presliding_cycles, cfg.presliding_hold) == (2.0, 3, 0.5)


def test_reference_is_seven_bursts_of_three_cycles_at_2_Hz(thesis):
    _, cfg, (entry, cols), _, _ = thesis
    t, r = cols["t"], cols["r"]
    x0 = r[0]
    assert np.all(r[:500] == x0) and np.all(r[-500:] == x0)  # 0.5 s holds at both ends
    bursts = _bursts(r, x0)
    assert len(bursts) == 7
    for amplitude, burst in zip(AMPLITUDES_MM, bursts):
        tb = t[burst] - t[burst.start]
        assert tb.size == 1500  # 3 cycles at 2 Hz, 1 ms samples
        np.testing.assert_allclose(r[burst] - x0, amplitude * np.sin(2 * math.pi * 2.0 * tb), rtol=0, atol=1e-12)
        assert np.max(np.abs(r[burst] - x0)) == pytest.approx(amplitude, rel=1e-12)
    # 0.5 s hold + 7 x (1.5 s burst + 0.5 s hold)
    assert t.size == 14500 and t[-1] == pytest.approx(14.499)


def test_reference_follows_the_config():
    _, cfg = preset("thesis-x")
    cfg = replace(cfg, presliding_amplitudes=(0.001, 0.004), presliding_frequency=5.0, presliding_cycles=2,
                  presliding_hold=0.2)
    offsets, bursts = presliding_reference(cfg)
    assert offsets.size == 200 + 2 * (400 + 200)
    assert [(a, s.start, s.stop) for a, s in bursts] == [(0.001, 200, 600), (0.004, 800, 1200)]
    np.testing.assert_allclose(offsets[800:1200], 0.004 * np.sin(2 * math.pi * 5.0 * np.arange(400) * 1e-3),
                               atol=1e-15)


def test_entry_is_closed_loop_pid_with_compensation_off(thesis):
    truth, cfg, (entry, cols), rig, runs = thesis
    gains = pid_gains(rig.motor.K, cfg.presliding_pid_pole)
    assert entry == {"file": "presliding.h5", "kind": "presliding", "controller": {"type": "pid", **gains},
                     "compensation": False}
    assert set(cols) == {"t", "u", "x", "r"}  # no feedforward logged: none was applied
    # a triple pole at -150 rad/s on the rig's K/s^2; on the true K (a few % off) still near it
    c = entry["controller"]
    for K, spread in ((rig.motor.K, 0.01), (truth.motor.K, 0.25)):
        roots = np.roots([1.0, K * c["kd"], K * c["kp"], K * c["ki"]])
        assert np.all(roots.real < 0)
        assert np.all(np.abs(np.abs(roots) - 150.0) < spread * 150.0), (K, roots)
    kinds = [e["kind"] for e, _ in runs]
    assert kinds.index("presliding") == kinds.index("dynamic") + 1


@pytest.fixture(scope="module")
def noise_free(thesis):
    """The presliding run on a noise-free twin (no process noise; encoder and DAC kept)."""
    truth, cfg, _, rig, _ = thesis
    quiet = replace(cfg, process_noise=0.0, measurement_noise=0.0)
    entry, cols = presliding_run(truth, quiet, np.random.default_rng(0), rig)
    return truth, cols


def test_small_bursts_stay_in_presliding_large_ones_slide(noise_free):
    truth, cols = noise_free
    fr = truth.friction
    presliding_mm = (fr.a0 + fr.a1) / fr.sigma0  # 2.9 µm: the most the bristles deflect
    x, u, r = cols["x"], cols["u"], cols["r"]
    x0 = r[0]
    bursts = _bursts(r, x0)
    deflection = [float(np.max(np.abs(x[b] - x0))) for b in bursts]
    for amplitude, reach in zip(AMPLITUDES_MM, deflection):
        assert reach == pytest.approx(amplitude, rel=0.06), (amplitude, reach)  # the stiff loop follows r
    for k in (0, 1):  # 0.5 and 1 µm: well inside the bristles' range
        assert deflection[k] < 0.4 * presliding_mm
        # below breakaway the axis is the bristle spring: u against x has slope sigma0
        slope = np.polyfit(x[bursts[k]] - x0, u[bursts[k]], 1)[0]
        assert slope == pytest.approx(fr.sigma0, rel=0.15), slope
    for k in (5, 6):  # 20 and 50 µm: far beyond what bristles can deflect, so the axis slid
        assert deflection[k] > 5 * presliding_mm
        slope = np.polyfit(x[bursts[k]] - x0, u[bursts[k]], 1)[0]
        assert abs(slope) < 0.1 * fr.sigma0, slope


def test_largest_burst_slides_on_the_stribeck_curve(noise_free):
    truth, cols = noise_free
    fr = truth.friction
    u, r = cols["u"], cols["r"]
    burst = _bursts(r, r[0])[-1]
    # r's zero crossings of the second cycle: the axis slides back (750 ms in) and forward
    # (1000 ms) at the peak speed a w = 0.63 mm/s, without acceleration. The ripple at x0 is
    # the same both ways, so half the difference of u is the friction there (eq. 37).
    speed = 0.05 * 2 * math.pi * 2.0
    back, forward = (float(np.mean(u[burst.start + k - 10:burst.start + k + 11])) for k in (750, 1000))
    friction = fr.a0 + fr.a1 * math.exp(-(speed / fr.v0) ** 2) + fr.a2 * speed
    assert (forward - back) / 2 == pytest.approx(friction + fr.a3 / 2, rel=0.1)


# --- bad presliding runs through the CLI: exit 2, one line, nothing written -------------------


def _run(amplitude_mm: float = 0.01) -> dict[str, np.ndarray]:
    t = np.arange(2600) * 1e-3
    burst = np.where((t >= 0.5) & (t < 2.0), amplitude_mm * np.sin(2 * math.pi * 2.0 * (t - 0.5)), 0.0)
    x = -3.0 + np.round(0.98 * burst / 2e-5) * 2e-5
    return {"t": t, "u": 0.1 + 120.0 * (x + 3.0), "x": x, "r": -3.0 + burst}


def _campaign(folder, columns, *, controller: bool = True):
    folder.mkdir(parents=True)
    (folder / "pre.csv").write_text("\n".join(csv_lines(columns)) + "\n", encoding="utf-8")
    entry = entry_for("presliding", "pre.csv")
    if not controller:
        del entry["controller"]
    write_manifest(folder, [entry], encoder_resolution=2e-5)
    return folder


def _fit(folder, out):
    from mill_ident.cli import main

    return CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--quiet"])


def _bad(tmp_path, breakage):
    columns = _run()
    if breakage == "no r":
        del columns["r"]
    elif breakage == "r within one count":
        columns = _run(1.5e-5)
    elif breakage == "x within one count":
        columns["x"] = np.where(columns["r"] > -3.0, -3.0 + 2e-5, -3.0)
    return _campaign(tmp_path / "c", columns, controller=breakage != "no controller")


@pytest.mark.parametrize("breakage, parts", [
    ("no r", ["pre.csv, column 'r'", "a 'presliding' run needs r, the reference position"]),
    ("no controller", ["campaign.toml", "(file 'pre.csv')", "a 'presliding' run needs 'controller'"]),
    ("r within one count", ["pre.csv, column 'r'", "the reference r never leaves the encoder's last count",
                            "one count = 2e-05 mm"]),
    ("x within one count", ["pre.csv, column 'x'", "the position x never leaves the encoder's last count"]),
])
def test_bad_presliding_run_exits_2_in_one_line_and_writes_nothing(tmp_path, breakage, parts):
    folder = _bad(tmp_path, breakage)
    out = tmp_path / "out"
    result = _fit(folder, out)
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    err = result.stderr
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in result.output
    for part in parts:
        assert part in err, (part, err)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c"]


def test_good_presliding_run_is_read(tmp_path):
    from mill_ident.campaign import load_campaign

    (run,) = load_campaign(_campaign(tmp_path / "c", _run())).runs
    assert run.kind == "presliding" and run.controller.type == "pid" and run.compensation is False
    assert run.r is not None and np.max(np.abs(run.r + 3.0)) == pytest.approx(0.01)
