"""The frf run kind (issue 22): its excitation table, its checks, inspect, the twin's run, and a fit
that does not see it."""

from __future__ import annotations

import dataclasses
import json
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from campaign_factory import ENCODER_MM, FRF_EXCITATION, csv_lines, entry_for, frf_signals, write_manifest
from mill_ident.campaign import Excitation, load_campaign, write_campaign
from mill_ident.campaign.inspect import inspect_campaign
from mill_ident.errors import CampaignError
from mill_ident.twin import campaign_runs, preset
from mill_ident.twin import experiments as ex
from mill_ident.twin.linear import run_stream
from mill_ident.twin.rig import perturbed_compensator


def _frf_folder(folder, *, n: int = 2100, amplitude_mm: float = 1e-3, speed: float = 10.0, f_max_hz: float = 200.0,
                u_edit=None, r_add=None, **entry):
    """A one-run frf campaign written by hand (write_campaign would refuse a bad one): the factory's
    multisine (period 0.25 s, 4-200 Hz) on a jog; ``entry`` keys replace the [[runs]] entry's (None drops)."""
    t = np.arange(n) * 1e-3
    r, x, u = frf_signals(t, amplitude_mm=amplitude_mm, speed=speed, f_max_hz=f_max_hz)
    if r_add is not None:
        r, x = r + r_add(t), x + 0.9 * r_add(t)
    if u_edit is not None:
        u = u_edit(u)
    x = np.round(x / ENCODER_MM) * ENCODER_MM
    folder.mkdir(parents=True)
    (folder / "a.csv").write_text("\n".join(csv_lines({"t": t, "u": u, "x": x, "r": r})) + "\n", encoding="utf-8")
    run = entry_for("frf", "a.csv")
    for key, value in entry.items():
        run.pop(key) if value is None else run.__setitem__(key, value)
    return write_manifest(folder, [run], encoder_resolution=ENCODER_MM)


def _error(folder) -> str:
    with pytest.raises(CampaignError) as info:
        load_campaign(folder)
    return str(info.value)


# --- the excitation table ------------------------------------------------------------------------


def test_the_excitation_table_becomes_a_typed_field(tmp_path):
    run = load_campaign(_frf_folder(tmp_path / "c", excitation={**FRF_EXCITATION, "start_s": 0.1})).runs[0]
    assert run.kind == "frf" and run.warnings == ()
    assert run.excitation == Excitation("multisine", "reference", 4.0, 200.0, period_s=0.25, start_s=0.1)
    assert run.excitation.to_dict() == {**FRF_EXCITATION, "start_s": 0.1}


@pytest.mark.parametrize("table, message", [
    ("nope", "excitation must be a table such as excitation = { signal = \"multisine\""),
    ({**FRF_EXCITATION, "f_max": 200.0}, "excitation: unknown key 'f_max' (did you mean 'f_max_hz'?); known keys: "
                                         "signal, added_to, f_min_hz, f_max_hz, period_s, start_s"),
    ({k: v for k, v in FRF_EXCITATION.items() if k != "signal"}, "excitation needs signal, one of multisine, chirp"),
    ({**FRF_EXCITATION, "signal": "multisin"}, "excitation.signal must be one of multisine, chirp, prbs, noise, got "
                                               "'multisin' (did you mean 'multisine'?)"),
    ({**FRF_EXCITATION, "added_to": "u"}, "excitation.added_to must be one of reference, command, got 'u'"),
    ({k: v for k, v in FRF_EXCITATION.items() if k != "f_max_hz"}, "excitation needs f_max_hz (Hz)"),
    ({**FRF_EXCITATION, "f_min_hz": -1.0}, "excitation.f_min_hz must be a positive number (hz), got -1.0"),
    ({**FRF_EXCITATION, "f_min_hz": 300.0}, "f_min_hz = 300 Hz must be below f_max_hz = 200 Hz"),
    ({**FRF_EXCITATION, "period_s": "1"}, "excitation.period_s must be a positive number"),
    ({k: v for k, v in FRF_EXCITATION.items() if k != "period_s"}, "a multisine repeats: it needs period_s (s)"),
    ({**FRF_EXCITATION, "f_min_hz": 1.0}, "f_min_hz = 1 Hz is below 1/period_s = 4 Hz"),
    ({**FRF_EXCITATION, "start_s": True}, "excitation.start_s must be a finite number of seconds, got True"),
])
def test_a_bad_excitation_table_is_an_error_naming_the_run_and_key(tmp_path, table, message):
    text = _error(_frf_folder(tmp_path / "c", excitation=table))
    assert text.startswith("campaign.toml: [[runs]] entry 1 (file 'a.csv'): "), text
    assert message in text, text


