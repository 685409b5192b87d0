"""`mill-ident batch` (placeholder until its issue lands)."""

import click


@click.command("batch")
def command() -> None:
    """Not available yet."""
    raise click.ClickException("'batch' is not available yet")
