"""`mill-ident validate` (placeholder until its issue lands)."""

import click


@click.command("validate")
def command() -> None:
    """Not available yet."""
    raise click.ClickException("'validate' is not available yet")
