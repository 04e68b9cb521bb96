"""`python -m gripkit`: the same entry point as the `gripkit` command."""

from .cli import main

main()