def test_an_frf_run_needs_a_controller_and_an_excitation_elsewhere_is_kept_unused(tmp_path):
    assert "a 'frf' run needs 'controller', e.g. controller = { type = \"pid\"" in _error(
        _frf_folder(tmp_path / "c", controller=None))
    from campaign_factory import make_campaign
    folder = make_campaign(tmp_path / "s", ("step",))
    text = (folder / "campaign.toml").read_text().replace('kind = "step"', 'kind = "step"\nexcitation = { signal = '
                                                          '"chirp", added_to = "reference", f_min_hz = 1.0, f_max_hz = 9.0 }')
    (folder / "campaign.toml").write_text(text)
    campaign = load_campaign(folder)
    assert campaign.runs[0].excitation.signal == "chirp"
    assert campaign.warnings == ("step_0.csv: an 'excitation' table on a 'step' run: kept, not used (only frf runs are "
                                 "analysed for their frequency response)",)


# --- checks of the run's data: errors (exit 2) and warnings --------------------------------------


@pytest.mark.parametrize("case, kwargs, message", [
    ("a jog alone", dict(amplitude_mm=0.0), "no broadband excitation in the reference r (its acceleration) over "
                                            "4-200 Hz: no excited frequency; an frf run needs at least 10"),
    ("one sinusoid", dict(amplitude_mm=0.0, r_add=lambda t: 0.1 * np.sin(2 * np.pi * 10.0 * t)),
     "no broadband excitation in the reference r (its acceleration) over 4-200 Hz: 6 excited frequencies (4-24 Hz)"),
    ("below the encoder", dict(amplitude_mm=1e-9), "no excited frequency"),
    ("too short", dict(excitation={**FRF_EXCITATION, "start_s": 1.9}),
     "too short for one excitation period: 0.2 s from t = 1.9 s (excitation.start_s) to the end, "
     "excitation.period_s = 0.25 s"),
    ("start outside", dict(excitation={**FRF_EXCITATION, "start_s": 5.0}),
     "excitation.start_s = 5 s lies outside the run (t from 0 s to 2.099 s)"),
    ("above Nyquist", dict(excitation={**FRF_EXCITATION, "f_max_hz": 600.0}),
     "excitation.f_max_hz = 600 Hz is at or above the Nyquist frequency 500 Hz of the 1 ms sampling"),
    ("saturated", dict(u_edit=lambda u: np.where((np.arange(u.size) >= 1000) & (np.arange(u.size) < 1006), 10.0, u)),
     "u at the drive limit (|u| >= 9.99 of ±10 V) on 6 samples of the analysed span (at most 5): the loop was not "
     "linear"),
])
def test_an_unusable_frf_run_is_an_error_and_exit_2(tmp_path, case, kwargs, message):
    folder = _frf_folder(tmp_path / "c", **kwargs)
    assert message in _error(folder)
    result = CliRunner().invoke(__import__("mill_ident.cli", fromlist=["main"]).main, ["inspect", str(folder)])
    assert result.exit_code == 2, (case, result.output)
    assert "a.csv" in result.output and message[:40] in result.output


@pytest.mark.parametrize("case, kwargs, warning", [
    ("few periods", dict(excitation={**FRF_EXCITATION, "start_s": 1.4}),
     "only 2 whole excitation periods from the start of the analysis: fewer than 4 to average; the frequency "
     "response's coherence is undetermined"),
    ("narrow band", dict(f_max_hz=40.0), "spans 4-52 Hz, narrower than the declared 4-200 Hz"),
    ("no table", dict(excitation=None), "frf run without an 'excitation' table: its band, period and start are "
                                        "unknown"),
    ("reversal", dict(speed=0.05), "the axis' speed changes sign in the analysed span"),
    ("few saturated", dict(u_edit=lambda u: np.where((np.arange(u.size) >= 1000) & (np.arange(u.size) < 1005),
                                                     10.0, u)), "u saturated (|u| >= 9.99 V) on 5 of 2100 samples"),
    ("period off the grid", dict(excitation={**FRF_EXCITATION, "period_s": 0.2505, "f_min_hz": 4.0}),
     "excitation.period_s = 0.2505 s is 250.5 samples, not a whole number"),
])
def test_a_weak_frf_run_loads_with_a_warning(tmp_path, case, kwargs, warning):
    campaign = load_campaign(_frf_folder(tmp_path / "c", **kwargs))
    assert any(warning in w for w in campaign.warnings), (case, campaign.warnings)


