"""`mill-ident inspect` (placeholder until its issue lands)."""

import click


@click.command("inspect")
def command() -> None:
    """Not available yet."""
    raise click.ClickException("'inspect' is not available yet")
