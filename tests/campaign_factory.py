"""Small campaigns for tests: plausible columns per kind, CSV text to break, manifests.

Everything is seeded; sizes default to 100 samples above the kind's minimum duration so
that tests stay fast.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from mill_ident.campaign import dumps_toml, write_campaign
from mill_ident.units import CLOSED_LOOP_KINDS, MIN_DURATION_S_BY_KIND

SAMPLE_TIME_S = 0.001
ENCODER_MM = 2e-5
#: Commanded speed, mm/s, of the constant-speed kinds.
SPEED_MM_S = {"ripple": 4.0, "static": 5.0, "rigid": 60.0}


def run_columns(kind: str, *, n: int | None = None, sample_time: float = SAMPLE_TIME_S,
                seed: int = 0) -> dict[str, np.ndarray]:
    """t (s), u (V), x (mm, quantised to 20 nm) and, for closed-loop kinds (presliding, step,
    tracking, frf) and ripple/static, r (mm)."""
    rng = np.random.default_rng(seed)
    n = int(round(MIN_DURATION_S_BY_KIND[kind] / sample_time)) + 100 if n is None else n
    t = np.arange(n) * sample_time
    if kind in SPEED_MM_S:
        speed = SPEED_MM_S[kind]
        x = speed * t + 0.002 * np.sin(2 * np.pi * speed * t / 31.93)
        u = 0.3 + 0.05 * np.sin(2 * np.pi * 3.0 * t) + 0.002 * rng.standard_normal(n)
        r = speed * t if kind != "rigid" else None
    elif kind == "dynamic":
        x = 0.4 * np.sin(2 * np.pi * 0.5 * t)
        u = 0.3 * np.sin(2 * np.pi * 0.5 * t)
        r = None
    elif kind == "presliding":
        # bursts at 2 Hz about x0 = 5 mm: 2 µm for 1 s, then 20 µm; x follows at 98 %, u a stiff spring
        burst = np.where(t < 1.0, 0.002, 0.02) * np.sin(2 * np.pi * 2.0 * t)
        r = 5.0 + burst
        x = 5.0 + 0.98 * burst
        u = 0.1 + np.clip(120.0 * 0.98 * burst, -0.35, 0.35)
    elif kind == "step":
        r = np.where(t > 0.05, -4.0, 0.0)
        x = np.where(t > 0.05, -4.0 + 4.0 * np.cos(2 * np.pi * 5.0 * (t - 0.05)), 0.0)
        u = 0.02 * (r - x)
    elif kind == "tracking":
        r = 5.0 * np.sin(2 * np.pi * 0.4 * t)
        x = r - 0.01 * np.cos(2 * np.pi * 0.4 * t)
        u = 0.5 * np.cos(2 * np.pi * 0.4 * t)
    elif kind == "frf":
        r, x, u = frf_signals(t)
    else:
        raise ValueError(f"unknown kind {kind!r}")
    x = np.round(x / ENCODER_MM) * ENCODER_MM
    columns = {"t": t, "u": u, "x": x}
    if r is not None:
        columns["r"] = r
    return columns


#: The factory's frf excitation: a multisine of period 0.25 s, lines every 4 Hz from 4 to 200 Hz.
FRF_EXCITATION = {"signal": "multisine", "added_to": "reference", "f_min_hz": 4.0, "f_max_hz": 200.0,
                  "period_s": 0.25}


def frf_signals(t: np.ndarray, *, amplitude_mm: float = 1e-3, speed: float = 10.0,
                f_max_hz: float = 200.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r mm, x mm, u V) of an frf run: a jog at ``speed`` mm/s plus a multisine in r of period 0.25 s,
    lines every 4 Hz from 4 Hz to ``f_max_hz`` of ``amplitude_mm`` * 4 Hz / f (Schroeder phases);
    x follows r at 90 %, u = 0.3 V + 0.02 V per line (no amplitude: ``amplitude_mm = 0``)."""
    freqs = np.arange(4.0, f_max_hz + 1e-9, 4.0)
    phases = -np.pi * np.arange(1, freqs.size + 1) * np.arange(freqs.size) / freqs.size
    waves = np.cos(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None])
    offset = (amplitude_mm * 4.0 / freqs) @ waves
    r = speed * t + offset
    u = 0.3 + (0.02 if amplitude_mm > 0 else 0.0) * waves.sum(axis=0) / np.sqrt(freqs.size)
    return r, speed * t + 0.9 * offset, u


def entry_for(kind: str, file: str, **extra: Any) -> dict[str, Any]:
    """A [[runs]] entry with what the kind needs (controller for closed loop, speed where commanded)."""
    entry: dict[str, Any] = {"file": file, "kind": kind}
    if kind in SPEED_MM_S and kind != "rigid":
        entry["speed"] = SPEED_MM_S[kind]
    if kind == "ripple":
        entry["load"] = "none"
    if kind == "step":
        entry.update(controller={"type": "p", "kp": 0.02}, compensation=True)
    if kind == "tracking":
        entry.update(controller={"type": "pd", "kp": 103.8, "kd": 0.771}, compensation_from=1.0)
    if kind == "presliding":
        entry.update(controller={"type": "pid", "kp": 197.2, "ki": 9862.0, "kd": 1.315}, compensation=False)
    if kind == "frf":
        entry.update(speed=10.0, controller={"type": "pid", "kp": 31.56, "ki": 631.1, "kd": 0.526},
                     excitation=dict(FRF_EXCITATION))
    entry.update(extra)
    return entry


