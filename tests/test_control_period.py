"""``controller.period_s`` (issue 14, "Real rigs"): a loop run at 1 ms, logged every 15 ms.

A drive closes its loop at its control period; the logger keeps every k-th sample. Simulating
such a run "as it was done" must run the controller at that period (`model.replay.simulate_run`),
not at the logged sample time, where the same PID is another, often unstable, loop. The rotary
twin declares ``period_s`` on every closed-loop run, and its bootstrap then runs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import entry_for, run_columns
from mill_ident.campaign import ControllerSpec, dumps_toml, load_campaign, write_campaign
from mill_ident.campaign.model import Run
from mill_ident.cli import main
from mill_ident.errors import CampaignError
from mill_ident.identify.pipeline import FitConfig, fit
from mill_ident.model.replay import control_substeps, simulate_run
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop
from mill_ident.schema import names, write_fit
from mill_ident.twin.rotary import ROTARY_FIT_CONFIG, ROTARY_TRUTH, RotaryConfig, make_rotary_campaign
from truths import TRUTH_THESIS

CONTROL_PERIOD_S = 1e-3
DECIMATION = 15  # logged every 15th control period: 15 ms
ENCODER_MM = 1e-4
RIG = LoopSettings(encoder_resolution=ENCODER_MM, dac_bits=0)  # noise-free, no DAC steps
PD = ControllerSpec("pd", kp=100.9, kd=0.749)  # V/mm, V s/mm: the thesis axis's tracking loop at 1 ms
#: The rotary twin's campaign at its cheapest (4 speeds each way, 4 s rigid), as tests/test_report_units.py.
SMALL_ROTARY = RotaryConfig(static_speeds=(1.0, 5.0, 20.0, 60.0), rigid_duration=4.0)


def _logged_tracking_run() -> Run:
    """A PD tracking run simulated at 1 ms on the thesis truth (no noise) and logged every 15th sample."""
    t = np.arange(1800) * CONTROL_PERIOD_S
    r = 3.0 * np.sin(2 * math.pi * 1.0 * t) * np.clip(t, 0.0, 1.0)  # mm, amplitude growing over 1 s
    loop = simulate_closed_loop(TRUTH_THESIS, sample_time=CONTROL_PERIOD_S, reference=r, controller_type="pd",
                                kp=PD.kp, kd=PD.kd, settings=RIG)
    kept = slice(None, None, DECIMATION)
    return Run(file="track.csv", kind="tracking", t=t[kept], u=loop.u[kept], x=loop.x_meas[kept], r=r[kept],
               controller=dataclasses.replace(PD, period_s=CONTROL_PERIOD_S), compensation=False)


def test_a_decimated_run_is_replayed_at_its_control_period():
    run = _logged_tracking_run()
    assert run.sample_time == pytest.approx(0.015) and control_substeps(run, run.sample_time) == 15
    sim = simulate_run(run, TRUTH_THESIS, rig=RIG)
    assert sim.t.size == run.t.size and sim.sample_time == pytest.approx(0.015)
    counts = np.max(np.abs(sim.x - run.x)) / ENCODER_MM
    assert counts <= 3, counts  # measured: 1 count
    assert np.sqrt(np.mean((sim.u - run.u) ** 2)) < 0.1  # V; measured 0.037
    # a linearly interpolated reference kicks the D term at every logged instant: 24 counts
    linear = simulate_run(run, TRUTH_THESIS, rig=RIG, reference_interpolation="linear")
    assert 10 < np.max(np.abs(linear.x - run.x)) / ENCODER_MM < 100
    # the same PD run at the logged 15 ms is another loop: it saturates and leaves the run by mm
    slow = simulate_run(dataclasses.replace(run, controller=PD), TRUTH_THESIS, rig=RIG)
    assert np.max(np.abs(slow.x - run.x)) > 1.0  # mm; measured 3.9 mm (38557 counts)
    assert np.max(np.abs(slow.u)) == pytest.approx(10.0)  # V, at the drive's limit


def test_a_period_equal_to_the_sample_time_changes_nothing():
    t = np.arange(1200) * CONTROL_PERIOD_S
    r = 3.0 * np.sin(2 * math.pi * t)
    loop = simulate_closed_loop(TRUTH_THESIS, sample_time=CONTROL_PERIOD_S, reference=r, controller_type="pd",
                                kp=PD.kp, kd=PD.kd, settings=RIG)
    run = Run(file="track.csv", kind="tracking", t=t, u=loop.u, x=loop.x_meas, r=r, controller=PD,
              compensation=False)
    noise = 0.002 * np.random.default_rng(0).standard_normal(t.size)
    plain = simulate_run(run, TRUTH_THESIS, rig=RIG, process_noise_V=noise)
    same = simulate_run(dataclasses.replace(run, controller=dataclasses.replace(PD, period_s=CONTROL_PERIOD_S)),
                        TRUTH_THESIS, rig=RIG, process_noise_V=noise)
    for field in ("x", "x_true", "v", "u", "u_comp"):
        np.testing.assert_array_equal(getattr(plain, field), getattr(same, field))


def test_period_s_is_read_written_and_checked(tmp_path):
    columns = run_columns("tracking")
    spec = {"type": "pd", "kp": 103.8, "kd": 0.771, "period_s": 0.0005}
    folder = write_campaign(tmp_path / "ok", {"name": "p"}, [(entry_for("tracking", "tr.csv", controller=spec),
                                                             columns)])
    run = load_campaign(folder).runs[0]
    assert run.controller == ControllerSpec("pd", kp=103.8, kd=0.771, period_s=0.0005)
    again = write_campaign(tmp_path / "again", {"name": "p"}, [(entry_for("tracking", "tr.csv",
                                                                          controller=run.controller), columns)])
    assert tomllib.loads((again / "campaign.toml").read_text())["runs"][0]["controller"]["period_s"] == 0.0005
    document = tomllib.loads((folder / "campaign.toml").read_text())
    for bad in (0.0, -1e-3, "1 ms"):
        document["runs"][0]["controller"]["period_s"] = bad
        (folder / "campaign.toml").write_text(dumps_toml(document))
        with pytest.raises(CampaignError, match=r"campaign.toml: \[\[runs\]\] entry 1 .*controller.period_s "
                                                r"must be a positive number of seconds"):
            load_campaign(folder)


def test_a_period_that_does_not_divide_the_sample_interval_is_one_error_line(tmp_path):
    """1 ms samples, period_s = 0.4 ms (2.5 periods a sample): exit 2, one line, nothing written."""
    spec = {"type": "pd", "kp": 103.8, "kd": 0.771, "period_s": 0.0005}
    folder = write_campaign(tmp_path / "camp", {"name": "p"},
                            [(entry_for("tracking", "tr.csv", controller=spec), run_columns("tracking"))])
    manifest = folder / "campaign.toml"  # write_campaign checks what it writes: the bad period comes after
    manifest.write_text(manifest.read_text().replace("period_s = 0.0005", "period_s = 0.0004"))
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["fit", str(folder), "--out", str(out), "--no-intervals", "--quiet"])
    assert result.exit_code == 2, (result.output, result.exception)
    assert "Traceback" not in result.stderr and "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: campaign.toml: [[runs]] entry 1 (file 'tr.csv')"), lines
    assert "controller.period_s = 0.0004 s" in lines[0] and "0.001 s" in lines[0] and "whole number" in lines[0]
    assert not out.exists()


@pytest.fixture(scope="module")
def rotary_bootstrap(tmp_path_factory):
    """The small rotary campaign fitted with its preset's config and a 5-replicate bootstrap."""
    root = tmp_path_factory.mktemp("rotary-period")
    campaign = make_rotary_campaign(ROTARY_TRUTH, root / "joint", seed=0, config=SMALL_ROTARY)
    text = ROTARY_FIT_CONFIG + "[intervals]\nreplicates = 5\n"
    result = fit(load_campaign(campaign), FitConfig.from_mapping(tomllib.loads(text), source="fit.toml"))
    write_fit(result, root / "fit")
    manifest = tomllib.loads((campaign / "campaign.toml").read_text())
    return manifest, json.loads((root / "fit" / names.PARAMS_FILE).read_text())


