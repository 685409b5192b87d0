"""Timing and results of the R^3 suite (issue 13: "the r3 suite runs in <= 60 s on 2 cores").

    python experiments/contour_r3_suite.py [--json FILE] [--workers 2] [--repeats 2] [--seeds 5] [--cold]

Runs `mill-ident contour --suite r3` end to end in fresh subprocesses (import, numba cache load,
8 simulations of 15,342 samples on a thread pool, exact 3-D contour errors, contour.json +
contour.h5 + 7 PNG figures), with and without figures, and times each. Then, in this process: the
library call `r3_runs.run_r3_cases` on 1 and N threads, the targets over several seeds (the
process noise is the only random part), and the frame costs. ``--cold`` also times one run
after deleting the numba cache of `r3_simulate` (the first run after an install or an edit).
The machine is shared: the load average is printed at the start and the end.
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

ROOT = Path(__file__).resolve().parents[1]


def _cli_run(out: Path, figures: bool, workers: int) -> float:
    cmd = [sys.executable, "-m", "mill_ident.cli", "contour", "--suite", "r3", "--out", str(out),
           "--jobs", str(workers)] + ([] if figures else ["--no-figures"])
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--cold", action="store_true", help="also time a run with the numba cache deleted")
    args = ap.parse_args()
    report: dict = {"load_average_start": os.getloadavg()}
    print(f"load average at start: {report['load_average_start']}")

    with tempfile.TemporaryDirectory() as tmp:
        if args.cold:
            cache = ROOT / "mill_ident" / "contour" / "__pycache__"
            for f in cache.glob("r3_simulate.*.nb[ic]"):
                f.unlink()
            report["cli_cold_cache_s"] = _cli_run(Path(tmp) / "cold", True, args.workers)
            print(f"CLI, cold numba cache (compile + run): {report['cli_cold_cache_s']:.1f} s")
        walls = [_cli_run(Path(tmp) / f"f{i}", True, args.workers) for i in range(args.repeats)]
        report["cli_with_figures_s"] = walls
        print(f"CLI, whole suite with figures, fresh process: best {min(walls):.1f} s of {walls}")
        walls = [_cli_run(Path(tmp) / f"n{i}", False, args.workers) for i in range(args.repeats)]
        report["cli_no_figures_s"] = walls
        print(f"CLI, --no-figures: best {min(walls):.1f} s of {walls}")

    from mill_ident.contour.checks import r3_checks
    from mill_ident.contour.r3_cases import r3_specs
    from mill_ident.contour.r3_runs import run_r3_cases
    from mill_ident.contour.tables import format_r3_table

    specs = r3_specs()
    run_r3_cases(specs[:1], workers=1)  # warm the kernel
    for w in (1, args.workers):
        t0 = time.perf_counter()
        c0 = time.process_time()
        results = run_r3_cases(specs, seed=0, workers=w)
        report[f"run_r3_cases_{w}_threads_s"] = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}
        wall = report[f"run_r3_cases_{w}_threads_s"]["wall"]
        print(f"run_r3_cases (8 runs + exact errors), {w} thread(s): {wall:.2f} s")
    print()
    print(format_r3_table(results))
    report["seed0"] = [{"id": r.spec.id, "contour_error_um": r.metrics.to_dict(), "frame_cost_max": r.frame_cost_max,
                        "saturated_samples": r.run.saturated_samples} for r in results]
    print()
    seeds = []
    for seed in range(args.seeds):
        res = run_r3_cases(specs, seed=seed, workers=args.workers)
        checks = r3_checks(res)
        row = {"seed": seed, "checks": {c.name: {"value": c.value, "passed": c.passed, "text": c.text} for c in checks}}
        tri = next(r for r in res if r.spec.frame == "trihedron" and r.spec.controller == "task-frame"
                   and r.spec.estimate == "linear")
        row["trihedron_saturated_samples"] = tri.run.saturated_samples
        seeds.append(row)
        print(f"seed {seed}: " + "; ".join(f"{'ok' if c.passed else 'MISS'} {c.text}" for c in checks))
    report["seeds"] = seeds
    report["load_average_end"] = os.getloadavg()
    print(f"\nload average at end: {report['load_average_end']}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    sys.exit(main())
