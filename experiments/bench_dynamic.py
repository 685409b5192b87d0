"""Speed of the dynamic stage's simulations (issue "Speed"): kernels, swarm, stage, baselines, scaling.

On the default campaign's dynamic run (``datasets/thesis-x``, 20 s at 1 kHz; ``--simulated``
or a missing dataset: the same experiment simulated here from the thesis-x truth), in one
process:

1. ms per cost evaluation (eq. 33, one 20,000-sample simulation) on one thread at the
   default accuracy, alone and inside a 20-particle swarm;
2. swarm throughput on 1 and 2 threads (numba.set_num_threads) and the speed-up;
3. wall time of the whole dynamic stage at 20 particles x 200 iterations, of the whole fit
   (`mill_ident.fit`), and the compile time of the kernels;
4. baselines on the same model: scipy's solve_ivp (LSODA) and the plain-Python loop of the
   same integrator (both on a slice, scaled to the run), and a straightforward numba kernel
   (one sample at a time, ripple and both exponentials every sub-step, first-order
   symplectic Euler, no parallelism) at the fewest sub-steps that reach the same 1 µm accuracy;
5. scaling of an evaluation with the samples (5k-40k) and of a swarm call with the
   particles (10-40), with the fitted exponents.

Timings are the best of several repeats (the machine is shared); CPU times are given beside
wall times. ``--json FILE`` writes every number (keys name their units).

    python experiments/bench_dynamic.py [--json FILE] [--simulated] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np

from mill_ident.campaign.model import Run
from mill_ident.identify.dynamic import (
    PLANT_PARAMETERS,
    dynamic_cost,
    fit_dynamic,
)
from mill_ident.identify.dynamic_settings import DynamicSettings
from mill_ident.identify.pso import SwarmSettings
from mill_ident.model._open_loop_kernels import _open_loop_sse
from mill_ident.model._plant_kernels import slot_index
from mill_ident.model._swarm_kernels import _swarm_sse
from mill_ident.model import reference as ref
from mill_ident.model._jit import JIT, JIT_PARALLEL
from mill_ident.model.params import Params, load_params
from mill_ident.model.simulate import LoopSettings, simulate_closed_loop
from mill_ident.units import SUBSTEPS_DEFAULT, SUBSTEPS_REFERENCE, U_SATURATION_V

REPO = Path(__file__).resolve().parents[1]
DATASET = REPO / "datasets" / "thesis-x"
TRUTH_FILE = REPO / "datasets" / "thesis-x.truth.json"
ACCURACY_MM = 1e-3  # the accuracy target: 1 µm of the 50-sub-step reference
#: Plant-vector slots of the dynamic stage's (sigma0, sigma1, a3_dyn), for calling the private kernels.
PLANT_INDEX = slot_index(PLANT_PARAMETERS)


# --- the straightforward numba kernel (baseline) --------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def straightforward_x(u, dt, substeps, plant, orders, ha, hb, hq, x0, x_out):
    """Eq. 38 the plain way: per sub-step the ripple, g(v) and the bristle exponential, then
    symplectic Euler (the kernel this project started from, with the ripple per sub-step);
    fills x_out (mm) at each sample."""
    K, offset, period, a0, a1, v0, a2, a3, sigma0, sigma1, vb = (plant[0], plant[1], plant[2], plant[3], plant[4],
                                                                  plant[5], plant[6], plant[7], plant[8], plant[9],
                                                                  plant[10])
    h = dt / substeps
    x, v, z = x0, 0.0, 0.0
    for k in range(u.size):
        x_out[k] = x
        uk = min(max(u[k], -10.0), 10.0)
        for _ in range(substeps):
            fr = 0.0
            for i in range(orders.size):
                fr += (ha[i] * uk + hb[i]) * math.sin(2.0 * math.pi * orders[i] * x / period + hq[i])
            g = a0 + a1 * math.exp(-(v / v0) ** 2)
            z_ss = g / sigma0 if v >= 0 else -g / sigma0
            z_new = z_ss + (z - z_ss) * math.exp(-sigma0 * abs(v) * h / g)
            s = min(max(-v / vb, 0.0), 1.0)
            friction = sigma0 * z_new + sigma1 * (z_new - z) / h + a2 * v - a3 * s
            v = v + K * (uk - fr - offset - friction) * h
            x = x + v * h
            z = z_new


@numba.njit(cache=True, error_model="numpy")
def straightforward_sse(u, x_meas, dt, substeps, plant, orders, ha, hb, hq, x0):
    """Eq. 33 on the straightforward kernel's trajectory."""
    x = np.empty(u.size)
    straightforward_x(u, dt, substeps, plant, orders, ha, hb, hq, x0, x)
    sse = 0.0
    for k in range(u.size):
        err = x[k] - x_meas[k]
        sse += err * err
    return sse


