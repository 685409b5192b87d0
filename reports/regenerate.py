"""Regenerate the example report reports/thesis-x from the shipped campaign with this mill-ident.

    python3 reports/regenerate.py

Runs the README's commands from the repository root::

    mill-ident fit datasets/thesis-x --out reports/thesis-x --seed 0
    mill-ident validate datasets/thesis-x --params reports/thesis-x/params.json --out reports/thesis-x
    mill-ident report reports/thesis-x

and keeps params.json, validate.json, report.html and report.pdf. The artifact files fit.h5 and
validate.h5 (several MB of arrays for the figures, made again by the same commands) are removed
afterwards, so the folder holds the documents and the rendered report only. Run it whenever a
change alters the results or the report; tests/test_golden.py checks that the folder is current.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATASET = Path("datasets") / "thesis-x"
OUT = Path("reports") / "thesis-x"
SEED = 0
#: What the folder keeps; everything else the commands wrote there is removed.
KEPT = ("params.json", "validate.json", "report.html", "report.pdf")


def regenerate(out: Path = OUT) -> list[Path]:
    """Fit, validate and report datasets/thesis-x into ``out`` (relative to the repository root).

    Returns the kept files. Raises RuntimeError with the command's stderr when a command fails.
    """
    cli = [sys.executable, "-m", "mill_ident.cli"]
    commands = (
        cli + ["fit", str(DATASET), "--out", str(out), "--seed", str(SEED), "--quiet"],
        cli + ["validate", str(DATASET), "--params", str(out / "params.json"), "--out", str(out)],
        cli + ["report", str(out)],
    )
    folder = REPO / out
    if folder.is_dir():
        for path in folder.iterdir():  # nothing of an older run may survive into the new one
            if path.is_file():
                path.unlink()
    for command in commands:
        proc = subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=900)
        if proc.returncode != 0:
            raise RuntimeError(f"mill-ident {' '.join(command[3:])} exited {proc.returncode}:\n{proc.stderr}")
    for path in folder.iterdir():
        if path.name not in KEPT:
            path.unlink()
    return [folder / name for name in KEPT]


def main() -> None:
    """Regenerate reports/thesis-x and print what it holds."""
    for path in regenerate():
        print(f"wrote {path.relative_to(REPO)}")


if __name__ == "__main__":
    main()
