"""Issue 15: real signals sent to `mill-ident fit` / `validate` / `report` subprocesses at chosen
points of their write (the ``MILL_IDENT_TEST_PAUSE_AT`` hook of mill_ident/atomic.py).

After SIGINT or SIGTERM the folder holds the complete old result or the complete new one and no
temp file; after ``kill -9`` the next run's recovery (`atomic.recover_folder`) restores one of
the two. One small twin campaign is fitted and validated once, in-process (conftest's
`small_result`, shared with test_hostile_outputs and test_report_units).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner

from mill_ident import atomic
from campaign_factory import SmallResult, tree_hash
from conftest import SMALL_RESULT_GROUP
from mill_ident.cli import main

REPO = Path(__file__).resolve().parents[1]


def hidden(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


pytestmark = pytest.mark.xdist_group(SMALL_RESULT_GROUP)  # its fit is conftest's small_result


@pytest.fixture(scope="module")
def setup(small_result) -> SmallResult:
    """The small validated twin result (read-only: `folder` copies it)."""
    return small_result


@pytest.fixture
def folder(setup, tmp_path) -> Path:
    out = tmp_path / "result"
    shutil.copytree(setup.result_dir, out)
    return out


def run_until(args: list[str], phase: str, sig: int, timeout: float = 240.0) -> tuple[int, str]:
    """Run ``mill-ident args`` until it pauses at ``phase``, send ``sig``; (exit code, stderr)."""
    env = {**os.environ, atomic.PAUSE_ENV: phase, atomic.PAUSE_SECONDS_ENV: "60", "NUMBA_NUM_THREADS": "1",
           "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "mill_ident.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    lines: list[str] = []
    paused = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if f"paused at {phase}" in line:
                paused.set()
        paused.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if not paused.wait(timeout) or proc.poll() is not None:
        proc.kill()
        pytest.fail(f"never paused at {phase}: {''.join(lines)}")
    proc.send_signal(sig)
    code = proc.wait(timeout=60)
    reader.join(timeout=10)
    return code, "".join(lines)


#: The runs the interrupted fits fit (`--runs`): the ripple and rigid stages, about 1 s of fitting. What
#: is under test is the write of the new params.json + fit.h5 pair, which is the same whatever ran.
SIGNAL_FIT_RUNS = ("ripple_load0.h5", "rigid.csv")


def fit_args(setup: SmallResult, out: Path, seed: int = 5) -> list[str]:
    runs = [arg for run in SIGNAL_FIT_RUNS for arg in ("--runs", run)]
    return ["fit", str(setup.campaign), "--out", str(out), "--no-intervals", "--quiet", "--config", str(setup.config),
            "--seed", str(seed), *runs]


def test_sigterm_before_the_commit_leaves_the_old_result(setup, folder):
    before = tree_hash(folder)
    code, err = run_until(fit_args(setup, folder), "staged", signal.SIGTERM)
    assert code == 128 + signal.SIGTERM, err
    assert [line for line in err.splitlines() if line.startswith("error:")] == [
        "error: interrupted by SIGTERM: every output folder holds its old result or the complete new one"]
    assert "Traceback" not in err
    assert tree_hash(folder) == before and not hidden(folder)


def test_sigint_just_after_fit_h5_is_renamed_completes_the_new_pair(setup, folder):
    """The issue's case: Ctrl-C right after fit.h5 is in place. The signal waits for the commit:
    the folder holds the new fit.h5 with the new params.json, the stale validation gone."""
    before = tree_hash(folder)
    code, err = run_until(fit_args(setup, folder), "after-fit.h5-renamed", signal.SIGINT)
    assert code == 128 + signal.SIGINT, err
    assert "Traceback" not in err
    after = tree_hash(folder)
    assert after["fit.h5"] != before["fit.h5"] and after["params.json"] != before["params.json"]
    assert json.loads((folder / "params.json").read_text(encoding="utf-8"))["provenance"]["seed"] == 5
    assert sorted(after) == ["fit.h5", "params.json"]  # validate.json/.h5 replayed the old parameters
    from mill_ident.schema import read_fit
    from mill_ident.schema.fit import open_fit_artifacts

    open_fit_artifacts(read_fit(folder))


def test_sigterm_while_validate_moves_old_files_aside_completes_the_new_pair(setup, folder):
    before = tree_hash(folder)
    code, err = run_until(["validate", str(setup.campaign), "--params", str(folder / "params.json"), "--out",
                           str(folder)], "old-moved-aside", signal.SIGTERM)
    assert code == 128 + signal.SIGTERM, err
    from mill_ident.schema import read_validation

    read_validation(folder)
    assert tree_hash(folder)["params.json"] == before["params.json"] and not hidden(folder)


@pytest.mark.parametrize("phase,expect", [("old-moved-aside", "old"), ("after-validate.h5-renamed", "new")])
def test_kill_9_mid_commit_is_recovered_by_the_next_run(setup, folder, phase, expect):
    """SIGKILL cannot be caught: before the commit marker the next run rolls back (old pair), after
    it the next run finishes (new pair); no staging folder or lock is left."""
    (folder / "report.html").write_text("old report", encoding="utf-8")
    before = tree_hash(folder)
    code, _ = run_until(["validate", str(setup.campaign), "--params", str(folder / "params.json"), "--out",
                         str(folder)], phase, signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert hidden(folder)  # the dead writer's staging folder and lock
    done = atomic.recover_folder(folder)
    assert len(done) == 1 and ("rolled back" if expect == "old" else "finished") in done[0]
    after = tree_hash(folder)
    assert not hidden(folder)
    if expect == "old":
        assert after == before
    else:
        assert "report.html" not in after and after["params.json"] == before["params.json"]
        from mill_ident.schema import read_validation

        read_validation(folder)


def test_sigint_while_report_writes_leaves_the_old_report(setup, folder):
    """The report is rendered whole before it is staged: the folder without validate.* and the
    presliding artifacts (the slowest figures, which nothing here is about) renders in half the time."""
    (folder / "validate.json").unlink()
    (folder / "validate.h5").unlink()
    with h5py.File(folder / "fit.h5", "a") as h5:
        del h5["dynamic/presliding"]
    (folder / "report.html").write_text("old report", encoding="utf-8")
    (folder / "report.pdf").write_bytes(b"%PDF old")
    before = tree_hash(folder)
    code, err = run_until(["report", str(folder)], "staged", signal.SIGINT)
    assert code == 128 + signal.SIGINT, err
    assert tree_hash(folder) == before and not hidden(folder)
