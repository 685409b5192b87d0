"""One exception family for everything the user can get wrong or a stage can refuse.

`MillIdentError` subclasses `ValueError` so that library callers can catch bad input the
usual way; the CLI turns any of these into one line on stderr and exit code 2.
"""

from __future__ import annotations


class MillIdentError(ValueError):
    """Base of every error mill-ident raises on purpose."""


class CampaignError(MillIdentError):
    """A campaign folder, manifest or run file is not usable.

    The message names the file and, where known, the row and column and what was
    expected, e.g. ``run1.csv: row 17, column 'x': expected a number, got 'abc'``.
    """

    def __init__(self, message: str, *, file: str | None = None, row: int | None = None,
                 column: str | None = None) -> None:
        where = []
        if file is not None:
            where.append(str(file))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.file = file
        self.row = row
        self.column = column


class ParamsError(MillIdentError):
    """A params.json (or --truth file) is malformed or misses a required key."""


class StageError(MillIdentError):
    """An identification, validation or report stage cannot run on the data it was given."""


class UnknownName(MillIdentError, KeyError):
    """A name looked up in a table of a result that does not hold it (``fit.interval("friction.sigma")``);
    the message names the closest known name. A `KeyError` as well, so mappings behave as usual."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class InvalidSetting(StageError):
    """A setting of a settings dataclass that is wrong: ``owner`` (the dataclass), ``setting``
    (the field) and ``reason``; the message is ``Owner: setting reason``, or ``where setting
    reason`` when ``where`` says where it was read (``fit.toml: [dynamic.swarm]``).

    Raised as one of its two kinds: `SettingTypeError` or `SettingValueError`.
    """

    def __init__(self, owner: str, setting: str, reason: str, where: str = "") -> None:
        super().__init__(f"{where} {setting} {reason}" if where else f"{owner}: {setting} {reason}")
        self.owner = owner
        self.setting = setting
        self.reason = reason
        self.where = where

    def __reduce__(self):  # picklable across process pools (batch)
        return (type(self), (self.owner, self.setting, self.reason, self.where))

    def located(self, where: str) -> "InvalidSetting":
        """The same error (same class) worded with where it was read, e.g. ``fit.toml: [rigid]``."""
        return type(self)(self.owner, self.setting, self.reason, where)


class SettingTypeError(InvalidSetting, TypeError):
    """A setting of the wrong type (``SwarmSettings: n_particles must be an integer, got 'a'``):
    a `TypeError` and a `MillIdentError` alike (as scikit-learn's ``InvalidParameterError``)."""


class SettingValueError(InvalidSetting):
    """A setting of the right type and a wrong value: out of range, not finite, not one of the
    choices (``SwarmSettings: n_particles must be >= 2, got 0``)."""


class ContourError(MillIdentError):
    """A contour path, knot file, feed or contour case is not usable (fewer than 4 knots,
    repeated knots, non-finite values, feed <= 0, unknown built-in path, ...).

    The message names the file and row when the knots come from a CSV, e.g.
    ``knots.csv: row 5: knot repeats the previous one (1.0, 2.0) mm``.
    """
