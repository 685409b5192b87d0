"""How far each number of the shipped campaign's params.json moves under last-bit changes of its data.

Another machine (another BLAS kernel) changes the last bits of intermediate results; the fit must
not turn that into large changes. This script stands in for "another machine" by perturbing every
logged sample by a relative 1e-12 (a few seeds of the perturbation), fitting with the README's
default settings (seed 0, intervals by the bootstrap), and printing, for each group of params.json,
the largest relative change against the unperturbed fit and the field where it occurs. The spreads it
prints justify the per-field tolerances of tests/test_golden.py.

    python3 experiments/golden_spread.py --seeds 3 --out /tmp/golden-spread
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

import mill_ident as mi
from blas_kernels import numbers  # this folder is on sys.path when a script of it runs

REPO = Path(__file__).resolve().parents[1]
GROUPS = ("motor", "ripple", "friction", "uncertainty", "intervals", "diagnostics", "provenance.optimiser")


def perturbed(campaign, seed: int, relative: float):
    """The campaign with every u and x sample scaled by (1 + relative * z), z standard normal."""
    rng = np.random.default_rng(seed)
    runs = []
    for run in campaign.runs:
        u = np.asarray(run.u, float) * (1 + relative * rng.standard_normal(run.n_samples))
        x = np.asarray(run.x, float) * (1 + relative * rng.standard_normal(run.n_samples))
        runs.append(replace(run, u=u, x=x))
    return replace(campaign, runs=tuple(runs))


def document(campaign, folder: Path) -> dict:
    fit = mi.fit(campaign, mi.FitConfig(seed=0))
    mi.write_fit(fit, folder)
    return json.loads((folder / "params.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--relative", type=float, default=1e-12)
    parser.add_argument("--out", type=Path, default=Path("/tmp/golden-spread"))
    args = parser.parse_args()
    campaign = mi.load_campaign(REPO / "datasets" / "thesis-x")
    base = dict(numbers(document(campaign, args.out / "base")))
    worst: dict[str, tuple[float, str]] = {}
    per_path: dict[str, float] = {}
    for seed in range(args.seeds):
        new = dict(numbers(document(perturbed(campaign, seed, args.relative), args.out / f"seed{seed}")))
        for path, value in base.items():
            if path not in new or "runtime" in path or "seconds" in path or "wall_time" in path:
                continue
            scale = max(abs(value), abs(new[path]))
            rel = abs(new[path] - value) / scale if scale > 1e-300 else 0.0
            per_path[path] = max(per_path.get(path, 0.0), rel)
            group = next((g for g in GROUPS if path.startswith(g)), "other")
            if rel > worst.get(group, (-1.0, ""))[0]:
                worst[group] = (rel, path)
    print(f"largest relative change over {args.seeds} perturbation seeds of {args.relative:g}:")
    for group, (rel, path) in sorted(worst.items()):
        print(f"  {group:22s} {rel:9.3g}  at {path}")
    (args.out / "spread.json").write_text(json.dumps(per_path, indent=1, sort_keys=True))
    moved = sorted(((r, p) for p, r in per_path.items() if r > 1e-6), reverse=True)
    print(f"{len(moved)} numbers moved by more than 1e-6 relative; the largest 40:")
    for rel, path in moved[:40]:
        print(f"  {rel:9.3g}  {path}")


if __name__ == "__main__":
    main()
