"""Honest intervals: a parametric bootstrap of the whole identification (issue 10, campaign-format.md).

The interval of a parameter must follow the noise's correlation in time and the errors an
earlier stage hands on to a later one (K and the static map into sigma0 and sigma1). Both
come for free when the whole campaign is made again and the stages re-run on it:

1. **Noise level.** The process disturbance d (V per sample, eq. 14) is estimated from the
   closed-loop runs at constant speed (``static``, and ``ripple`` with its load): replayed
   without noise at the identified parameters, a run's command differs from the logged one
   by the loop's answer to d. Below ``noise_band_hz`` the controller cancels d almost
   sample by sample, while the encoder's quantisation lands mostly above it. The level is
   the q whose simulated residual (the run with q * xi, xi standard normal, against the
   noise-free replay, both through the encoder and DAC) has the logged residual's variance
   in that band, solved by three fixed-point steps q <- q sqrt(var_logged / var_sim(q)).
   The campaign's level is the median over those runs (each run's is in the diagnostics).
   **Spectrum** (``noise_spectrum = "shaped"``, the default): a real rig's residual is not
   white. On EMPS most of it lies below 1 Hz, where a white d of the matched level has a
   sixteenth of its power (and ten times its power above 50 Hz); the replicates then scatter
   c_v, f_c and the offset by a quarter to a third of what the residual's correlation allows
   (the Newey-West standard deviations, experiments/README.md "EMPS"). So each run's d is
   given octave-band gains (`noise_shape`) by `_SHAPE_ITERATIONS` fixed-point steps that
   match the simulated residual's power to the logged one's in every band where the loop
   passes d to u (`run_noise_gains`); the campaign's gains are the median per band, and its
   level the median of the runs' shaped levels. On the twin (white d) the gains come out 1
   within 2 %.
   Runs with large nonlinear responses (stick-slip, pre-sliding) are not used: one noise
   draw moves a slip by whole samples there, so their residual variance says little.
2. **Replicates.** Replicate i re-simulates every run the re-fitted stages use as it was
   done (`mill_ident.model.replay.simulate_run`: its logged reference and controller in
   closed loop, its logged command in open loop, the campaign's encoder and the DAC) at the
   identified parameters (`run_params`: the static stage's a3 for the runs that stage and
   the rigid one read, the dynamic stage's a3_dyn for its own), with fresh noise of that
   level and spectrum (`NoiseLevel.sample`; and a ripple jog's constant load, estimated as
   the replay's mean command residual), and re-runs the stages rigid, static and dynamic on
   it through the stage runner `pipeline.fit` hands in (`StageRunner`: the pipeline's
   `point_fit`), with the point fit's settings and its own seed (`replicate_config`). The
   dynamic stage runs as in the point fit, swarm included (its optimiser scatter is part of
   the point estimate's error, so the replicates must carry it too), with two savings: the process
   noise of its ensembles is fixed at the point fit's estimate, and its own covariance,
   which the replicates replace, is skipped. The ripple stage is re-run only with
   ``ripple = true``; otherwise its point result is reused (its estimation error moves K,
   a0, a1 and v0 by under 6 % of their spread, experiments/README.md).
3. **Intervals** from the replicates (`intervals.bootstrap_interval`: basic bootstrap with
   Student-t widths, see that module), for every parameter a re-run stage estimates. The
   rigid stage's c_v and f_c are its Coulomb + viscous summary of a plant whose friction
   is the LuGre set: the simulation does not read them, so their replicates scatter about
   a2 and the map, not about the point; they get the replicates' spread about the point
   without the pivot. A parameter the bootstrap does not re-estimate (the ripple period
   without ``ripple``) keeps a stage's own interval, else the normal interval of its
   standard deviation, and the method string says which.

Seeds: replicate i draws run j's noise from ``SeedSequence(seed, spawn_key=(4, i, 0, j))``
and seeds its stages with ``SeedSequence(seed, spawn_key=(4, i, 1))`` (the point fit's
stages use children 0-3). A replicate therefore depends on the seed and its index only:
the intervals are the same for any number of workers or threads. Replicates run on a thread
pool of ``workers`` threads (None: every core); each thread sets its numba threads to 1 so
the swarm kernels (compiled ``nogil``) run side by side instead of competing for the cores.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable, Mapping, Protocol

import numba
import numpy as np
from scipy import signal

from ..campaign.model import Campaign, Run
from ..errors import MillIdentError, StageError
from ..model import replay
from ..model.params import Params
from ..model.registry import PARAMETERS, ParameterSpec
from ..model.simulate import LoopSettings
from ..model.threads import numba_threads, single_thread_blas
from ..schema import names
from . import noise_shape
from .interval_settings import MIN_REPLICATES, IntervalSettings
from .intervals import bootstrap_interval, normal_interval
from .result import STAGE_NAMES, StageResult

if TYPE_CHECKING:
    from .pipeline import FitConfig, FitResult

#: Probability of every interval (campaign-format.md).
LEVEL = 0.95
#: spawn_key prefix of the replicates' streams: the point fit's stages use 0..3.
REPLICATE_STREAM = len(STAGE_NAMES)
#: Run kinds whose runs each stage reads (what a replicate must re-simulate).
STAGE_RUN_KINDS = {"ripple": ("ripple",), "rigid": ("rigid",), "static": ("static",),
                   "dynamic": ("dynamic", "presliding")}
#: Closed-loop runs at constant speed: the noise level is estimated on these.
STEADY_KINDS = ("static", "ripple")
#: Parameters that never get an interval (set, not fitted).
_NOT_FITTED = tuple(p for p in PARAMETERS if p.stage == "chosen")
#: Share of a run left out at its start (the jog's ramp) when estimating the noise level.
_SKIP_FRACTION = 0.1
_NOISE_ITERATIONS = 3
_SHAPE_ITERATIONS = 4

#: progress(done, total) as replicates finish.
Progress = Callable[[int, int], None]


class StageRunner(Protocol):
    """What re-runs the stages on a replicate's campaign: the pipeline's `point_fit`, handed in by
    `pipeline.fit` (so this module never imports the pipeline).

    Called as ``refit(campaign, config, reuse=..., start=..., replicate=True)`` with
    campaign: the replicate's campaign (`replicate_campaign`); config: its settings
    (`replicate_config` with the replicate's seed, `replicate_seed`); reuse: stage name -> the
    point fit's result to take instead of re-running that stage; start: the point fit's
    parameters, whose sigma0, sigma1 and a3_dyn warm-start the dynamic stage's polish instead
    of its swarm (``IntervalSettings.warm_start``), else None; replicate: True, the dynamic
    stage skips its own covariance and intervals. Returns the replicate's `FitResult` without
    an interval step (its ``params`` are read); raises a `MillIdentError` when a stage refuses
    the replicate's data.
    """

    def __call__(self, campaign: Campaign, config: "FitConfig", *, reuse: Mapping[str, StageResult] | None,
                 start: Params | None, replicate: bool) -> "FitResult":
        ...


@dataclass(frozen=True)
class NoiseLevel:
    """The process disturbance a replicate carries.

    noise_std_V: V per sample (eq. 14 d), the standard deviation of the disturbance of every
        re-simulated run.
    per_run: file -> the level estimated on that run alone (the runs it was estimated on).
    loads_V: file -> a constant load (V) of a ripple jog, added to its noise.
    source: one line: which runs, how.
    band_edges_hz, band_gains: the disturbance's spectral shape (`noise_shape`: octave bands,
        Hz, and one amplitude gain per band); empty: white.
    white_std_V: the white level the shape was fitted from (the level of a white disturbance;
        None when white).
    """

    noise_std_V: float
    per_run: Mapping[str, float]
    loads_V: Mapping[str, float]
    source: str
    band_edges_hz: tuple[float, ...] = ()
    band_gains: tuple[float, ...] = ()
    white_std_V: float | None = None

    def sample(self, xi: np.ndarray, sample_time_s: float) -> np.ndarray:
        """The disturbance (V, one per sample) made from standard normal ``xi``: shaped, at ``noise_std_V``."""
        if not self.band_gains:
            return self.noise_std_V * np.asarray(xi, dtype=float)
        edges = np.asarray(self.band_edges_hz)
        gains, _ = noise_shape.normalise(edges, np.asarray(self.band_gains), sample_time_s, len(xi))
        return self.noise_std_V * noise_shape.shape_noise(xi, sample_time_s, edges, gains)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"noise_std_V": self.noise_std_V, "per_run": dict(self.per_run), "loads_V": dict(self.loads_V),
                "source": self.source, "spectrum": "shaped" if self.band_gains else "white",
                "band_edges_hz": list(self.band_edges_hz), "band_gains": list(self.band_gains),
                "white_std_V": self.white_std_V}


@dataclass(frozen=True, eq=False)
class BootstrapResult:
    """The replicates of a parametric bootstrap and the intervals from them.

    replicates: qualified name ("friction.sigma0") -> every replicate's estimate in replicate
        order (NaN where the replicate failed).
    failed: replicate index -> why the replicate failed (a stage refused its data).
    noise: the `NoiseLevel` the replicates were made with. stages: the stages re-run.
    seconds: wall time of the whole bootstrap.
    """

    replicates: Mapping[str, np.ndarray]
    failed: Mapping[int, str]
    noise: NoiseLevel
    stages: tuple[str, ...]
    requested: int
    seconds: float = 0.0

    @property
    def n_used(self) -> int:
        """Replicates that succeeded."""
        return self.requested - len(self.failed)


@dataclass(frozen=True, eq=False)
class IntervalsResult:
    """What the interval step adds to a fit.

    block: params.json ``intervals`` ({"level", "method", <section>: {<name>: [low, high]}}; {}
        when none is known). bootstrap: the replicates (None without a bootstrap).
    diagnostics: JSON-ready details (noise level, replicates used and failed, stages re-run).
    poorly_determined: "<section>.<name>" -> why, for the parameters the intervals show the
        campaign does not determine (`bootstrap_flags`), beside those the stages flag.
    seconds: wall time of the interval step.
    fallback: why a bootstrap that was asked for did not run (the intervals are then the
        "delta" ones); "" when it ran or was not asked for. Also ``diagnostics["fallback"]``.
    """

    block: Mapping[str, Any]
    bootstrap: BootstrapResult | None = None
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    poorly_determined: Mapping[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    fallback: str = ""

    def artifacts(self) -> dict[str, np.ndarray]:
        """fit.h5 datasets: ``intervals/replicates/<section>.<name>`` per re-estimated parameter."""
        if self.bootstrap is None:
            return {}
        return {names.interval_replicates(*key.split(".")): np.asarray(values, dtype=float)
                for key, values in self.bootstrap.replicates.items()}


# --- the rig and the noise --------------------------------------------------------------------

def campaign_rig(campaign: Campaign) -> LoopSettings:
    """The simulated rig of a campaign's replicates: its encoder resolution (0 when not stated), the default DAC."""
    resolution = campaign.encoder_resolution
    return LoopSettings(encoder_resolution=float(resolution) if resolution else 0.0)


