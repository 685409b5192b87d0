"""Many campaigns at once: fit -> validate -> report, resumable, on local processes or Dask.

`run_batch(root, out_dir, ...)` is the library entry point (`mill-ident batch` is thin over
it): `discover` finds the campaigns, `job` runs one in a worker, `executor` places jobs,
`resume` decides what is already done and commits results atomically, `summary` writes
summary.csv and summary.html.
"""

from .discover import CampaignSource, discover_campaigns
from .executor import EXECUTORS, BatchExecutor, DaskExecutor, LocalExecutor
from .job import CampaignJob, JobOutcome, run_job
from .resume import STAMP_NAME, read_stamp
from .runner import (SUMMARY_CSV, SUMMARY_HTML, BatchResult, CampaignOutcome, load_batch_config, run_batch,
                     settings_record, validate_settings_from)
from .summary import COLUMNS

__all__ = [
    "run_batch", "BatchResult", "CampaignOutcome", "load_batch_config", "validate_settings_from",
    "settings_record", "discover_campaigns", "CampaignSource", "CampaignJob", "JobOutcome", "run_job",
    "BatchExecutor", "LocalExecutor", "DaskExecutor", "EXECUTORS", "STAMP_NAME", "read_stamp", "COLUMNS",
    "SUMMARY_CSV", "SUMMARY_HTML",
]
