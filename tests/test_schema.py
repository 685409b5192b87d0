"""The output documents (mill_ident.schema): what the stages write reads back, and every defect
of a document is an error naming the file and the key, never a guess."""

from __future__ import annotations

import dataclasses
import json
import shutil
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from mill_ident.errors import MillIdentError, ParamsError, StageError
from mill_ident.model.registry import PARAMETERS
from mill_ident.schema import names, read_fit, read_fit_artifacts, read_validation, write_fit
from mill_ident.schema.checks import Checker
from mill_ident.schema.fit import DOCUMENT_KEYS, FitDocument
from mill_ident.schema.results import (FitResults, MapFormScore, MapSelectionShown, RigidShown, StaticShown,
                                       read_results)


@pytest.fixture()
def folder(default_result_folder, tmp_path):
    """A copy of the real fit + validate outputs of the shipped campaign, to damage."""
    out = tmp_path / "result"
    shutil.copytree(default_result_folder, out)
    return out


def _edit(path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_params_json_reads_back_as_written(default_result_folder, default_fit):
    raw = json.loads((default_result_folder / names.PARAMS_FILE).read_text())
    assert tuple(raw) == DOCUMENT_KEYS
    doc = read_fit(default_result_folder)
    assert doc.to_dict() == raw
    assert doc.params == default_fit.params
    assert doc.provenance.input_hashes == default_fit.campaign.input_hashes()
    assert raw["provenance"]["input_hashes"]["campaign.toml"] == default_fit.campaign.manifest_sha256
    # uncertainty keyed by the registry's plain names, every one of them a parameter of its section
    sections = {p.section: set() for p in PARAMETERS}
    for p in PARAMETERS:
        sections[p.section].add(p.name)
    for section, block in raw["uncertainty"].items():
        assert set(block) - {"harmonics"} <= sections[section], section
    assert doc.std("friction", "sigma0") == raw["uncertainty"]["friction"]["sigma0"] > 0
    assert [v.label for v in doc.parameter_values()][:5] == ["K", "c_v", "f_c", "offset", "period"]


def test_fit_artifacts_are_the_declared_datasets(default_result_folder, default_fit):
    artifacts = read_fit_artifacts(default_result_folder)
    assert artifacts and all(names.is_fit_dataset(name) for name in artifacts)
    expected = default_fit.result.artifacts()
    assert set(artifacts) == set(expected)
    np.testing.assert_array_equal(artifacts[names.STATIC_SPEED], expected[names.STATIC_SPEED])


def test_write_fit_refuses_an_undeclared_artifact(default_result_folder, tmp_path):
    doc = read_fit(default_result_folder)
    with pytest.raises(MillIdentError, match=r"ripple/guess_V are not declared"):
        write_fit(doc, tmp_path / "out", artifacts={"ripple/guess_V": np.zeros(3)})
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("provenance"), "'provenance' is missing"),
    (lambda d: d.update(schema="mill-ident/params/0"), "'schema' is 'mill-ident/params/0', expected 'mill-ident/params/1'"),
    (lambda d: d.update(extras={}), "'extras' is not a known key"),
    (lambda d: d["provenance"].update(input_hashes_sha256=d["provenance"].pop("input_hashes")),
     "'provenance.input_hashes_sha256' is not a known key"),
    (lambda d: d["uncertainty"]["friction"].update(a0_V=1e-3), "'uncertainty.friction.a0_V' is not a known key"),
    (lambda d: d["stages"]["dynamic"].update(status="done"), "'stages.dynamic.status' must be 'ok' or 'skipped'"),
    (lambda d: d["friction"].pop("sigma0"), "'stages.dynamic' says the stage ran, but 'friction.sigma0' is absent"),
    (lambda d: d["campaign_summary"][0].pop("kind"), "'campaign_summary[0].kind' is missing"),
    (lambda d: d["provenance"]["input_hashes"].update({"campaign.toml": "abc"}),
     "'provenance.input_hashes.campaign.toml' must be a hex sha256"),
    (lambda d: d.pop("results"), "'results' is missing"),
    (lambda d: d["results"].pop("dynamic"), "'results.dynamic' is missing, but stage 'dynamic' ran"),
    (lambda d: d["results"]["rigid"].update(velocity_relative_error_percent="1.2"),
     "'results.rigid.velocity_relative_error_percent' must be a finite number or null, got '1.2'"),
    (lambda d: d["results"]["ripple"]["runs"][0].update(rms_V=0.01), "'results.ripple.runs[0].rms_V' is not a known key"),
    (lambda d: d["results"]["dynamic"]["runs"][1].update(kind="closed"),
     "'results.dynamic.runs[1].kind' must be one of dynamic, presliding, got 'closed'"),
    (lambda d: d["results"]["dynamic"]["runs"][1].pop("hold_point_mm"),
     "'results.dynamic.runs[1].hold_point_mm' is missing"),
    (lambda d: d["results"]["static"].update(map_selection={"form": "model"}),
     "'results.static.map_selection.scores' is missing"),
])
def test_a_defective_params_json_is_an_error_naming_file_and_key(folder, change, message):
    _edit(folder / names.PARAMS_FILE, change)
    with pytest.raises(ParamsError) as info:
        read_fit(folder)
    assert str(info.value).startswith(f"{folder / names.PARAMS_FILE}: ")
    assert message in str(info.value)