def _encoder(x: np.ndarray, resolution: float) -> np.ndarray:
    """The encoder's reading of x (mm): rounded to whole counts, as the closed-loop kernel does."""
    if resolution <= 0:
        return np.asarray(x, dtype=float).copy()
    return np.floor(np.asarray(x, dtype=float) / resolution + 0.5) * resolution


def _lowpass(band_hz: float, sample_time_s: float) -> np.ndarray:
    nyquist = 0.5 / sample_time_s
    return signal.butter(4, min(band_hz / nyquist, 0.4), output="sos")


def run_params(params: Params, kind: str) -> Params:
    """The parameters a replicate simulates a run of ``kind`` with.

    The plant has one asymmetry term; the simulation takes a3_dyn where the dynamic stage
    gave one (eq. 38). A run the dynamic stage does not read (static, rigid, ripple) is
    made with the static stage's a3 instead, so that each stage's replicates scatter about
    that stage's own estimate.
    """
    fr = params.friction
    if kind in STAGE_RUN_KINDS["dynamic"] or fr is None or fr.a3_dyn is None:
        return params
    return params.with_(friction=replace(fr, a3_dyn=fr.a3))


def simulated_parameters(params: Params) -> frozenset[str]:
    """Qualified names of the parameters a replicate's simulation reads (`model.simulate.plant_arrays`).

    With a friction section the plant's friction is the LuGre set, and the rigid stage's
    c_v and f_c (its Coulomb + viscous summary of it) are not simulated; without one they are.
    """
    names_read = {"motor.K", "motor.offset", "ripple.period"}
    if params.friction is None:
        names_read |= {"motor.c_v", "motor.f_c"}
    else:
        names_read |= {p.qualified for p in PARAMETERS if p.section == "friction"}
    return frozenset(names_read)


