"""The command line as a whole: every subcommand answers --help, the version, the shipped campaign."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest
from click.testing import CliRunner

from conftest import DATASET
from mill_ident import __version__
from mill_ident.cli import SUBCOMMANDS, main


@pytest.mark.parametrize("name", list(SUBCOMMANDS))
def test_every_subcommand_has_help(name):
    result = CliRunner().invoke(main, [name, "--help"])
    assert result.exit_code == 0, result.output
    assert f"Usage: main {name}" in result.output or f"Usage: mill-ident {name}" in result.output


def test_version_and_group_help():
    result = CliRunner().invoke(main, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output
    result = CliRunner().invoke(main, ["--help"])
    assert all(name in result.output for name in SUBCOMMANDS)


def test_unknown_subcommand_is_a_usage_error():
    result = CliRunner().invoke(main, ["fitt"])
    assert result.exit_code == 2
    assert "No such command 'fitt'" in result.output


def _hashes(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_shipped_campaign_is_regenerated_byte_identically_by_the_readme_command(tmp_path):
    """`mill-ident simulate --preset thesis-x --out datasets/thesis-x --seed 0` (README)."""
    out = tmp_path / "thesis-x"
    proc = subprocess.run([sys.executable, "-m", "mill_ident.cli", "simulate", "--preset", "thesis-x", "--out",
                           str(out), "--seed", "0"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert _hashes(out) == _hashes(DATASET)
    assert (tmp_path / "thesis-x.truth.json").read_bytes() == (DATASET.parent / "thesis-x.truth.json").read_bytes()
    assert sum(p.stat().st_size for p in DATASET.iterdir()) < 10 * 2 ** 20


def test_simulate_takes_any_truth_and_writes_it_beside_the_campaign(tmp_path):
    import json

    from truths import TRUTH_ODD

    from mill_ident.campaign import load_campaign
    from mill_ident.model.params import load_params

    truth_file = tmp_path / "truth.json"
    truth_file.write_text(json.dumps(TRUTH_ODD.to_dict()))
    out = tmp_path / "axis"
    result = CliRunner().invoke(main, ["simulate", "--truth", str(truth_file), "--out", str(out), "--seed", "2",
                                       "--sample-time", "0.002", "--name", "other-axis"])
    assert result.exit_code == 0, result.output
    campaign = load_campaign(out)
    assert campaign.name == "other-axis"
    assert all(r.sample_time == pytest.approx(0.002) for r in campaign.runs)
    assert not any(p.name.endswith("truth.json") for p in out.iterdir())  # never inside the campaign
    written = load_params(tmp_path / "axis.truth.json")
    assert written.motor == TRUTH_ODD.motor and written.ripple == TRUTH_ODD.ripple
    assert written.friction == TRUTH_ODD.friction


def test_simulate_refuses_a_truth_without_dynamic_friction(tmp_path):
    import json

    from truths import TRUTH_ODD

    doc = TRUTH_ODD.to_dict()
    del doc["friction"]["sigma0"]
    truth_file = tmp_path / "truth.json"
    truth_file.write_text(json.dumps(doc))
    result = CliRunner().invoke(main, ["simulate", "--truth", str(truth_file), "--out", str(tmp_path / "c")])
    assert result.exit_code == 2
    assert "sigma0" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "c").exists()


# --- the commands on real pipeline outputs ------------------------------------------------------


def table_rows(text: str) -> dict[str, list[str]]:
    """The fit summary's lines by first word, a flag mark ``!`` after the name taken out."""
    rows = {}
    for line in text.splitlines():
        words = line.split()
        if words:
            rows[words[0]] = words[:1] + words[2:] if words[1:2] == ["!"] else words
    return rows


def row_interval(words: list[str]) -> tuple[float, float] | None:
    """The ``[low, high]`` of a table row's words, None when the row has none."""
    import re

    found = re.search(r"\[(\S+), (\S+)\]", " ".join(words))
    return (float(found.group(1)), float(found.group(2))) if found else None


def test_fit_table_lists_every_registry_parameter_with_its_unit(default_result_folder):
    from mill_ident.cli.fit import summary_table
    from mill_ident.model.registry import PARAMETERS
    from mill_ident.schema import read_fit

    document = read_fit(default_result_folder)
    lines = table_rows(summary_table(document))
    for spec in PARAMETERS:
        value = getattr({"motor": document.params.motor, "ripple": document.params.ripple,
                         "friction": document.params.friction}[spec.section], spec.name)
        if value is None:  # a richer static map's term (a0_neg, delta, ...) that model.md's map has not
            assert spec.name not in lines, spec.name
            continue
        row = lines[spec.name]
        assert float(row[1]) == pytest.approx(value, rel=1e-5), spec.name
        assert " ".join(row[-len(spec.unit.split()):]) == spec.unit, spec.name
        interval = document.interval(spec.section, spec.name)
        assert row_interval(row) == (None if interval is None else (pytest.approx(interval[0], rel=5e-4, abs=1e-12),
                                                                    pytest.approx(interval[1], rel=5e-4, abs=1e-12)))
    assert float(lines["sigma0"][2]) == pytest.approx(document.std("friction", "sigma0"), rel=0.05)
    assert lines["phase_6"][-1] == "rad"
    assert [line for line in lines if line == "stage"] == ["stage"]  # the stage lines follow the table


