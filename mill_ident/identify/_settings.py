"""Checks for the stages' settings dataclasses, run in their ``__post_init__``.

A bad value raises `InvalidSetting`, which names the dataclass and the setting
(``SwarmSettings: n_particles must be >= 2, got 0``); `FitConfig.from_mapping` re-words it
with the config file and table (``fit.toml: [dynamic.swarm] n_particles must be >= 2, got 0``).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from ..errors import StageError


class InvalidSetting(StageError):
    """A setting out of its type or range: ``owner`` (dataclass), ``setting`` and ``reason``."""

    def __init__(self, owner: str, setting: str, reason: str) -> None:
        super().__init__(f"{owner}: {setting} {reason}")
        self.owner = owner
        self.setting = setting
        self.reason = reason

    def __reduce__(self):  # picklable across process pools (batch)
        return (type(self), (self.owner, self.setting, self.reason))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_int(owner: str, name: str, value: Any, *, minimum: int | None = None,
              maximum: int | None = None) -> None:
    """An integer (not a bool) within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InvalidSetting(owner, name, f"must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise InvalidSetting(owner, name, f"must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise InvalidSetting(owner, name, f"must be <= {maximum}, got {value!r}")


def check_float(owner: str, name: str, value: Any, *, minimum: float | None = None,
                maximum: float | None = None, strict_minimum: bool = False,
                strict_maximum: bool = False) -> None:
    """A finite number within the given (closed or open) bounds."""
    if not _is_number(value) or not math.isfinite(value):
        raise InvalidSetting(owner, name, f"must be a finite number, got {value!r}")
    if minimum is not None and (value <= minimum if strict_minimum else value < minimum):
        raise InvalidSetting(owner, name, f"must be {'>' if strict_minimum else '>='} {minimum:g}, got {value!r}")
    if maximum is not None and (value >= maximum if strict_maximum else value > maximum):
        raise InvalidSetting(owner, name, f"must be {'<' if strict_maximum else '<='} {maximum:g}, got {value!r}")


def check_bool(owner: str, name: str, value: Any) -> None:
    """True or False."""
    if not isinstance(value, bool):
        raise InvalidSetting(owner, name, f"must be true or false, got {value!r}")


def check_choice(owner: str, name: str, value: Any, choices: Sequence[str]) -> None:
    """One of ``choices``."""
    if value not in choices:
        raise InvalidSetting(owner, name, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")


def check_interval(owner: str, name: str, value: Any, *, minimum: float | None = None,
                   strict_minimum: bool = False) -> None:
    """A pair (low, high) of finite numbers with low < high (and low >= minimum)."""
    if (not isinstance(value, (tuple, list)) or len(value) != 2
            or not all(_is_number(v) and math.isfinite(v) for v in value) or not value[0] < value[1]):
        raise InvalidSetting(owner, name, f"must be two finite numbers low < high, got {value!r}")
    if minimum is not None and (value[0] <= minimum if strict_minimum else value[0] < minimum):
        raise InvalidSetting(owner, name, f"must have low {'>' if strict_minimum else '>='} {minimum:g}, "
                                          f"got {value!r}")


def check_type(owner: str, name: str, value: Any, kind: type) -> None:
    """An instance of ``kind`` (a nested settings block)."""
    if not isinstance(value, kind):
        raise InvalidSetting(owner, name, f"must be a {kind.__name__}, got {type(value).__name__}")