def test_the_rotary_twin_declares_its_control_period(rotary_bootstrap):
    manifest, _ = rotary_bootstrap
    runs = manifest["runs"]
    assert len(runs) == 9 and all(r["controller"]["period_s"] == SMALL_ROTARY.sample_time for r in runs)
    assert all("r" in r["signals"] for r in runs)  # static runs too: replayed in their loop


def test_the_rotary_bootstrap_runs_and_covers_the_coulomb_levels(rotary_bootstrap):
    _, params = rotary_bootstrap
    block = params["provenance"]["optimiser"]["intervals"]
    assert block["method"] == "bootstrap" and block["replicates_used"] >= 5 and not block["failed"]
    intervals, truth = params["intervals"]["friction"], ROTARY_TRUTH.friction
    for name in ("a0", "a0_neg"):  # measured: a0 [1.9987, 2.0036] N m, a0_neg [1.7979, 1.8013] N m
        low, high = intervals[name]
        assert low <= getattr(truth, name) <= high, (name, low, high, getattr(truth, name))
        assert high - low < 0.02 * getattr(truth, name)  # an interval, not the whole line
    # the interval step's description names the campaign's units (its noise level), not model.md's V
    method = params["intervals"]["method"]
    assert re.search(r"process noise of [\d.e-]+ N·m per sample", method), method
    assert not re.search(r"(?<![A-Za-z])V(?![A-Za-z])", method), method


def test_a_presliding_run_logged_slower_than_its_loop_is_refused_by_the_dynamic_stage():
    """The dynamic stage's ensemble replays close the loop once per logged sample: a presliding run
    whose controller.period_s is shorter than its sample time is refused by name, not fitted wrongly."""
    from mill_ident.errors import StageError
    from mill_ident.identify.dynamic import fit_dynamic

    cols = run_columns("presliding")
    run = Run(file="presliding.csv", kind="presliding", t=cols["t"], u=cols["u"], x=cols["x"], r=cols["r"],
              controller=ControllerSpec(type="pid", kp=100.0, ki=2000.0, kd=0.5, period_s=0.0005))
    with pytest.raises(StageError, match=r"presliding\.csv: the dynamic stage replays a presliding run's loop at "
                                         r"its logged sample time \(0\.001 s\).*controller\.period_s = 0\.0005 s"):
        fit_dynamic([run], TRUTH_THESIS, rng=np.random.default_rng(0))