# --- helpers --------------------------------------------------------------------------------------

def best_of(fn, repeats: int, min_total_s: float = 0.0) -> dict[str, float]:
    """Best wall and CPU time (s) of ``repeats`` calls (at least ``min_total_s`` spent)."""
    fn()
    wall, cpu = math.inf, math.inf
    spent = 0.0
    count = 0
    while count < repeats or spent < min_total_s:
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        w, c = time.perf_counter() - w0, time.process_time() - c0
        wall, cpu = min(wall, w), min(cpu, c)
        spent += w
        count += 1
    return {"wall_s": wall, "cpu_s": cpu}


def machine() -> dict[str, object]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"nproc": os.cpu_count(), "cpu_model": cpu, "python": platform.python_version(),
            "numba": numba.__version__, "numpy": np.__version__, "numba_num_threads": numba.config.NUMBA_NUM_THREADS,
            "load_average_1min_at_start": os.getloadavg()[0]}


def truth_params() -> Params:
    if TRUTH_FILE.exists():
        return load_params(TRUTH_FILE)
    from mill_ident.twin import preset
    return preset("thesis-x")[0]


def simulated_run(truth: Params, seed: int = 0) -> Run:
    """The default dynamic experiment: 1.1 (a0+a1) sin(2 pi 2 Hz t), 20 s open loop, 16-bit DAC,
    0.02 µm encoder, 2 mV process noise."""
    n = 20000
    t = np.arange(n) * 1e-3
    fr = truth.friction
    rng = np.random.default_rng(seed)
    res = simulate_closed_loop(truth, sample_time=1e-3, reference=np.zeros(n),
                               u_open=1.1 * (fr.a0 + fr.a1) * np.sin(2 * math.pi * 2.0 * t),
                               settings=LoopSettings(encoder_resolution=2e-5), x0=-7.5,
                               disturbance=0.002 * rng.standard_normal(n))
    return Run(file="dynamic (simulated)", kind="dynamic", t=t, u=res.u, x=res.x_meas)


def load_run(simulated: bool, truth: Params) -> tuple[Run, str]:
    if not simulated and (DATASET / "campaign.toml").exists():
        from mill_ident.campaign import load_campaign
        campaign = load_campaign(DATASET)
        runs = campaign.runs_of("dynamic")
        if runs:
            return runs[0], f"{DATASET.relative_to(REPO)}/{runs[0].file}"
    return simulated_run(truth), "simulated in this script (1.1 (a0+a1) sin(2 pi 2 Hz t), 20 s)"


def fitted_exponent(sizes, times) -> float:
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


