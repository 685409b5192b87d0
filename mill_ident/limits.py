"""Resource limits: how much a run file, a grid or a user-given count may cost before any work starts.

A hostile or corrupt input (issue 15: a 1.9 KB HDF5 file declaring 3e8 never-written chunks,
``resample_step_mm = 1e-9``, a harmonic order of 10^7) must fail with one clear error, not
exhaust memory or hang. The readers compare what a file *declares* (dataset shapes, row
counts) with `max_input_bytes` before reading a byte of data; the stages compare grid and
FFT sizes with the limits here before allocating them.

The byte budget comes from the environment variable ``MILL_IDENT_MAX_INPUT_BYTES`` (an
integer, bytes; suffixes K, M, G accepted, powers of 1024) or else from the memory the
machine has available: `DEFAULT_MEMORY_FRACTION` of MemAvailable, clamped to
[`MIN_INPUT_BYTES`, `MAX_DEFAULT_INPUT_BYTES`].
"""

from __future__ import annotations

import math
import os

from .errors import MillIdentError

#: Environment variable overriding the input byte budget (bytes; K/M/G suffixes, powers of 1024).
ENV_MAX_INPUT_BYTES = "MILL_IDENT_MAX_INPUT_BYTES"
#: Fraction of the available memory one run file's data may take as float64 once read.
DEFAULT_MEMORY_FRACTION = 0.125
#: Floor and ceiling of the default budget, bytes (64 MiB, 512 MiB).
MIN_INPUT_BYTES = 64 * 1024 ** 2
MAX_DEFAULT_INPUT_BYTES = 512 * 1024 ** 2
#: Most chunks an HDF5 dataset may declare (each chunk costs index and cache bookkeeping).
MAX_HDF5_CHUNKS = 1_000_000
#: Most points of a resampled grid (ripple: travel / resample_step_mm), per run.
MAX_GRID_POINTS = 20_000_000
#: Most points of one FFT (ripple spectrum: zero_padding x grid points, rounded up to 2^k).
MAX_FFT_POINTS = 1 << 24
#: Highest harmonic order a parameter file may state (model.md ripple: orders 1..max_order <= 200).
MAX_HARMONIC_ORDER = 1000
#: Most harmonics a parameter file may list.
MAX_HARMONICS = 1000
#: Deepest nesting of a JSON document mill-ident reads (params.json is 5 levels deep).
MAX_JSON_DEPTH = 64
#: Largest integer a setting may take when its own check gives no maximum (iterations, counts).
MAX_SETTING_COUNT = 10_000_000
#: Largest magnitude of a float setting when its own check gives no maximum.
MAX_SETTING_MAGNITUDE = 1e12


class ResourceLimitError(MillIdentError):
    """An input would need more memory or time than the limits allow; the message says what and how much."""


def _parse_bytes(text: str) -> int:
    value = text.strip().upper().removesuffix("B").removesuffix("I")
    factor = 1
    for suffix, power in (("K", 1), ("M", 2), ("G", 3), ("T", 4)):
        if value.endswith(suffix):
            value, factor = value[:-1], 1024 ** power
            break
    number = float(value)
    if not math.isfinite(number) or number <= 0:
        raise ValueError(text)
    return int(number * factor)


def available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (Linux), else physical pages * page size; None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def max_input_bytes() -> int:
    """Bytes one run file's columns may take once read as float64 (module docstring)."""
    text = os.environ.get(ENV_MAX_INPUT_BYTES)
    if text:
        try:
            return _parse_bytes(text)
        except ValueError:
            raise MillIdentError(f"environment variable {ENV_MAX_INPUT_BYTES}={text!r}: expected a positive "
                                 f"number of bytes, e.g. 268435456 or 256M") from None
    available = available_memory_bytes()
    if available is None:
        return MAX_DEFAULT_INPUT_BYTES
    return int(min(MAX_DEFAULT_INPUT_BYTES, max(MIN_INPUT_BYTES, DEFAULT_MEMORY_FRACTION * available)))


def fmt_bytes(n: float) -> str:
    """``1.5 GiB``-style size."""
    for unit, size in (("TiB", 1024 ** 4), ("GiB", 1024 ** 3), ("MiB", 1024 ** 2), ("KiB", 1024)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check_declared_bytes(n_bytes: float, *, file: str, what: str) -> None:
    """Refuse a file whose declared data (``what``: e.g. "dataset 'x' of shape (3e8,)") exceed the budget.

    n_bytes: the size the data take as float64 once read (8 bytes per value).
    """
    limit = max_input_bytes()
    if n_bytes > limit:
        raise ResourceLimitError(
            f"{file}: {what} declares {fmt_bytes(n_bytes)} of data as float64, more than the "
            f"{fmt_bytes(limit)} allowed (set {ENV_MAX_INPUT_BYTES} to raise the limit); not read")


def check_count(n: float, limit: float, *, what: str, hint: str = "") -> None:
    """Refuse a loop or an allocation of ``n`` items when ``n > limit``; the message says what and why."""
    if not n <= limit:  # also NaN
        raise ResourceLimitError(f"{what}: {n:.4g} points, more than the limit of {limit:.4g} "
                                 f"(mill_ident.limits){'; ' + hint if hint else ''}")
