"""`run_batch`: fit -> validate -> report over many campaigns, resumable, in parallel."""

from __future__ import annotations

import math
import shutil
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

from .. import __version__
from ..errors import MillIdentError
from ..identify.pipeline import FitConfig
from ..schema import names
from ..validate import ValidateSettings
from . import resume
from .discover import CampaignSource, discover_campaigns
from .executor import EXECUTORS, import_distributed, make_executor
from .job import CampaignJob, JobOutcome, available_cores, utc_now
from .summary import UNREADABLE, SummaryRow, order_rows, result_values, write_csv, write_html

SUMMARY_CSV = names.SUMMARY_CSV_FILE
SUMMARY_HTML = names.SUMMARY_HTML_FILE


@dataclass(frozen=True)
class CampaignOutcome:
    """One campaign of a batch: ``status`` "ok" or "failed"; ``reused`` when its complete result
    from an earlier batch was kept. ``seconds`` is the time its run took (the earlier run's when
    reused). On failure ``error`` is the message, ``failed_stage`` one of load, fit, validate,
    report (or worker), and ``traceback`` is set only for an unexpected exception.
    ``redo_reason`` says why a campaign that was run was not reused ("no stamp", "forced", ...)."""

    name: str
    source: Path
    result_dir: Path
    status: str
    reused: bool
    campaign_name: str | None
    date: str | None
    seconds: float
    error: str
    failed_stage: str
    traceback: str | None
    stamp: Mapping[str, Any]
    redo_reason: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True)
class BatchResult:
    """Every campaign's outcome (in summary order), the summary files and how the batch ran."""

    root: Path
    out_dir: Path
    outcomes: tuple[CampaignOutcome, ...]
    rows: tuple[SummaryRow, ...]
    summary_csv: Path
    summary_html: Path
    executor: str
    workers: int
    numba_threads: int | None
    fail_under: float | None
    by_date: bool
    removed_leftovers: tuple[Path, ...]

    @property
    def failed(self) -> tuple[CampaignOutcome, ...]:
        return tuple(o for o in self.outcomes if not o.ok)

    @property
    def any_failed(self) -> bool:
        return bool(self.failed)

    @property
    def n_run(self) -> int:
        """Campaigns that were run in this batch (not reused), failed ones included."""
        return sum(not o.reused for o in self.outcomes)

    @property
    def n_reused(self) -> int:
        return sum(o.reused for o in self.outcomes)

    @property
    def below_threshold(self) -> tuple[str, ...]:
        """Campaigns that ran but whose smallest replay fit % is under ``fail_under`` (or undefined)."""
        return tuple(r["campaign"] for r in self.rows if r["fit_check"] == "fail")

    @property
    def unreadable(self) -> tuple[str, ...]:
        """Campaigns that ran but whose result documents cannot be read (their rows say why)."""
        return tuple(r["campaign"] for r in self.rows if r["status"] == UNREADABLE)

    @property
    def exit_code(self) -> int:
        """1 when any campaign failed, has an unreadable result or fell under ``fail_under``, else 0."""
        return 1 if self.any_failed or self.unreadable or self.below_threshold else 0


def settings_record(config: FitConfig, validate_settings: ValidateSettings, report: bool = True) -> dict[str, Any]:
    """What, besides the inputs and the tool version, decides a campaign's result."""
    return resume.normalised({"fit": config.to_dict(), "validate": validate_settings.to_dict(),
                              "report": bool(report)})


def _check_arguments(jobs: int | None, executor: str, scheduler: str | None, fail_under: float | None,
                     config: Any, validate_settings: Any) -> None:
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise MillIdentError(f"jobs must be a positive integer, got {jobs!r}")
    if executor not in EXECUTORS:
        raise MillIdentError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise MillIdentError("a scheduler address is only used with the dask executor (--executor dask)")
    if fail_under is not None and not math.isfinite(fail_under):
        raise MillIdentError(f"fail_under must be a finite percentage, got {fail_under!r}")
    if not isinstance(config, FitConfig):
        raise MillIdentError(f"config must be a FitConfig, got {type(config).__name__}")
    if not isinstance(validate_settings, ValidateSettings):
        raise MillIdentError(f"validate_settings must be a ValidateSettings, got {type(validate_settings).__name__}")
    if executor == "dask":
        import_distributed()  # before any work when the extra is missing


def _check_out_dir(out: Path, sources: tuple[CampaignSource, ...]) -> None:
    if out.exists() and not out.is_dir():
        raise MillIdentError(f"{out}: the output folder is a file")
    resolved = out.resolve()
    for source in sources:
        result = resolved / source.name
        if result == source.path or result in source.path.parents:
            raise MillIdentError(f"{out}: the result folder {result} would replace the campaign folder "
                                 f"{source.path}; choose another --out")


