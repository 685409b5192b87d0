"""mill-ident: system identification of direct-drive feed axes (Zhao 2014, chapter 2)."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("mill-ident")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.1.0"

from .errors import CampaignError, MillIdentError, ParamsError, StageError  # noqa: E402
from .model.params import FrictionParams, Harmonic, MotorParams, Params, RippleParams, load_params  # noqa: E402

__all__ = [
    "__version__", "MillIdentError", "CampaignError", "ParamsError", "StageError",
    "Params", "MotorParams", "RippleParams", "Harmonic", "FrictionParams", "load_params",
]
