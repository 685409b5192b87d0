"""Interval coverage (issue 10, item 3): how often the 0.95 bootstrap interval holds the truth.

For each noise seed s of ``--seeds`` (default 0..19), the twin (preset thesis-x, or a lighter
campaign of the same run kinds with ``--light``) logs a campaign with seed s; ``mill_ident.fit``
fits it with the default settings and a ``--replicates``-replicate bootstrap
(`mill_ident.identify.bootstrap`), and the script records for K, a0, a1, sigma0, sigma1 (and
every other bootstrapped parameter) whether the truth lies inside the interval and the
interval's width. The replicates are kept, so the table also scores the other constructions
of `mill_ident.identify.intervals.bootstrap_interval` (basic on quantiles, percentile, normal)
on the same fits.

    python experiments/interval_coverage.py [--seeds 0-19] [--replicates 20] [--light] [--warm-start]
                                            [--estimate-noise] [--json FILE] [--resume]

One seed takes about a minute on 2 cores (point fit and 20 replicates). ``--json`` writes every
seed's intervals and replicates as they finish; ``--resume`` reads that file and skips the seeds
it already holds. Prints the table that experiments/README.md records under "Interval coverage".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import mill_ident
from mill_ident.campaign import load_campaign
from mill_ident.identify.bootstrap import simulated_parameters
from mill_ident.identify.interval_settings import IntervalSettings
from mill_ident.identify.intervals import BOOTSTRAP_INTERVALS, bootstrap_interval
from mill_ident.identify.pipeline import FitConfig
from mill_ident.twin import TwinConfig, make_campaign, preset

#: The parameters issue 10 holds to >= 85 % coverage.
TARGETS = ("motor.K", "friction.a0", "friction.a1", "friction.sigma0", "friction.sigma1")
TARGET_COVERAGE = 0.85


def light_config(cfg: TwinConfig) -> TwinConfig:
    """The same run kinds with fewer and shorter runs: 3 ripple jogs, 10 static speeds, shorter dynamic runs."""
    return replace(cfg, ripple_loads=(-1.2, 0.0, 1.2),
                   static_speeds=(-25.0, -12.0, -5.0, -2.0, -0.5, 0.5, 2.0, 5.0, 12.0, 25.0),
                   dynamic_duration=10.0, tracking_duration=10.0, tracking_compensation_from=5.0)


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def _value(params, qualified: str) -> float:
    section, name = qualified.split(".")
    value = getattr(getattr(params, section), name)
    return math.nan if value is None else float(value)


def fit_seed(seed: int, *, replicates: int, light: bool, workers: int | None,
             settings: IntervalSettings | None = None) -> dict:
    """Log, fit and bootstrap one twin campaign; return its point estimates, intervals and replicates."""
    truth, cfg = preset("thesis-x")
    if light:
        cfg = light_config(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        folder = make_campaign(truth, Path(tmp) / "thesis-x", seed=seed, config=cfg)
        campaign = load_campaign(folder)
        started = time.perf_counter()
        base = settings or IntervalSettings()
        fit = mill_ident.fit(campaign, FitConfig(intervals=replace(base, replicates=replicates, workers=workers)))
        seconds = time.perf_counter() - started
    boot = fit.intervals.bootstrap
    block = fit.intervals.block
    keys = sorted(boot.replicates) if boot is not None else []
    simulated = simulated_parameters(fit.params)
    return {
        "seed": seed, "seconds": seconds, "intervals_seconds": fit.intervals.seconds,
        "method": block.get("method", ""),
        "noise_std_V": boot.noise.noise_std_V if boot is not None else None,
        "truth": {k: _value(truth, k) for k in keys},
        "point": {k: _value(fit.params, k) for k in keys},
        "interval": {k: block[k.split(".")[0]][k.split(".")[1]] for k in keys
                     if k.split(".")[1] in block.get(k.split(".")[0], {})},
        "replicates": {k: [None if not math.isfinite(v) else float(v) for v in boot.replicates[k]] for k in keys},
        "simulated": sorted(k for k in keys if k in simulated),
        "failed": {str(k): v for k, v in (boot.failed.items() if boot is not None else ())},
    }


def score(records: list[dict], construction: str | None = None) -> dict[str, dict[str, float]]:
    """Per parameter: share of seeds whose interval holds the truth, mean relative width, mean |error|.

    construction None scores the intervals the fit wrote; otherwise they are rebuilt from the
    stored replicates with that `bootstrap_interval` method (a parameter the simulation does not
    read keeps "normal", as the fit does).
    """
    out: dict[str, dict[str, float]] = {}
    keys = sorted({k for r in records for k in r["interval"]})
    for key in keys:
        hits, widths, errors = [], [], []
        for r in records:
            if key not in r["interval"]:
                continue
            truth, point = r["truth"][key], r["point"][key]
            if construction is None:
                low, high = r["interval"][key]
            else:
                reps = np.array([np.nan if v is None else v for v in r["replicates"][key]], dtype=float)
                method = construction if key in r["simulated"] else "normal"
                low, high = bootstrap_interval(point, reps, method=method,
                                               lower_limit=0.0 if key.startswith("friction") else None)
            hits.append(low <= truth <= high)
            scale = abs(truth) if truth else 1.0
            widths.append((high - low) / scale)
            errors.append(abs(point - truth) / scale)
        out[key] = {"coverage": float(np.mean(hits)), "n": len(hits), "mean_relative_width": float(np.mean(widths)),
                    "mean_relative_error": float(np.mean(errors))}
    return out


def table(records: list[dict]) -> str:
    """The README table: coverage and mean width per parameter, the fit's intervals and the alternatives."""
    written = score(records)
    others = {c: score(records, c) for c in BOOTSTRAP_INTERVALS}
    lines = ["| parameter | coverage (written, basic-t) | mean width, % of truth | mean abs. error, % | "
             + " | ".join(f"coverage {c}" for c in BOOTSTRAP_INTERVALS if c != "basic-t") + " |",
             "| --- | --- | --- | --- | " + " | ".join("---" for c in BOOTSTRAP_INTERVALS if c != "basic-t") + " |"]
    order = [k for k in TARGETS if k in written] + [k for k in written if k not in TARGETS]
    for key in order:
        w = written[key]
        mark = "**" if key in TARGETS else ""
        cells = [f"{mark}{key}{mark}", f"{100 * w['coverage']:.0f} % ({w['n']})", f"{100 * w['mean_relative_width']:.3g}",
                 f"{100 * w['mean_relative_error']:.3g}"]
        cells += [f"{100 * others[c][key]['coverage']:.0f} %" for c in BOOTSTRAP_INTERVALS if c != "basic-t"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the seeds, print the table; exit 1 when a target parameter's coverage is under 85 %."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-19")
    parser.add_argument("--replicates", type=int, default=20)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--light", action="store_true", help="fewer and shorter runs of the same kinds")
    parser.add_argument("--warm-start", action="store_true", help="IntervalSettings.warm_start = true")
    parser.add_argument("--estimate-noise", action="store_true", help="IntervalSettings.fixed_noise = false")
    parser.add_argument("--json", type=Path, default=None, help="write every seed's record here as it finishes")
    parser.add_argument("--resume", action="store_true", help="skip the seeds the --json file already holds")
    args = parser.parse_args(argv)
    records: list[dict] = []
    if args.resume and args.json is not None and args.json.is_file():
        records = json.loads(args.json.read_text(encoding="utf-8"))["records"]
    done = {r["seed"] for r in records}
    for seed in _seeds(args.seeds):
        if seed in done:
            continue
        settings = IntervalSettings(warm_start=args.warm_start, fixed_noise=not args.estimate_noise)
        record = fit_seed(seed, replicates=args.replicates, light=args.light, workers=args.workers,
                          settings=settings)
        records.append(record)
        inside = " ".join(f"{k.split('.')[1]}:{'in' if r[0] <= record['truth'][k] <= r[1] else 'OUT'}"
                          for k, r in record["interval"].items() if k in TARGETS)
        print(f"seed {seed:3d}: {record['seconds']:.0f} s (intervals {record['intervals_seconds']:.0f} s), "
              f"noise {record['noise_std_V']:.3g} V, {inside}", flush=True)
        if args.json is not None:
            args.json.write_text(json.dumps({"light": args.light, "replicates": args.replicates, "records": records},
                                            indent=1), encoding="utf-8")
    print()
    print(f"{len(records)} seeds, {args.replicates} replicates, {'light' if args.light else 'full'} thesis-x campaign")
    print(table(records))
    written = score(records)
    short = [k for k in TARGETS if k in written and written[k]["coverage"] < TARGET_COVERAGE]
    if short:
        print(f"under {100 * TARGET_COVERAGE:.0f} %: {', '.join(short)}")
    return 1 if short else 0


if __name__ == "__main__":
    sys.exit(main())