def run_batch(root: str | Path, out_dir: str | Path, *, jobs: int | None = None, executor: str = "local",
              scheduler: str | None = None, force: bool = False, config: FitConfig = FitConfig(),
              validate_settings: ValidateSettings = ValidateSettings(), report: bool = True,
              fail_under: float | None = None, progress: bool = True) -> BatchResult:
    """Fit, validate and report every campaign of ``root`` into ``out_dir/<campaign folder name>/``.

    ``root``: a folder of campaign folders or a batch manifest (`discover.discover_campaigns`).
    ``jobs``: campaigns run at once (default: the cores); each job's numba kernels get
    cores // jobs threads. ``executor``: "local" (worker processes) or "dask" (``scheduler``
    address, or a local cluster of ``jobs`` workers). ``report``: also write report.html and
    report.pdf. A campaign whose complete result was made from the same inputs, settings and
    tool version is reused unless ``force`` (so is a failure on bad input, while the campaign
    folder is unchanged; an unexpected failure is retried).
    ``fail_under``: percent; a campaign whose smallest replay fit is under it is flagged
    (``fit_check`` "fail", `BatchResult.exit_code` 1) though its result is kept.

    A failing campaign is recorded (its stamp and summary row carry the message) and the
    others go on. Raises MillIdentError only when the batch itself cannot start: ``root``
    unusable, bad arguments, the output folder taken, Dask missing or unreachable.
    """
    _check_arguments(jobs, executor, scheduler, fail_under, config, validate_settings)
    root = Path(root)
    sources = discover_campaigns(root)
    out = Path(out_dir)
    _check_out_dir(out, sources)
    out.mkdir(parents=True, exist_ok=True)
    settings = settings_record(config, validate_settings, report)
    with resume.OutputLock(out):
        removed = tuple(resume.remove_leftovers(out))
        outcomes: dict[str, CampaignOutcome] = {}
        todo: list[CampaignSource] = []
        redo: dict[str, str] = {}
        for source in sources:
            result_dir = out / source.name
            stamp = resume.read_stamp(result_dir)
            reason = "forced" if force else resume.why_not_reusable(
                stamp, result_dir, source.path, settings=settings, tool_version=__version__)
            if reason:
                todo.append(source)
                redo[source.name] = reason
            else:
                outcomes[source.name] = _outcome(source, result_dir, stamp, reused=True)

        cores = available_cores()
        workers = max(1, min(jobs or cores, len(todo) or 1))
        threads = None if (executor == "dask" and scheduler) else max(1, cores // workers)
        runner = make_executor(executor, workers=workers, numba_threads=threads, scheduler=scheduler)
        by_name = {s.name: s for s in todo}
        pending = {s.name: CampaignJob(name=s.name, source=str(s.path),
                                       work_dir=str(resume.make_work_dir(out, s.name)), config=config,
                                       validate_settings=validate_settings, report=report,
                                       numba_threads=threads)
                   for s in todo}
        bar = _progress_bar(len(sources), len(outcomes), enabled=progress)
        try:
            for job_outcome in runner.run(list(pending.values())):
                job = pending.pop(job_outcome.name)
                source = by_name[job.name]
                stamp = _commit(job, job_outcome, out / source.name, settings, executor)
                outcomes[source.name] = _outcome(source, out / source.name, stamp, reused=False,
                                                 redo_reason=redo[source.name])
                bar.set_postfix_str(f"{source.name}: {job_outcome.status}", refresh=False)
                bar.update(1)
        finally:
            bar.close()
            for job in pending.values():  # interrupted: what a later batch would remove anyway
                shutil.rmtree(job.work_dir, ignore_errors=True)
        for source in todo:  # an executor that lost a job without an outcome
            if source.name not in outcomes:
                raise MillIdentError(f"the {executor} executor returned no outcome for {source.name}")

        rows, by_date = order_rows([_row(outcomes[s.name], fail_under) for s in sources])
        ordered = tuple(outcomes[r["campaign"]] for r in rows)
        csv_path, html_path = out / SUMMARY_CSV, out / SUMMARY_HTML
        write_csv(csv_path, rows)
        write_html(html_path, rows, by_date=by_date, fail_under=fail_under, version=__version__,
                   generated=utc_now())
    return BatchResult(root=root, out_dir=out, outcomes=ordered, rows=rows, summary_csv=csv_path,
                       summary_html=html_path, executor=executor, workers=workers, numba_threads=threads,
                       fail_under=fail_under, by_date=by_date, removed_leftovers=removed)


def _progress_bar(total: int, done: int, *, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, desc="campaigns", unit="campaign", file=sys.stderr,
                disable=not enabled, dynamic_ncols=True, leave=True)


def _commit(job: CampaignJob, outcome: JobOutcome, result_dir: Path, settings: Mapping[str, Any],
            executor: str) -> dict[str, Any]:
    """Move the job's outputs into place and write its stamp last; returns the stamp."""
    work = Path(job.work_dir)
    if outcome.status != "ok":
        shutil.rmtree(work, ignore_errors=True)  # a failed result keeps only its stamp
        work.mkdir()
    resume.commit(work, result_dir)
    error = None
    if outcome.status != "ok":
        error = {"stage": outcome.stage, "type": outcome.error_type, "message": outcome.error_message,
                 "traceback": outcome.traceback}
    stamp = {
        "campaign": job.name,
        "campaign_name": outcome.campaign_name,
        "date": outcome.date,
        "source": job.source,
        "status": outcome.status,
        "tool_version": __version__,
        "settings": settings,
        "input_hashes": dict(outcome.input_hashes),
        "outputs_sha256": dict(outcome.outputs),
        "folder_hashes_sha256": dict(outcome.folder_hashes) if outcome.status != "ok" else None,
        "seconds": dict(outcome.seconds),
        "started_utc": outcome.started_utc,
        "finished_utc": outcome.finished_utc,
        "executor": executor,
        "worker": outcome.worker,
        "numba_threads": outcome.numba_threads,
        "error": error,
    }
    resume.write_stamp(result_dir, stamp)
    return resume.read_stamp(result_dir) or stamp


def _outcome(source: CampaignSource, result_dir: Path, stamp: Mapping[str, Any], *, reused: bool,
             redo_reason: str = "") -> CampaignOutcome:
    error = stamp.get("error") or {}
    seconds = stamp.get("seconds") or {}
    return CampaignOutcome(name=source.name, source=source.path, result_dir=result_dir,
                           status=str(stamp.get("status")), reused=reused,
                           campaign_name=stamp.get("campaign_name"), date=stamp.get("date"),
                           seconds=float(seconds.get("total", 0.0)), error=str(error.get("message") or ""),
                           failed_stage=str(error.get("stage") or ""), traceback=error.get("traceback"),
                           stamp=dict(stamp), redo_reason=redo_reason)


def _row(outcome: CampaignOutcome, fail_under: float | None) -> SummaryRow:
    values: dict[str, Any] = {
        "campaign": outcome.name, "name": outcome.campaign_name, "date": outcome.date, "status": outcome.status,
        "reused": outcome.reused, "failed_stage": outcome.failed_stage or None, "error": outcome.error or None,
        "time_s": round(outcome.seconds, 3), "result": outcome.name,
    }
    if outcome.ok:
        try:
            values.update(result_values(outcome.result_dir))
        except MillIdentError as exc:  # the row says so; the batch goes on and exits 1
            values.update(status=UNREADABLE, error=str(exc))
            return SummaryRow(values)
        if fail_under is not None:
            worst = values.get("replay_fit_min_percent")
            values["fit_check"] = "pass" if worst is not None and worst >= fail_under else "fail"
    return SummaryRow(values)


# --- settings from a TOML file ------------------------------------------------------------

def load_batch_config(path: str | Path | None, seed: int | None = None) -> tuple[FitConfig, ValidateSettings]:
    """The fit and validation settings of a batch from a TOML file like `mill-ident fit --config`'s
    (``seed`` and tables [ripple], [rigid], [static], [dynamic]) plus an optional [validate]
    table of `ValidateSettings` fields; ``seed`` overrides the file's."""
    data: dict[str, Any] = {}
    source = "config"
    if path is not None:
        source = str(path)
        from ..identify._settings import read_config_file

        data = read_config_file(Path(path))  # names the file on unreadable, non-UTF-8 or bad TOML (issue 15)
    validate_table = data.pop("validate", {})
    if not isinstance(validate_table, Mapping):
        raise MillIdentError(f"{source}: [validate] must be a table")
    config = FitConfig.from_mapping(data, source=source)
    if seed is not None:
        if seed < 0:
            raise MillIdentError(f"seed must be a non-negative integer, got {seed}")
        config = replace(config, seed=seed)
    return config, validate_settings_from(validate_table, source=source)


def validate_settings_from(values: Mapping[str, Any], *, source: str = "config") -> ValidateSettings:
    """`ValidateSettings` from a mapping; unknown keys and wrong types are errors naming them."""
    defaults = ValidateSettings()
    known = {f.name for f in fields(ValidateSettings)}
    changes: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            raise MillIdentError(f"{source}: [validate]: unknown setting {key!r}; known: {', '.join(sorted(known))}")
        current = getattr(defaults, key)
        if key == "kinds":
            if not isinstance(value, list) or not all(isinstance(k, str) for k in value):
                raise MillIdentError(f"{source}: [validate]: 'kinds' must be a list of run kinds, got {value!r}")
            value = tuple(value)
        elif key == "encoder_resolution" or isinstance(current, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise MillIdentError(f"{source}: [validate]: {key!r} must be a number, got {value!r}")
            value = float(value)
        elif isinstance(current, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise MillIdentError(f"{source}: [validate]: {key!r} must be an integer, got {value!r}")
        changes[key] = value
    return replace(defaults, **changes)
