"""The digital twin: logs every experiment of dissertation chapter 2, and the presliding run, as a rig would.

`make_campaign(truth, out_dir, seed=...)` writes a campaign folder in the interchange format
and the truth as ``<out_dir>.truth.json`` beside it (never inside). The rig config builds its
own campaign (`TwinConfig.make_campaign`, `rotary.RotaryConfig.make_campaign`).

Modules: `config` (the linear rig's settings), `linear` (its streams, runs and writer),
`experiments` (the runs of chapter 2), `rig` (compensator, PID gains, one logged loop),
`rotary` (the rotary joint's rig), `presets` (named truths and rigs), `truth_file` (the
truth beside the folder).
"""

from __future__ import annotations

from pathlib import Path

from ..model.params import Params
from .config import TwinConfig
from .linear import STREAMS, campaign_runs, run_stream
from .presets import PRESETS, preset
from .rotary import RotaryConfig
from .truth_file import truth_path

__all__ = ["make_campaign", "campaign_runs", "run_stream", "STREAMS", "preset", "PRESETS", "TwinConfig",
           "RotaryConfig", "truth_path"]


def make_campaign(truth: Params, out_dir: str | Path, *, seed: int = 0,
                  config: TwinConfig | RotaryConfig | None = None) -> Path:
    """Write a whole twin campaign to ``out_dir`` and its truth to `truth_path(out_dir)`.

    ``config``: the rig that logs it (default a `TwinConfig`; a `rotary.RotaryConfig`, preset
    "rotary", writes the rotary rig's campaign), which builds the campaign itself.
    """
    return (config or TwinConfig()).make_campaign(truth, out_dir, seed=seed)
