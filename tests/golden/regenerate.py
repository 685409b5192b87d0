"""Rewrite the golden outputs of the shipped campaign: tests/golden/thesis-x/{params,validate}.json.

Run it deliberately, when a change is meant to alter the results, and say why in the commit:

    python3 tests/golden/regenerate.py

It runs the README's commands on datasets/thesis-x (``mill-ident fit --seed 0`` then
``mill-ident validate``) in a temporary folder and copies the two JSON documents here;
tests/test_golden.py compares a fresh run against them field by field.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DATASET = REPO / "datasets" / "thesis-x"
GOLDEN = Path(__file__).resolve().parent / "thesis-x"
#: The documents kept as golden files (fit.h5 / validate.h5 hold arrays for plots, not results).
DOCUMENTS = ("params.json", "validate.json")
SEED = 0


def produce(out_dir: Path) -> Path:
    """Run ``mill-ident fit`` (seed 0) and ``mill-ident validate`` on datasets/thesis-x into ``out_dir``.

    Raises RuntimeError with the command's stderr when either command fails.
    """
    out_dir = Path(out_dir)
    cli = [sys.executable, "-m", "mill_ident.cli"]
    commands = (
        cli + ["fit", str(DATASET), "--out", str(out_dir), "--seed", str(SEED)],
        cli + ["validate", str(DATASET), "--params", str(out_dir / "params.json"), "--out", str(out_dir)],
    )
    for command in commands:
        proc = subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(command[2:])} exited {proc.returncode}:\n{proc.stderr}")
    return out_dir


def main() -> None:
    """Regenerate the golden files and print where they went."""
    with tempfile.TemporaryDirectory() as tmp:
        out = produce(Path(tmp) / "thesis-x")
        GOLDEN.mkdir(parents=True, exist_ok=True)
        for name in DOCUMENTS:
            shutil.copyfile(out / name, GOLDEN / name)
            print(f"wrote {GOLDEN / name}")


if __name__ == "__main__":
    main()
