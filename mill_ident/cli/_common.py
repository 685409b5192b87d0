"""What every subcommand shares: one clear line and an exit code for every error, checks of the
output folders before any work, and the click types of seeds and percentages."""

from __future__ import annotations

import functools
import math
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import click

from ..errors import MillIdentError

#: Exit codes: 0 ok, 1 ran but a check failed (validate --fail-under, batch with failures), 2 bad input
#: (or an output that cannot be written); 128 + N killed by signal N (130 Ctrl-C, 143 SIGTERM).
EXIT_OK, EXIT_CHECK_FAILED, EXIT_BAD_INPUT = 0, 1, 2

#: Largest seed accepted (numpy's generators and the numba kernels take 64-bit seeds).
MAX_SEED = 2 ** 63 - 1
#: ``--seed``: a non-negative integer (a usage error, exit 2, otherwise).
SEED = click.IntRange(min=0, max=MAX_SEED)


class FiniteFloat(click.ParamType):
    """A float that is finite: ``nan`` and ``inf`` are usage errors (exit 2)."""

    name = "float"

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


FINITE_FLOAT = FiniteFloat()


def undecodable(path: str | Path, exc: UnicodeDecodeError) -> MillIdentError:
    """The error of a text file that is not UTF-8: names the file, the byte offset and the byte."""
    bad = exc.object[exc.start:exc.start + 1] if isinstance(exc.object, (bytes, bytearray)) else b""
    shown = f" (0x{bad[0]:02x})" if bad else ""
    return MillIdentError(f"{path}: not UTF-8 text: byte {exc.start}{shown} cannot be decoded; save the file "
                          f"as UTF-8")


@contextmanager
def reading(path: str | Path) -> Iterator[None]:
    """Turn a UnicodeDecodeError of the block into an error naming ``path`` and the byte offset."""
    try:
        yield
    except UnicodeDecodeError as exc:
        raise undecodable(path, exc) from None


def handle_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Run a command body; a MillIdentError (or an unreadable file) becomes
    ``error: <message>`` on stderr and exit code 2, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except MillIdentError as exc:
            click.echo(f"error: {_one_line(str(exc))}", err=True)
            sys.exit(EXIT_BAD_INPUT)
        except UnicodeDecodeError as exc:
            click.echo(f"error: not UTF-8 text: byte {exc.start} cannot be decoded ({exc.reason})", err=True)
            sys.exit(EXIT_BAD_INPUT)
        except OSError as exc:
            name = getattr(exc, "filename", None)
            detail = getattr(exc, "strerror", None) or str(exc)
            click.echo(f"error: {str(name) + ': ' if name else ''}{detail}", err=True)
            sys.exit(EXIT_BAD_INPUT)

    return wrapper


def _one_line(text: str) -> str:
    return " ".join(text.splitlines()) if "\n" in text else text


def campaign_root(campaign: str | Path) -> Path:
    """The folder of a campaign given as its folder or its campaign.toml."""
    p = Path(campaign)
    return p.parent if p.name == "campaign.toml" and not p.is_dir() else p


def check_outputs(out_dir: str | Path, *, campaign: str | Path | None = None, outputs: Iterable[str] = (),
                  inputs: Iterable[str | Path | None] = ()) -> None:
    """Refuse, before any work, an ``--out`` that would touch an input or cannot be written.

    Finishes or rolls back what a killed writer left in ``out_dir`` (`atomic.recover_folder`),
    then raises an error naming the folder when: it is the campaign folder (the outputs would
    sit among, or replace, the run files); one of its ``outputs`` (file names) is one of
    ``inputs``; it names a file; or no file can be created there. `check_run_files` checks
    the run files themselves once the campaign is read.
    """
    from ..atomic import OutputError, check_output_folder, recover_folder

    out = Path(out_dir)
    if campaign is not None and out.resolve() == campaign_root(campaign).resolve():
        raise OutputError(f"{out}: --out is the campaign folder {campaign_root(campaign)}; results may not be "
                          f"written among the run files — choose another folder")
    resolved_inputs = {Path(p).resolve(): Path(p) for p in inputs if p is not None}
    for name in outputs:
        target = (out / name).resolve()
        if target in resolved_inputs:
            raise OutputError(f"{out / name}: this output would overwrite the input {resolved_inputs[target]}; "
                              f"choose another --out")
    check_output_folder(out)
    recover_folder(out)


def check_run_files(out_dir: str | Path, campaign: Any) -> None:
    """Refuse an ``--out`` that holds one of the campaign's files (a run in a sub-folder of it, say):
    the outputs may not sit among, or replace, run files. ``campaign``: a loaded `Campaign`."""
    from ..atomic import OutputError

    where = Path(out_dir).resolve()
    for rel in campaign.input_hashes():
        path = Path(campaign.root) / rel
        if path.resolve().parent == where:
            raise OutputError(f"{out_dir}: --out holds the campaign's file {path}; results may not be written "
                              f"among the run files — choose another folder")


def neutral(text: str) -> str:
    """CLI text with bidi control characters neutralised (`mill_ident.display`)."""
    from ..display import neutralise_bidi

    return neutralise_bidi(text)
