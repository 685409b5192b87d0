"""`mill-ident simulate` (placeholder until its issue lands)."""

import click


@click.command("simulate")
def command() -> None:
    """Not available yet."""
    raise click.ClickException("'simulate' is not available yet")
