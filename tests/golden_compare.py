"""How two JSON documents of mill-ident are compared: the golden test's rules, in one place.

tests/test_golden.py compares a fresh fit of the shipped campaign with tests/golden/thesis-x;
tests/test_provenance.py and the api-docs example of tests/test_codebase.py use the same rules.
`compare` walks both trees, so it follows the schema as it grows: a key that appears or
disappears is a difference too. On the machine the golden files were made on
(`machine_signature`) every number must agree to its last digits (`TOLERANCES`); on another,
each field to what is portable about it (`PORTABLE_TOLERANCES`, measured: issue 28).
"""

from __future__ import annotations

import math
from fnmatch import fnmatchcase
from typing import Any

#: Key paths (dotted, list items by index, fnmatch patterns) left out of the comparison: what
#: changes from run to run or machine to machine, not results.
EXCLUDED = (
    "provenance.runtime", "provenance.runtime.*",          # wall times, threads, the machine (versions, BLAS, SIMD)
    "*wall_time*", "*stage_seconds*", "*elapsed*",
    "provenance.tool_version", "provenance.version",        # the tool's version (checked apart for reports/)
    "provenance.campaign_root", "*path", "*_dir", "*folder",  # where the files were
    "provenance.params_sha256",                             # hash of a params.json that holds runtimes
    "*generated*", "*timestamp*", "*created*",
)

#: (pattern, "rel" | "abs", tolerance), first match wins; every other number: DEFAULT.
TOLERANCES = (
    ("*fit*percent*", "abs", 1e-6),                         # fit percentages
    ("uncertainty.*", "rel", 1e-6), ("*.uncertainty.*", "rel", 1e-6),
    ("intervals.*", "rel", 1e-6), ("*.intervals.*", "rel", 1e-6),
    ("motor.*", "rel", 1e-9), ("ripple.*", "rel", 1e-9), ("friction.*", "rel", 1e-9),  # the parameters
    ("provenance.params.*", "rel", 1e-9),                   # validate.json's copy of them
    ("diagnostics.*", "rel", 1e-6), ("*.diagnostics.*", "rel", 1e-6),
)
DEFAULT = ("rel", 1e-6)

#: Portability (issue 28). `TOLERANCES` hold where the fresh run is computed as the golden file was:
#: the same numpy, scipy and numba, the same BLAS kernels, the same SIMD level (`machine_signature`);
#: then every number agrees to its last digits, since a fit runs BLAS on one thread
#: (`model.threads.single_thread_blas`) and numba's kernels give the same bits on any thread count.
#: On another machine the last bits of intermediate results differ, and what a step amplifies moves by
#: more. The table below states, per field, what is portable. Figures: experiments/golden_spread.py,
#: three perturbations of every logged sample by a relative 1e-12 (the stand-in for another machine;
#: experiments/README.md "golden_spread.py"), largest relative change over the three; each tolerance
#: is about 3x that.
PORTABLE_TOLERANCES = (
    # The continuous stages: ripple, rigid, static (measured <= 5.4e-7 under a 1e-12 change of the
    # data: condition numbers up to 5e5; a machine's last bits are 1e-16, so 1e-9 holds with room).
    ("motor.*", "rel", 1e-9), ("ripple.period", "rel", 1e-9),
    ("friction.a0", "rel", 1e-9), ("friction.a1", "rel", 1e-9), ("friction.v0", "rel", 1e-9),
    ("friction.a2", "rel", 1e-9), ("friction.a3", "rel", 1e-9),
    # a ripple coefficient near zero (order 1's a, 5.6e-6 V) moved by 2.6e-8 V: absolute, in V and rad
    ("ripple.harmonics.*", "abs", 1e-7),
    # The dynamic stage fits replays of the quantised closed loop (encoder counts, DAC steps): a last
    # bit forks a replay, and its polish's path with it (experiments/README.md, "Amplifiers").
    # Measured: a3_dyn 6.5e-3 (and 6.1e-3 between 1 and 2 BLAS threads before the pin), sigma1
    # 1.7e-3, sigma0 1.3e-4 (1.7e-4).
    ("friction.a3_dyn", "rel", 0.02), ("friction.sigma1", "rel", 5e-3), ("friction.sigma0", "rel", 5e-4),
    ("provenance.params.friction.a3_dyn", "rel", 0.02), ("provenance.params.friction.sigma1", "rel", 5e-3),
    ("provenance.params.friction.sigma0", "rel", 5e-4), ("provenance.params.*", "rel", 1e-9),  # validate.json's copy
    # The bootstrap's standard deviations and intervals: every replicate re-simulates the quantised
    # loop, so a fork re-draws part of its noise. Measured: sd of sigma1 0.17, sigma0 0.145, a3_dyn
    # 0.06 (a 20-replicate standard deviation's own sampling error is 16 %); a3_dyn's interval 0.067,
    # sigma1's 2.9e-3, sigma0's 2.4e-4; every other sd and interval <= 4.1e-3 (the ripple stage's).
    ("uncertainty.friction.sigma0", "rel", 0.5), ("uncertainty.friction.sigma1", "rel", 0.5),
    ("uncertainty.friction.a3_dyn", "rel", 0.5), ("uncertainty.*", "rel", 0.02),
    ("intervals.friction.a3_dyn.*", "rel", 0.2), ("intervals.friction.sigma1.*", "rel", 0.01),
    ("intervals.*", "rel", 2e-3),
    # the noise the replicates carry, measured on the quantised replays: a run's level 0.198, the
    # band gains and the campaign level less (tests/test_perturbation.py bounds them the same way)
    ("provenance.optimiser.intervals.noise.*", "rel", 0.5), ("provenance.optimiser.*", "rel", 1e-6),
    # the ripple stage's per-run residual RMS (8.4e-3, a resampling of the jogs): 3x
    ("results.ripple.*", "rel", 0.03), ("results.rigid.*", "rel", 1e-4), ("results.static.*", "rel", 1e-4),
    # validate.json: the replays are of the quantised loop too, at parameters that moved as above.
    # Measured between 1 and 2 BLAS threads (before the pin; the dynamic stage then moved as on another
    # machine): fit percentages by 1.03 points, the runs' error statistics by 0.123 relative.
    ("*fit*percent*", "abs", 3.0), ("runs.*", "rel", 0.4), ("summary.*", "rel", 0.4),
)
#: What is not portable at all, beside `EXCLUDED`: the dynamic stage's per-run and per-burst fit
#: statistics (results.dynamic: chi2 of one burst moved 0.73), the stages' iteration counts and
#: messages, and
#: ``diagnostics`` (a dump for people: the dynamic stage's covariance entries moved by up to 100 %).
PORTABLE_EXCLUDED = ("results.dynamic", "results.dynamic.*", "diagnostics", "diagnostics.*",
                     "stages.*.nit", "stages.*.nfev", "*.nfev", "*.njev", "*.nit", "*polish_nfev*",
                     # texts that print moving numbers or a termination test (the static polish's
                     # gtol against ftol, its parameters the same to 1e-12)
                     "stages.*.message", "intervals.method")
