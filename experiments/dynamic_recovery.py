"""Dynamic stage recovery (issue 10): sigma0, sigma1, a3_dyn on twin campaigns, with and without a presliding run.

For each twin axis (a truth and a `TwinConfig`), log a campaign with the digital twin (seed 11;
the shipped campaign as it is), run the point fit (`mill_ident.fit`, interval step "none": the stages'
own 0.95 intervals, the dynamic stage's by the delta method), and report per parameter the
relative error, whether the truth lies inside the stated interval, and the flags of
``poorly_determined``; the process-noise level the stage estimated against the twin's; the
rounds of the polish; the dynamic stage's and the whole fit's wall time. Then the same
campaign without its presliding run (the dissertation's stick-slip run alone), where a
parameter must be inside its interval or flagged.

    python experiments/dynamic_recovery.py [--axes shipped,k500,s60,s300,t05,t2,noisy] [--no-without]

Prints a markdown table that experiments/README.md ("Dynamic stage recovery") records.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from mill_ident.campaign import load_campaign
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.pipeline import FitConfig, fit
from mill_ident.model.params import Params, load_params
from mill_ident.twin import TwinConfig, make_campaign

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "datasets" / "thesis-x"
SHIPPED_TRUTH = ROOT / "datasets" / "thesis-x.truth.json"
PARAMETERS = ("sigma0", "sigma1", "a3_dyn")


def axes() -> dict[str, tuple[Params, TwinConfig, float]]:
    """name -> (truth, twin config, the twin's process noise V): the axes of issue 10's "Done when"."""
    base = load_params(SHIPPED_TRUTH)
    fr = base.friction
    cfg = TwinConfig()
    return {
        "shipped": (base, cfg, cfg.process_noise),
        "k500": (base.with_(motor=replace(base.motor, K=500.0)), cfg, cfg.process_noise),
        "s60": (base.with_(friction=replace(fr, sigma0=60.0, sigma1=0.3)), cfg, cfg.process_noise),
        "s300": (base.with_(friction=replace(fr, sigma0=300.0, sigma1=1.0)), cfg, cfg.process_noise),
        "t05": (base, replace(cfg, sample_time=0.5e-3), cfg.process_noise),
        "t2": (base, replace(cfg, sample_time=2e-3), cfg.process_noise),
        "noisy": (base, replace(cfg, process_noise=5 * cfg.process_noise), 5 * cfg.process_noise),
    }


def fit(campaign) -> tuple[object, float]:
    started = time.perf_counter()
    result = fit(campaign, FitConfig(seed=0, intervals=IntervalSettings(method="none")))
    return result, time.perf_counter() - started


def cells(result, truth: Params) -> list[str]:
    dynamic = result.stages["dynamic"].result
    out = []
    for name in PARAMETERS:
        value, true = dynamic.params[name], getattr(truth.friction, name)
        interval = dynamic.intervals.get(name)
        inside = interval is not None and interval[0] <= true <= interval[1]
        mark = "in" if inside else ("**flagged**" if name in dynamic.poorly_determined else "**OUT**")
        if inside and name in dynamic.poorly_determined:
            mark = "in, flagged"
        out.append(f"{100 * (value / true - 1):+.2f} % ({mark})")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axes", default=",".join(axes()))
    parser.add_argument("--no-without", action="store_true", help="skip the fits without the presliding run")
    args = parser.parse_args(argv)
    table = axes()
    rows = []
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.axes.split(","):
            truth, cfg, noise = table[name]
            if name == "shipped":
                folder = SHIPPED
            else:
                folder = make_campaign(truth, Path(tmp) / name, seed=11, config=replace(cfg, name=name))
            campaign = load_campaign(folder)
            result, seconds = fit(campaign)
            dynamic = result.stages["dynamic"].result
            d = dynamic.diagnostics
            q = next(iter(d["noise_std_V"].values()))
            row = [name, "yes", *cells(result, truth), f"{q / noise:.2f}", str(len(d["rounds"])),
                   f"{result.stages['dynamic'].seconds:.1f}", f"{seconds:.1f}"]
            rows.append(row)
            print(" | ".join(row), flush=True)
            if not args.no_without:
                without = replace(campaign, runs=tuple(r for r in campaign.runs if r.kind != "presliding"))
                result, seconds = fit(without)
                row = [name, "no", *cells(result, truth), "", "", f"{result.stages['dynamic'].seconds:.1f}",
                       f"{seconds:.1f}"]
                rows.append(row)
                print(" | ".join(row), flush=True)
    print()
    print("| axis | presliding run | σ0 error | σ1 error | a3_dyn error | q / true q | rounds | dynamic stage s "
          "| fit s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
