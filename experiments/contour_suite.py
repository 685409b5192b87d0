"""Timing and results of the contour lab's dissertation suite (issue 12: "the whole suite in <= 60 s on 2 cores").

    python experiments/contour_suite.py [--json FILE] [--workers N] [--repeats R] [--seeds S]

Runs `mill-ident contour --suite dissertation` end to end in fresh subprocesses (the CLI as a
user runs it: import, numba cache load, 14 simulations on a thread pool, exact contour errors,
contour.json + contour.h5 + 21 PNG figures), with and without figures, and times each. Then,
in this process, it times the library call alone (`suite.run_cases`) on 1 and on N threads,
repeats the suite over several seeds to show how much the targets depend on the noise, and
runs the circle's cases under the other readings of what chapter 3 leaves open (docs/contour.md).
Prints the table beside the dissertation's numbers, the targets and the timings; the machine
is shared, so the load average is printed at start and end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cli_run(out: Path, figures: bool, workers: int) -> float:
    cmd = [sys.executable, "-m", "mill_ident.cli", "contour", "--suite", "dissertation", "--out", str(out),
           "--jobs", str(workers)]
    if not figures:
        cmd.append("--no-figures")
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    return elapsed


def _hf_rms_V(u, dt=1e-3, f0_hz=200.0):
    import numpy as np

    u = u - u.mean(axis=0)
    spec = np.fft.rfft(u, axis=0)
    f = np.fft.rfftfreq(len(u), dt)
    return (np.sqrt(2 * np.sum(np.abs(spec[f >= f0_hz]) ** 2, axis=0)) / len(u)).tolist()


def ablation(X, Y, workers: int) -> list[dict]:
    """The circle's three cases under readings of what the text leaves open (docs/contour.md), and the PID."""
    import math

    from mill_ident.contour.dsmcc import DSMCCSettings
    from mill_ident.contour.simulate import ContourSettings
    from mill_ident.contour.cases import CaseSpec
    from mill_ident.contour.suite import run_cases

    variants = [
        ("PID (reference)", "pid", DSMCCSettings()),
        ("DSMCC default (mid-point = last sample)", "dsmcc", DSMCCSettings()),
        ("DSMCC, mid-point low-passed too", "dsmcc", DSMCCSettings(filter_midpoint=True)),
        ("DSMCC, no low pass", "dsmcc", DSMCCSettings(lowpass_hz=math.inf)),
        ("DSMCC, bounds centred on zero (eq. 80)", "dsmcc", DSMCCSettings(bounds="zero")),
        ("DSMCC, zero-centred, half-width 1 mm/s", "dsmcc", DSMCCSettings(bounds="zero", width=(0.0, 1.0))),
    ]
    rows = []
    for name, ctrl, ds in variants:
        specs = [CaseSpec("circle", None, case, ctrl) for case in ("nominal", "payload", "step")]
        nom, pay, step = run_cases(specs, X, Y, settings=ContourSettings(dsmcc=ds), seed=0, workers=workers)
        rows.append({"variant": name, "nominal_max_um": nom.metrics.max_um,
                     "payload_change": abs(pay.metrics.max_um - nom.metrics.max_um) / nom.metrics.max_um,
                     "step_std_ratio": step.metrics.std_um / nom.metrics.std_um,
                     "hf_rms_V": _hf_rms_V(nom.run.u_V[nom.window])})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()

    from mill_ident.contour import axes
    from mill_ident.contour.cases import suite_specs
    from mill_ident.contour.checks import suite_checks
    from mill_ident.contour.suite import run_cases
    from mill_ident.contour.tables import format_table

    load_start = os.getloadavg()
    out: dict = {"load_average_start": load_start, "workers": args.workers}
    with tempfile.TemporaryDirectory() as tmp:
        cli_fig = [_cli_run(Path(tmp) / f"fig{i}", True, args.workers) for i in range(args.repeats)]
        cli_nofig = [_cli_run(Path(tmp) / f"nofig{i}", False, args.workers) for i in range(args.repeats)]
    out["cli_wall_s_with_figures"] = cli_fig
    out["cli_wall_s_without_figures"] = cli_nofig

    X, Y = axes.twin_axis("X"), axes.twin_axis("Y")
    specs = suite_specs("dissertation")
    run_cases(specs, X, Y, seed=0, workers=1)  # warm: numba cache loaded, compiled if needed
    timings = {}
    for workers in sorted({1, args.workers}):
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            cpu0 = time.process_time()
            results = run_cases(specs, X, Y, seed=0, workers=workers)
            best = min(best, time.perf_counter() - start)
            cpu = time.process_time() - cpu0
        timings[workers] = {"wall_s": best, "cpu_s_last": cpu}
    out["library_run_cases"] = {str(k): v for k, v in timings.items()}

    results = run_cases(specs, X, Y, seed=0, workers=args.workers)
    table = format_table(results)
    checks = suite_checks(results)
    out["cases"] = [{"id": r.spec.id, "max_um": r.metrics.max_um, "mean_um": r.metrics.mean_um,
                     "std_um": r.metrics.std_um, "saturated_samples": r.run.saturated_samples,
                     "dissertation_um": r.dissertation} for r in results]
    out["checks"] = [{"name": c.name, "value": c.value, "limit": c.limit, "passed": c.passed} for c in checks]

    seed_checks = {}
    for seed in range(args.seeds):
        for c in suite_checks(run_cases(specs, X, Y, seed=seed, workers=args.workers)):
            seed_checks.setdefault(c.name, []).append(c.value)
    out["checks_over_seeds"] = {k: {"min": min(v), "max": max(v)} for k, v in seed_checks.items()}
    out["ablation"] = ablation(X, Y, args.workers)
    out["load_average_end"] = os.getloadavg()

    print(f"load average at start {load_start}, end {out['load_average_end']}")
    print(table)
    print()
    for c in checks:
        print(f"[{'ok' if c.passed else 'MISS'}] {c.name}: {c.text}")
    print(f"\nover seeds 0..{args.seeds - 1} (min .. max):")
    for k, v in out["checks_over_seeds"].items():
        print(f"  {k}: {v['min']:.3f} .. {v['max']:.3f}")
    print(f"\nCLI `contour --suite dissertation --jobs {args.workers}`, fresh process, best of {args.repeats}: "
          f"{min(cli_fig):.2f} s with figures, {min(cli_nofig):.2f} s without")
    for workers, t in timings.items():
        print(f"library run_cases on {workers} thread(s): {t['wall_s']:.2f} s wall (cpu {t['cpu_s_last']:.2f} s)")
    print("\nDSMCC readings on the circle (nominal max um, payload change %, step std ratio, "
          "HF rms V above 200 Hz X/Y on the nominal circle):")
    for row in out["ablation"]:
        print(f"  {row['variant']:<44s} max {row['nominal_max_um']:.2f}  payload {100 * row['payload_change']:5.1f} %  "
              f"step std x{row['step_std_ratio']:.2f}  HF {row['hf_rms_V'][0]:.3f}/{row['hf_rms_V'][1]:.3f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