# --- the benchmark --------------------------------------------------------------------------------

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the results to this JSON file")
    parser.add_argument("--simulated", action="store_true", help="simulate the dynamic run instead of "
                        "reading datasets/thesis-x")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and a shorter stage (smoke run)")
    args = parser.parse_args(argv)
    repeats = 2 if args.quick else 5
    out: dict[str, object] = {"machine": machine()}
    max_threads = numba.config.NUMBA_NUM_THREADS
    threads_2 = min(2, max_threads)

    truth = truth_params()
    run, source = load_run(args.simulated, truth)
    base = truth.with_(friction=replace(truth.friction, sigma0=None, sigma1=None, a3_dyn=None))
    theta = np.array([truth.friction.sigma0, truth.friction.sigma1, truth.friction.a3_dyn])
    objective = dynamic_cost(run, base)
    pa = objective.plant
    n = run.n_samples
    dt = objective.sample_time
    out["run"] = {"source": source, "n_samples": n, "sample_time_s": dt, "travel_mm": float(np.ptp(run.x)),
                  "substeps_default": SUBSTEPS_DEFAULT}
    print(f"dynamic run: {source}: {n} samples, travel {np.ptp(run.x):.3f} mm; "
          f"{SUBSTEPS_DEFAULT} sub-steps per sample (default)")

    # 3a. compile time: a fresh, uncached compilation of each kernel, and the cached load
    plant = pa.plant.copy()
    plant[PLANT_INDEX] = theta
    started = time.perf_counter()
    _open_loop_sse(objective.u[:10], objective.x_measured[:10], dt, SUBSTEPS_DEFAULT, plant, pa.orders, pa.ha,
                   pa.hb, pa.hq, objective.x0, 0.0, 0.0, U_SATURATION_V)
    _swarm_sse(objective.u[:10], objective.x_measured[:10], dt, SUBSTEPS_DEFAULT, pa.plant, pa.orders, pa.ha,
               pa.hb, pa.hq, objective.x0, 0.0, 0.0, U_SATURATION_V, theta[None, :], PLANT_INDEX)
    first_call = time.perf_counter() - started
    fresh_serial = numba.njit(**dict(JIT, cache=False))(_open_loop_sse.py_func)
    fresh_swarm_src = _swarm_sse.py_func
    started = time.perf_counter()
    fresh_serial(objective.u[:10], objective.x_measured[:10], dt, SUBSTEPS_DEFAULT, plant, pa.orders, pa.ha,
                 pa.hb, pa.hq, objective.x0, 0.0, 0.0, U_SATURATION_V)
    compile_serial = time.perf_counter() - started
    started = time.perf_counter()
    numba.njit(**dict(JIT_PARALLEL, cache=False))(fresh_swarm_src)(
        objective.u[:10], objective.x_measured[:10], dt, SUBSTEPS_DEFAULT, pa.plant, pa.orders, pa.ha, pa.hb, pa.hq,
        objective.x0, 0.0, 0.0, U_SATURATION_V, theta[None, :], PLANT_INDEX)
    compile_swarm = time.perf_counter() - started
    out["compile"] = {"first_call_this_process_s": first_call, "fresh_compile_open_loop_sse_s": compile_serial,
                      "fresh_compile_swarm_sse_s": compile_swarm,
                      "note": "first_call loads the on-disk cache (cache=True) when a process compiled before"}
    print(f"compile: first call in this process {first_call:.2f} s (cache); an uncached compile takes "
          f"{compile_serial:.2f} s (serial kernel) + {compile_swarm:.2f} s (swarm kernel)")

    # 1. one evaluation on one thread
    numba.set_num_threads(1)
    single = best_of(lambda: _open_loop_sse(objective.u, objective.x_measured, dt, SUBSTEPS_DEFAULT, plant,
                                            pa.orders, pa.ha, pa.hb, pa.hq, objective.x0, 0.0, 0.0, U_SATURATION_V),
                     repeats * 4)
    rng = np.random.default_rng(0)
    lo, hi = np.array([1.0, 0.0, 0.0]), np.array([2000.0, 5.0, 0.35])
    swarm20 = lo + (hi - lo) * rng.random((20, 3))
    swarm20[:, 0] = 10 ** rng.uniform(0, math.log10(2000), 20)
    # 1 and 2 threads alternate, best of many, so that a burst of other load hits both alike
    swarm_1 = {"wall_s": math.inf, "cpu_s": math.inf}
    swarm_2 = {"wall_s": math.inf, "cpu_s": math.inf}
    for _ in range(4 * repeats):
        for threads, best in ((1, swarm_1), (threads_2, swarm_2)):
            numba.set_num_threads(threads)
            timing = best_of(lambda: objective(swarm20), 1)
            best["wall_s"] = min(best["wall_s"], timing["wall_s"])
            best["cpu_s"] = min(best["cpu_s"], timing["cpu_s"])
    numba.set_num_threads(1)
    per_eval_1 = {k: v / 20 for k, v in swarm_1.items()}
    out["evaluation_one_thread"] = {"single_wall_ms": 1e3 * single["wall_s"], "single_cpu_ms": 1e3 * single["cpu_s"],
                                    "in_swarm_wall_ms": 1e3 * per_eval_1["wall_s"],
                                    "in_swarm_cpu_ms": 1e3 * per_eval_1["cpu_s"], "target_ms": 3.0}
    print(f"1. one evaluation, 1 thread: {1e3 * per_eval_1['wall_s']:.3f} ms per particle in a 20-particle swarm "
          f"(SIMD lanes; cpu {1e3 * per_eval_1['cpu_s']:.3f} ms), {1e3 * single['wall_s']:.3f} ms for a single "
          f"scalar run (target <= 3 ms)")

    # 2. swarm throughput, 1 vs 2 threads
    speedup = swarm_1["wall_s"] / swarm_2["wall_s"]
    out["swarm"] = {"particles": 20, "threads_1_wall_ms": 1e3 * swarm_1["wall_s"],
                    f"threads_{threads_2}_wall_ms": 1e3 * swarm_2["wall_s"],
                    "evaluations_per_s_1_thread": 20 / swarm_1["wall_s"],
                    f"evaluations_per_s_{threads_2}_threads": 20 / swarm_2["wall_s"],
                    "speedup": speedup, "target_speedup": 1.8}
    print(f"2. swarm of 20: {1e3 * swarm_1['wall_s']:.1f} ms on 1 thread, {1e3 * swarm_2['wall_s']:.1f} ms on "
          f"{threads_2}: {20 / swarm_2['wall_s']:.0f} evaluations/s, speed-up {speedup:.2f}x (target >= 1.8x)")

    # 3b. the whole dynamic stage, 20 x 200, and the whole fit
    settings = DynamicSettings(swarm=SwarmSettings(max_iter=60 if args.quick else 200, stall_iterations=10 ** 6),
                               threads=threads_2)
    started = time.perf_counter()
    result = fit_dynamic(run, base, settings=settings, rng=np.random.default_rng(0))
    stage_s = time.perf_counter() - started
    d = result.diagnostics
    out["dynamic_stage"] = {"particles": settings.swarm.n_particles, "iterations": result.pso.nit,
                            "evaluations": d["evaluations"], "wall_s": stage_s, "target_wall_s": 8.0,
                            "threads": d["threads"], "sigma0_V_per_mm": result.sigma0,
                            "sigma1_V_s_per_mm": result.sigma1, "a3_dyn_V": result.a3_dyn,
                            "truth": {"sigma0_V_per_mm": theta[0], "sigma1_V_s_per_mm": theta[1], "a3_dyn_V": theta[2]},
                            "rms_position_error_mm": result.rms_position_error_mm,
                            "fraction_stuck": d["runs"][0]["fraction_stuck"],
                            "sensitivity": d["sensitivity"]}
    print(f"3. dynamic stage {settings.swarm.n_particles} x {result.pso.nit}: {stage_s:.2f} s wall on {d['threads']} "
          f"threads (target <= 8 s); sigma0 {result.sigma0:.2f} V/mm, sigma1 {result.sigma1:.4f} V s/mm, "
          f"a3_dyn {result.a3_dyn:.5f} V (truth {theta[0]:g}, {theta[1]:g}, {theta[2]:g}); rms error "
          f"{1e3 * result.rms_position_error_mm:.2f} µm")
    fit_info: dict[str, object]
    try:
        from mill_ident.campaign import load_campaign
        import mill_ident
    except ImportError as exc:
        fit_info = {"available": False, "reason": f"mill_ident.fit is not importable: {exc}"}
        print(f"   whole fit: not measured ({fit_info['reason']})")
    else:
        if args.simulated or not (DATASET / "campaign.toml").exists():
            fit_info = {"available": False, "reason": "needs the campaign folder datasets/thesis-x"}
            print("   whole fit: not measured (needs datasets/thesis-x)")
        elif args.quick:
            fit_info = {"available": False, "reason": "skipped with --quick"}
            print("   whole fit: skipped with --quick")
        else:
            campaign = load_campaign(DATASET)
            started = time.perf_counter()
            fit = mill_ident.fit(campaign)
            fit_s = time.perf_counter() - started
            fit_info = {"available": True, "wall_s": fit_s,
                        "stages_s": {k: o.seconds for k, o in fit.stages.items()},
                        "stages_status": {k: o.status for k, o in fit.stages.items()}}
            print(f"   whole fit (mill_ident.fit on {DATASET.name}): {fit_s:.2f} s wall; stages "
                  + ", ".join(f"{k} {o.seconds:.2f} s ({o.status})" for k, o in fit.stages.items()))
    out["whole_fit"] = fit_info

    # 4. baselines on the same model
    numba.set_num_threads(1)
    reference_plant = ref.Plant.from_arrays(plant, pa.orders, pa.ha, pa.hb, pa.hq)
    x_ref50 = replace(objective, substeps=SUBSTEPS_REFERENCE).simulate(theta)[0]
    ode_slice = 200 if args.quick else 500
    started = time.perf_counter()
    x_ode, _ = ref.ode_open_loop(reference_plant, objective.u[:ode_slice], dt, x0=objective.x0, rtol=1e-8, atol=1e-11)
    ode_s = (time.perf_counter() - started) * n / ode_slice
    ode_error = float(np.max(np.abs(x_ode - x_ref50[:ode_slice])))
    python_slice = 1000 if args.quick else 3000
    started = time.perf_counter()
    ref.open_loop_sse(reference_plant, objective.u[:python_slice], objective.x_measured[:python_slice], dt,
                      SUBSTEPS_DEFAULT, x0=objective.x0)
    python_s = (time.perf_counter() - started) * n / python_slice
    x_tmp = np.empty(n)
    straight_substeps = None
    for substeps in (8, 16, 32, 64, 128):
        straightforward_x(objective.u, dt, substeps, plant, pa.orders, pa.ha, pa.hb, pa.hq, objective.x0, x_tmp)
        err = float(np.max(np.abs(x_tmp - x_ref50)))
        if err <= ACCURACY_MM:
            straight_substeps, straight_error = substeps, err
            break
    if straight_substeps is None:
        straight_substeps, straight_error = 128, err
    straight = best_of(lambda: straightforward_sse(objective.u, objective.x_measured, dt, straight_substeps, plant,
                                                   pa.orders, pa.ha, pa.hb, pa.hq, objective.x0), repeats)
    straight8 = best_of(lambda: straightforward_sse(objective.u, objective.x_measured, dt, 8, plant, pa.orders, pa.ha,
                                                    pa.hb, pa.hq, objective.x0), repeats)
    ours_s = per_eval_1["wall_s"]
    x_ours = objective.simulate(theta)[0]
    ours_error = float(np.max(np.abs(x_ours - x_ref50)))
    out["baselines"] = {
        "this_kernel_ms": 1e3 * ours_s, "this_kernel_error_um": 1e3 * ours_error,
        "solve_ivp_lsoda_ms": 1e3 * ode_s, "solve_ivp_slice_samples": ode_slice,
        "solve_ivp_error_um_on_slice": 1e3 * ode_error,
        "python_loop_ms": 1e3 * python_s, "python_loop_slice_samples": python_slice,
        "straightforward_numba_ms": 1e3 * straight["wall_s"], "straightforward_numba_substeps": straight_substeps,
        "straightforward_numba_error_um": 1e3 * straight_error,
        "straightforward_numba_8_substeps_ms": 1e3 * straight8["wall_s"],
        "ratio_solve_ivp": ode_s / ours_s, "ratio_python_loop": python_s / ours_s,
        "ratio_straightforward_numba": straight["wall_s"] / ours_s,
        "ratio_straightforward_numba_8_substeps": straight8["wall_s"] / ours_s,
        "targets": {"ratio_solve_ivp": 500.0, "ratio_straightforward_numba": 2.0},
    }
    print("4. per evaluation of the 20,000-sample run, 1 thread (error: max |x - x_50 sub-steps|):")
    rows = [("this kernel (swarm, per particle)", ours_s, f"{SUBSTEPS_DEFAULT} sub-steps, {1e3 * ours_error:.3f} µm"),
            ("straightforward numba kernel", straight["wall_s"],
             f"{straight_substeps} sub-steps, {1e3 * straight_error:.3f} µm"),
            ("straightforward numba kernel", straight8["wall_s"], "8 sub-steps"),
            ("plain-Python loop, same integrator", python_s, f"{python_slice}-sample slice, scaled"),
            ("solve_ivp LSODA, same model", ode_s,
             f"{ode_slice}-sample slice, scaled; rtol 1e-8, {1e3 * ode_error:.3f} µm")]
    for name, seconds, note in rows:
        print(f"   {name:38s} {1e3 * seconds:12.3f} ms  {seconds / ours_s:9.1f}x   ({note})")

    # 5. scaling: the swarm kernel's work on one thread (and the 2-thread particle sweep)
    numba.set_num_threads(1)
    sizes = [5000, 10000, 20000, 40000]
    u_long = np.tile(objective.u, 2)
    x_long = np.tile(objective.x_measured, 2)
    times_n = []
    for size in sizes:
        longer = replace(objective, u=np.ascontiguousarray(u_long[:size]), x_measured=np.ascontiguousarray(x_long[:size]))
        times_n.append(best_of(lambda f=longer: f(swarm20), repeats)["wall_s"] / 20)
    counts = [10, 20, 40]
    swarms = {m: np.column_stack([10 ** np.random.default_rng(m).uniform(0, math.log10(2000), m),
                                  lo[1:] + (hi[1:] - lo[1:]) * np.random.default_rng(m + 1).random((m, 2))])
              for m in counts}
    times_m = [best_of(lambda p=swarms[m]: objective(p), repeats)["wall_s"] for m in counts]
    numba.set_num_threads(threads_2)
    times_m2 = [best_of(lambda p=swarms[m]: objective(p), repeats)["wall_s"] for m in counts]
    exp_n, exp_m = fitted_exponent(sizes, times_n), fitted_exponent(counts, times_m)
    out["scaling"] = {"samples": sizes, "evaluation_ms_by_samples_1_thread": [1e3 * t for t in times_n],
                      "exponent_samples": exp_n, "particles": counts,
                      "swarm_ms_by_particles_1_thread": [1e3 * t for t in times_m], "exponent_particles": exp_m,
                      f"swarm_ms_by_particles_{threads_2}_threads": [1e3 * t for t in times_m2]}
    print("5. scaling (1 thread): evaluation " + ", ".join(f"{s // 1000}k {1e3 * t:.2f} ms"
                                                         for s, t in zip(sizes, times_n))
          + f" -> exponent {exp_n:.2f}; swarm call " + ", ".join(f"{m} {1e3 * t:.1f} ms" for m, t in zip(counts, times_m))
          + f" -> exponent {exp_m:.2f}; on {threads_2} threads "
          + ", ".join(f"{m} {1e3 * t:.1f} ms" for m, t in zip(counts, times_m2)))

    out["machine"]["load_average_1min_at_end"] = os.getloadavg()[0]
    print(f"machine: {out['machine']['cpu_model']}, nproc {out['machine']['nproc']}, load average (1 min) "
          f"{out['machine']['load_average_1min_at_start']:.2f} at start, {os.getloadavg()[0]:.2f} at end "
          f"(other processes share the cores)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, default=float) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
