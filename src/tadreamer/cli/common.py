"""Shared CLI plumbing: one-line errors, exit codes, rich consoles."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import typer
from rich.console import Console

from tadreamer.errors import TadreamerError

P = ParamSpec("P")
R = TypeVar("R")

console = Console()
err_console = Console(stderr=True, highlight=False, soft_wrap=True)

#: Exit codes: 1 for errors a user can fix (bad input, infeasible request), 130 for Ctrl-C.
EXIT_ERROR = 1
EXIT_INTERRUPTED = 130


def fail(message: str) -> typer.Exit:
    """Print ``error: message`` on stderr and return the Exit to raise."""
    err_console.print(f"[bold red]error:[/bold red] {message}", markup=True, highlight=False)
    return typer.Exit(EXIT_ERROR)


def handle_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Turn domain errors into one stderr line and a non-zero exit, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return func(*args, **kwargs)
        except TadreamerError as exc:
            raise fail(_escape(str(exc))) from None
        except KeyboardInterrupt:
            err_console.print("interrupted")
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper


def _escape(text: str) -> str:
    return text.replace("[", r"\[")
