"""`python -m mill_ident.cli`: the same as the `mill-ident` command."""

from . import main

main()