def test_a_command_excitation_is_sought_in_u(tmp_path):
    """added_to = "command": the factory's u carries 0.02/sqrt(50) V lines, r only the jog: accepted; a
    u without lines is refused."""
    command = {**FRF_EXCITATION, "added_to": "command"}
    assert load_campaign(_frf_folder(tmp_path / "c", amplitude_mm=1e-3, excitation=command,
                                     r_add=lambda t: -frf_signals(t)[0] + 10.0 * t)).warnings == ()
    text = _error(_frf_folder(tmp_path / "d", amplitude_mm=0.0, excitation=command))
    assert "no broadband excitation in u (excitation.added_to = \"command\") over 4-200 Hz" in text


# --- the twin's frf run --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def twin_frf():
    """The thesis-x twin's frf run with 4 periods (5 s: 1 s settling + 4 x 1 s)."""
    truth, cfg = preset("thesis-x")
    cfg = dataclasses.replace(cfg, frf_periods=4)
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(0, "rig_compensator"))
    entry, cols = ex.frf_run(truth, cfg, run_stream(0, "frf"), rig)
    return cfg, entry, cols


def _per_period_spectra(cfg, signal):
    """Complex line amplitudes (per period, rows) of ``signal`` over the analysed periods: 2 DFT / P."""
    period = int(round(cfg.frf_period_s / cfg.sample_time))
    start = int(round(cfg.frf_settle_s / cfg.sample_time))
    return np.fft.rfft(signal[start:].reshape(cfg.frf_periods, period), axis=1) * 2 / period


def test_twin_frf_run_keeps_the_speed_positive_and_far_from_saturation(twin_frf):
    cfg, entry, cols = twin_frf
    assert cols["t"].size == 5000 and set(cols) == {"t", "u", "x", "r"}
    start = int(round(cfg.frf_settle_s / cfg.sample_time))
    speed = np.convolve(np.diff(cols["x"][start:]) / cfg.sample_time, np.full(5, 0.2), mode="valid")
    # measured 7.86 .. 14.2 mm/s about the jog's 10: friction stays kinetic with a 7.8 mm/s margin
    assert 7.0 < speed.min() and speed.max() < 15.0
    assert np.abs(cols["u"]).max() < 1.0  # V, of the 10 V drive (measured 0.85)
    ac = cols["u"][start:] - cols["u"][start:].mean()
    assert np.abs(ac).max() / ac.std() < 2.2  # crest factor of the command's excitation (measured 1.92)


def test_twin_frf_excitation_lies_on_the_period_grid_and_stands_above_the_noise(twin_frf):
    cfg, _, cols = twin_frf
    lines = np.arange(1, 201)  # bins of a 1 s period: 1..200 Hz
    reference = _per_period_spectra(cfg, cols["r"] - cfg.frf_speed * cols["t"]).mean(axis=0)
    # r is exactly periodic over the analysed span: nothing off the lines (relative 1e-14 measured)
    assert np.abs(reference[201:]).max() < 1e-10 * np.abs(reference[lines]).max()
    spectra = _per_period_spectra(cfg, cols["u"])
    command = spectra.mean(axis=0)
    # every line puts ~0.03 V into u (measured 0.0297-0.0359: the lowest lines carry ripple leakage)
    assert np.allclose(np.abs(command[10:201]), cfg.frf_amplitude, rtol=0.05)
    assert np.allclose(np.abs(command[1:10]), cfg.frf_amplitude, rtol=0.25)
    noise = np.abs(spectra - command).std(axis=0) / np.sqrt(cfg.frf_periods)  # V, std of a line's period mean
    snr = np.abs(command[lines]) / noise[lines]
    assert np.median(snr) > 100 and snr[9:].min() > 20  # measured 312 and 37 (lines from 10 Hz)
    assert np.abs(command[201:]).max() < cfg.frf_amplitude / 50  # off the band: noise only (measured 4.2e-4 V)


