"""A fixed seed gives the same params.json whatever the number of numba and BLAS threads (issues 25, 28)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from campaign_factory import CHEAP_DYNAMIC_TOML
from conftest import DATASET


def _fit(tmp_path, threads: str) -> dict:
    out = tmp_path / f"threads{threads}"
    # OpenBLAS's thread count changes the last bits of its sums, which the dynamic stage would amplify
    # (experiments/README.md, "Amplifiers"): a fit runs BLAS on one thread, so the count must not matter
    env = dict(os.environ, NUMBA_NUM_THREADS=threads, OPENBLAS_NUM_THREADS=threads)
    # The smallest bootstrap (5 replicates, run side by side on the threads) over campaign_factory's
    # cheap dynamic stage: every kernel and the interval step stay under test, at a fifth of the
    # default cost.
    config = tmp_path / "fit.toml"
    config.write_text(CHEAP_DYNAMIC_TOML + "[intervals]\nreplicates = 5\n")
    proc = subprocess.run([sys.executable, "-m", "mill_ident.cli", "fit", str(DATASET), "--out", str(out),
                           "--seed", "3", "--config", str(config), "--quiet"], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "params.json").read_text())
    runtime = doc["provenance"].pop("runtime")
    return doc, runtime


def test_params_json_identical_on_one_and_two_threads(tmp_path):
    one, runtime_one = _fit(tmp_path, "1")
    two, runtime_two = _fit(tmp_path, "2")
    assert one == two
    # the environments really differed: each process's BLAS came up with its own count
    assert {b["num_threads"] for b in runtime_one["machine"]["blas"]} == {1}
    assert {b["num_threads"] for b in runtime_two["machine"]["blas"]} == {2}
    assert one["provenance"]["seed"] == 3
    assert runtime_one["stages"]["dynamic"]["threads"] == 1
    assert runtime_two["stages"]["dynamic"]["threads"] == 2
    assert len(one["intervals"]) > 0, "the bootstrap's intervals are part of what must not depend on threads"
