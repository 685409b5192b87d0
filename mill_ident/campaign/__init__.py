"""Reading, checking and writing campaign folders (docs/campaign-format.md)."""

from .load import load_campaign
from .model import Campaign, ControllerSpec, Excitation, KnownLoad, Run
from .writer import dumps_toml, write_campaign

__all__ = ["load_campaign", "write_campaign", "dumps_toml", "Campaign", "Run", "ControllerSpec", "KnownLoad",
           "Excitation"]
