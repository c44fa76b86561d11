"""``python -m tadreamer`` runs the command-line interface."""

from tadreamer.cli import main

main()
