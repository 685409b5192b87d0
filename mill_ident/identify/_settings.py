"""Checks for the settings dataclasses, run in their ``__post_init__``.

A bad setting raises one of the two kinds of `mill_ident.errors.InvalidSetting`, naming the
dataclass and the setting: `SettingTypeError` (also a TypeError) for a value of the wrong type
(``SwarmSettings: n_particles must be an integer, got 'a'``), `SettingValueError` for one of
the right type out of its range or choices (``SwarmSettings: n_particles must be >= 2, got 0``).
`FitConfig.from_mapping` re-words either with the config file and table, keeping its class
(``fit.toml: [dynamic.swarm] n_particles must be >= 2, got 0``).

A settings dataclass declares each field's check beside it with `setting` (``cutoff_hz:
float = setting(100.0, "float", minimum=0.0, strict_minimum=True)``) and derives from
`CheckedSettings`, whose ``__post_init__`` runs `check_settings`: every declared check, in
field order. A check no `setting` expresses goes in the class's own ``__post_init__``, after
``super().__post_init__()``, raising `SettingTypeError` or `SettingValueError`.
"""

from __future__ import annotations

import math
from dataclasses import field, fields
from pathlib import Path
from typing import Any, Sequence

from ..errors import InvalidSetting, MillIdentError, SettingTypeError, SettingValueError
from ..limits import MAX_SETTING_COUNT, MAX_SETTING_MAGNITUDE

