"""Write results so that a reader never sees half of one, whatever interrupts the writer.

Two layers:

- `atomic_path`, `write_text_atomic`, `write_json_atomic`: one file, written to a temp file in
  the same folder and renamed onto the target.
- `ResultTransaction`: every file one command writes (fit: fit.h5 and params.json; validate:
  validate.h5 and validate.json; report: report.html and report.pdf), and the stale files it
  removes, replaced all or nothing. The protocol (docs/cli.md, "Result folders as transactions"):

  1. **stage**: the folder's lock file ``D/.mill-ident-txn-<id>.lock`` is created and held
     (``flock``) for the transaction's life; then every new file is written into
     ``D/.mill-ident-txn-<id>/new/<name>`` and synced. Nothing in D has changed yet.
  2. **commit**, with SIGINT and SIGTERM held until it is done: every file to be replaced or
     removed is renamed into ``D/.mill-ident-txn-<id>/old/``; the marker ``committed`` is
     written; every new file is renamed into D; the staging folder and the lock are removed.
  3. **rollback**, on any exception before the marker (Ctrl-C, SIGTERM, a full disk, a bug):
     the old files are renamed back, the staging folder and the lock removed, and a folder the
     transaction created is removed again when empty.
  4. **recovery** (`recover_folder`, run by every writing command on its output folders before
     it starts): a staging folder whose lock no process holds belongs to a writer that died
     (``kill -9``, power loss): with the marker it is finished, without it rolled back.

So after any interruption the folder holds the complete old result or the complete new one.

Signals: `install_signal_handlers` makes SIGTERM (what ``timeout``, docker and CI send) behave
like SIGINT: both raise `Interrupted` (a `KeyboardInterrupt`), so every ``finally`` and every
rollback runs. A test hook, ``MILL_IDENT_TEST_PAUSE_AT=<phase>``, makes the process announce
``mill-ident test hook: paused at <phase>`` on stderr and wait there (``MILL_IDENT_TEST_PAUSE_S``
seconds, default 30), so that a test can send a signal at a known point (tests/test_signals.py).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator

from .errors import MillIdentError

#: Names of the staging folders and lock files of `ResultTransaction` (hidden, in the result folder).
TXN_PREFIX = ".mill-ident-txn-"
TXN_LOCK_SUFFIX = ".lock"
COMMIT_MARKER = "committed"
#: Environment variables of the test hook (see the module docstring).
PAUSE_ENV = "MILL_IDENT_TEST_PAUSE_AT"
PAUSE_SECONDS_ENV = "MILL_IDENT_TEST_PAUSE_S"
#: Result files whose single-file temp leftovers (``.<name>.*.tmp``) recovery removes.
_RESULT_NAMES = ("params.json", "fit.h5", "validate.json", "validate.h5", "report.html", "report.pdf",
                 "batch.json")


class OutputError(MillIdentError):
    """An output cannot be written: the message names the file or folder and the reason."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; ``signum`` says which (exit code 128 + signum)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


# --- signals -------------------------------------------------------------------------------------
_HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _raise_interrupted(signum: int, frame: Any) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM raise `Interrupted` in the main thread (the CLI calls this first)."""
    if threading.current_thread() is threading.main_thread():
        for sig in _HANDLED_SIGNALS:
            signal.signal(sig, _raise_interrupted)


@contextmanager
def signals_held() -> Iterator[list[int]]:
    """Hold SIGINT and SIGTERM while the block runs; one that arrived is delivered after it.

    Yields the list of signals that arrived so far (the test hook stops waiting when it fills).
    Outside the main thread (where Python cannot handle signals) it holds nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    pending: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in _HANDLED_SIGNALS}

    def hold(signum: int, frame: Any) -> None:
        pending.append(signum)

    for sig in _HANDLED_SIGNALS:
        signal.signal(sig, hold)
    try:
        yield pending
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
    if pending:
        signal.raise_signal(pending[0])  # the restored handler runs now: Interrupted, or the default


