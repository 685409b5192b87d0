"""One campaign of a batch, as a worker process runs it: load -> fit -> validate -> report.

`run_job` never raises for a campaign's own problems: it returns a `JobOutcome` with the
stage that failed and the message (a traceback only for unexpected exceptions). It writes
only into the job's temporary work folder; the batch process commits it (`resume.commit`).
The numerical code is imported on the first call, in the worker.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
import traceback
from dataclasses import dataclass, field
from datetime import date, datetime, timezone
from pathlib import Path
from typing import Any, Mapping

from ..errors import MillIdentError

#: Stages of a campaign in a batch, in order.
JOB_STAGES = ("load", "fit", "validate", "report")


@dataclass(frozen=True)
class CampaignJob:
    """What a worker needs for one campaign. ``config`` is a `FitConfig`, ``validate_settings``
    a `ValidateSettings`; ``numba_threads`` None lets the worker choose (see `threads_for_worker`)."""

    name: str
    source: str  # campaign folder
    work_dir: str  # temporary folder the outputs are written into
    config: Any
    validate_settings: Any
    report: bool = True
    numba_threads: int | None = None


@dataclass(frozen=True)
class JobOutcome:
    """What became of one job. ``status`` is "ok" or "failed"; on failure ``stage`` is the
    stage that failed (`JOB_STAGES`) and ``error_message`` the error's text."""

    name: str
    status: str
    stage: str = ""
    error_type: str = ""
    error_message: str = ""
    traceback: str | None = None
    campaign_name: str | None = None
    date: str | None = None
    input_hashes: Mapping[str, str] = field(default_factory=dict)
    outputs: Mapping[str, str] = field(default_factory=dict)  # relative path -> sha256
    folder_hashes: Mapping[str, str] = field(default_factory=dict)  # of the campaign folder, on failure
    seconds: Mapping[str, float] = field(default_factory=dict)  # per stage and "total"
    started_utc: str = ""
    finished_utc: str = ""
    worker: str = ""
    numba_threads: int | None = None


def utc_now() -> str:
    """Now, UTC, as ISO text to the millisecond."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def manifest_date(manifest: Mapping[str, Any]) -> str | None:
    """The campaign.toml ``date`` (a TOML date, date-time or ISO text) as ISO text, or None."""
    value = manifest.get("date")
    if isinstance(value, (date, datetime)):
        return value.isoformat()
    if isinstance(value, str):
        text = value.strip()
        try:
            parsed = datetime.fromisoformat(text)
        except ValueError:
            return None
        return parsed.date().isoformat() if len(text) == 10 else parsed.isoformat()
    return None


def threads_for_worker() -> int:
    """numba threads for a job whose batch did not fix them: the cores of this machine over the
    threads of this Dask worker (1 outside Dask)."""
    cores = available_cores()
    share = 1
    try:
        from distributed import get_worker

        share = max(1, int(get_worker().state.nthreads))
    except (ImportError, ValueError, AttributeError):
        pass
    return max(1, cores // share)


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def thread_share(threads: int) -> int:
    """``threads`` capped at numba's pool size, at least 1: the numba threads of one job."""
    from ..model.threads import thread_limit

    return max(1, min(int(threads), thread_limit()))


def run_job(job: CampaignJob) -> JobOutcome:
    """Load, fit, validate and report one campaign into ``job.work_dir``; never raises for the
    campaign's own errors (a `JobOutcome` with status "failed" instead).

    numba's parallel kernels run on ``job.numba_threads`` (None: `threads_for_worker`) threads
    of this thread while the job runs (`model.threads.numba_threads`); the count is restored after.
    """
    # Never via NUMBA_NUM_THREADS in os.environ: numba re-reads it when it compiles, and a
    # process whose thread pool is already running then refuses every later change.
    from ..model.threads import numba_threads

    with numba_threads(thread_share(job.numba_threads if job.numba_threads is not None
                                    else threads_for_worker())) as threads:
        return _run_job(job, threads)


def _run_job(job: CampaignJob, threads: int) -> JobOutcome:
    """`run_job` on ``threads`` numba threads (already set)."""
    started, started_utc = time.perf_counter(), utc_now()
    work = Path(job.work_dir)
    seconds: dict[str, float] = {}
    info: dict[str, Any] = {}
    stage = "load"
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        from ..atomic import sha256_file
        from ..campaign import load_campaign
        from ..identify.pipeline import fit
        from ..report import write_report
        from ..schema.fit import read_fit, write_fit
        from ..schema.validation import write_validation
        from ..validate import validate_campaign

        from .resume import output_hashes

        mark = time.perf_counter()
        campaign = load_campaign(job.source)
        info = {"campaign_name": campaign.name, "date": manifest_date(campaign.manifest),
                "input_hashes": dict(campaign.input_hashes())}
        seconds["load"] = time.perf_counter() - mark

        stage, mark = "fit", time.perf_counter()
        paths = write_fit(fit(campaign, job.config), work)
        seconds["fit"] = time.perf_counter() - mark

        stage, mark = "validate", time.perf_counter()
        params = read_fit(paths["params"]).params
        validation = validate_campaign(campaign, params, settings=job.validate_settings,
                                       params_sha256=sha256_file(paths["params"]))
        write_validation(validation, work)
        seconds["validate"] = time.perf_counter() - mark

        if job.report:
            stage, mark = "report", time.perf_counter()
            write_report(work)
            seconds["report"] = time.perf_counter() - mark

        outputs = output_hashes(work)
    except Exception as exc:  # noqa: BLE001 - every failure is recorded, the batch goes on
        shutil.rmtree(work, ignore_errors=True)
        expected = isinstance(exc, (MillIdentError, OSError, UnicodeDecodeError))
        seconds["total"] = time.perf_counter() - started
        return JobOutcome(name=job.name, status="failed", stage=stage, error_type=type(exc).__name__,
                          error_message=error_text(exc), traceback=None if expected else traceback.format_exc(),
                          folder_hashes=_folder_hashes(job.source), seconds=_rounded(seconds),
                          started_utc=started_utc, finished_utc=utc_now(), worker=worker, numba_threads=threads,
                          **info)
    seconds["total"] = time.perf_counter() - started
    return JobOutcome(name=job.name, status="ok", outputs=outputs, seconds=_rounded(seconds),
                      started_utc=started_utc, finished_utc=utc_now(), worker=worker, numba_threads=threads,
                      **info)


def _folder_hashes(folder: str) -> dict[str, str]:
    from .resume import folder_hashes

    try:
        return folder_hashes(Path(folder))
    except OSError:
        return {}


def error_text(exc: BaseException) -> str:
    """The message a user reads: a MillIdentError's text as is; a file error with its file;
    anything else prefixed with its type, since it is a defect rather than bad input."""
    if isinstance(exc, MillIdentError):
        return str(exc)
    if isinstance(exc, OSError):
        name = getattr(exc, "filename", None)
        detail = getattr(exc, "strerror", None) or str(exc)
        return f"{name}: {detail}" if name else detail
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text ({exc})"
    return f"unexpected {type(exc).__name__}: {exc}"


def _rounded(seconds: Mapping[str, float]) -> dict[str, float]:
    return {k: round(float(v), 3) for k, v in seconds.items()}
