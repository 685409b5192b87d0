"""The named presets of the twin: a truth and the rig settings that log it."""

from __future__ import annotations

import json
from importlib import resources

from ..errors import MillIdentError
from ..model.params import Params
from .config import TwinConfig
from .rotary import ROTARY_TRUTH, RotaryConfig

PRESETS = ("thesis-x", "rotary")


def preset(name: str) -> tuple[Params, TwinConfig | RotaryConfig]:
    """The truth and rig settings of a named preset: 'thesis-x' (the dissertation's X axis,
    model.md; a `TwinConfig`) or 'rotary' (a direct-drive joint in deg and N m with gravity and
    rising low-speed friction, 15 ms text logs; a `rotary.RotaryConfig`)."""
    if name not in PRESETS:
        raise MillIdentError(f"unknown preset {name!r}; expected one of {', '.join(PRESETS)}")
    if name == "rotary":
        return ROTARY_TRUTH, RotaryConfig()
    text = resources.files("mill_ident.twin").joinpath("presets", f"{name}.json").read_text(encoding="utf-8")
    truth = Params.from_dict(json.loads(text), source=f"preset {name}")
    return truth, TwinConfig(name=name)