def pause_point(phase: str, pending: list[int] | None = None) -> None:
    """The test hook: wait at ``phase`` when ``MILL_IDENT_TEST_PAUSE_AT`` names it (a no-op otherwise).

    ``pending``: the list of `signals_held`; the wait ends as soon as a held signal arrives.
    """
    if os.environ.get(PAUSE_ENV) != phase:
        return
    sys.stderr.write(f"mill-ident test hook: paused at {phase}\n")
    sys.stderr.flush()
    deadline = time.monotonic() + float(os.environ.get(PAUSE_SECONDS_ENV, "30"))
    while time.monotonic() < deadline and not pending:
        time.sleep(0.02)


# --- single files ---------------------------------------------------------------------------------
@contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success it is renamed onto ``target``.

    On any exception the temporary file is removed and ``target`` is left untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text_atomic(target: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically: readers see the old file or the new one."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(target: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON to ``target`` atomically; NaN and infinities are refused (ValueError)."""
    write_text_atomic(target, json_text(data))


def json_text(data: Any) -> str:
    """``data`` as the indented JSON text mill-ident writes (NaN and infinities refused: ValueError)."""
    return json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n"


def sha256_file(path: str | Path) -> str:
    """The sha256 of a file's bytes, as hex, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_all(fh: Any, data: bytes) -> None:
    """Write every byte (the one place the transaction's data reach the disk; tests fail it)."""
    fh.write(data)


def _write_synced(path: Path, data: bytes, mode: int | None = None) -> None:
    with open(path, "wb") as fh:
        _write_all(fh, data)
        fh.flush()
        os.fsync(fh.fileno())
    os.chmod(path, mode if mode is not None else 0o666 & ~_umask())


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


# --- checks before the work starts ------------------------------------------------------------------
def check_output_folder(folder: str | Path, option: str = "--out") -> None:
    """Refuse, before any work, an output folder that cannot be written: `OutputError` naming it.

    A path that names a file, a parent that is a file, a dangling symlink, or a folder (or
    its nearest existing parent) in which a file cannot be created (read-only, full, no
    permission: probed by creating and removing a file).
    """
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{p}: {option} names a file, not a folder")
    probe = p
    while not probe.exists():
        if probe.is_symlink():
            raise OutputError(f"{p}: {probe} is a dangling symbolic link")
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise OutputError(f"{p}: cannot create this folder: {probe} is a file")
    check_writable(probe, what=p)


def check_writable(folder: str | Path, *, what: str | Path | None = None) -> None:
    """`OutputError` naming ``what`` (default ``folder``) when no file can be created in ``folder``."""
    folder = Path(folder)
    try:
        fd, name = tempfile.mkstemp(prefix=".mill-ident-probe-", dir=folder)
    except OSError as exc:
        raise OutputError(f"{what if what is not None else folder}: cannot write into {folder}: "
                          f"{_reason(exc)}") from None
    os.close(fd)
    os.unlink(name)


# --- the transaction ------------------------------------------------------------------------------
class _Folder:
    """The part of a transaction in one folder: its lock, staging folder, new and old files."""

    def __init__(self, folder: Path, txn_id: str) -> None:
        self.folder = folder
        self.created: list[Path] = []  # folders this transaction made, innermost last
        probe = folder
        missing = []
        while not probe.exists():
            missing.append(probe)
            probe = probe.parent
        folder.mkdir(parents=True, exist_ok=True)
        self.created = list(reversed(missing))
        self.stage = folder / f"{TXN_PREFIX}{txn_id}"
        self.lock_path = folder / f"{TXN_PREFIX}{txn_id}{TXN_LOCK_SUFFIX}"
        self.lock = _Lock(self.lock_path)
        self.lock.acquire()
        (self.stage / "new").mkdir(parents=True)
        (self.stage / "old").mkdir()
        self.replace: list[str] = []
        self.remove: list[str] = []
        self.moved_old: list[str] = []

    def new(self, name: str) -> Path:
        return self.stage / "new" / name

    def move_old_aside(self) -> None:
        for name in dict.fromkeys(self.replace + self.remove):
            current = self.folder / name
            if current.exists() or current.is_symlink():
                os.rename(current, self.stage / "old" / name)
                self.moved_old.append(name)

    def restore_old(self) -> None:
        for name in reversed(self.moved_old):
            os.replace(self.stage / "old" / name, self.folder / name)
        self.moved_old = []

    def mark(self) -> None:
        _write_synced(self.stage / COMMIT_MARKER, b"")
        _fsync_dir(self.stage)

    def move_new_in(self, pending: list[int]) -> None:
        for name in self.replace:
            os.replace(self.new(name), self.folder / name)
            pause_point(f"after-{name}-renamed", pending)
        _fsync_dir(self.folder)

    def discard(self, *, rolled_back: bool) -> None:
        shutil.rmtree(self.stage, ignore_errors=True)
        self.lock.release()
        if rolled_back:
            for folder in reversed(self.created):
                try:
                    folder.rmdir()  # only when empty
                except OSError:
                    break


class _Lock:
    """An exclusive ``flock`` on a file, held by this process until `release`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: Any = None

    def acquire(self) -> None:
        self._fh = open(self.path, "w")
        try:
            import fcntl

            fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX)
        except ImportError:  # not POSIX: recovery then only finds locks of dead writers by age
            pass

    def release(self) -> None:
        if self._fh is not None:
            self.path.unlink(missing_ok=True)
            self._fh.close()
            self._fh = None


class ResultTransaction:
    """Several output files replaced all or nothing (the module docstring has the protocol).

    Use as a context manager: `stage` (or `write_bytes` / `write_text` / `write_json`) each new
    file, `remove` each stale one; leaving the block without an exception commits, an
    exception rolls back and propagates. A write that fails (a full disk, a read-only folder)
    is an `OutputError` naming the target file, not the temp file.
    """

    def __init__(self) -> None:
        self.id = uuid.uuid4().hex[:12]
        self._folders: dict[Path, _Folder] = {}
        self.removed: list[Path] = []  # stale files the commit removed (that existed)
        self._done = False

    def _folder(self, target: Path) -> _Folder:
        parent = Path(os.path.abspath(target.parent))
        if parent not in self._folders:
            try:
                self._folders[parent] = _Folder(parent, self.id)
            except OSError as exc:
                raise OutputError(f"{target}: cannot write into {parent}: {_reason(exc)}") from None
        return self._folders[parent]

    def stage(self, target: str | Path) -> Path:
        """The staging path to write ``target``'s new content to (committed onto ``target``)."""
        target = Path(target)
        part = self._folder(target)
        if target.name in part.replace:
            raise OutputError(f"{target}: written twice by one command")
        part.replace.append(target.name)
        return part.new(target.name)

    def remove(self, target: str | Path) -> None:
        """Remove ``target`` at commit (if it exists then); undone by a rollback like every change."""
        target = Path(target)
        if target.exists() or target.is_symlink():
            self._folder(target).remove.append(target.name)

    @contextmanager
    def writing(self, target: str | Path) -> Iterator[Path]:
        """`stage` ``target`` and turn any OSError of the block into an `OutputError` naming it."""
        path = self.stage(target)
        try:
            yield path
        except OSError as exc:
            raise OutputError(f"{target}: cannot write: {_reason(exc)}") from None

    def write_bytes(self, target: str | Path, data: bytes, *, mode: int | None = None) -> None:
        """Stage ``data`` as ``target``'s new content, synced to disk (file ``mode``: default 0666 less
        the umask)."""
        with self.writing(target) as path:
            _write_synced(path, data, mode)

    def write_text(self, target: str | Path, text: str) -> None:
        """Stage ``text`` (UTF-8) as ``target``'s new content."""
        self.write_bytes(target, text.encode("utf-8"))

    def write_json(self, target: str | Path, data: Any) -> None:
        """Stage ``data`` as indented JSON (NaN and infinities refused: ValueError)."""
        self.write_text(target, json_text(data))

    def commit(self) -> None:
        """Swap every staged file in and remove the stale ones; all or nothing (see the protocol)."""
        if self._done:
            return
        pause_point("staged")
        parts = list(self._folders.values())
        with signals_held() as pending:
            try:
                for part in parts:
                    part.move_old_aside()
                pause_point("old-moved-aside", pending)
                for part in parts:
                    part.mark()
            except BaseException:
                self._undo(parts)
                raise
            try:
                for part in parts:
                    part.move_new_in(pending)
            except OSError as exc:  # after the marker: the next run's recovery finishes it
                raise OutputError(f"{parts[0].folder}: the result was written but could not be moved into "
                                  f"place ({_reason(exc)}); the next mill-ident run in this folder finishes "
                                  f"it") from None
            for part in parts:
                self.removed += [part.folder / n for n in part.moved_old if n not in part.replace]
                part.discard(rolled_back=False)
            self._done = True

    def _undo(self, parts: Iterable[_Folder]) -> None:
        for part in parts:
            try:
                part.restore_old()
            finally:
                part.discard(rolled_back=True)

    def rollback(self) -> None:
        """Leave every folder as it was: nothing staged stays, nothing is replaced."""
        if not self._done:
            with signals_held():
                self._undo(self._folders.values())
            self._done = True

    def __enter__(self) -> "ResultTransaction":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.rollback()
                raise
        else:
            self.rollback()


# --- recovery ---------------------------------------------------------------------------------------
def recover_folder(folder: str | Path) -> list[str]:
    """Finish or roll back what a writer that died left in ``folder``; returns what was done.

    Each staging folder whose lock no live process holds is finished when it carries the
    commit marker (its new files moved in) and rolled back otherwise (its old files moved
    back); then it is removed, with its lock file. Leftover ``.<result file>.*.tmp`` files of
    single-file writes are removed too. A staging folder of a live writer is left alone.
    """
    p = Path(folder)
    done: list[str] = []
    if not p.is_dir():
        return done
    try:
        entries = sorted(p.iterdir())
    except OSError:
        return done
    for entry in entries:
        name = entry.name
        if name.startswith(TXN_PREFIX) and not name.endswith(TXN_LOCK_SUFFIX) and entry.is_dir():
            lock_path = p / f"{name}{TXN_LOCK_SUFFIX}"
            lock = _try_lock(lock_path)
            if lock is False:
                continue  # a live writer
            try:
                done.append(_recover_stage(p, entry))
            finally:
                if lock is not None:
                    lock_path.unlink(missing_ok=True)
                    lock.close()
        elif name.startswith(TXN_PREFIX) and name.endswith(TXN_LOCK_SUFFIX) and entry.is_file():
            if not (p / name[: -len(TXN_LOCK_SUFFIX)]).exists():
                lock = _try_lock(entry)
                if lock is not False:
                    entry.unlink(missing_ok=True)
                    if lock is not None:
                        lock.close()
        elif name.startswith(".") and name.endswith(".tmp") and entry.is_file() and any(
                name.startswith(f".{result}.") for result in _RESULT_NAMES):
            entry.unlink(missing_ok=True)
            done.append(f"removed {name}")
    return done


def _try_lock(path: Path) -> Any:
    """An open file holding the lock (None when there is no lock file), or False when it is held."""
    if not path.exists():
        return None
    try:
        import fcntl
    except ImportError:
        return None
    fh = open(path, "a")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        return False
    return fh


def _recover_stage(folder: Path, stage: Path) -> str:
    new, old = stage / "new", stage / "old"
    if (stage / COMMIT_MARKER).exists():
        for path in sorted(new.iterdir()) if new.is_dir() else ():
            os.replace(path, folder / path.name)
        what = f"finished the interrupted write {stage.name}"
    else:
        for path in sorted(old.iterdir()) if old.is_dir() else ():
            os.replace(path, folder / path.name)
        what = f"rolled back the interrupted write {stage.name}"
    shutil.rmtree(stage, ignore_errors=True)
    _fsync_dir(folder)
    return what


def no_space_error(path: str | Path) -> OSError:
    """The OSError of a full disk for ``path`` (what tests inject)."""
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
