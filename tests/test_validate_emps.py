"""Validation on real data: the EMPS benchmark's pulses run replayed in closed loop (pv controller).

The model is fitted on DATA_EMPS.mat by the rigid stage and compared with the published
reference parameters (docs/model.md EMPS table) on the validation run DATA_EMPS_PULSES.mat.
Both .mat files are shipped in datasets/EMPS; each campaign is built in tmp_path from one of them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from mill_ident.campaign import load_campaign
from mill_ident.identify.rigid import fit_rigid
from mill_ident.model.params import MotorParams, Params
from mill_ident.validate import validate_campaign

EMPS = Path(__file__).resolve().parents[1] / "datasets" / "EMPS"

#: docs/model.md, EMPS table: IDIM-LS of Janot, Gautier & Brunot (2019) in V, mm, s.
PUBLISHED = Params(campaign="EMPS published", motor=MotorParams(K=369.58, c_v=0.0057895, f_c=0.58018,
                                                                 offset=-0.090035))

RUN_TOML = """
[[runs]]
file = "{file}"
kind = "rigid"
columns = {{ t = "t", u = "vir", x = "qm", r = "qg" }}
scale = {{ x = 1000.0, r = 1000.0 }}
controller = {{ type = "pv", kp = 160.18, kv = 0.24345 }}
"""


def _campaign(folder: Path, file: str):
    folder.mkdir()
    shutil.copyfile(EMPS / file, folder / file)
    (folder / "campaign.toml").write_text(f'name = "EMPS {file}"\naxis = "EMPS"\n' + RUN_TOML.format(file=file))
    return load_campaign(folder)


@pytest.fixture(scope="module")
def emps(tmp_path_factory):
    root = tmp_path_factory.mktemp("emps")
    estimation = _campaign(root / "estimation", "DATA_EMPS.mat")
    validation = _campaign(root / "validation", "DATA_EMPS_PULSES.mat")
    identified = Params(campaign="EMPS identified", motor=fit_rigid(estimation.runs_of("rigid")).motor)
    results = {name: validate_campaign(validation, p) for name, p in
               (("identified", identified), ("published", PUBLISHED))}
    return identified, results


def test_emps_pulses_replay_identified_vs_published(emps):
    identified, results = emps
    rows = {name: res.runs[0] for name, res in results.items()}
    for name, run in rows.items():
        motor = results[name].provenance["params"]["motor"]
        print(f"EMPS pulses, {name} (K {motor['K']:.2f}, c_v {motor['c_v']:.6f}, f_c {motor['f_c']:.4f}, "
              f"offset {motor['offset']:.5f}): fit e {run.e.fit_percent:.3f} %, fit x {run.x.fit_percent:.4f} %, "
              f"fit u {run.u.fit_percent:.2f} %, rmse x {run.x.rmse * 1000:.1f} µm")
    for run in rows.values():
        # closed-loop replay of 24.8 s with the pv controller; fit_percent is on e = r - x
        assert run.replay.mode == "closed_loop" and run.fit_signal == "e"
        assert run.replay.t[-1] == pytest.approx(24.84, abs=0.01)
        assert run.e.fit_percent > 80.0
        assert run.x.fit_percent > 99.8
        assert run.u.fit_percent > 55.0
    assert rows["identified"].fit_percent >= rows["published"].fit_percent - 1.0
    assert rows["identified"].x.fit_percent >= rows["published"].x.fit_percent - 1.0