#: The parts of ``provenance.runtime.machine`` that decide the last bits of a fit (thread counts do not).
MACHINE_KEYS = ("numpy", "scipy", "numba", "simd_level")
#: Below this magnitude a relative tolerance is read as absolute (numbers that are zero up to rounding).
ABS_FLOOR = 1e-12


def is_excluded(path: str, portable: bool = False) -> bool:
    """True when the dotted key path is one of `EXCLUDED` (or lies below one), or, comparing
    across machines (``portable``), of `PORTABLE_EXCLUDED`."""
    patterns = EXCLUDED + (PORTABLE_EXCLUDED if portable else ())
    return any(fnmatchcase(path, p) or fnmatchcase(path, p + ".*") for p in patterns)


def tolerance(path: str, portable: bool = False) -> tuple[str, float]:
    """("rel" | "abs", tolerance) that applies to the number at the dotted key path: `TOLERANCES`
    on the golden file's machine, `PORTABLE_TOLERANCES` (then `TOLERANCES`) on another."""
    for pattern, kind, tol in (PORTABLE_TOLERANCES if portable else ()) + TOLERANCES:
        if fnmatchcase(path, pattern):
            return kind, tol
    return DEFAULT


def machine_signature(document: Any) -> tuple:
    """What decides a fit's last bits, from a params.json (its ``provenance.runtime.machine``): the
    `MACHINE_KEYS` and each BLAS library's (API, version, kernel architecture); None when not recorded."""
    machine = document.get("provenance", {}).get("runtime", {}).get("machine")
    if not machine:
        return (None,)
    blas = tuple(sorted((b.get("internal_api"), b.get("version"), b.get("architecture")) for b in machine.get("blas", ())))
    return tuple(machine.get(key) for key in MACHINE_KEYS) + (blas,)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers_differ(path: str, golden: float, new: float, portable: bool) -> str | None:
    if isinstance(golden, float) and isinstance(new, float) and math.isnan(golden) and math.isnan(new):
        return None
    kind, tol = tolerance(path, portable)
    error = abs(new - golden)
    scale = max(abs(golden), abs(new))
    if kind == "abs" and error <= tol:
        return None
    if kind == "rel" and (error <= tol * scale or scale < ABS_FLOOR and error <= ABS_FLOOR):
        return None
    rel = f", relative {error / scale:.3g}" if scale else ""
    return f"{path}: golden {golden!r}, new {new!r} (off by {error:.3g}{rel}; allowed {kind} {tol:g})"


def compare(golden: Any, new: Any, path: str = "", portable: bool = False) -> list[str]:
    """Every difference between two JSON trees, one line per key path, excluded paths skipped;
    ``portable``: with the tolerances and exclusions of a comparison across machines."""
    if path and is_excluded(path, portable):
        return []
    where = path or "<document>"
    if isinstance(golden, dict) and isinstance(new, dict):
        out = []
        for key in list(golden) + [k for k in new if k not in golden]:
            child = f"{path}.{key}" if path else str(key)
            if is_excluded(child, portable):
                continue
            if key not in new:
                out.append(f"{child}: in the golden file, missing now")
            elif key not in golden:
                out.append(f"{child}: new key, not in the golden file")
            else:
                out.extend(compare(golden[key], new[key], child, portable))
        return out
    if isinstance(golden, list) and isinstance(new, list):
        out = [] if len(golden) == len(new) else [f"{where}: {len(golden)} items in the golden file, {len(new)} now"]
        for i, (g, n) in enumerate(zip(golden, new)):
            out.extend(compare(g, n, f"{path}.{i}" if path else str(i), portable))
        return out
    if _is_number(golden) and _is_number(new):
        diff = _numbers_differ(where, golden, new, portable)
        return [] if diff is None else [diff]
    if type(golden) is not type(new) or golden != new:
        return [f"{where}: golden {golden!r}, new {new!r}"]
    return []
