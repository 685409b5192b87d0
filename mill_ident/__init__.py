"""mill-ident: system identification of direct-drive feed axes (Zhao 2014, chapter 2).

The names a notebook needs, from campaign to report (docs/api.md has a worked example)::

    campaign = load_campaign("datasets/thesis-x")
    fit = mill_ident.fit(campaign, FitConfig(seed=0))
    write_fit(fit, "out/thesis-x")                  # params.json, fit.h5
    validation = validate_campaign(campaign, fit.params)
    write_validation(validation, "out/thesis-x")    # validate.json, validate.h5
    write_report("out/thesis-x")                    # report.html, report.pdf

Each name is imported on first use, so ``import mill_ident`` (and the ``mill-ident`` command)
does not pay for numba, matplotlib or h5py until they are needed.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("mill-ident")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.1.0"

#: public name -> module that defines it
_SOURCES = {
    # errors
    "MillIdentError": "mill_ident.errors", "CampaignError": "mill_ident.errors",
    "ParamsError": "mill_ident.errors", "StageError": "mill_ident.errors",
    # campaigns
    "load_campaign": "mill_ident.campaign", "write_campaign": "mill_ident.campaign",
    "Campaign": "mill_ident.campaign", "Run": "mill_ident.campaign", "ControllerSpec": "mill_ident.campaign",
    # parameters
    "Params": "mill_ident.model.params", "MotorParams": "mill_ident.model.params",
    "RippleParams": "mill_ident.model.params", "Harmonic": "mill_ident.model.params",
    "FrictionParams": "mill_ident.model.params", "load_params": "mill_ident.model.params",
    # identification
    "fit": "mill_ident.identify.pipeline", "FitConfig": "mill_ident.identify.pipeline",
    "FitResult": "mill_ident.identify.pipeline", "IntervalSettings": "mill_ident.identify.interval_settings",
    "write_fit": "mill_ident.schema",
    "read_fit": "mill_ident.schema",
    # validation
    "validate_campaign": "mill_ident.validate", "ValidateSettings": "mill_ident.validate",
    "ValidationResult": "mill_ident.validate", "write_validation": "mill_ident.schema",
    "read_validation": "mill_ident.schema",
    "FitDocument": "mill_ident.schema", "ValidationDocument": "mill_ident.schema",
    # simulation and the digital twin
    "simulate_open_loop": "mill_ident.model.simulate", "simulate_closed_loop": "mill_ident.model.simulate",
    "LoopSettings": "mill_ident.model.simulate", "simulate_run": "mill_ident.model.replay",
    "make_campaign": "mill_ident.twin", "preset": "mill_ident.twin", "TwinConfig": "mill_ident.twin",
    # reports and batches
    "write_report": "mill_ident.report", "run_batch": "mill_ident.batch",
}

__all__ = ["__version__", *_SOURCES]


def __getattr__(name: str):
    """Import a public name from its module on first use (PEP 562)."""
    if name not in _SOURCES:
        raise AttributeError(f"module 'mill_ident' has no attribute {name!r}")
    value = getattr(import_module(_SOURCES[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names, for tab completion."""
    return sorted(__all__)

