"""The dynamic stage's settings (`DynamicSettings`), apart from the stage so that building them,
a `FitConfig` or a fit config file's ``[dynamic]`` table does not load numba.

The stage itself is `mill_ident.identify.dynamic.fit_dynamic` (dissertation 2.5.3, eq. 33, 38).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..units import DAC_BITS, SUBSTEPS_DEFAULT
from ._settings import CheckedSettings, InvalidSetting, setting
from .pso import SwarmSettings


@dataclass(frozen=True)
class DynamicSettings(CheckedSettings):
    """Settings of the dynamic stage.

    sigma0_bounds: search range of the bristle stiffness, V/mm. The default [1, 2000] spans
        pre-sliding displacements (a0+a1)/sigma0 from ~0.2 µm to ~0.4 mm.
    sigma1_bounds: search range of the bristle damping, V s/mm.
    a3_dyn_bounds: search range of the negative-direction excess a3', V; None: [0, a0 + a1]
        of the static stage (at most doubling the breakaway force in the negative direction).
    swarm: the particle swarm (`SwarmSettings`, eq. 34-36; 20 particles and 200 iterations in
        the dissertation).
    presliding_particles, presliding_iterations: with a presliding run the swarm only screens
        (each particle a closed-loop replay; the polish finishes): at most this many particles
        and iterations of ``swarm``, without its stall stop.
    members: M, closed-loop replays per candidate of a presliding run (common random numbers).
    final_members: M of the last round (more members smooth the cost the polish ends on: the
        fit's scatter over common-random-number draws halves from 4 to 8).
    weight_members: independent replays that give the weights and the score covariance.
    noise_std_V: process-noise level of the presliding replays, V per sample; None: estimated
        per run (EKF maximum likelihood, `model.ensemble.estimate_process_noise`).
    release_static: refine a0 and a1 with the static stage's result as a Gaussian prior (its
        estimate and standard deviation) inside a band; None: only with a presliding run. Off
        by default: on the twins it moved them away from the truth as often as towards it and
        did not improve sigma0, sigma1 (experiments/README.md, "Dynamic stage recovery").
    release_band_se: half-width of that band, in the static stage's standard deviations.
    dac_bits: the rig's DAC word length in the presliding replays (0: none).
    swarm_search: run the swarm (unless `fit_dynamic` gets a ``start``); False starts the polish
        from the seed particle.
    polish: least-squares polish after the swarm. polish_max_nfev: its evaluation budget.
    rounds: with a presliding run, at most this many rounds of (noise level, weights and
        open-loop normalisations at the current estimate; polish from it). The EKF's level
        depends on the estimate it is taken at, so interim rounds on the quick level (drift
        held at `presliding.QUICK_DRIFT_STD_V`; M members, forward differences, a short
        budget) follow while it moves by more than `dynamic.QUICK_ROUND_TOLERANCE`; the last round
        runs on the full level with ``final_members`` and central differences.
    estimate_drift: the full level estimates the EKF's drift jointly with the white level (about
        ten times the filter passes; the quick level is 20-50 % low on the study's twins);
        False keeps the quick one.
    substeps: integrator sub-steps per sample (the same scheme as the twin and validation).
    log_sigma0: let the swarm search log10(sigma0) instead of sigma0 (the position responds to
        1/sigma0, so a log axis spreads the particles evenly over pre-sliding displacements).
    seed_particle: start one particle at a physical guess (sigma0 = (a0+a1)/1 µm, critically
        damped bristles, a3' = the static a3), clipped into the box.
    initial_velocity: "zero" (the run starts at rest, as the dynamic experiment does) or
        "encoder" (slope of a line through the first ``initial_velocity_samples`` positions).
    initial_velocity_samples: samples used by "encoder".
    stuck_speed_mm_s: |v| below which a simulated sample counts as stuck (diagnostics).
    sensitivity_step: relative parameter change of the sensitivity report and of the open-loop
        runs' Jacobian (0.1 = +-10 %).
    threads: numba threads for the stage's parallel kernels (None: numba's current setting), at
        most numba's pool size (`model.threads.thread_limit`); restored afterwards
        (`model.threads.numba_threads`).
    """

    sigma0_bounds: tuple[float, float] = setting((1.0, 2000.0), "interval", minimum=0.0, strict_minimum=True)
    sigma1_bounds: tuple[float, float] = setting((0.0, 5.0), "interval", minimum=0.0)
    a3_dyn_bounds: tuple[float, float] | None = setting(None, "interval", optional=True, minimum=0.0)
    swarm: SwarmSettings = setting(SwarmSettings(), "type", kind=SwarmSettings)
    presliding_particles: int = setting(12, "int", minimum=2)
    presliding_iterations: int = setting(20, "int", minimum=1)
    members: int = setting(4, "int", minimum=1)
    final_members: int = setting(8, "int", minimum=1)
    weight_members: int = setting(48, "int", minimum=8)
    noise_std_V: float | None = setting(None, "float", optional=True, minimum=0.0)
    release_static: bool | None = setting(False, "bool", optional=True)
    release_band_se: float = setting(5.0, "float", minimum=0.0, strict_minimum=True)
    dac_bits: int = setting(DAC_BITS, "int", minimum=0)
    swarm_search: bool = setting(True, "bool")
    polish: bool = setting(True, "bool")
    polish_max_nfev: int = setting(25, "int", minimum=1)
    rounds: int = setting(5, "int", minimum=1)
    estimate_drift: bool = setting(True, "bool")
    substeps: int = setting(SUBSTEPS_DEFAULT, "int", minimum=1)
    log_sigma0: bool = setting(True, "bool")
    seed_particle: bool = setting(True, "bool")
    initial_velocity: str = setting("zero", "choice", choices=("zero", "encoder"))
    initial_velocity_samples: int = setting(20, "int", minimum=2)
    stuck_speed_mm_s: float = setting(0.1, "float", minimum=0.0)
    sensitivity_step: float = setting(0.1, "float", minimum=0.0, maximum=1.0, strict_minimum=True,
                                      strict_maximum=True)
    threads: int | None = setting(None, "int", optional=True, minimum=1)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.threads is not None:
            # numba loads only for a thread count: its pool size is the most there is
            from ..model.threads import thread_limit

            limit = thread_limit()
            if self.threads > limit:
                raise InvalidSetting(type(self).__name__, "threads", f"must be <= {limit} (numba's thread pool, "
                                                                     f"NUMBA_NUM_THREADS), got {self.threads!r}")