def test_unreadable_files_are_errors_naming_them(folder):
    (folder / names.PARAMS_FILE).write_text("{not json")
    with pytest.raises(ParamsError, match=r"params\.json: line 1: not valid JSON"):
        read_fit(folder)
    (folder / names.FIT_ARTIFACTS_FILE).write_bytes(b"not hdf5")
    with pytest.raises(StageError, match=r"fit\.h5: not a readable HDF5 file"):
        read_fit_artifacts(folder)
    (folder / "empty").mkdir()
    with pytest.raises(ParamsError, match=r"empty: no params\.json here"):
        read_fit(folder / "empty")


def test_validate_json_reads_back_and_defects_name_file_and_key(folder):
    raw = json.loads((folder / names.VALIDATE_FILE).read_text())
    doc = read_validation(folder)
    assert doc.to_dict() == raw
    assert [r.kind for r in doc.runs] == ["rigid", "dynamic", "step", "tracking", "frf"]
    assert all(r.group == names.validate_group(i, r.file) for i, r in enumerate(doc.runs))
    path = folder / names.VALIDATE_FILE
    _edit(path, lambda d: d["runs"][0].pop("group"))
    with pytest.raises(StageError, match=rf"^{path}: 'runs\[0\]\.group' is missing$"):
        read_validation(folder)
    path.write_text(json.dumps(raw))
    with h5py.File(folder / names.VALIDATE_ARTIFACTS_FILE, "a") as h5:
        del h5[raw["runs"][3]["group"]]
    with pytest.raises(StageError, match=r"validate\.h5: group '003_tracking\.h5' of run 'tracking\.h5' is missing"):
        read_validation(folder)


def test_from_dict_round_trip_is_exact(default_result_folder):
    raw = json.loads((default_result_folder / names.PARAMS_FILE).read_text())
    again = FitDocument.from_dict(json.loads(json.dumps(FitDocument.from_dict(raw).to_dict())))
    assert again.to_dict() == raw


def test_stage_messages_and_reasons_are_written_in_the_campaigns_units(default_fit):
    """The stages word their messages and reasons in model.md's units; params.json says them in the
    campaign's (a rotary axis: µm -> mdeg, V -> N·m), values untouched."""

    from mill_ident.units import CampaignUnits

    result = default_fit.result
    rigid = result.stages["rigid"]
    worded = dataclasses.replace(rigid.result, message="residual 3 µm over 12 mm at 0.2 V",
                                 poorly_determined={"f_c": "only 0.2 V of it"})
    rotary = dataclasses.replace(result, units=CampaignUnits.parse("deg", "N m", "rotary"),
                                 stages={**result.stages, "rigid": dataclasses.replace(rigid, result=worded)})
    doc = FitDocument.from_result(rotary)
    assert doc.stages["rigid"].message == "residual 3 mdeg over 12 deg at 0.2 N·m"
    assert doc.poorly_determined["motor.f_c"] == "only 0.2 N·m of it"
    assert doc.params.motor == result.params.motor
    linear = FitDocument.from_result(dataclasses.replace(result, stages=rotary.stages))
    assert linear.stages["rigid"].message == "residual 3 µm over 12 mm at 0.2 V"


