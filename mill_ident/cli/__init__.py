"""The `mill-ident` command: a click group; each subcommand lives in its own module here.

Subcommands are imported when invoked, so `mill-ident inspect` does not pay for numba,
matplotlib or dask, and one subcommand's import problem cannot break another.
"""

from __future__ import annotations

import importlib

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


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mill-ident")
def main() -> None:
    """System identification of direct-drive feed axes: ripple, motor constant, LuGre friction."""