def test_twin_frf_run_passes_the_campaign_checks_and_inspect_shows_it(twin_frf, tmp_path):
    cfg, entry, cols = twin_frf
    folder = write_campaign(tmp_path / "c", {"name": "frf", "encoder_resolution": cfg.encoder_resolution},
                            [({**entry, "file": "frf.csv"}, cols)])
    campaign = load_campaign(folder)
    assert campaign.warnings == ()
    assert campaign.runs[0].excitation == Excitation("multisine", "reference", 1.0, 200.0, period_s=1.0, start_s=1.0)
    report = inspect_campaign(campaign)
    assert "frf excitation (1 run):\n  - frf.csv: multisine on the reference, 1-200 Hz, period 1 s from t = 1 s\n" \
        in report.to_table()
    assert report.to_dict()["excitations"] == [{"file": "frf.csv", "excitation": {
        "signal": "multisine", "added_to": "reference", "f_min_hz": 1.0, "f_max_hz": 200.0, "period_s": 1.0,
        "start_s": 1.0}}]


def test_random_phases_come_from_the_run_stream_and_keep_the_lines():
    truth, cfg = preset("thesis-x")
    cfg = dataclasses.replace(cfg, frf_phases="random", frf_periods=1)
    rig = perturbed_compensator(truth, cfg.compensator_error, run_stream(0, "rig_compensator"))
    freqs, a = ex.frf_excitation(cfg, rig, np.random.default_rng(1))
    _, b = ex.frf_excitation(cfg, rig, np.random.default_rng(2))
    _, schroeder = ex.frf_excitation(dataclasses.replace(cfg, frf_phases="schroeder"), rig, np.random.default_rng(1))
    assert freqs.tolist() == list(np.arange(1.0, 201.0)) and not np.allclose(a, b)
    line = [np.abs(np.fft.rfft(s[1000:2000]))[1:201] for s in (a, b, schroeder)]
    assert np.allclose(line[0], line[2], rtol=1e-9) and np.allclose(line[1], line[2], rtol=1e-9)


@pytest.mark.parametrize("field, value, message", [
    ("frf_f_max_hz", 600.0, "frf_f_max_hz = 600.0 Hz must be below the Nyquist frequency 500 Hz"),
    ("frf_f_min_hz", 0.5, "frf band needs 1/frf_period_s <= frf_f_min_hz < frf_f_max_hz"),
    ("frf_settle_s", 0.4, "frf_settle_s = 0.4 s must cover the jog's ramp (to 0.3 s) and the fade-in (0.3 s)"),
    ("frf_periods", 0, "frf_periods must be an integer >= 1, got 0"),
    ("frf_phases", "zero", "frf_phases must be 'schroeder' or 'random', got 'zero'"),
])
def test_twin_config_checks_the_frf_fields(field, value, message):
    from mill_ident.errors import MillIdentError
    from mill_ident.twin import TwinConfig

    with pytest.raises(MillIdentError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        TwinConfig(**{field: value})


# --- the stages ignore it ------------------------------------------------------------------------


def test_a_fit_with_an_frf_run_gives_the_same_numbers_as_without(tmp_path):
    """Ripple, rigid and frf runs of a twin: the point fit's parameters and stage uncertainties are
    the same to the bit with the frf run read and left out (--runs)."""
    from mill_ident.identify.pipeline import FitConfig, fit

    truth, cfg = preset("thesis-x")
    cfg = dataclasses.replace(cfg, ripple_loads=(-0.6, 0.6), rigid_duration=2.0, frf_periods=2)
    manifest, runs, _ = campaign_runs(truth, seed=4, config=cfg)
    keep = [run for run in runs if run[0]["kind"] in ("ripple", "rigid", "frf")]
    folder = write_campaign(tmp_path / "c", manifest, keep)
    config = FitConfig.from_mapping(tomllib.loads('[intervals]\nmethod = "none"\n'))
    with_frf = fit(load_campaign(folder), config)
    without = fit(load_campaign(folder, select=["ripple*", "rigid*"]), config)
    assert [r.kind for r in load_campaign(folder).runs][-1] == "frf"
    assert {n: o.status for n, o in with_frf.stages.items()} == {"ripple": "ok", "rigid": "ok", "static": "skipped",
                                                                 "dynamic": "skipped"}
    assert json.dumps(with_frf.params.to_dict()) == json.dumps(without.params.to_dict())
    for name in ("ripple", "rigid"):
        assert with_frf.stages[name].result.uncertainty == without.stages[name].result.uncertainty
