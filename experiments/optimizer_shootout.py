"""Optimiser shoot-out on the identification objectives (dissertation section 2.5.2).

Compares, on the same objective and the same box:

- ``pso``          the project's particle swarm (`mill_ident.identify.pso`, eq. 34-36), 20 particles;
- ``de-workers2``  ``scipy.optimize.differential_evolution`` with 2 workers (a picklable
                   objective evaluated in a 2-process "spawn" pool handed over as ``workers=pool.map``,
                   since forked children cannot use numba's OpenMP threads) and its default
                   L-BFGS-B polish;
- ``de-vectorized`` the same, serial, with the whole population per call (``vectorized=True``);
- ``nelder-mead``  ``scipy.optimize.minimize(method="Nelder-Mead")`` restarted from uniform
                   random points inside the box until the budget is spent.

Every method gets the same cap on objective evaluations (default 20000; the dissertation's
swarm spends 20 particles x 200 iterations = 4000) and stops by its own rule before that
(PSO: 50 iterations without relative gain 1e-10; DE: its population tolerance; Nelder-Mead:
restarts until the cap). For each seed a run succeeds when its best cost is within 1%
of the best cost any method found on that problem; the evaluations and the wall time it took
to first get there are recorded.

Problems: the static friction objective g_static (eq. 32, V^2) on the map points of a
digital-twin campaign (``mill_ident.twin.make_campaign(*preset("thesis-x"))``, read back with
``load_campaign``; own simulated runs if the twin is not importable), and the dynamic
objective g_dynamic (eq. 33, mm^2) of ``mill_ident.identify.dynamic.dynamic_cost`` on the
twin's dynamic run (see `dynamic_problem`). One dynamic evaluation simulates 20 s of the
plant, so that problem has its own, smaller budget.

    python experiments/optimizer_shootout.py [--json FILE] [--seeds 10] [--budget 20000]
        [--dynamic-budget 4000] [--dynamic-seeds N] [--no-dynamic]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.optimize import differential_evolution, minimize

from mill_ident.identify.pso import minimize_pso
from mill_ident.identify.static import PARAM_NAMES, MapObjective, map_point, search_bounds
from mill_ident.identify.static_settings import StaticSettings

SUCCESS_FRACTION = 0.01  # within 1% of the best cost found by any method


@dataclass
class Problem:
    name: str
    objective: Callable[[np.ndarray], np.ndarray]  # (m, d) -> (m,), and (d,) -> scalar; picklable
    bounds: list[tuple[float, float]]
    cost_unit: str
    source: str
    param_names: tuple[str, ...]


@dataclass
class Trace:
    """Best cost so far after each recorded point: evaluations, seconds since the start."""

    nfev: list[int]
    seconds: list[float]
    best: list[float]
    x: np.ndarray | None = None

    def add(self, nfev: int, seconds: float, best: float) -> None:
        self.nfev.append(int(nfev))
        self.seconds.append(float(seconds))
        self.best.append(float(best))

    @property
    def best_cost(self) -> float:
        return min(self.best) if self.best else math.inf

    def first_reaching(self, threshold: float) -> tuple[int | None, float | None]:
        for n, s, b in zip(self.nfev, self.seconds, self.best):
            if b <= threshold:
                return n, s
        return None, None


# --- problems --------------------------------------------------------------------------------

_CAMPAIGN_CACHE: dict[str, Any] = {}


def twin_campaign():
    """(campaign, truth) of ``make_campaign(*preset("thesis-x"))`` at seed 0, read back with
    ``load_campaign``; None if the twin or the campaign reader cannot be imported. Made once."""
    if "value" not in _CAMPAIGN_CACHE:
        try:
            from mill_ident.campaign import load_campaign
            from mill_ident.twin import make_campaign, preset
        except ImportError as exc:
            _CAMPAIGN_CACHE["value"], _CAMPAIGN_CACHE["why"] = None, str(exc)
        else:
            truth, cfg = preset("thesis-x")
            with tempfile.TemporaryDirectory() as tmp:
                folder = make_campaign(truth, Path(tmp) / "thesis-x", seed=0, config=cfg)
                _CAMPAIGN_CACHE["value"] = (load_campaign(folder), truth)
    return _CAMPAIGN_CACHE["value"]


def static_problem() -> Problem:
    """g_static on the map of a twin campaign (the truth's ripple taken out of the control)."""
    twin = twin_campaign()
    if twin is None:  # the twin or the reader is not there: own simulated runs
        runs, ripple = _own_static_runs(), _own_truth().ripple
        source = f"own simulated runs (twin unavailable: {_CAMPAIGN_CACHE['why']})"
    else:
        campaign, truth = twin
        runs, ripple, source = campaign.runs_of("static"), truth.ripple, "twin campaign thesis-x, seed 0"
    settings = StaticSettings()
    points = [map_point(r, ripple=ripple, settings=settings) for r in runs if r.kind == "static"]
    speed = np.array([p.speed_mm_s for p in points])
    friction = np.array([p.friction_V for p in points])
    objective = MapObjective("model", speed, friction, float(settings.vb_mm_s), PARAM_NAMES, {},
                             analytic_jacobian=True)  # the static stage's own, as its swarm sees it
    return Problem("static", objective, search_bounds(speed, friction), "V^2",
                   f"{source}: {len(points)} map points", PARAM_NAMES)


class RowObjective:
    """Lets a swarm objective ((m, d) -> (m,)) also take one point ((d,) -> float). Picklable."""

    def __init__(self, objective):
        self.objective = objective

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return float(self.objective(x[None, :])[0])
        return self.objective(x)


def dynamic_problem() -> tuple[Problem | None, str]:
    """g_dynamic (eq. 33, mm^2) from `mill_ident.identify.dynamic.dynamic_cost` on the twin's
    dynamic run, with K, ripple and the static friction taken from the truth (so only the
    optimiser differs); (None, why) when the stage or the twin is not available."""
    try:
        from mill_ident.identify.dynamic import dynamic_cost
        from mill_ident.identify.dynamic_settings import DynamicSettings
        from mill_ident.identify.dynamic import search_bounds as dynamic_bounds
    except ImportError as exc:
        return None, f"mill_ident.identify.dynamic is not available ({exc})"
    twin = twin_campaign()
    if twin is None:
        return None, f"the twin is not available ({_CAMPAIGN_CACHE['why']})"
    campaign, truth = twin
    runs = campaign.runs_of("dynamic")
    if not runs:
        return None, "the twin campaign has no dynamic run"
    settings = DynamicSettings()
    objective = dynamic_cost(runs[0], truth, settings)
    bounds = dynamic_bounds(truth, settings)
    return (Problem("dynamic", RowObjective(objective), list(bounds), "mm^2",
                    f"twin campaign thesis-x, seed 0: run {runs[0].file}, {runs[0].n_samples} samples; "
                    "K, ripple, a0, a1, v0, a2, a3 from the truth", ("sigma0", "sigma1", "a3_dyn")), "")


def _own_truth():
    from mill_ident.model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams

    ripple = RippleParams(31.93, (Harmonic(1, 0.0, 0.10, 2.93), Harmonic(2, 0.0105, 0.0067, 3.70),
                                  Harmonic(6, 0.0049, 0.000685, 4.33)))
    return Params(motor=MotorParams(K=342.24, c_v=0.005, f_c=0.16), ripple=ripple,
                  friction=FrictionParams(0.16, 0.19, 2.0, 0.005, 0.0066, sigma0=120.0, sigma1=0.6))


def _own_static_runs():
    from types import SimpleNamespace

    from mill_ident.model.simulate import LoopSettings, simulate_closed_loop

    truth = _own_truth()
    K = truth.motor.K
    rng = np.random.default_rng(0)
    pole = 60.0
    kp, ki, kd = 3 * pole ** 2 / K, pole ** 3 / K, 3 * pole / K
    t = np.arange(8000) * 1e-3
    runs = []
    for speed in [sg * s for s in (0.5, 1, 2, 3, 5, 8, 12, 16, 20, 25) for sg in (1.0, -1.0)]:
        sim = simulate_closed_loop(truth, sample_time=1e-3, reference=speed * t, controller_type="pid",
                                   kp=kp, ki=ki, kd=kd, settings=LoopSettings(encoder_resolution=2e-5),
                                   measurement_noise=rng.normal(0.0, 2e-5, t.size),
                                   disturbance=rng.normal(0.0, 0.005, t.size))
        # the fields of campaign.Run that the static map reads
        runs.append(SimpleNamespace(file=f"static_{speed:+g}", label=None, kind="static", t=t, u=sim.u,
                                    x=sim.x_meas, speed=speed))
    return runs


# --- methods ---------------------------------------------------------------------------------

def run_pso(problem: Problem, seed: int, budget: int) -> Trace:
    n_particles = 20
    trace = Trace([], [], [])
    start = time.perf_counter()

    def callback(state):
        trace.add(state.nfev, time.perf_counter() - start, state.global_cost)

    # the project's defaults (stall after 50 iterations without relative gain 1e-10)
    res = minimize_pso(problem.objective, problem.bounds, n_particles=n_particles,
                       max_iter=max(1, budget // n_particles), rng=seed, callback=callback)
    trace.x = res.x
    return trace


class _Transposed:
    """DE's vectorized calls pass (d, S); the project objectives take (S, d).

    Counts evaluations (rows), since DE's own ``nfev`` counts one per vectorized call.
    """

    def __init__(self, objective):
        self.objective = objective
        self.nfev = 0

    def __call__(self, x):
        x = np.asarray(x)
        self.nfev += 1 if x.ndim == 1 else x.shape[1]
        return self.objective(x.T)


def _run_de(problem: Problem, seed: int, budget: int, *, workers: int) -> Trace:
    popsize = 15
    per_generation = popsize * len(problem.bounds)
    maxiter = max(1, budget // per_generation - 1)  # population init + maxiter generations
    trace = Trace([], [], [])
    start = time.perf_counter()

    kwargs: dict[str, Any] = {"updating": "deferred"}
    func = problem.objective
    counter = None
    if workers == 1:
        kwargs["vectorized"] = True
        func = counter = _Transposed(problem.objective)

    def callback(intermediate_result):
        nfev = counter.nfev if counter is not None else intermediate_result.nfev
        trace.add(nfev, time.perf_counter() - start, intermediate_result.fun)

    if workers == 1:
        res = differential_evolution(func, problem.bounds, rng=seed, popsize=popsize, maxiter=maxiter,
                                     callback=callback, polish=True, **kwargs)
    else:
        # "spawn", not fork: the numba kernels run on an OpenMP thread pool, which a forked
        # child cannot use. Pool start-up is part of the measured time, as with workers=2.
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            res = differential_evolution(func, problem.bounds, rng=seed, popsize=popsize, maxiter=maxiter,
                                         callback=callback, polish=True, workers=pool.map, **kwargs)
    nfev = counter.nfev if counter is not None else res.nfev
    trace.add(nfev, time.perf_counter() - start, res.fun)  # after the polish
    trace.x = res.x
    return trace


def run_de_workers2(problem: Problem, seed: int, budget: int) -> Trace:
    return _run_de(problem, seed, budget, workers=2)


def run_de_vectorized(problem: Problem, seed: int, budget: int) -> Trace:
    return _run_de(problem, seed, budget, workers=1)


def run_nelder_mead(problem: Problem, seed: int, budget: int) -> Trace:
    rng = np.random.default_rng(seed)
    low = np.array([b[0] for b in problem.bounds])
    high = np.array([b[1] for b in problem.bounds])
    trace = Trace([], [], [])
    state = {"nfev": 0, "best": math.inf, "x": None}
    start = time.perf_counter()

    def counted(x):
        cost = float(problem.objective(np.asarray(x, dtype=float)))
        if not math.isfinite(cost):
            cost = math.inf
        state["nfev"] += 1
        if cost < state["best"]:
            state["best"], state["x"] = cost, np.array(x, dtype=float)
            trace.add(state["nfev"], time.perf_counter() - start, cost)
        return cost

    while state["nfev"] < budget:
        x0 = low + rng.random(low.size) * (high - low)
        minimize(counted, x0, method="Nelder-Mead", bounds=list(problem.bounds),
                 options={"maxfev": budget - state["nfev"], "xatol": 1e-12, "fatol": 1e-16})
    trace.add(state["nfev"], time.perf_counter() - start, state["best"])
    trace.x = state["x"]
    return trace


METHODS = {"pso": run_pso, "de-workers2": run_de_workers2, "de-vectorized": run_de_vectorized,
           "nelder-mead": run_nelder_mead}


# --- the shoot-out ---------------------------------------------------------------------------

def shootout(problem: Problem, seeds: int, budget: int) -> dict[str, Any]:
    traces = {name: [fn(problem, seed, budget) for seed in range(seeds)] for name, fn in METHODS.items()}
    best_any = min(t.best_cost for ts in traces.values() for t in ts)
    threshold = best_any + SUCCESS_FRACTION * abs(best_any)
    cost_key = f"best_cost_{problem.cost_unit.replace('^', '')}"
    out: dict[str, Any] = {
        "source": problem.source, "parameters": list(problem.param_names),
        "bounds": [[float(a), float(b)] for a, b in problem.bounds],
        f"best_cost_any_{problem.cost_unit.replace('^', '')}": best_any,
        f"success_threshold_{problem.cost_unit.replace('^', '')}": threshold,
        "budget_evaluations": budget, "methods": {},
    }
    for name, ts in traces.items():
        runs = []
        for seed, t in enumerate(ts):
            n, s = t.first_reaching(threshold)
            runs.append({"seed": seed, "success": n is not None, cost_key: t.best_cost,
                         "evaluations_to_target": n, "wall_time_to_target_s": s,
                         "total_evaluations": t.nfev[-1] if t.nfev else 0,
                         "total_wall_time_s": t.seconds[-1] if t.seconds else 0.0,
                         "x": None if t.x is None else [float(v) for v in t.x]})
        ok = [r for r in runs if r["success"]]
        out["methods"][name] = {
            "successes": len(ok), "runs": runs,
            "median_evaluations_to_target": _median([r["evaluations_to_target"] for r in ok]),
            "median_wall_time_to_target_s": _median([r["wall_time_to_target_s"] for r in ok]),
            f"median_{cost_key}": _median([r[cost_key] for r in runs]),
            "median_total_wall_time_s": _median([r["total_wall_time_s"] for r in runs]),
        }
    return out


def _median(values):
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(vals)) if vals else None


def print_table(name: str, result: dict[str, Any], seeds: int, unit: str) -> None:
    best = result[f"best_cost_any_{unit.replace('^', '')}"]
    print(f"\n{name}: {result['source']}; best cost by any method {best:.6g} {unit}; "
          f"success = within 1%; budget {result['budget_evaluations']} evaluations")
    head = f"{'method':<15}{'success':>9}{'evals to target':>17}{'time to target s':>18}" \
           f"{'median best ' + unit:>22}{'total time s':>14}"
    print(head)
    print("-" * len(head))
    for method, m in result["methods"].items():
        def fmt(v, spec):
            width = int(spec.split(".")[0])
            return format(v, spec) if v is not None else format("-", f">{width}")
        print(f"{method:<15}{m['successes']:>5}/{seeds:<3}{fmt(m['median_evaluations_to_target'], '17.0f')}"
              f"{fmt(m['median_wall_time_to_target_s'], '18.4f')}"
              f"{fmt(m['median_best_cost_' + unit.replace('^', '')], '22.6g')}"
              f"{fmt(m['median_total_wall_time_s'], '14.3f')}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the full results here")
    parser.add_argument("--seeds", type=int, default=10, help="seeds per method (default 10)")
    parser.add_argument("--budget", type=int, default=20000,
                        help="objective evaluations per run at most (default 20000)")
    parser.add_argument("--dynamic-budget", type=int, default=4000,
                        help="objective evaluations per run on the dynamic objective (default 4000; "
                             "each one simulates the whole dynamic run)")
    parser.add_argument("--dynamic-seeds", type=int, default=None,
                        help="seeds on the dynamic objective (default: --seeds)")
    parser.add_argument("--no-dynamic", action="store_true", help="static objective only")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.budget < 100 or args.dynamic_budget < 100 or (
            args.dynamic_seeds is not None and args.dynamic_seeds < 1):
        parser.error("seeds must be >= 1 and budgets >= 100")

    results: dict[str, Any] = {"seeds": args.seeds, "success_fraction": SUCCESS_FRACTION, "problems": {}}
    problems = [(static_problem(), args.seeds, args.budget)]
    note = None
    if args.no_dynamic:
        note = "dynamic objective not compared (--no-dynamic)"
    else:
        dyn, why = dynamic_problem()
        if dyn is None:
            note = f"dynamic objective not compared: {why}"
        else:
            problems.append((dyn, args.dynamic_seeds or args.seeds, args.dynamic_budget))
    if note is not None:
        results["dynamic_note"] = note
    for problem, seeds, budget in problems:
        res = shootout(problem, seeds, budget)
        results["problems"][problem.name] = res
        print_table(problem.name, res, seeds, problem.cost_unit)
    sys.stdout.flush()
    if note is not None:
        print(f"\n{note}", file=sys.stderr)
    if args.json is not None:
        from mill_ident.atomic import write_json_atomic

        write_json_atomic(args.json, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
