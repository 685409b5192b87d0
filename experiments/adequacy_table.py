"""The adequacy verdict on twins of the shipped axis (issue 22, "Done when"): false alarms and detections.

For each rig (the thesis-x twin, `TwinConfig`, with one unmodelled effect of
`mill_ident.twin.effects.UnmodelledEffects` or none) and seed, the twin logs the whole preset
campaign (frf run included), ``mill_ident.fit`` makes the point fit (seeded, no interval step:
the adequacy tests read only the point estimate) and ``validate_campaign`` replays it and gives
the verdict. Prints, per rig: how many campaigns were judged adequate / inadequate /
undetermined, which tests failed how often, and for the effect rigs whether the expected
finding was named with its size within 25 %.

    PYTHONPATH=$PWD python3 experiments/adequacy_table.py [--seeds 0-19] [--effect-seeds 0-4]
                                                           [--rigs matching,noisy,...] [--work DIR] [--jobs 2]

Campaigns and params.json files are kept under ``--work`` (default /tmp/mill-ident-adequacy), so
a rerun only validates. About 25 s per campaign and 2 jobs on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

#: rig name -> (TwinConfig changes, UnmodelledEffects keywords, expected failing test, quantity, true size)
RIGS = {
    "matching": ({}, {}, None, None, None),
    # issue 29's noisy axis: 5x the process noise and a 0.01 V cable-force sine of 13 s period
    "noisy": ({"process_noise": 0.01}, {"drift_V": 0.01, "drift_period_s": 13.0}, None, None, None),
    "noisy_drift30mV": ({"process_noise": 0.01}, {"drift_V": 0.03, "drift_period_s": 60.0}, None, None, None),
    "delay1": ({}, {"drive_delay_samples": 1}, "frf.delay", ("delay", "samples"), 1.0),
    "mode38": ({}, {"mode_frequency_hz": 38.0, "mode_damping": 0.04, "mode_participation": 0.02}, "frf.mode",
               ("mode_frequency", "Hz"), 38.0),
    "coulomb20": ({}, {"coulomb_variation": 0.20}, "stroke.dry_friction", ("dry_friction_change", "%"), 20.0),
    "coulomb35": ({}, {"coulomb_variation": 0.35}, "stroke.dry_friction", ("dry_friction_change", "%"), 35.0),
}


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def _campaign_and_params(rig: str, seed: int, work: Path) -> tuple[Path, Path]:
    """The rig's campaign of ``seed`` and its point fit, made once under ``work``."""
    from mill_ident import fit, write_fit
    from mill_ident.campaign import load_campaign
    from mill_ident.identify.interval_settings import IntervalSettings
    from mill_ident.identify.pipeline import FitConfig
    from mill_ident.twin import preset
    from mill_ident.twin.effects import UnmodelledEffects

    changes, effects, *_ = RIGS[rig]
    folder, out = work / rig / f"seed{seed}" / "campaign", work / rig / f"seed{seed}" / "fit"
    if not (out / "params.json").is_file():
        truth, cfg = preset("thesis-x")
        cfg = replace(cfg, **changes, effects=UnmodelledEffects(**effects))
        if not (folder / "campaign.toml").is_file():
            cfg.make_campaign(truth, folder, seed=seed)
        result = fit(load_campaign(folder), FitConfig(seed=seed, intervals=IntervalSettings(method="none")))
        write_fit(result, out)
    return folder, out / "params.json"


def judge(rig: str, seed: int, work: str) -> dict:
    """Fit (once) and validate one campaign; the verdict and the failed findings."""
    from mill_ident.campaign import load_campaign
    from mill_ident.model.params import Params
    from mill_ident.validate import validate_campaign

    folder, params_path = _campaign_and_params(rig, seed, Path(work))
    params = Params.from_dict(json.loads(params_path.read_text()), source=str(params_path))
    started = time.perf_counter()
    result = validate_campaign(load_campaign(folder), params)
    seconds = time.perf_counter() - started
    failed = [{"test": f.test, "run": f.run, "message": f.message,
               "quantities": {f"{q.name} ({q.unit})": q.value for q in f.quantities}}
              for f in result.adequacy.failed]
    return {"rig": rig, "seed": seed, "verdict": result.adequacy.verdict, "failed": failed, "seconds": seconds}


def _size(entry: dict, test: str, quantity: tuple[str, str]) -> float:
    for f in entry["failed"]:
        if f["test"] == test:
            value = f["quantities"].get(f"{quantity[0]} ({quantity[1]})")
            if value is not None:
                return abs(value)
    return math.nan


def report(entries: list[dict]) -> str:
    """The table experiments/README.md records."""
    lines = ["| rig | campaigns | adequate | inadequate | undetermined | failed tests (campaigns) | expected finding "
             "named | size within 25 % | validate s (median; 2 jobs on 2 cores) |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for rig, (_, _, test, quantity, truth) in RIGS.items():
        mine = [e for e in entries if e["rig"] == rig]
        if not mine:
            continue
        verdicts = Counter(e["verdict"] for e in mine)
        tests = Counter(t for e in mine for t in sorted({f["test"] for f in e["failed"]}))
        named = within = "-"
        if test is not None:
            sizes = [_size(e, test, quantity) for e in mine]
            named = f"{sum(math.isfinite(s) for s in sizes)}/{len(mine)}"
            within = f"{sum(math.isfinite(s) and abs(s - truth) <= 0.25 * truth for s in sizes)}/{len(mine)}"
            found = [s for s in sizes if math.isfinite(s)]
            if found:
                within += f" ({min(found):.3g}-{max(found):.3g})"
        seconds = sorted(e["seconds"] for e in mine)[len(mine) // 2]
        lines.append(f"| {rig} | {len(mine)} | {verdicts['adequate']} | {verdicts['inadequate']} | "
                     f"{verdicts['undetermined']} | {', '.join(f'{t} ({n})' for t, n in tests.most_common()) or '-'} | "
                     f"{named} | {within} | {seconds:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-19", help="seeds of the matching and noisy rigs")
    parser.add_argument("--effect-seeds", default="0-4", help="seeds of the rigs with an effect")
    parser.add_argument("--rigs", default=",".join(RIGS))
    parser.add_argument("--work", default="/tmp/mill-ident-adequacy")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", default=None, help="write every campaign's verdict and failed findings here")
    args = parser.parse_args(argv)
    rigs = args.rigs.split(",")
    jobs = [(rig, seed) for rig in rigs
            for seed in (_seeds(args.seeds) if RIGS[rig][2] is None else _seeds(args.effect_seeds))]
    with ProcessPoolExecutor(args.jobs) as pool:
        entries = list(pool.map(judge, *zip(*jobs), [args.work] * len(jobs)))
    for e in entries:
        if e["failed"] and (RIGS[e["rig"]][2] is None):
            for f in e["failed"]:
                print(f"false alarm {e['rig']} seed {e['seed']}: {f['test']} {f['run']}: {f['message']}", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(entries, indent=1))
    print(report(entries))
    return 0


if __name__ == "__main__":
    sys.exit(main())
