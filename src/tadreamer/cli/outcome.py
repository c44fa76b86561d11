"""How a run's outcome reads on a terminal: the ground-truth verdict line of a simulated run, and a
failed run in at most two lines (the full reason is in run.json and the report)."""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import typer

from tadreamer.cli.common import EXIT_ERROR, console, err_console

if TYPE_CHECKING:
    from tadreamer.pipeline import PipelineError

__all__ = ["print_verdict", "short_reason", "stop_on_failure"]


def short_reason(reason: str, width: int) -> str:
    """``reason`` cut to one line of ``width`` characters: its head before the first parenthesis or
    semicolon when it is longer, then an ellipsis if still too long."""
    text = " ".join(reason.split())
    if len(text) <= width:
        return text
    for mark in (" (", "; ", ": "):
        head = text.split(mark, 1)[0]
        if 20 <= len(head) <= width:
            return head + " …"
    return text[: max(1, width - 2)].rstrip() + " …"


def stop_on_failure(exc: PipelineError) -> typer.Exit:
    """Print a failed run in two lines (the cause, where the details are) and return the Exit."""
    width = max(60, min(shutil.get_terminal_size((100, 24)).columns, 160))
    first = f"error: run failed: {short_reason(exc.reason, width - len('error: run failed: '))}"
    where = []
    if exc.root is not None:
        where.append(f"{exc.root}/run.json")
    if exc.report is not None:
        where.append(str(exc.report))
    err_console.print(first, markup=False, highlight=False, style="bold red")
    if where:
        err_console.print(f"details: {', '.join(where)}", markup=False, highlight=False)
    return typer.Exit(EXIT_ERROR)


def print_verdict(verdict: Mapping[str, Any] | None) -> None:
    """The ground-truth verdict of a simulated run (stdout); nothing on real data."""
    if not verdict:
        return
    from tadreamer.experiments.verdict import describe, verdict_status

    if "error" in verdict:
        console.print(f"ground truth: could not judge: {verdict['error']}", markup=False, highlight=False)
        return
    status = verdict_status(verdict)
    style = "bold green" if status == "reached" else "bold red"
    console.print(f"ground truth (simulated): {status.upper()}", style=style, markup=False, highlight=False)
    console.print(f"  {describe(verdict)}", markup=False, highlight=False)
