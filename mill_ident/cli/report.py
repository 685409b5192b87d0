"""`mill-ident report` (placeholder until its issue lands)."""

import click


@click.command("report")
def command() -> None:
    """Not available yet."""
    raise click.ClickException("'report' is not available yet")
