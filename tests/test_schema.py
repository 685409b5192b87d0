"""The output documents (mill_ident.schema): what the stages write reads back, and every defect
of a document is an error naming the file and the key, never a guess."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from mill_ident.errors import MillIdentError, ParamsError, StageError
from mill_ident.model.registry import PARAMETERS
from mill_ident.schema import names, read_fit, read_fit_artifacts, read_validation, write_fit
from mill_ident.schema.fit import DOCUMENT_KEYS, FitDocument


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
    assert [r.kind for r in doc.runs] == ["rigid", "dynamic", "step", "tracking"]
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
    import dataclasses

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
