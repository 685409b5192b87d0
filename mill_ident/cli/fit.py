"""`mill-ident fit` (placeholder until its issue lands)."""

import click


@click.command("fit")
def command() -> None:
    """Not available yet."""
    raise click.ClickException("'fit' is not available yet")
