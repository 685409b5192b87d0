"""Issue 10 acceptance on twin axes: sigma0, sigma1 recovery and the closed-loop replay gap.

For each twin axis (a truth and a `TwinConfig`), log a campaign with the digital twin, fit it
(point fit, then with intervals unless ``--no-intervals``), and report:

- the relative errors of sigma0 (V/mm), sigma1 (V s/mm) and whether the truth lies inside the
  reported 0.95 interval, or the parameter is flagged in ``poorly_determined``;
- the closed-loop step and tracking replays (dissertation 2.6) with the identified parameters
  against the same replays with the true parameters: the gap in fit points (target <= 1).

    python experiments/dynamic_acceptance.py [--axes shipped,k500,s60,s300,t05,t2,noisy] [--no-intervals]

Seeded (campaign seed 11, fit seed 0). Prints one table; experiments/README.md records it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import mill_ident
from mill_ident.campaign import load_campaign
from mill_ident.identify.pipeline import FitConfig
from mill_ident.model.params import Params, load_params
from mill_ident.twin import TwinConfig, make_campaign
from mill_ident.validate import validate_campaign

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_TRUTH = ROOT / "datasets" / "thesis-x.truth.json"


def _axes() -> dict[str, tuple[Params, TwinConfig]]:
    """The axes of the issue: the shipped one, another K, sigma0 60 and 300, T 0.5 and 2 ms, 5x noise with drift."""
    base = load_params(SHIPPED_TRUTH)
    fr = base.friction
    cfg = TwinConfig()

    def with_friction(**changes) -> Params:
        return base.with_(friction=replace(fr, **changes))

    return {
        "shipped": (base, cfg),
        "k500": (base.with_(motor=replace(base.motor, K=500.0)), cfg),
        "s60": (with_friction(sigma0=60.0, sigma1=0.3), cfg),
        "s300": (with_friction(sigma0=300.0, sigma1=1.0), cfg),
        "t05": (base, replace(cfg, sample_time=0.5e-3)),
        "t2": (base, replace(cfg, sample_time=2e-3)),
        # 5x process noise; the drift is a constant cable pull the rigid stage sees as an offset
        "noisy": (base.with_(motor=replace(base.motor, offset=0.01)), replace(cfg, process_noise=5 * cfg.process_noise)),
    }


def _fit_points(validation) -> dict[str, float]:
    return {run.kind: float(run.fit_percent) for run in validation.runs if run.kind in ("step", "tracking")}


def main(argv: list[str] | None = None) -> int:
    """Run the chosen axes and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axes", default="shipped,k500,s60,s300,t05,t2,noisy")
    parser.add_argument("--no-intervals", action="store_true")
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args(argv)
    axes = _axes()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.axes.split(","):
            truth, cfg = axes[name]
            folder = Path(tmp) / name
            make_campaign(truth, folder, seed=args.seed, config=replace(cfg, name=name))
            campaign = load_campaign(folder)
            config = FitConfig(seed=0)
            if args.no_intervals and hasattr(config, "intervals"):
                config = replace(config, intervals=replace(config.intervals, method="none"))
            started = time.perf_counter()
            fit = mill_ident.fit(campaign, config)
            seconds = time.perf_counter() - started
            doc_intervals, flags = {}, {}
            outcome = fit.stages["dynamic"]
            if outcome.result is not None:
                doc_intervals = dict(outcome.result.intervals)
                flags = dict(getattr(outcome.result, "poorly_determined", {}) or {})
            if fit.intervals.block:
                doc_intervals.update(fit.intervals.block.get("friction", {}))
                flags.update({k.split(".", 1)[1]: v for k, v in fit.intervals.poorly_determined.items()
                              if k.startswith("friction.")})
            identified = _fit_points(validate_campaign(campaign, fit.params))
            true_points = _fit_points(validate_campaign(campaign, truth))
            row = {"axis": name, "seconds": seconds}
            for p in ("sigma0", "sigma1"):
                est, true = getattr(fit.params.friction, p), getattr(truth.friction, p)
                lo, hi = doc_intervals.get(p, (float("nan"), float("nan")))
                row[p] = 100 * (est / true - 1)
                row[p + "_in"] = "yes" if lo <= true <= hi else ("flagged" if f"friction.{p}" in flags or p in flags
                                                                  else "NO")
                row[p + "_interval"] = (lo, hi)
            for kind in ("step", "tracking"):
                row[kind] = identified.get(kind, float("nan")) - true_points.get(kind, float("nan"))
            rows.append(row)
            print(f"{name:8s} sigma0 {row['sigma0']:+6.1f}% [{row['sigma0_interval'][0]:.4g}, "
                  f"{row['sigma0_interval'][1]:.4g}] {row['sigma0_in']:7s} sigma1 {row['sigma1']:+6.1f}% "
                  f"[{row['sigma1_interval'][0]:.4g}, {row['sigma1_interval'][1]:.4g}] {row['sigma1_in']:7s} "
                  f"step gap {row['step']:+.2f} tracking gap {row['tracking']:+.2f} fit points  ({seconds:.1f} s)",
                  flush=True)
    print("\n| axis | sigma0 error | inside | sigma1 error | inside | step gap (fit points) | tracking gap | fit s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['axis']} | {r['sigma0']:+.1f} % | {r['sigma0_in']} | {r['sigma1']:+.1f} % | {r['sigma1_in']} | "
              f"{r['step']:+.2f} | {r['tracking']:+.2f} | {r['seconds']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
