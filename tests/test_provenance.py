"""params.json says where a result was computed (issue 28): the numerical libraries' versions, the
BLAS libraries and the kernels they chose, the CPU's SIMD level, in ``provenance.runtime.machine``,
read back as typed fields of the fit document's provenance."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numba
import numpy as np
import pytest
import scipy
from threadpoolctl import threadpool_info

from conftest import SHIPPED_OUTPUTS_GROUP
from mill_ident.errors import ParamsError
from mill_ident.schema.fit import BlasLibrary, FitDocument, MachineProvenance

GOLDEN_PARAMS = Path(__file__).resolve().parent / "golden" / "thesis-x" / "params.json"


def _golden() -> dict:
    return json.loads(GOLDEN_PARAMS.read_text(encoding="utf-8"))


def _with_machine(machine: dict) -> dict:
    """The golden params.json with ``provenance.runtime.machine`` set to ``machine``."""
    data = _golden()
    data["provenance"]["runtime"]["machine"] = machine
    return data


def test_the_machine_is_this_process():
    machine = MachineProvenance.current()
    assert (machine.numpy, machine.scipy, machine.numba) == (np.__version__, scipy.__version__, numba.__version__)
    blas = [info for info in threadpool_info() if info["user_api"] == "blas"]
    assert len(machine.blas) == len(blas) >= 1
    assert {(b.internal_api, b.version, b.architecture, b.num_threads) for b in machine.blas} == {
        (i["internal_api"], i["version"], i.get("architecture"), i["num_threads"]) for i in blas}
    simd = np.__config__.CONFIG["SIMD Extensions"]
    assert machine.simd_features == (*simd["baseline"], *simd["found"])
    assert machine.simd_level == machine.simd_features[-1]


def test_a_fit_document_keeps_the_machine_through_a_round_trip():
    machine = MachineProvenance(python="3.11.2", numpy="2.4.6", scipy="1.17.1", numba="0.68.1",
                                blas=(BlasLibrary("openblas", "0.3.30", "SkylakeX", 2),
                                      BlasLibrary("mkl", None, None, 1)),
                                simd_level="X86_V4", simd_features=("X86_V2", "X86_V3", "X86_V4"))
    doc = FitDocument.from_dict(_with_machine(machine.to_dict()))
    assert doc.provenance.machine == machine
    assert "machine" not in doc.provenance.runtime
    written = json.loads(json.dumps(doc.to_dict()))
    assert written["provenance"]["runtime"]["machine"] == {
        "python": "3.11.2", "numpy": "2.4.6", "scipy": "1.17.1", "numba": "0.68.1",
        "blas": [{"internal_api": "openblas", "version": "0.3.30", "architecture": "SkylakeX", "num_threads": 2},
                 {"internal_api": "mkl", "version": None, "architecture": None, "num_threads": 1}],
        "simd_level": "X86_V4", "simd_features": ["X86_V2", "X86_V3", "X86_V4"]}
    assert FitDocument.from_dict(written).provenance == doc.provenance


def test_a_document_written_before_the_machine_was_recorded_reads_with_none():
    data = _golden()
    del data["provenance"]["runtime"]["machine"]  # as params.json was written before the block existed
    doc = FitDocument.from_dict(data)
    assert doc.provenance.machine is None
    assert "machine" not in doc.to_dict()["provenance"]["runtime"]


@pytest.mark.parametrize(("change", "message"), [
    (lambda m: m.pop("scipy"), "'provenance.runtime.machine.scipy' is missing"),
    (lambda m: m.update(cpu="zen"), "'provenance.runtime.machine.cpu' is not a known key; expected one of blas, "
                                    "numba, numpy, python, scipy, simd_features, simd_level"),
    (lambda m: m["blas"][0].update(num_threads="2"), "'provenance.runtime.machine.blas[0].num_threads' must be"),
    (lambda m: m["blas"][0].update(architecture=7),
     "'provenance.runtime.machine.blas[0].architecture' must be a string or null, got 7"),
    (lambda m: m.update(blas=["openblas"]), "'provenance.runtime.machine.blas[0]' must be an object {internal_api, "
                                            "version, architecture, num_threads}, got str"),
    (lambda m: m.update(simd_features=["X86_V2", 3]), "'provenance.runtime.machine.simd_features' must be a list of "
                                                      "strings"),
])
def test_a_defective_machine_block_is_an_error_naming_the_key(change, message):
    machine = MachineProvenance.current().to_dict()
    change(machine)
    with pytest.raises(ParamsError) as raised:
        FitDocument.from_dict(_with_machine(machine))
    assert str(raised.value).startswith(f"params.json: {message}"), str(raised.value)


@pytest.mark.xdist_group(SHIPPED_OUTPUTS_GROUP)
def test_the_fit_records_its_machine_and_the_golden_comparison_leaves_it_out(shipped_outputs):
    from golden_compare import compare

    raw = json.loads((shipped_outputs / "params.json").read_text(encoding="utf-8"))
    machine = raw["provenance"]["runtime"]["machine"]
    assert machine == MachineProvenance.current().to_dict()  # sorted: the same whatever loaded first
    assert all(isinstance(b["architecture"], str) and b["num_threads"] >= 1 for b in machine["blas"])
    other = json.loads(json.dumps(raw))
    other["provenance"]["runtime"]["machine"] = dataclasses.replace(
        MachineProvenance.current(), blas=(BlasLibrary("openblas", "0.3.30", "Sandybridge", 1),),
        simd_level="X86_V2").to_dict()
    assert compare(raw, other) == []
