"""What every subcommand shares: turning library errors into one clear line and an exit code."""

from __future__ import annotations

import functools
import sys
from typing import Any, Callable

import click

from ..errors import MillIdentError

#: Exit codes: 0 ok, 1 ran but a check failed (validate --fail-under, batch with failures), 2 bad input.
EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def handle_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Run a command body; a MillIdentError (or an unreadable file) becomes
    ``error: <message>`` on stderr and exit code 2, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except MillIdentError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)
        except (OSError, UnicodeDecodeError) as exc:
            name = getattr(exc, "filename", None)
            detail = getattr(exc, "strerror", None) or str(exc)
            click.echo(f"error: {name + ': ' if name else ''}{detail}", err=True)
            sys.exit(EXIT_BAD_INPUT)

    return wrapper
