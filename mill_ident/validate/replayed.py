"""A logged run replayed on an identified plant, as it was done (dissertation 2.6): `Replay`, `replay_run`.

The simulation itself is `mill_ident.model.replay.simulate_run` (its module docstring gives
the rules: open or closed loop, compensation source, initial state, drive limit, known load).
A replay sees the rig as ideal (no DAC quantisation, no noise) except for the encoder
resolution when one is given and the drive's limit (the run's ``u_limit``). `replay` scores
replays; the adequacy tests (`run_adequacy`, `frf_point`, `residuals`) read them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..campaign.model import Run
from ..model.params import Params
from ..model.replay import simulate_run
from ..model.simulate import LoopSettings
from ..units import SUBSTEPS_DEFAULT


@dataclass(frozen=True, eq=False)
class Replay:
    """Measured and replayed signals of one run, sample by sample (t s, x and r mm, u V)."""

    t: np.ndarray
    x_measured: np.ndarray
    x_replayed: np.ndarray  # as the encoder reads it (closed loop; an open-loop free run has no encoder)
    u_measured: np.ndarray
    u_replayed: np.ndarray  # the command the replay sent, less any known load (= u_measured open loop)
    r: np.ndarray | None
    u_comp_replayed: np.ndarray | None  # V, feedforward part of u_replayed (closed loop)
    u_comp_measured: np.ndarray | None  # V, the run's logged feedforward, when it has one
    mode: str  # "closed_loop" or "open_loop"
    compensation_source: str  # "logged" (the run's u_comp), "model" (params as feedforward) or "none"
    sample_time: float  # s
    x0: float  # mm, initial position of the replay
    v0: float  # mm/s, initial velocity of the replay


def replay_run(run: Run, params: Params, *, encoder_resolution: float = 0.0, dac_bits: int = 0,
               substeps: int = SUBSTEPS_DEFAULT) -> Replay:
    """Simulate ``params`` through ``run`` as the run was done (`model.replay.simulate_run`).

    ``encoder_resolution`` (mm per count, 0: none), ``dac_bits`` (0: none) and ``substeps``
    set the replayed rig; the drive saturates at the run's ``u_limit`` (V, campaign.toml: the
    run's, else the campaign's), else units.U_SATURATION_V (10 V). A closed-loop run of a
    campaign with a known load is replayed against it: the replayed controller's command
    drives the plant as command - u_load, with u_load evaluated on the run's logged x
    (``run.u_load``; a first-order approximation, `model.replay` module docstring), and
    ``u_replayed`` is that effective command, like the run's ``u``. Raises StageError
    when the run or the parameters cannot be replayed.
    """
    # simulate_run saturates the drive at the run's u_limit, else the rig's 10 V (issue 14)
    rig = LoopSettings(encoder_resolution=encoder_resolution, dac_bits=dac_bits, substeps=substeps)
    sim = simulate_run(run, params, rig=rig)
    return Replay(t=run.t, x_measured=run.x, x_replayed=sim.x, u_measured=run.u, u_replayed=sim.u, r=run.r,
                  u_comp_replayed=sim.u_comp, u_comp_measured=run.u_comp, mode=sim.mode,
                  compensation_source=sim.compensation_source, sample_time=sim.sample_time, x0=sim.x0, v0=sim.v0)
