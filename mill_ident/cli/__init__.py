"""The `mill-ident` command: a click group; each subcommand lives in its own module here.

Subcommands are imported when invoked, so `mill-ident inspect` does not pay for numba,
matplotlib or dask, and one subcommand's import problem cannot break another.

The group's `main` keeps the exit-code promise of docs/cli.md: a usage error (unknown option
or subcommand, a value out of range, ``--out`` naming a file) is one ``error: ...`` line and
exit 2, never click's usage text; SIGINT and SIGTERM both unwind the command (rolling back
what it was writing, `mill_ident.atomic`) and end it with one ``error: interrupted ...`` line
and exit 128 + the signal number (130, 143), as shells and ``timeout`` expect.
"""

from __future__ import annotations

import importlib
import signal
import sys
from typing import Any

import click

from .. import __version__

#: name -> (module, one-line help shown by `mill-ident --help`)
SUBCOMMANDS = {
    "inspect": ("inspect", "Summarise a campaign: one row per run, with warnings."),
    "simulate": ("simulate", "Log every experiment of dissertation chapter 2 on the digital twin."),
    "fit": ("fit", "Identify ripple, motor constant and LuGre friction (dissertation 2.3-2.5)."),
    "validate": ("validate", "Replay the closed-loop runs with the identified model (dissertation 2.6)."),
    "report": ("report", "Write the HTML and PDF report of a result folder."),
    "batch": ("batch", "Fit, validate and report many campaigns, resumably."),
    "contour": ("contour", "Two-axis contouring under PID and DSMCC on the identified model (dissertation ch. 3)."),
}


class _LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in SUBCOMMANDS:
            return None
        module = importlib.import_module(f"{__name__}.{SUBCOMMANDS[name][0]}")
        return module.command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(name, short) for name, (_, short) in SUBCOMMANDS.items()])

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        """click's main, with usage errors as one ``error:`` line (exit 2) and SIGTERM as SIGINT."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        from ..atomic import install_signal_handlers

        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        install_signal_handlers()
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.exceptions.Abort as exc:
            signum = int(getattr(exc.__cause__ or exc.__context__, "signum", signal.SIGINT))
            click.echo(f"error: interrupted by {signal.Signals(signum).name}: every output folder holds its "
                       f"old result or the complete new one", err=True)
            sys.exit(128 + signum)
        except click.ClickException as exc:
            message = " ".join(exc.format_message().split())
            command = getattr(getattr(exc, "ctx", None), "command_path", None)
            hint = f" (see '{command} --help')" if command and isinstance(exc, click.UsageError) else ""
            click.echo(f"error: {message}{hint}", err=True)
            sys.exit(2)
        finally:
            for sig, handler in previous.items():
                if handler is not None:
                    signal.signal(sig, handler)
        sys.exit(code if isinstance(code, int) else 0)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mill-ident")
def main() -> None:
    """System identification of direct-drive feed axes: ripple, motor constant, LuGre friction."""
