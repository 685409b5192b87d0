"""Calibration of the residual tests (validate/residuals.py, issue 22) on the digital twin.

Two phases, each cheap to rerun:

    PYTHONPATH=$PWD python3 experiments/residual_calibration.py fit [VARIANT ...] [--seeds 0-19]
    PYTHONPATH=$PWD python3 experiments/residual_calibration.py frf [VARIANT ...] [--seeds 0-19]
    PYTHONPATH=$PWD python3 experiments/residual_calibration.py table

``fit`` makes each variant's twin campaign for each seed under CACHE/<variant>/seed<N>/campaign
and point-fits it (no intervals) to CACHE/<variant>/seed<N>/params.json; a seed whose
params.json exists is skipped, so the fits run once. ``frf`` adds the same campaign with the twin's
frf run (CACHE/.../campaign_frf; the fit does not read it and the other runs are byte-identical, so
params.json still holds). ``table`` replays every cached campaign on
its fitted parameters (`validate_campaign`), runs `residual_test` on each replay and prints

- the false-alarm table: for the matching twin and the noisy variant, per run kind the runs
  whose test fired, and the campaigns with any false alarm (target: at most 1 of 20);
- the power table: for each unmodelled effect, per run kind the campaigns whose test fired.

Variants (thesis-x preset; the rig's other settings as shipped):

- ``matching``: the preset itself (process noise 0.002 V);
- ``noisy``: 5x process noise (0.01 V) and a slow drift of 0.005 V amplitude over a 60 s period
  (a sinusoidal disturbance, random phase per run, 3 % of the Coulomb level: slower than every
  validated run but the tracking run, which sees most of one period);
- ``noisy_drift50mV``: the same with a 0.05 V drift (the brief's example): a third of the Coulomb
  level, which moves the 3 s open-loop rigid run by 10-100 mm; reported beside the power table;
- ``delay1``: the drive applies the command 1 sample late;
- ``mode38_p02`` / ``mode38_p05``: a structural mode at 38 Hz, zeta 0.04, participation 0.02 / 0.05;
- ``friction20`` / ``friction35``: dry friction varying by +-20 % / +-35 % along the stroke.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

CACHE = Path("/tmp/p4-resid")

VARIANTS = {
    "matching": {},
    "noisy": {"process_noise": 0.01, "effects": {"drift_V": 0.005, "drift_period_s": 60.0}},
    "noisy_drift50mV": {"process_noise": 0.01, "effects": {"drift_V": 0.05, "drift_period_s": 60.0}},
    "delay1": {"effects": {"drive_delay_samples": 1}},
    "mode38_p02": {"effects": {"mode_frequency_hz": 38.0, "mode_damping": 0.04, "mode_participation": 0.02}},
    "mode38_p05": {"effects": {"mode_frequency_hz": 38.0, "mode_damping": 0.04, "mode_participation": 0.05}},
    "friction20": {"effects": {"coulomb_variation": 0.20}},
    "friction35": {"effects": {"coulomb_variation": 0.35}},
}
NULL_VARIANTS = ("matching", "noisy")
#: the brief's example drift, 0.05 V: a third of the Coulomb level, which moves the open-loop runs
#: by tens of mm (rigid fit 65-90 %, dynamic -135 to 7 %): not a model that holds (reported apart)
DRIFT_VARIANTS = ("noisy_drift50mV",)
POWER_VARIANTS = ("delay1", "mode38_p02", "mode38_p05", "friction20", "friction35")


def twin_config(variant: str):
    """The thesis-x truth and the `TwinConfig` of ``variant``."""
    from mill_ident.twin.effects import UnmodelledEffects
    from mill_ident.twin.presets import preset

    truth, cfg = preset("thesis-x")
    spec = dict(VARIANTS[variant])
    effects = spec.pop("effects", {})
    return truth, replace(cfg, effects=UnmodelledEffects(**effects), **spec)


def seed_dir(variant: str, seed: int) -> Path:
    return CACHE / variant / f"seed{seed}"


def fit_one(variant: str, seed: int) -> None:
    """Make and point-fit the campaign of ``variant`` and ``seed`` unless its params.json exists."""
    import mill_ident as mi

    folder = seed_dir(variant, seed)
    if (folder / "params.json").exists():
        return
    truth, cfg = twin_config(variant)
    if variant != "matching" and not cfg.effects.any:
        raise SystemExit(f"{variant}: the twin's effects are off")
    start = time.perf_counter()
    cfg.make_campaign(truth, folder / "campaign", seed=seed)
    campaign = mi.load_campaign(folder / "campaign")
    fit = mi.fit(campaign, mi.FitConfig(seed=0, intervals=mi.IntervalSettings(method="none")))
    mi.write_fit(fit, folder / "fit")
    (folder / "params.json").write_text((folder / "fit" / "params.json").read_text())
    print(f"{variant} seed {seed}: {time.perf_counter() - start:.1f} s", flush=True)


def test_variant(variant: str) -> list[tuple[int, tuple]]:
    """(seed, residual tests) of every cached seed of ``variant``."""
    import mill_ident as mi
    from mill_ident.validate.residuals import residual_tests

    out = []
    for folder in sorted(CACHE.joinpath(variant).glob("seed*"), key=lambda p: int(p.name[4:])):
        if not (folder / "params.json").exists():
            continue
        with_frf = folder / "campaign_frf"
        campaign = mi.load_campaign(with_frf if FRF and with_frf.exists() else folder / "campaign")
        document = mi.read_fit(folder / "params.json")
        validation = mi.validate_campaign(campaign, document.params)
        out.append((int(folder.name[4:]), residual_tests(validation, campaign, document.params,
                                                         uncertainty=document.uncertainty if BOUNDED else None)))
    return out


BOUNDED = False  # True: parameter errors of PARAMETER_SD_FACTOR sd in the covariance instead of free
KINDS = ("step", "tracking", "rigid", "dynamic", "frf")
#: replay the campaign with the frf run (branch p4-frfrun) where `frf` made it: the same seed with
#: the frf run added, every other run byte-identical, so the cached params.json still fits it
FRF = True


def kind_row(variant: str, results: list[tuple[int, tuple]]) -> str:
    """One table row: per kind the runs whose test fired, and the campaigns with any."""
    cells, any_fired = [], 0
    for kind in KINDS:
        tests = [t for _, ts in results for t in ts if t.kind == kind]
        fired = sum(t.passed is False for t in tests)
        judged = [t for t in tests if t.passed is not None]
        worst = max((t.statistic / t.threshold for t in judged), default=float("nan"))
        share = max((100 * t.explained_fraction for t in judged), default=float("nan"))
        cells.append(f"{fired}/{len(tests)} ({worst:.2f}; {share:.1f} %; {len(tests) - len(judged)} n/a)")
    any_fired = sum(any(t.passed is False for t in ts) for _, ts in results)
    return f"| {variant} | " + " | ".join(cells) + f" | {any_fired}/{len(results)} |"


def print_tables() -> None:
    """The false-alarm and power tables (module docstring)."""
    header = ("| variant | " + " | ".join(KINDS) + " | campaigns with a firing |\n|"
              + " --- |" * (len(KINDS) + 2))
    print("false alarms: runs whose residual test fired / runs (largest statistic / threshold; largest "
          "explained share of the whitened residual; runs not judged)")
    print(header)
    for variant in NULL_VARIANTS:
        print(kind_row(variant, test_variant(variant)))
    print("\npower: runs whose residual test fired / runs (as above)")
    print(header)
    for variant in POWER_VARIANTS + DRIFT_VARIANTS:
        print(kind_row(variant, test_variant(variant)))


def add_frf(variant: str, seeds: list[int]) -> None:
    """Make CACHE/<variant>/seed<N>/campaign_frf: the campaign again, now with its frf run."""
    import filecmp

    for seed in seeds:
        folder = seed_dir(variant, seed)
        if (folder / "campaign_frf").exists() or not (folder / "params.json").exists():
            continue
        truth, cfg = twin_config(variant)
        cfg.make_campaign(truth, folder / "campaign_frf", seed=seed)
        for name in ("rigid.csv", "step.csv", "dynamic.csv", "tracking.h5"):
            if not filecmp.cmp(folder / "campaign" / name, folder / "campaign_frf" / name, shallow=False):
                raise SystemExit(f"{folder}: {name} differs with the frf run; refit instead")


def parse_seeds(text: str) -> list[int]:
    if "-" in text:
        low, high = text.split("-")
        return list(range(int(low), int(high) + 1))
    return [int(s) for s in text.split(",")]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    fit = sub.add_parser("fit")
    fit.add_argument("variants", nargs="*", default=list(VARIANTS))
    fit.add_argument("--seeds", default="0-19")
    frf = sub.add_parser("frf")
    frf.add_argument("variants", nargs="*", default=list(VARIANTS))
    frf.add_argument("--seeds", default="0-19")
    sub.add_parser("table")
    args = parser.parse_args(argv)
    if args.command == "fit":
        for variant in args.variants:
            for seed in parse_seeds(args.seeds):
                fit_one(variant, seed)
        return 0
    if args.command == "frf":
        for variant in args.variants:
            add_frf(variant, parse_seeds(args.seeds))
        return 0
    print_tables()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
