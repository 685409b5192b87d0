"""The columns of one run file as a reader returns them, before scaling and checks (`readers`, `text_signals`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .checks import RowLabel, sample_label


@dataclass
class RawTable:
    """Columns read from one run file, before scaling and checks."""

    format: str
    columns: dict[str, np.ndarray]  # name in the file -> float64 1-D (only the requested ones found)
    found: tuple[str, ...]  # every column name the file offers
    row_label: RowLabel = sample_label
    row_number: Callable[[int], int] = lambda i: i + 1
    #: Why the value at (sample index, name in file) is not finite, in words.
    explain_nonfinite: Callable[[int, str], str] | None = None
    time: np.ndarray | None = None  # time the file's own metadata gives (TDMS waveform), s
    time_source: str | None = None
    missing_hint: str = ""  # appended to a "missing column" error
    notes: list[str] = field(default_factory=list)  # soft problems found while reading
