"""Speed of the presliding run's simulations (issue 10): the closed-loop ensemble and the EKF.

On the shipped campaign's presliding run (``datasets/thesis-x/presliding.h5``, 14,500 samples
at 1 kHz, PID, compensation off), at the thesis-x truth, in one process:

1. baseline: the 80 (particle, member) closed loops of one evaluation one after the other through
   the public `simulate_closed_loop` (one thread);
2. `closed_loop_ensemble` of 20 particles x 4 members (one evaluation of the dynamic stage's
   presliding cost) on 1 and 2 threads (numba.set_num_threads): ms per evaluation, CPU ms, the
   ratio against the baseline and the 2-thread speed-up; the results are checked identical;
3. one EKF pass (`process_noise_nll`) and a whole `estimate_process_noise` (ms, s).

Timings are the best of several repeats (the machine is shared); ``--json FILE`` writes them.

    python experiments/bench_presliding.py [--json FILE] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

from mill_ident.campaign import load_campaign
from mill_ident.model.ensemble import closed_loop_ensemble, estimate_process_noise, process_noise_nll
from mill_ident.model.params import load_params
from mill_ident.model.simulate import LoopSettings, plant_arrays, simulate_closed_loop
from mill_ident.units import DAC_BITS

REPO = Path(__file__).resolve().parents[1]
DATASET = REPO / "datasets" / "thesis-x"
TRUTH_FILE = REPO / "datasets" / "thesis-x.truth.json"
PARTICLES = 20
MEMBERS = 4
NOISE_STD_V = 0.002  # the shipped twin's process noise
PARAMETERS = ("sigma0", "sigma1", "a3")


def best_of(fn, repeats: int) -> dict[str, float]:
    """Best wall and CPU time (s) of ``repeats`` calls after one warm-up call."""
    fn()
    wall, cpu = math.inf, math.inf
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return {"wall_s": wall, "cpu_s": cpu}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the numbers to this file")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)

    campaign = load_campaign(DATASET)
    run = campaign.runs_of("presliding")[0]
    truth = load_params(TRUTH_FILE)
    plant = plant_arrays(truth)
    rig = LoopSettings(encoder_resolution=campaign.encoder_resolution, dac_bits=DAC_BITS)
    ctrl = run.controller
    gains = dict(kp=ctrl.kp, ki=ctrl.ki, kd=ctrl.kd, kv=ctrl.kv)
    n = run.t.size
    dt = float(np.median(np.diff(run.t)))
    x0 = float(run.x[0])
    noise = np.random.default_rng(2024).standard_normal((MEMBERS, n))
    fr = truth.friction
    positions = np.column_stack([fr.sigma0 * np.linspace(0.5, 2.0, PARTICLES),
                                 fr.sigma1 * np.linspace(0.3, 3.0, PARTICLES)[::-1],
                                 np.full(PARTICLES, fr.a3_dyn)])
    pairs = PARTICLES * MEMBERS
    out: dict[str, object] = {"run": run.file, "samples": n, "sample_time_s": dt, "particles": PARTICLES,
                              "members": MEMBERS, "substeps": rig.substeps, "nproc": os.cpu_count(),
                              "load_average_1min_at_start": os.getloadavg()[0]}

    def ensemble():
        return closed_loop_ensemble(plant, sample_time_s=dt, reference_mm=run.r, controller_type=ctrl.type,
                                    positions=positions, parameters=PARAMETERS, noise=noise,
                                    noise_std_V=NOISE_STD_V, rig=rig, x0_mm=x0, **gains)

    def one_by_one():
        for p in range(PARTICLES):
            candidate = plant.with_values(dict(zip(PARAMETERS, positions[p])))
            for m in range(MEMBERS):
                simulate_closed_loop(candidate, sample_time=dt, reference=run.r, controller_type=ctrl.type,
                                     settings=rig, x0=x0, disturbance=NOISE_STD_V * noise[m], **gains)

    t0 = time.perf_counter()
    ensemble()
    out["first_call_s"] = time.perf_counter() - t0  # compile or cache load

    numba.set_num_threads(1)
    base = best_of(one_by_one, max(2, args.repeats // 2))
    out["baseline_ms"] = 1e3 * base["wall_s"]
    results = {}
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        timing = best_of(ensemble, args.repeats)
        res = ensemble()
        results[threads] = (res.u_V, res.x_measured_mm)
        out[f"ensemble_{threads}thread_ms"] = 1e3 * timing["wall_s"]
        out[f"ensemble_{threads}thread_cpu_ms"] = 1e3 * timing["cpu_s"]
        out[f"ensemble_{threads}thread_vs_baseline"] = timing["wall_s"] / base["wall_s"]
        out[f"ensemble_{threads}thread_us_per_pair_sample"] = 1e6 * timing["wall_s"] / (pairs * n)
    out["threads_available"] = numba.config.NUMBA_NUM_THREADS
    out["speedup_2_threads"] = out["ensemble_1thread_ms"] / out["ensemble_2thread_ms"]
    out["identical_1_and_2_threads"] = bool(np.array_equal(results[1][0], results[2][0])
                                            and np.array_equal(results[1][1], results[2][1]))
    numba.set_num_threads(1)

    kw = dict(sample_time_s=dt, u_V=run.u, x_measured_mm=run.x, encoder_resolution_mm=campaign.encoder_resolution,
              x0_mm=x0)
    out["ekf_pass_ms"] = 1e3 * best_of(lambda: process_noise_nll(plant, noise_std_V=NOISE_STD_V, drift_std_V=1e-4,
                                                                  **kw), args.repeats)["wall_s"]
    t0 = time.perf_counter()
    est = estimate_process_noise(plant, **kw)
    out["estimate_process_noise_s"] = time.perf_counter() - t0
    out["estimated_noise_std_V"] = est.noise_std_V
    out["estimated_drift_std_V"] = est.drift_std_V

    print(f"presliding run {run.file}: {n} samples at {1e3 * dt:g} ms, {PARTICLES} particles x {MEMBERS} members, "
          f"{rig.substeps} sub-steps (load {out['load_average_1min_at_start']:.2f} at start)")
    print(f"  baseline, {pairs} simulate_closed_loop calls, 1 thread   {out['baseline_ms']:8.1f} ms   1.00")
    for threads in (1, 2):
        key = f"ensemble_{threads}thread"
        print(f"  closed_loop_ensemble, {threads} thread(s)               {out[key + '_ms']:8.1f} ms"
              f"   {out[key + '_vs_baseline']:.2f}   (CPU {out[key + '_cpu_ms']:.1f} ms,"
              f" {1e3 * out[key + '_us_per_pair_sample']:.0f} ns per pair-sample)")
    print(f"  2-thread speed-up {out['speedup_2_threads']:.2f}x; results identical on 1 and 2 threads: "
          f"{out['identical_1_and_2_threads']}")
    print(f"  EKF pass {out['ekf_pass_ms']:.1f} ms; estimate_process_noise {out['estimate_process_noise_s']:.2f} s "
          f"-> {est.noise_std_V:.5f} V (twin: {NOISE_STD_V} V)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
