"""Another machine, measured: the default fit of the shipped campaign under two OpenBLAS kernels.

    python experiments/blas_kernels.py [--coretype Sandybridge] [--seed 0] [--keep DIR] [--json FILE]

Runs ``mill-ident fit datasets/thesis-x --seed 0`` (the README's fit, with its bootstrap
intervals) twice, each in its own process: as the machine is, and with
``OPENBLAS_CORETYPE=<coretype>``, which makes OpenBLAS (numpy's and scipy's) use that CPU's
kernels instead of the one it detects. Everything else (numpy's SIMD paths, numba's target,
the seed, the thread count) is the same, so what differs between the two params.json is what
the last bits of the BLAS kernel do to the results.

It prints, per group of params.json fields, the largest relative change
|a - b| / max(|a|, |b|) and the field where it occurs, and how many numbers changed by more
than 1e-6 relative. Groups:

- point estimates: ``motor.*``, ``ripple.*``, ``friction.*``
- standard deviations: ``uncertainty.*``
- intervals: ``intervals.*``
- noise levels: the interval step's per-run shaped noise levels and white level
  (``provenance.optimiser.intervals.noise`` less its band gains and edges)
- band gains: ``provenance.optimiser.intervals.noise.band_gains``
- covariance / correlation: ``diagnostics.*.covariance.*``
- other diagnostics: every other number under ``diagnostics``

Numbers below 1e-12 in magnitude on both sides count as equal (zero up to rounding). Each
run's BLAS kernel (``provenance.runtime.machine.blas``) is printed, so the output shows that
the variable took effect. The variable is for this experiment only: the tests and .ci/run
never set it (issue 28).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any, Iterator

REPO = Path(__file__).resolve().parents[1]
DATASET = REPO / "datasets" / "thesis-x"
#: Magnitude below which two numbers are read as both zero (rounding of a zero).
ZERO_FLOOR = 1e-12
#: A number "changed" when its relative change exceeds this.
CHANGED = 1e-6
#: (group, patterns), first match wins; a number matching none is not reported.
GROUPS = (
    ("point estimates", ("motor.*", "ripple.*", "friction.*")),
    ("standard deviations", ("uncertainty.*",)),
    ("intervals", ("intervals.*",)),
    ("band gains", ("provenance.optimiser.intervals.noise.band_gains*",)),
    ("band edges", ("provenance.optimiser.intervals.noise.band_edges_hz*",)),
    ("noise levels", ("provenance.optimiser.intervals.noise.*",)),
    ("covariance / correlation", ("diagnostics.*.covariance.*",)),
    ("other diagnostics", ("diagnostics.*",)),
)


def fit(out_dir: Path, seed: int, coretype: str | None) -> tuple[dict[str, Any], float]:
    """params.json of ``mill-ident fit datasets/thesis-x --seed SEED`` run in a fresh process, and its wall time (s).

    ``coretype``: the OPENBLAS_CORETYPE of that process (None: the variable unset, the kernel
    OpenBLAS detects).
    """
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    if coretype is not None:
        env["OPENBLAS_CORETYPE"] = coretype
    command = [sys.executable, "-m", "mill_ident.cli", "fit", str(DATASET), "--out", str(out_dir), "--seed", str(seed)]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, cwd=REPO, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"fit ({coretype or 'native'}) exited {proc.returncode}:\n{proc.stderr}")
    return json.loads((out_dir / "params.json").read_text(encoding="utf-8")), time.perf_counter() - start


def numbers(tree: Any, path: str = "") -> Iterator[tuple[str, float]]:
    """(dotted key path, value) of every number in a JSON tree (booleans left out)."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from numbers(value, f"{path}.{key}" if path else str(key))
    elif isinstance(tree, list):
        for i, value in enumerate(tree):
            yield from numbers(value, f"{path}.{i}")
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield path, float(tree)


def group_of(path: str) -> str | None:
    """The `GROUPS` name the dotted key path belongs to, None for a number not reported."""
    for name, patterns in GROUPS:
        if any(fnmatchcase(path, p) for p in patterns):
            return name
    return None


def relative_change(a: float, b: float) -> float:
    """|a - b| / max(|a|, |b|); 0 for two numbers both below `ZERO_FLOOR` or both NaN, inf for NaN vs a number."""
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    scale = max(abs(a), abs(b))
    return 0.0 if scale < ZERO_FLOOR else abs(a - b) / scale


def compare(native: dict[str, Any], other: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per group: the largest relative change, its field and both values, the count of numbers and of changed ones.

    ``provenance.runtime`` (times, versions, the machine) is left out; a field present on one
    side only is counted under ``missing``.
    """
    left = {p: v for p, v in numbers(native) if not p.startswith("provenance.runtime")}
    right = {p: v for p, v in numbers(other) if not p.startswith("provenance.runtime")}
    out: dict[str, dict[str, Any]] = {}
    for path in sorted(left.keys() | right.keys()):
        name = group_of(path)
        if name is None:
            continue
        entry = out.setdefault(name, {"largest": 0.0, "field": "", "native": None, "other": None,
                                      "numbers": 0, "changed": 0, "missing": []})
        if path not in left or path not in right:
            entry["missing"].append(path)
            continue
        change = relative_change(left[path], right[path])
        entry["numbers"] += 1
        entry["changed"] += change > CHANGED
        if change > entry["largest"]:
            entry.update(largest=change, field=path, native=left[path], other=right[path])
    return out


def blas_kernels(document: dict[str, Any]) -> str:
    """The BLAS libraries and kernels a params.json says it ran with, e.g. ``openblas 0.3.30 Haswell``."""
    machine = document.get("provenance", {}).get("runtime", {}).get("machine", {})
    return "; ".join(f"{b['internal_api']} {b['version']} {b['architecture']}" for b in machine.get("blas", [])) or "?"


def main() -> None:
    """Run both fits, print the comparison, and optionally keep the folders and write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coretype", default="Sandybridge", help="OPENBLAS_CORETYPE of the second fit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, help="write the two fit folders here (default: a temporary folder)")
    parser.add_argument("--json", type=Path, help="write the comparison to this file")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        native, native_s = fit(root / "native", args.seed, None)
        other, other_s = fit(root / args.coretype, args.seed, args.coretype)
    print(f"native:                     {native_s:6.0f} s, BLAS {blas_kernels(native)}")
    print(f"OPENBLAS_CORETYPE={args.coretype}: {other_s:6.0f} s, BLAS {blas_kernels(other)}")
    table = compare(native, other)
    print(f"\n{'group':26s} {'numbers':>7s} {'> 1e-6':>7s} {'largest':>9s}  field (native -> other)")
    for name, _ in GROUPS:
        if name not in table:
            continue
        e = table[name]
        where = f"{e['field']} ({e['native']:.6g} -> {e['other']:.6g})" if e["field"] else "-"
        print(f"{name:26s} {e['numbers']:7d} {e['changed']:7d} {e['largest']:9.2e}  {where}")
        if e["missing"]:
            print(f"{'':26s} on one side only: {', '.join(e['missing'][:5])}")
    if args.json:
        args.json.write_text(json.dumps({"coretype": args.coretype, "seed": args.seed, "seconds":
                                         {"native": native_s, "other": other_s},
                                         "blas": {"native": blas_kernels(native), "other": blas_kernels(other)},
                                         "groups": table}, indent=2), encoding="utf-8")


if __name__ == "__main__":
    main()
