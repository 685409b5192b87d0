"""The `mill-ident` command: a click group; each subcommand lives in its own module here."""

from __future__ import annotations

import click

from .. import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mill-ident")
def main() -> None:
    """System identification of direct-drive feed axes: ripple, motor constant, LuGre friction."""


from . import inspect as _inspect, simulate as _simulate, fit as _fit  # noqa: E402
from . import validate as _validate, report as _report, batch as _batch  # noqa: E402

for _module in (_inspect, _simulate, _fit, _validate, _report, _batch):
    main.add_command(_module.command)