def test_fit_table_marks_each_poorly_determined_parameter_and_shows_the_intervals(flagged_result_folder):
    """A ``!`` beside each flagged parameter and only those, the reasons under the table, the
    interval column with the numbers of params.json."""
    import json
    import re

    from conftest import FLAGGED_INTERVAL_FACTORS, FLAGGED_REASONS
    from mill_ident.cli.fit import summary_table
    from mill_ident.schema import read_fit

    text = summary_table(read_fit(flagged_result_folder))
    params = json.loads((flagged_result_folder / "params.json").read_text())
    lines = text.splitlines()
    assert re.fullmatch(r"parameter +value +std +95 % interval +unit", lines[0])
    marked = [line.split()[0] for line in lines if line.split()[1:2] == ["!"]]
    assert marked == [q.split(".")[1] for q in FLAGGED_REASONS]
    reasons = [line for line in lines if line.startswith("! poorly determined: ")]
    assert reasons == [f"! poorly determined: {q} — {why}" for q, why in FLAGGED_REASONS.items()]
    assert lines.index(reasons[0]) > max(lines.index(line) for line in lines if line.startswith("sigma1"))
    assert "intervals: 95 %, bootstrap" in lines
    rows = table_rows(text)
    for section, factors in FLAGGED_INTERVAL_FACTORS.items():
        for name in factors:
            low, high = params["intervals"][section][name]
            assert row_interval(rows[name]) == (pytest.approx(low, rel=5e-4, abs=1e-12),
                                                pytest.approx(high, rel=5e-4, abs=1e-12)), name
    assert row_interval(rows["a1"]) is None  # no interval stated for it


def test_fit_command_prints_the_flags_and_its_json_holds_them(default_fit, tmp_path, monkeypatch):
    """`mill-ident fit` on the real pipeline result with the dynamic stage's result stating two
    poorly determined parameters: the table marks them and gives the reasons, --json and
    params.json carry them as the schema writes them."""
    import dataclasses
    import json

    from conftest import FLAGGED_REASONS

    import mill_ident.cli.fit as fit_command

    outcome = default_fit.result.stages["dynamic"]
    stage = dataclasses.replace(outcome.result,
                                poorly_determined={q.split(".")[1]: why for q, why in FLAGGED_REASONS.items()})
    flagged = dataclasses.replace(default_fit.result, stages={**default_fit.result.stages,
                                                              "dynamic": dataclasses.replace(outcome, result=stage)})
    monkeypatch.setattr(fit_command, "fit", lambda campaign, config, progress=None: flagged)
    out = tmp_path / "fit"
    result = CliRunner().invoke(main, ["fit", str(DATASET), "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert [line.split()[0] for line in lines if line.split()[1:2] == ["!"]] == ["sigma0", "sigma1"]
    for qualified, why in FLAGGED_REASONS.items():
        assert f"! poorly determined: {qualified} — {why}" in lines
    written = json.loads((out / "params.json").read_text())
    assert written["poorly_determined"] == FLAGGED_REASONS
    rows = table_rows(result.output)
    stated = [(name, pair) for section in ("motor", "friction") for name, pair in
              written["intervals"].get(section, {}).items()]
    assert {"sigma0", "sigma1"} <= {name for name, _ in stated}  # the dynamic stage states them
    for name, (low, high) in stated:
        assert row_interval(rows[name]) == (pytest.approx(low, rel=5e-4, abs=1e-12),
                                            pytest.approx(high, rel=5e-4, abs=1e-12)), name
    as_json = CliRunner().invoke(main, ["fit", str(DATASET), "--out", str(tmp_path / "fit2"), "--quiet", "--json"])
    assert as_json.exit_code == 0, as_json.output
    doc = json.loads(as_json.output)
    assert doc["poorly_determined"] == FLAGGED_REASONS and doc["intervals"] == written["intervals"]


def test_validate_takes_the_params_json_of_a_fit(default_result_folder, tmp_path):
    result = CliRunner().invoke(main, ["validate", str(DATASET), "--params", str(default_result_folder / "params.json"),
                                       "--out", str(tmp_path / "v"), "--fail-under", "90"])
    assert result.exit_code == 0, result.output
    assert "tracking" in result.output and "envelope_ok True" in result.output


def test_report_of_a_malformed_params_json_is_one_error_line_and_exit_2(default_result_folder, tmp_path):
    import json
    import shutil

    folder = tmp_path / "result"
    shutil.copytree(default_result_folder, folder)
    doc = json.loads((folder / "params.json").read_text())
    del doc["provenance"]
    (folder / "params.json").write_text(json.dumps(doc))
    result = CliRunner().invoke(main, ["report", str(folder)])
    assert result.exit_code == 2
    assert result.stderr == f"error: {folder / 'params.json'}: 'provenance' is missing\n"
    assert not (folder / "report.html").exists() and not (folder / "report.pdf").exists()