__all__ = ["InvalidSetting", "SettingTypeError", "SettingValueError", "CheckedSettings", "setting",
           "check_settings", "check_int", "check_float", "check_bool", "check_choice", "check_interval",
           "check_type", "read_config_file"]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_int(owner: str, name: str, value: Any, *, minimum: int | None = None,
              maximum: int | None = None) -> None:
    """An integer (not a bool) within [minimum, maximum].

    Without a ``maximum``, `mill_ident.limits.MAX_SETTING_COUNT` caps it: every count a user
    gives (iterations, particles, members, replicates) bounds a loop (issue 15).
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise SettingTypeError(owner, name, f"must be an integer, got {value!r}")
    if maximum is None:
        maximum = MAX_SETTING_COUNT
    if minimum is not None and value < minimum:
        raise SettingValueError(owner, name, f"must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise SettingValueError(owner, name, f"must be <= {maximum}, got {value!r}")


def check_float(owner: str, name: str, value: Any, *, minimum: float | None = None,
                maximum: float | None = None, strict_minimum: bool = False,
                strict_maximum: bool = False) -> None:
    """A finite number within the given (closed or open) bounds, and at most
    `mill_ident.limits.MAX_SETTING_MAGNITUDE` in magnitude."""
    if not _is_number(value):
        raise SettingTypeError(owner, name, f"must be a finite number, got {value!r}")
    if not math.isfinite(value):
        raise SettingValueError(owner, name, f"must be a finite number, got {value!r}")
    if abs(value) > MAX_SETTING_MAGNITUDE:
        raise SettingValueError(owner, name, f"must be at most {MAX_SETTING_MAGNITUDE:g} in magnitude, got {value!r}")
    if minimum is not None and (value <= minimum if strict_minimum else value < minimum):
        raise SettingValueError(owner, name, f"must be {'>' if strict_minimum else '>='} {minimum:g}, got {value!r}")
    if maximum is not None and (value >= maximum if strict_maximum else value > maximum):
        raise SettingValueError(owner, name, f"must be {'<' if strict_maximum else '<='} {maximum:g}, got {value!r}")


def check_bool(owner: str, name: str, value: Any) -> None:
    """True or False."""
    if not isinstance(value, bool):
        raise SettingTypeError(owner, name, f"must be true or false, got {value!r}")


def check_choice(owner: str, name: str, value: Any, choices: Sequence[str]) -> None:
    """One of ``choices`` (strings): another type is a `SettingTypeError`, another string a
    `SettingValueError`."""
    message = f"must be one of {', '.join(map(repr, choices))}, got {value!r}"
    if not isinstance(value, str):
        raise SettingTypeError(owner, name, message)
    if value not in choices:
        raise SettingValueError(owner, name, message)


def check_interval(owner: str, name: str, value: Any, *, minimum: float | None = None,
                   strict_minimum: bool = False) -> None:
    """A pair (low, high) of finite numbers with low < high (and low >= minimum): anything but a
    pair of numbers is a `SettingTypeError`."""
    message = f"must be two finite numbers low < high, got {value!r}"
    if not isinstance(value, (tuple, list)) or len(value) != 2 or not all(_is_number(v) for v in value):
        raise SettingTypeError(owner, name, message)
    if not all(math.isfinite(v) for v in value) or not value[0] < value[1]:
        raise SettingValueError(owner, name, message)
    if max(abs(value[0]), abs(value[1])) > MAX_SETTING_MAGNITUDE:
        raise SettingValueError(owner, name, f"must be at most {MAX_SETTING_MAGNITUDE:g} in magnitude, got {value!r}")
    if minimum is not None and (value[0] <= minimum if strict_minimum else value[0] < minimum):
        raise SettingValueError(owner, name, f"must have low {'>' if strict_minimum else '>='} {minimum:g}, "
                                             f"got {value!r}")


def check_type(owner: str, name: str, value: Any, kind: type) -> None:
    """An instance of ``kind`` (a nested settings block)."""
    if not isinstance(value, kind):
        raise SettingTypeError(owner, name, f"must be a {kind.__name__}, got {type(value).__name__}")


_CHECKS = {"float": check_float, "int": check_int, "bool": check_bool, "choice": check_choice,
           "interval": check_interval, "type": check_type}


def setting(default: Any, check: str, *, optional: bool = False, factory: bool = False, **bounds: Any) -> Any:
    """A dataclass field with default ``default`` whose value `check_settings` checks.

    check: "float", "int", "bool", "choice", "interval" or "type" (`check_float`, `check_int`,
    ...); bounds: that function's keyword arguments (``minimum``, ``strict_minimum``, ...,
    ``choices`` of "choice", ``kind`` of "type"); optional: None is accepted as well;
    factory: ``default`` is a callable making the default (a nested settings block).
    """
    if check not in _CHECKS:
        raise ValueError(f"unknown setting check {check!r}; expected one of {', '.join(_CHECKS)}")
    metadata = {"check": (check, optional, bounds)}
    if factory:
        return field(default_factory=default, metadata=metadata)
    return field(default=default, metadata=metadata)


def check_settings(settings: Any) -> None:
    """Run the check every field of the dataclass instance ``settings`` declares with `setting`,
    in field order; `SettingTypeError` or `SettingValueError` naming the dataclass and the first bad setting."""
    owner = type(settings).__name__
    for f in fields(settings):
        if "check" not in f.metadata:
            continue
        check, optional, bounds = f.metadata["check"]
        value = getattr(settings, f.name)
        if not (optional and value is None):
            _CHECKS[check](owner, f.name, value, **bounds)


class CheckedSettings:
    """Base of the settings dataclasses: ``__post_init__`` runs `check_settings`."""

    def __post_init__(self) -> None:
        check_settings(self)


def read_config_file(path: Path) -> dict[str, Any]:
    """The TOML document of a fit config file, as a dict; MillIdentError naming the file when it
    cannot be read, is not UTF-8 (the byte and its offset) or is not TOML.

    `mill_ident.identify.pipeline.FitConfig.from_mapping` (with ``source=str(path)``) then
    checks every table and setting, naming the file too.
    """
    import tomllib

    from ..schema.checks import read_utf8_text

    text = read_utf8_text(path, MillIdentError)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MillIdentError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise MillIdentError(f"{path}: not valid TOML: nested too deeply") from None
