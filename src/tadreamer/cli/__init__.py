"""Command-line interface: a thin typer layer over the library (parse, call, print)."""

from tadreamer.cli.app import app, main

__all__ = ["app", "main"]