def test_results_are_the_stages_typed_fields(default_result_folder, default_fit):
    """params.json ``results``: the numbers the report and the CLI show, from the stages' typed
    fields, read back into the schema's dataclasses."""
    doc, stages = read_fit(default_result_folder), default_fit.result.stages
    ripple, rigid = stages["ripple"].result, stages["rigid"].result
    static, dynamic = stages["static"].result, stages["dynamic"].result
    assert [r.label for r in doc.results.ripple.runs] == [row.label for row in ripple.table] == list(ripple.runs_used)
    assert [r.resampled_residual_rms_V for r in doc.results.ripple.runs] == [
        ripple.diagnostics["resampled_residual_rms_V"][row.label] for row in ripple.table]
    assert doc.results.rigid == RigidShown(rigid.diagnostics["figure"]["velocity"],
                                           rigid.diagnostics["figure"]["velocity_relative_error_percent"])
    assert 0 < doc.results.rigid.velocity_relative_error_percent < 5
    assert not static.map_selection.reported and doc.results.static.map_selection is None
    shown = doc.results.dynamic
    assert shown.joint_cost == dynamic.joint_cost
    assert [dataclasses.astuple(r) for r in shown.runs] == [dataclasses.astuple(r) for r in dynamic.runs]
    assert shown.rms_position_error_mm == dynamic.rms_position_error_mm > 0
    (presliding,) = shown.runs_of("presliding")
    assert presliding.file == "presliding.h5" and len(presliding.burst_chi2) == 7 and presliding.n_statistics == 42
    # the dynamic stage's block of the first open-loop run's numbers at the top of diagnostics is gone
    raw = json.loads((default_result_folder / names.PARAMS_FILE).read_text())
    assert not {"rms_position_error_mm", "cost_mm2", "fraction_stuck"} & set(raw["diagnostics"]["dynamic"])
    assert list(raw["results"]) == ["ripple", "rigid", "static", "dynamic"]


def test_results_round_trip_with_a_map_selection_and_skipped_stages():
    """A static stage that chose among map forms, no ripple and no dynamic stage: ``results``
    holds the two that ran and reads back equal; a section of a skipped stage is refused."""
    results = FitResults(rigid=RigidShown("none: the simulated model diverged", None),
                         static=StaticShown(MapSelectionShown(
                             form="asymmetric", criterion="bic", reason="BIC lower by 14.2",
                             scores=(MapFormScore("model", 5, 0.0123, -310.5, -301.25),
                                     MapFormScore("asymmetric", 7, 0.0042, -330.0, -317.5)))))
    raw = json.loads(json.dumps(results.to_dict()))
    assert list(raw) == ["rigid", "static"]
    assert list(raw["static"]["map_selection"]["scores"]) == ["model", "asymmetric"]
    ran = {"ripple": False, "rigid": True, "static": True, "dynamic": False}
    assert read_results(Checker("p.json", ParamsError), {"results": raw}, ran) == results
    with pytest.raises(ParamsError, match=r"^p\.json: 'results\.static' is present, but stage 'static' was skipped$"):
        read_results(Checker("p.json", ParamsError), {"results": raw}, {**ran, "static": False})


def test_cli_and_report_show_the_map_selection_of_results(default_result_folder):
    """`static_map_lines` and the report's map-form table read ``results.static.map_selection``."""
    from mill_ident.cli.fit import static_map_lines
    from mill_ident.report.tables import static_map_tables

    doc = read_fit(default_result_folder)
    assert static_map_lines(doc) == []
    chosen = dataclasses.replace(doc, results=dataclasses.replace(doc.results, static=StaticShown(MapSelectionShown(
        "asymmetric", "aic", "AIC lower by 3.5", (MapFormScore("model", 5, 0.0123, -310.54, -301.25),
                                                 MapFormScore("asymmetric", 7, 0.0042, -314.04, -300.0))))))
    assert static_map_lines(chosen) == [
        "\nstatic map: asymmetric (AIC lower by 3.5)",
        "    model        k=5  RSS=0.0123 V²  AIC=-310.5  BIC=-301.2  (AIC chooses)",
        "  * asymmetric   k=7  RSS=0.0042 V²  AIC=-314.0  BIC=-300.0  (AIC chooses)"]
    (table,) = static_map_tables(SimpleNamespace(fit=chosen))
    assert table.title == "Static map form: asymmetric" and table.note == "AIC lower by 3.5"
    assert table.rows == (("model", "5", "0.0123", "-310.5", "-301.2"), ("asymmetric (chosen)", "7", "0.0042", "-314", "-300"))
    assert static_map_tables(SimpleNamespace(fit=doc)) == []
