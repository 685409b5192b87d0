"""Resuming a batch: the per-campaign stamp, when a result counts as done, and atomic commits.

A campaign's outputs are written into a hidden temporary sibling folder
``OUT/.<name>.batch-tmp-XXXX``, renamed into place as ``OUT/<name>`` (an older result is first
moved aside to ``OUT/.<name>.batch-old-XXXX`` and removed after), and only then is the stamp
``OUT/<name>/batch.json`` written, atomically. A result is complete only when its stamp exists
and every output file the stamp lists exists with the recorded sha256; a batch killed at any
point leaves at worst a temporary folder, which the next batch removes, or a folder without a
stamp, which the next batch redoes. The two renames of a commit run with SIGINT and SIGTERM
held (`atomic.signals_held`), and a ``kill -9`` between them leaves the older result moved aside
with no result in its place: the next batch moves it back (`remove_leftovers`) instead of
deleting it.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Any, Mapping

from ..atomic import sha256_file, signals_held, write_json_atomic
from ..schema import names

STAMP_NAME = names.BATCH_STAMP_FILE
STAMP_SCHEMA = names.BATCH_STAMP_SCHEMA
_TMP_MARK = ".batch-tmp-"
_OLD_MARK = ".batch-old-"


def normalised(data: Any) -> Any:
    """``data`` as it reads back from JSON (tuples become lists), for comparing with a stamp."""
    return json.loads(json.dumps(data, allow_nan=False))


def read_stamp(folder: Path) -> dict[str, Any] | None:
    """The stamp of a result folder, or None when it is absent or not a readable stamp."""
    try:
        stamp = json.loads((folder / STAMP_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(stamp, dict) or stamp.get("schema") != STAMP_SCHEMA:
        return None
    return stamp


def _hashes_match(base: Path, recorded: Any) -> str:
    """'' when every file of ``recorded`` ({relative path: sha256}) under ``base`` has its hash."""
    if not isinstance(recorded, Mapping) or not recorded:
        return "no files recorded"
    for rel, digest in recorded.items():
        path = base / rel
        if not path.is_file():
            return f"{rel} is missing"
        if sha256_file(path) != digest:
            return f"{rel} changed"
    return ""


def folder_hashes(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` by relative POSIX path ({} when it is not a folder)."""
    if not folder.is_dir():
        return {}
    return {p.relative_to(folder).as_posix(): sha256_file(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def why_not_reusable(stamp: Mapping[str, Any] | None, result_dir: Path, campaign_dir: Path, *,
                     settings: Mapping[str, Any], tool_version: str) -> str:
    """'' when the result in ``result_dir`` is complete and was made from the campaign's current
    inputs with ``settings`` by ``tool_version``; otherwise why it must be redone.

    A recorded failure counts as a result too when it is deterministic: the campaign's own
    error (no traceback, not a lost worker) on a campaign folder whose files are all unchanged.
    """
    if stamp is None:
        return "no stamp"
    if stamp.get("tool_version") != tool_version:
        return f"made by mill-ident {stamp.get('tool_version')}, this is {tool_version}"
    if stamp.get("settings") != normalised(settings):
        return "settings changed"
    if stamp.get("status") == "failed":
        error = stamp.get("error") if isinstance(stamp.get("error"), Mapping) else {}
        if error.get("traceback") or error.get("stage") == "worker":
            return "last run failed unexpectedly"
        if folder_hashes(campaign_dir) != stamp.get("folder_hashes_sha256"):
            return "the campaign folder changed since it failed"
        return ""
    if stamp.get("status") != "ok":
        return f"status {stamp.get('status')!r}"
    # campaign.toml's hash pins the list of run files, so checking the recorded ones suffices.
    inputs = _hashes_match(campaign_dir, stamp.get("input_hashes"))
    if inputs:
        return f"input {inputs}"
    outputs = _hashes_match(result_dir, stamp.get("outputs_sha256"))
    if outputs:
        return f"output {outputs}"
    return ""


def output_hashes(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (relative POSIX paths), the stamp excepted."""
    out = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if rel != STAMP_NAME:
            out[rel] = sha256_file(path)
    return out


def make_work_dir(out_dir: Path, name: str) -> Path:
    """A new, empty hidden temporary sibling of ``out_dir/name`` to write a result into."""
    work = Path(tempfile.mkdtemp(prefix=f".{name}{_TMP_MARK}", dir=out_dir))
    mask = os.umask(0o022)
    os.umask(mask)
    os.chmod(work, 0o777 & ~mask)  # mkdtemp makes 0700; it becomes an ordinary result folder
    return work


def commit(work_dir: Path, result_dir: Path) -> None:
    """Rename ``work_dir`` into place as ``result_dir``, replacing an older result (signals held;
    the older result is moved back when the second rename fails)."""
    old = None
    with signals_held():
        if result_dir.exists():
            old = result_dir.with_name(f".{result_dir.name}{_OLD_MARK}{uuid.uuid4().hex[:8]}")
            os.rename(result_dir, old)
        try:
            os.rename(work_dir, result_dir)
        except BaseException:
            if old is not None:
                os.rename(old, result_dir)
            raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_stamp(result_dir: Path, stamp: Mapping[str, Any]) -> None:
    """Write ``result_dir/batch.json`` atomically, with the stamp's schema id."""
    write_json_atomic(result_dir / STAMP_NAME, {"schema": STAMP_SCHEMA, **stamp})


def is_leftover(path: Path) -> bool:
    """A temporary or moved-aside folder of an interrupted batch."""
    return path.name.startswith(".") and (_TMP_MARK in path.name or _OLD_MARK in path.name)


def remove_leftovers(out_dir: Path) -> list[Path]:
    """Remove what an interrupted batch left in ``out_dir``; returns what was removed.

    An older result moved aside (``.<name>.batch-old-*``) whose ``<name>`` is missing (the batch
    died between the two renames of `commit`) is moved back instead.
    """
    removed = []
    if out_dir.is_dir():
        for path in sorted(out_dir.iterdir()):
            if path.is_dir() and _OLD_MARK in path.name and path.name.startswith("."):
                original = out_dir / path.name[1:path.name.index(_OLD_MARK)]
                if not original.exists():
                    os.rename(path, original)
                    continue
            if path.is_dir() and is_leftover(path):
                shutil.rmtree(path, ignore_errors=True)
                removed.append(path)
            elif path.is_file() and path.name.startswith(".summary.") and path.name.endswith(".tmp"):
                path.unlink(missing_ok=True)  # a summary file's atomic write cut short
                removed.append(path)
    return removed


class OutputLock:
    """An exclusive lock on ``OUT/.batch.lock`` so that two batches never write one folder."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / ".batch.lock"
        self._fh = None

    def __enter__(self) -> "OutputLock":
        from ..errors import MillIdentError

        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return self
        self._fh = open(self.path, "a+")
        try:
            fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._fh.close()
            self._fh = None
            raise MillIdentError(f"{self.path.parent}: another batch is writing into this folder") from None
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._fh is not None:
            self._fh.close()  # releases the lock
            self._fh = None