def make_campaign(folder: Path, kinds: Sequence[str] = ("rigid",), *, ext: str = ".csv", seed: int = 0,
                  **manifest: Any) -> Path:
    """A valid campaign with one run per kind, written by `write_campaign`."""
    runs = [(entry_for(kind, f"{kind}_{i}{ext}"), run_columns(kind, seed=seed + i))
            for i, kind in enumerate(kinds)]
    top = {"name": "test-campaign", "axis": "X", "encoder_resolution": ENCODER_MM}
    top.update(manifest)
    return write_campaign(folder, top, runs)


def csv_lines(columns: Mapping[str, np.ndarray]) -> list[str]:
    """The lines of a run CSV (header first, no line ends): ``lines[k]`` is file line ``k + 1``."""
    names = list(columns)
    table = np.column_stack([np.asarray(columns[c], dtype=float) for c in names])
    return [",".join(names)] + [",".join(f"{v:.10g}" for v in row) for row in table]


def write_manifest(folder: Path, entries: Sequence[Mapping[str, Any]], **top: Any) -> Path:
    """Write ``folder/campaign.toml`` for ``entries`` (default name "test")."""
    folder.mkdir(parents=True, exist_ok=True)
    document = {"name": "test", **top, "runs": list(entries)}
    (folder / "campaign.toml").write_text(dumps_toml(document), encoding="utf-8")
    return folder


def write_csv_run(folder: Path, file: str, lines: Sequence[str], *, kind: str = "rigid",
                  final_newline: bool = True, **entry: Any) -> Path:
    """A one-run campaign whose CSV holds exactly ``lines``; returns the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines) + ("\n" if final_newline else "")
    (folder / file).write_text(text, encoding="utf-8")
    write_manifest(folder, [entry_for(kind, file, **entry)])
    return folder


# --- a small twin campaign, fitted and validated -------------------------------------------------

#: Short runs, three loads, six static speeds: every stage of a twin campaign runs in seconds.
SMALL_TWIN = dict(ripple_loads=(-0.6, 0.0, 0.6), static_speeds=(-10.0, -4.0, -1.0, 1.0, 4.0, 10.0),
                  static_max_duration=4.0, rigid_duration=2.0, dynamic_duration=5.0, step_duration=2.0,
                  tracking_duration=6.0, tracking_compensation_from=3.0, frf_periods=4)
#: A cheap dynamic stage (small swarms, one estimation round on two-member ensembles, a short
#: polish; the static swarm is fast at its defaults) and no interval step: for tests of mechanics
#: (batch, outputs, signals), not of accuracy or intervals (test_presliding_fit, test_bootstrap).
#: About half the default point fit's time on a SMALL_TWIN campaign.
CHEAP_DYNAMIC_TOML = ("[dynamic]\nmembers = 2\nfinal_members = 2\nweight_members = 8\nrounds = 1\n"
                      "polish_max_nfev = 4\npresliding_particles = 6\npresliding_iterations = 4\n"
                      "[dynamic.swarm]\nmax_iter = 10\nn_particles = 10\n")
CHEAP_FIT_TOML = CHEAP_DYNAMIC_TOML + "[intervals]\nmethod = \"none\"\n"


@dataclass(frozen=True)
class SmallResult:
    """What `small_validated_result` made: the campaign folder, the result folder (params.json, fit.h5,
    validate.json, validate.h5), the fit config file and the `FitResult`."""

    campaign: Path
    result_dir: Path
    config: Path
    fit_result: Any


def tree_hash(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (hidden ones too), by relative path; folders as "dir"."""
    return {p.relative_to(folder).as_posix(): ("dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(folder.rglob("*"))}


def small_validated_result(base: Path, *, seed: int = 1) -> SmallResult:
    """A `SMALL_TWIN` campaign of the thesis-x truth under ``base``, fitted with `CHEAP_FIT_TOML` and
    validated through the CLI."""
    import dataclasses

    from click.testing import CliRunner

    from mill_ident.campaign import load_campaign
    from mill_ident.cli import main
    from mill_ident.identify.pipeline import FitConfig, fit
    from mill_ident.schema import write_fit
    from mill_ident.twin import make_campaign, preset

    truth, cfg = preset("thesis-x")
    campaign = make_campaign(truth, base / "campaign", seed=seed, config=dataclasses.replace(cfg, **SMALL_TWIN))
    config = base / "cheap.toml"
    config.write_text(CHEAP_FIT_TOML, encoding="utf-8")
    result = fit(load_campaign(campaign),
                      FitConfig.from_mapping(tomllib.loads(CHEAP_FIT_TOML), source=str(config)))
    out = base / "result"
    write_fit(result, out)
    run = CliRunner().invoke(main, ["validate", str(campaign), "--params", str(out / "params.json"),
                                    "--out", str(out)])
    assert run.exit_code == 0, run.output
    return SmallResult(campaign, out, config, result)