def run_noise_level(run: Run, params: Params, *, rig: LoopSettings, band_hz: float,
                    xi: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(noise level V per sample, constant load V, the noise-free replay's command V) of one
    closed-loop run (module docstring, step 1).

    params: the plant to replay (`run_params` of the run's kind). xi: standard normal numbers,
    one per sample (common to the fixed-point steps). The load is estimated for a run whose
    manifest states one (a ripple jog), else 0.
    """
    noise_free = np.zeros(run.n_samples)
    load = 0.0
    base = replay.simulate_run(run, params, rig=rig)
    if run.load is not None:
        load = float(np.mean((np.asarray(run.u) - base.u)[run.n_samples // 2:]))
        noise_free = np.full(run.n_samples, load)
        base = replay.simulate_run(run, params, rig=rig, process_noise_V=noise_free)
    sos = _lowpass(band_hz, base.sample_time)
    skip = int(_SKIP_FRACTION * run.n_samples)

    def band_variance(u: np.ndarray) -> float:
        return float(np.var(signal.sosfiltfilt(sos, u - base.u)[skip:]))

    logged = band_variance(np.asarray(run.u, dtype=float))
    if not logged > 0:
        return 0.0, load, base.u
    # first guess: the loop cancels d in the band, so the residual is d low-passed
    q = math.sqrt(logged * 0.5 / (base.sample_time * band_hz))
    for _ in range(_NOISE_ITERATIONS):
        sim = replay.simulate_run(run, params, rig=rig, process_noise_V=noise_free + q * xi)
        simulated = band_variance(sim.u)
        if not simulated > 0:
            break
        q *= math.sqrt(logged / simulated)
    return float(q), load, base.u


def run_noise_gains(run: Run, params: Params, *, rig: LoopSettings, edges_hz: np.ndarray, level_V: float,
                    load_V: float, base_u: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, float]:
    """(band gains, level V per sample) of one closed-loop run's shaped disturbance (module docstring,
    step 1): the gains (`noise_shape`) normalised on this run, NaN for a band above its Nyquist
    frequency, and the level that goes with them.

    level_V: the run's white level (`run_noise_level`), the starting point; load_V its constant
    load; base_u the noise-free replay's command (V, `run_noise_level`'s). Each of
    `_SHAPE_ITERATIONS` steps simulates the run with the shaped disturbance and
    multiplies every band's gain by the root of the logged over the simulated residual power
    in the band (a step's factor kept within 1/10 .. 10), where the loop passes d to the command
    (`noise_shape.MIN_COHERENCE`); the other bands take their nearest such band's gain.
    """
    T = run.sample_time
    skip = int(_SKIP_FRACTION * run.n_samples)
    logged = noise_shape.band_powers((np.asarray(run.u, dtype=float) - base_u)[skip:], T, edges_hz)
    gains = np.ones(len(edges_hz) - 1)
    seen = np.fft.rfftfreq(run.n_samples - skip, T)
    present = np.array([np.any((seen >= lo) & (seen < hi)) for lo, hi in zip(edges_hz[:-1], edges_hz[1:])])
    present[-1] |= np.any(seen >= edges_hz[-2])
    passed = present
    for _ in range(_SHAPE_ITERATIONS):
        d = level_V * noise_shape.shape_noise(xi, T, edges_hz, gains)
        sim = replay.simulate_run(run, params, rig=rig, process_noise_V=d + load_V)
        residual = (sim.u - base_u)[skip:]
        simulated = noise_shape.band_powers(residual, T, edges_hz)
        coherence = noise_shape.band_coherence(d[skip:], residual, T, edges_hz)
        passed = present & (np.nan_to_num(coherence) >= noise_shape.MIN_COHERENCE)
        usable = passed & (simulated > 0) & (logged > 0)
        gains[usable] *= np.sqrt(np.clip(logged[usable] / simulated[usable], 0.01, 100.0))
    gains = noise_shape.fill_from_neighbours(gains, passed)
    gains, rms = noise_shape.normalise(edges_hz, gains, T, run.n_samples)
    return np.where(present, gains, np.nan), level_V * rms


def campaign_edges(runs: list[Run]) -> np.ndarray:
    """The octave bands of a campaign's noise shape: from the shortest sample time's Nyquist
    frequency down to the coarsest Welch resolution among ``runs`` (`noise_shape.octave_edges`)."""
    skip = [int(_SKIP_FRACTION * r.n_samples) for r in runs]
    return noise_shape.octave_edges(0.5 / min(r.sample_time for r in runs),
                                    max(noise_shape.bin_width_hz(r.sample_time, r.n_samples - k)
                                        for r, k in zip(runs, skip)))


def estimate_noise_level(campaign: Campaign, params: Params, *, rig: LoopSettings, band_hz: float = 20.0,
                         seed: int = 0, spectrum: str = "shaped") -> NoiseLevel:
    """The process-noise level of a campaign at the identified ``params`` (module docstring, step 1).

    Uses the closed-loop ``static`` and ``ripple`` runs; without any, every closed-loop run.
    spectrum: "shaped" also fits the disturbance's band gains on each run (`run_noise_gains`)
    and takes their median per band; "white" stops at the white level.
    Raises StageError when the campaign has no closed-loop run to measure it on.
    """
    closed = [(j, r) for j, r in enumerate(campaign.runs) if replay.is_closed_loop(r)]
    steady = [(j, r) for j, r in closed if r.kind in STEADY_KINDS]
    used = steady or closed
    if not used:
        raise StageError("the bootstrap needs the process-noise level, measured on a closed-loop run; "
                         "the campaign has none")
    per_run: dict[str, float] = {}
    loads: dict[str, float] = {}
    draws: dict[str, np.ndarray] = {}
    bases: dict[str, np.ndarray] = {}
    for j, run in used:
        xi = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(REPLICATE_STREAM + 1, j))) \
            .standard_normal(run.n_samples)
        q, load, base_u = run_noise_level(run, run_params(params, run.kind), rig=rig, band_hz=band_hz, xi=xi)
        per_run[run.file], draws[run.file], bases[run.file] = q, xi, base_u
        if run.load is not None:
            loads[run.file] = load
    # ripple jogs not measured (never: they are steady) keep no load
    level = float(np.median(list(per_run.values())))
    kinds = sorted({r.kind for _, r in used})
    source = (f"median over {len(used)} closed-loop {'/'.join(kinds)} run(s) of the white disturbance whose "
              f"simulated command residual below {band_hz:g} Hz matches the logged one")
    runs = [r for _, r in used if r.n_samples - int(_SKIP_FRACTION * r.n_samples) >= noise_shape.MIN_SAMPLES]
    if spectrum == "white" or not runs:
        if spectrum != "white":
            source += (f"; white: no run is long enough for its spectrum ({noise_shape.MIN_SAMPLES} samples "
                       "after the start left out)")
        return NoiseLevel(noise_std_V=level, per_run=per_run, loads_V=loads, source=source)
    edges = campaign_edges(runs)
    fitted = [run_noise_gains(run, run_params(params, run.kind), rig=rig, edges_hz=edges, level_V=per_run[run.file],
                              load_V=loads.get(run.file, 0.0), base_u=bases[run.file], xi=draws[run.file])
              for run in runs]
    table = np.array([gains for gains, _ in fitted])
    shaped = {run.file: q for run, (_, q) in zip(runs, fitted)}
    gains = np.array([np.nanmedian(col) if np.any(np.isfinite(col)) else 1.0 for col in table.T])
    reference = min(runs, key=lambda r: r.sample_time)
    gains, _ = noise_shape.normalise(edges, gains, reference.sample_time, reference.n_samples)
    source += (f"; shaped: the median over {len(runs)} of those runs of the gains in {len(gains)} octave bands "
               f"(0-{edges[1]:.3g} Hz up to {edges[-1]:.3g} Hz) whose simulated residual has the logged one's "
               "spectrum")
    # the level of the shape is the shaped runs'; a run too short for a spectrum shows its white level
    return NoiseLevel(noise_std_V=float(np.median(list(shaped.values()))), per_run={**per_run, **shaped},
                      loads_V=loads, source=source, band_edges_hz=tuple(float(e) for e in edges),
                      band_gains=tuple(float(g) for g in gains), white_std_V=level)


# --- one replicate ----------------------------------------------------------------------------

def replicate_campaign(campaign: Campaign, params: Params, noise: NoiseLevel, *, rig: LoopSettings,
                       kinds: tuple[str, ...], seed: int, index: int) -> Campaign:
    """Replicate ``index`` of ``campaign``: every run of ``kinds`` made again at ``params`` with fresh noise.

    Each run is simulated with `run_params` of its kind.
    A closed-loop run gets the simulated command and encoder reading; an open-loop run keeps
    its logged command and gets the simulated encoder reading. Other runs are kept as logged
    (the stages re-run do not read them). Manifest, files and run order are unchanged.
    """
    runs = []
    for j, run in enumerate(campaign.runs):
        if run.kind not in kinds:
            runs.append(run)
            continue
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(REPLICATE_STREAM, index, 0, j)))
        noise_V = noise.sample(rng.standard_normal(run.n_samples), run.sample_time) \
            + noise.loads_V.get(run.file, 0.0)
        sim = replay.simulate_run(run, run_params(params, run.kind), rig=rig, process_noise_V=noise_V)
        if sim.mode == replay.MODE_CLOSED_LOOP:
            u, x = sim.u, sim.x
        else:
            u, x = np.asarray(run.u, dtype=float).copy(), _encoder(sim.x_true, rig.encoder_resolution)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise StageError(f"{run.file}: the re-simulation of replicate {index} diverged")
        runs.append(replace(run, u=u, x=x, sha256=""))
    return replace(campaign, runs=tuple(runs))


def replicate_seed(seed: int, index: int) -> int:
    """The stage seed of replicate ``index`` (a `FitConfig.seed`)."""
    return int(np.random.SeedSequence(seed, spawn_key=(REPLICATE_STREAM, index, 1)).generate_state(1)[0])


def _estimates(params: Params, specs: tuple[ParameterSpec, ...]) -> dict[str, float]:
    out = {}
    for spec in specs:
        section = getattr(params, spec.section)
        value = None if section is None else getattr(section, spec.name, None)
        out[spec.qualified] = math.nan if value is None else float(value)
    return out


def _single_thread() -> None:
    numba.set_num_threads(1)


@dataclass(frozen=True, eq=False)
class BootstrapPlan:
    """Everything a replicate needs, fixed before the first one runs (`plan_bootstrap`).

    point: the fit being bootstrapped. refit: what re-runs the stages (`StageRunner`). noise:
    the level the replicates carry. rig: the simulated rig. stages: the stages re-run
    (pipeline order); reuse: the point results of the others that ran. kinds: the run kinds
    re-simulated. specs: the parameters recorded.
    """

    campaign: Campaign
    point: "FitResult"
    refit: StageRunner
    noise: NoiseLevel
    rig: LoopSettings
    stages: tuple[str, ...]
    reuse: Mapping[str, StageResult]
    kinds: tuple[str, ...]
    specs: tuple[ParameterSpec, ...]
    warm_start: bool = False
    fixed_noise: bool = True

    def replicate(self, index: int) -> dict[str, float] | str:
        """Replicate ``index``: qualified name -> estimate (NaN where its stage gave none), or
        the message of the `MillIdentError` a stage raised on the replicate's data.

        Depends only on the point fit's seed and ``index`` (module docstring).
        """
        seed = self.point.config.seed
        try:
            data = replicate_campaign(self.campaign, self.point.params, self.noise, rig=self.rig, kinds=self.kinds,
                                      seed=seed, index=index)
            config = replace(replicate_config(self.point, fixed_noise=self.fixed_noise),
                             seed=replicate_seed(seed, index))
            fit = self.refit(data, config, reuse=self.reuse, start=self.point.params if self.warm_start else None,
                             replicate=True)
        except MillIdentError as exc:
            return str(exc)
        return _estimates(fit.params, self.specs)


def plan_bootstrap(campaign: Campaign, point: "FitResult", settings: IntervalSettings = IntervalSettings(), *,
                   refit: StageRunner) -> BootstrapPlan:
    """Estimate the noise level and fix what the replicates re-run (module docstring, steps 1-2);
    ``refit`` re-runs the stages of each replicate (`StageRunner`)."""
    rig = campaign_rig(campaign)
    noise = estimate_noise_level(campaign, point.params, rig=rig, band_hz=settings.noise_band_hz,
                                 seed=point.config.seed, spectrum=settings.noise_spectrum)
    ran = [name for name in STAGE_NAMES if point.stages[name].status == "ok"]
    rerun = tuple(n for n in ran if n != "ripple" or settings.ripple)
    return BootstrapPlan(campaign=campaign, point=point, refit=refit, noise=noise, rig=rig, stages=rerun,
                         reuse={n: point.stages[n].result for n in ran if n not in rerun},
                         kinds=tuple(k for n in rerun for k in STAGE_RUN_KINDS[n]),
                         specs=tuple(p for p in PARAMETERS if p.stage in rerun and p not in _NOT_FITTED),
                         warm_start=settings.warm_start, fixed_noise=settings.fixed_noise)


def bootstrap(campaign: Campaign, point: "FitResult", settings: IntervalSettings = IntervalSettings(), *,
              refit: StageRunner, progress: Progress | None = None) -> BootstrapResult:
    """Re-simulate ``campaign`` ``settings.replicates`` times at ``point.params`` and re-run the stages.

    point: the fit of ``campaign`` (`pipeline.fit`, any interval method). refit: what re-runs
    the stages on a replicate (`StageRunner`: the pipeline's `point_fit`). Returns the replicates
    of every parameter the re-run stages estimate (module docstring), run on
    ``settings.workers`` threads. A replicate whose stages refuse their data is counted in
    ``failed`` (NaN in the table). Raises StageError when the noise level cannot be measured.
    """
    started = time.perf_counter()
    plan = plan_bootstrap(campaign, point, settings, refit=refit)
    n = settings.replicates
    workers = min(settings.workers or os.cpu_count() or 1, n)
    results: list[dict[str, float] | str] = [""] * n
    done = 0
    if workers == 1:
        with numba_threads(1):
            for i in range(n):
                results[i] = plan.replicate(i)
                done += 1
                if progress is not None:
                    progress(done, n)
    else:
        with ThreadPoolExecutor(max_workers=workers, initializer=_single_thread) as pool:
            futures = {pool.submit(plan.replicate, i): i for i in range(n)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                done += 1
                if progress is not None:
                    progress(done, n)
    failed = {i: r for i, r in enumerate(results) if isinstance(r, str)}
    table = {spec.qualified: np.array([math.nan if isinstance(r, str) else r[spec.qualified] for r in results])
             for spec in plan.specs}
    # a parameter every successful replicate left undetermined (its stage skipped it) has no row
    table = {k: v for k, v in table.items() if np.any(np.isfinite(v))}
    return BootstrapResult(replicates=table, failed=failed, noise=plan.noise, stages=plan.stages, requested=n,
                           seconds=time.perf_counter() - started)


def replicate_config(point: "FitResult", *, fixed_noise: bool = True) -> "FitConfig":
    """The settings of a replicate's stages: the point fit's, without an interval step of their own,
    and (``fixed_noise``) with the dynamic stage's process-noise level fixed at the point fit's estimate.

    That level (the EKF's, per presliding run; their median when there are several) is what
    the point estimate was made with, so the replicates repeat any error it carries and the
    pivot corrects it; re-estimating it (and the polish round after it) costs a replicate
    half its time, for a level that moves sigma1 by 1 % at most when off by a factor of 2
    (experiments/README.md, "Presliding estimator study"; "Interval coverage" has the effect
    on the intervals).
    """
    config = point.config
    config = replace(config, intervals=replace(config.intervals, method="none"))
    outcome = point.stages.get("dynamic")
    if not fixed_noise or outcome is None or outcome.result is None or config.dynamic.noise_std_V is not None:
        return config
    values = [v for v in outcome.result.noise_std_V.values() if math.isfinite(v) and v > 0]
    if not values:
        return config
    return replace(config, dynamic=replace(config.dynamic, noise_std_V=float(np.median(values))))


# --- the params.json block ----------------------------------------------------------------------

def _lower_limit(spec: ParameterSpec, point: float | None = None) -> float | None:
    # every fitted friction parameter and the viscous / Coulomb terms are >= 0 by model.md; the
    # richer static maps' Stribeck excess a1 (a1_neg) may be negative (a breakaway below Coulomb)
    if spec.name in ("a1", "a1_neg") and point is not None and point < 0:
        return None
    if spec.section == "friction" or spec.name in ("c_v", "f_c", "K", "period"):
        return 0.0
    return None


def _point_values(params: Params) -> dict[str, float]:
    return {k: v for k, v in _estimates(params, PARAMETERS).items() if math.isfinite(v)}


def _stage_intervals(point: "FitResult") -> dict[str, tuple[float, float]]:
    out = {}
    for name, result in point.results().items():
        for key, (low, high) in result.intervals.items():
            out[".".join(names.stage_key(name, key))] = (float(low), float(high))
    return out


def _stds(point: "FitResult") -> dict[str, float]:
    out = {}
    for name, result in point.results().items():
        for key, value in result.uncertainty.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                out[".".join(names.stage_key(name, key))] = float(value)
    return out


def _block(values: Mapping[str, tuple[float, float]], method: str | None) -> dict[str, Any]:
    """params.json's ``intervals``; without a method the document takes the stages' own description."""
    if not values:
        return {}
    block: dict[str, Any] = {"level": LEVEL}
    if method is not None:
        block["method"] = method
    for spec in PARAMETERS:
        if spec.qualified in values:
            low, high = values[spec.qualified]
            block.setdefault(spec.section, {})[spec.name] = [float(low), float(high)]
    return block


#: An interval wider than this factor (high / low) says the campaign does not determine the parameter.
FLAG_FACTOR = 2.0


def bootstrap_flags(campaign: Campaign, point: "FitResult", intervals: Mapping[str, tuple[float, float]],
                    replicates: Mapping[str, np.ndarray]) -> dict[str, str]:
    """sigma0 and sigma1 the bootstrap shows undetermined on a campaign without a presliding run.

    Flagged when the interval spans more than `FLAG_FACTOR` or reaches a bound of the dynamic
    stage's search box, or a replicate ends on one (issue 10, "flags that fire").
    """
    if campaign.runs_of("presliding") or point.stages["dynamic"].status != "ok":
        return {}
    bounds = point.stages["dynamic"].result.bounds
    flags = {}
    for name in ("sigma0", "sigma1"):
        key = f"friction.{name}"
        if key not in intervals:
            continue
        low, high = intervals[key]
        box = bounds.get(name)
        reps = np.asarray(replicates.get(key, ()), dtype=float)
        reps = reps[np.isfinite(reps)]
        on_bound = box is not None and (
            low <= box[0] + 1e-9 * (box[1] - box[0]) or high >= box[1] - 1e-9 * (box[1] - box[0])
            or bool(np.any((reps <= box[0] + 1e-9 * (box[1] - box[0])) | (reps >= box[1] - 1e-9 * (box[1] - box[0])))))
        wide = not low > 0 or high / low > FLAG_FACTOR
        if wide or on_bound:
            what = (f"spans more than a factor of {FLAG_FACTOR:g}" if wide else
                    f"reaches the search bound [{box[0]:g}, {box[1]:g}]")
            flags[key] = (f"its 95 % bootstrap interval [{low:.3g}, {high:.3g}] {what}: the stick-slip run does "
                          f"not determine it; a presliding run would pin it")
    return flags


def asymmetry_flags(intervals: Mapping[str, tuple[float, float]], *, offset_identified: bool = True,
                    apparent_offset_V: float = 0.0) -> dict[str, str]:
    """a3, a3_dyn and sigma1 when the campaign does not determine the friction's asymmetry.

    a3 (static map) and a3_dyn (refitted on the dynamic runs, eq. 38) are the same physical
    term (model.md), and sigma1 shapes the same slips, so it absorbs what a3_dyn misses. Two
    cases are flagged:

    - their 0.95 intervals do not even overlap: the dynamic runs have not determined it;
    - a3's interval reaches its bound 0 while the rigid stage could not identify a constant
      offset (``offset_identified`` false): steady runs at +-v determine only offset - a3/2
      (u(+v) = g + offset, -u(-v) = g + a3 - offset), so an unmodelled constant load has
      pushed a3 onto 0 and a3_dyn and sigma1 follow. Measured on the twin axis with 5x noise
      and a 0.01 V offset, before the static stage took out its apparent offset: a3 = 0,
      a3_dyn 0.0002 V (truth 0.0066), sigma1 +12 % with a bootstrap interval that misses the
      truth (experiments/README.md, "Dynamic stage acceptance"); replicates made at the point
      estimate cannot show this bias. (Now that case is the next one, unless the user's map
      form has no a3, or a0 or a3 is held.)
    - the static stage took an apparent offset out of the map (``apparent_offset_V`` > 0,
      `identify.static.apparent_offset`): the smallest one that explains the map with a3 >= 0;
      the offset, a3, a3_dyn and sigma1 are flagged, since only offset - a3/2 is determined.
    """
    remedy_offset = ("a rigid run in both directions and a run slower than the asymmetry ramp vb (or a hold with "
                     "the loop open) would separate the offset from a3")
    if apparent_offset_V > 0.0:
        why = (f"the rigid stage could not identify a constant offset and the static map needs one: "
               f"{apparent_offset_V:.3g} V is the smallest that explains it with a3 >= 0, but steady runs at +-v "
               f"determine only offset - a3/2")
        flags = {"motor.offset": f"{why}; the true offset may be larger (a3 = 2 (offset - {apparent_offset_V:.3g} V)); "
                                 f"{remedy_offset}",
                 "friction.a3": f"{why}, so a3 = 0 is the smallest value it may have; {remedy_offset}"}
        if intervals.get("friction.a3_dyn") is not None:
            flags["friction.a3_dyn"] = f"{why}, and a3_dyn follows the offset on the same slips; {remedy_offset}"
            flags["friction.sigma1"] = (f"{why}; sigma1 trades against a3_dyn and the offset on the same slips, so "
                                        f"it may be biased beyond its interval; {remedy_offset}")
        return flags
    static, dynamic = intervals.get("friction.a3"), intervals.get("friction.a3_dyn")
    if static is None or not all(map(math.isfinite, static)):
        return {}
    remedy = ("a dynamic run that slips about as far in the negative direction as in the positive one "
              "(campaign-format.md, kind 'dynamic') would determine it")
    if not offset_identified and static[0] <= 0.0:
        why = (f"the static stage's a3 interval [{static[0]:.3g}, {static[1]:.3g}] V reaches 0 and the rigid stage "
               f"could not identify a constant offset: steady runs at +-v determine only offset - a3/2, so a constant "
               f"load may have pushed a3 onto 0")
        offset_remedy = remedy_offset
        flags = {"friction.a3": f"{why}; {offset_remedy}"}
        if dynamic is not None:
            flags["friction.a3_dyn"] = f"{why}, and a3_dyn follows it on the same slips; {offset_remedy}"
            flags["friction.sigma1"] = (f"{why}; sigma1 trades against a3_dyn on the same slips, so it may be biased "
                                        f"beyond its interval; {offset_remedy}")
        return flags
    if dynamic is None or not all(map(math.isfinite, dynamic)):
        return {}
    if static[0] <= dynamic[1] and dynamic[0] <= static[1]:
        return {}
    why = (f"the dynamic runs' a3_dyn interval [{dynamic[0]:.3g}, {dynamic[1]:.3g}] V and the static stage's a3 "
           f"interval [{static[0]:.3g}, {static[1]:.3g}] V do not overlap")
    return {"friction.a3_dyn": f"{why}: the dynamic runs do not determine the asymmetry; {remedy}",
            "friction.sigma1": f"{why}, and sigma1 trades against a3_dyn on the same slips, so it may be biased "
                               f"beyond its interval; {remedy}"}


def _offset_identified(point: "FitResult") -> bool:
    """Whether the constant offset is known: fixed or given a prior (``point.known``,
    identify/known.py), or identified by the rigid stage (`RigidResult.unidentified_offset_direction`,
    the static stage's rule too)."""
    known = point.known
    outcome = point.stages.get("rigid")
    if outcome is None or outcome.result is None:
        return "offset" in known.fixed or "offset" in known.priors
    return outcome.result.unidentified_offset_direction(known) == 0


def _apparent_offset(point: "FitResult") -> float:
    """The offset (V) the static stage took out of the map (`identify.static.apparent_offset`), else 0."""
    outcome = point.stages.get("static")
    return 0.0 if outcome is None or outcome.result is None else float(outcome.result.apparent_offset_V)


def compute_intervals(campaign: Campaign, point: "FitResult", settings: IntervalSettings, *,
                      refit: StageRunner | None = None, progress: Progress | None = None) -> IntervalsResult:
    """The ``intervals`` block of a fit (``settings.method``), its replicates and diagnostics.

    "none": the stages' own intervals. "delta": those, and point ± 1.96 sd for every other
    parameter with a standard deviation. "bootstrap": the bootstrap's intervals for every
    parameter a re-run stage estimates; the stages' own for the others, else the delta one. A
    bootstrap that cannot run (no closed-loop run for the noise level) or with fewer than
    `MIN_REPLICATES` successful replicates falls back to "delta" and says why (``fallback``).
    refit: what re-runs the stages of a replicate (`StageRunner`: the pipeline's `point_fit`);
    needed by "bootstrap" only.
    """
    started = time.perf_counter()
    points = _point_values(point.params)
    stage_values = {k: v for k, v in _stage_intervals(point).items() if k in points}
    if settings.method == "none":
        return IntervalsResult(_block(stage_values, None), None, {"method": "none"}, _asymmetry(point, stage_values),
                               seconds=time.perf_counter() - started)
    diagnostics: dict[str, Any] = {"method": settings.method}
    if settings.method == "delta":
        values = {**_delta_values(point, points), **stage_values}
        text = "normal (point ± 1.96 standard deviations) where the stages give no interval of their own"
        return IntervalsResult(_block(values, text), None, diagnostics, _asymmetry(point, values),
                               seconds=time.perf_counter() - started)
    if refit is None:
        raise TypeError("compute_intervals: the 'bootstrap' method needs refit, the stage runner "
                        "(identify.pipeline.point_fit)")
    with single_thread_blas():  # as in point_fit: the replicates' threads then find BLAS on one already
        boot, why = _bootstrap_or_why(campaign, point, settings, refit=refit, progress=progress)
    if why:
        values = {**_delta_values(point, points), **stage_values}
        diagnostics.update(fallback=why)
        text = f"normal (point ± 1.96 standard deviations); the bootstrap did not run: {why}"
        return IntervalsResult(_block(values, text), boot, diagnostics, _asymmetry(point, values),
                               seconds=time.perf_counter() - started, fallback=why)

    assert boot is not None
    values, booted, text = _bootstrap_values(point, boot, points, stage_values)
    diagnostics.update(replicates_requested=boot.requested, replicates_used=boot.n_used,
                       failed={str(k): v for k, v in boot.failed.items()}, stages=list(boot.stages),
                       noise=boot.noise.to_dict(), bootstrapped=booted)
    flags = bootstrap_flags(campaign, point, {k: values[k] for k in booted}, boot.replicates)
    asymmetry = _asymmetry(point, values)
    flags.update({k: v for k, v in asymmetry.items() if k not in flags})
    return IntervalsResult(_block(values, text), boot, diagnostics, flags, seconds=time.perf_counter() - started)


def _asymmetry(point: "FitResult", values: Mapping[str, tuple[float, float]]) -> dict[str, str]:
    """`asymmetry_flags` of the intervals ``values`` with what ``point`` knows of the offset."""
    return asymmetry_flags(values, offset_identified=_offset_identified(point),
                           apparent_offset_V=_apparent_offset(point))


def _delta_values(point: "FitResult", points: Mapping[str, float]) -> dict[str, tuple[float, float]]:
    """point ± 1.96 sd (`intervals.normal_interval`) of every fitted parameter with a standard deviation."""
    specs = {p.qualified: p for p in PARAMETERS}
    out = {}
    for key, std in _stds(point).items():
        if key in points and specs[key] not in _NOT_FITTED:
            out[key] = normal_interval(points[key], std, level=LEVEL,
                                       lower_limit=_lower_limit(specs[key], points[key]))
    return out


def _bootstrap_or_why(campaign: Campaign, point: "FitResult", settings: IntervalSettings, *,
                      refit: StageRunner, progress: Progress | None) -> tuple[BootstrapResult | None, str]:
    """(the bootstrap, "") when enough replicates succeeded; else (it or None, why it is not used)."""
    try:
        boot = bootstrap(campaign, point, settings, refit=refit, progress=progress)
    except StageError as exc:
        return None, str(exc)
    if boot.n_used < MIN_REPLICATES:
        return boot, (f"only {boot.n_used} of {boot.requested} replicates succeeded (at least {MIN_REPLICATES} "
                      f"needed): {'; '.join(sorted(set(boot.failed.values())))[:400]}")
    return boot, ""


def _bootstrap_values(point: "FitResult", boot: BootstrapResult, points: Mapping[str, float],
                      stage_values: Mapping[str, tuple[float, float]]) \
        -> tuple[dict[str, tuple[float, float]], list[str], str]:
    """(every interval, the bootstrapped names, the method string) of a bootstrap that ran: its
    interval (`intervals.bootstrap_interval`) for each parameter it re-estimated, else the stage's
    own, else the delta one."""
    specs = {p.qualified: p for p in PARAMETERS}
    delta, simulated = _delta_values(point, points), simulated_parameters(point.params)
    values = {**delta, **stage_values}
    booted, unpivoted = [], []
    for key, reps in boot.replicates.items():
        if key not in points:
            continue
        reps = reps[np.isfinite(reps)]
        if reps.size < MIN_REPLICATES or (np.ptp(reps) == 0 and key not in _stds(point)):
            continue  # held fixed by its stage (e.g. the offset of a one-direction rigid run)
        # a parameter the simulation does not read has no value the replicates scatter about:
        # their spread is used about the point estimate, without the pivot's bias correction
        method = "basic-t" if key in simulated else "normal"
        values[key] = bootstrap_interval(points[key], reps, level=LEVEL,
                                         lower_limit=_lower_limit(specs[key], points[key]), method=method)
        booted.append(key)
        if method == "normal":
            unpivoted.append(key)
    return values, booted, _bootstrap_method(boot, values, booted, unpivoted, stage_values)


def _bootstrap_method(boot: BootstrapResult, values: Mapping[str, Any], booted: list[str], unpivoted: list[str],
                      stage_values: Mapping[str, Any]) -> str:
    """params.json ``intervals.method`` of a bootstrap that ran: how, and which parameters got which interval."""
    shape = (f"process noise of {boot.noise.noise_std_V:.3g} V per sample shaped to the logged command "
             f"residual's spectrum ({len(boot.noise.band_gains)} octave bands)" if boot.noise.band_gains
             else f"white process noise of {boot.noise.noise_std_V:.3g} V per sample")
    text = (f"parametric bootstrap, {boot.n_used} replicates: the campaign re-simulated at the identified "
            f"parameters with {shape}, stages "
            f"{', '.join(boot.stages)} re-run; basic interval with Student-t widths")
    if unpivoted:
        text += f" ({', '.join(unpivoted)}, which the simulation does not read: about the estimate)"
    stated = sorted(k for k in values if k not in booted and k in stage_values)
    normal = sorted(k for k in values if k not in booted and k not in stage_values)
    if stated:
        text += f"; {', '.join(stated)}: the stage's own interval"
    if normal:
        text += f"; {', '.join(normal)}: normal from the standard deviation"
    return text
