"""Shared CLI plumbing: one-line errors and exit codes, the output policy, progress, shared options.

Every command follows the same rules (docs/cli.md):

- Bad input is one ``error:`` line on stderr naming the file or option, exit 1, no traceback
  (:func:`handle_errors`; filesystem errors included).
- Outputs are checked before the work (:func:`preflight`): an output is never one of the inputs,
  a folder above it must not be a file and must be writable, and an existing output file or
  non-empty output folder is replaced only with ``--force``. All outputs of a command are
  written or none (staged beside their targets, renamed at the end).
- Progress goes to stderr, only when stderr is a terminal, and never with ``--quiet``.
- Ctrl-C exits 130, SIGTERM 143; temp files and staged folders are removed on the way out.
"""

from __future__ import annotations

import contextlib
import functools
import math
import signal
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ParamSpec, TypeVar

import typer
from rich.console import Console

from tadreamer.errors import ConfigError, TadreamerError

if TYPE_CHECKING:
    from tadreamer.frames import Frame
    from tadreamer.types import PointCloud

P = ParamSpec("P")
R = TypeVar("R")

# soft_wrap: a line piped to a file or another program is not broken at 80 columns.
console = Console(soft_wrap=True)
err_console = Console(stderr=True, highlight=False, soft_wrap=True)

#: Exit codes: 1 for errors a user can fix (bad input, infeasible request), 130 for Ctrl-C,
#: 143 for SIGTERM (128 + the signal number, as shells report them).
EXIT_ERROR = 1
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that ``finally`` blocks clean up as for Ctrl-C."""


def fail(message: str) -> typer.Exit:
    """Print ``error: message`` on stderr and return the Exit to raise."""
    err_console.print(f"[bold red]error:[/bold red] {message}", markup=True, highlight=False)
    return typer.Exit(EXIT_ERROR)


def warn(message: str) -> None:
    """Print ``warning: message`` on stderr (always: a warning is not progress)."""
    err_console.print(f"[yellow]warning:[/yellow] {_escape(message)}", markup=True, highlight=False)


def handle_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Turn domain and filesystem errors into one stderr line and a non-zero exit, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return func(*args, **kwargs)
        except TadreamerError as exc:
            raise fail(_escape(str(exc))) from None
        except OSError as exc:
            raise fail(_escape(os_error_line(exc))) from None
        except Terminated:
            err_console.print("terminated")
            raise typer.Exit(EXIT_TERMINATED) from None
        except KeyboardInterrupt:
            err_console.print("interrupted")
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper


def os_error_line(exc: OSError) -> str:
    """``path: reason`` for a filesystem error (both paths of a failed rename)."""
    reason = exc.strerror or exc.__class__.__name__
    if exc.filename is None:
        return str(exc) or reason
    if exc.filename2 is not None:
        return f"{exc.filename2}: {reason} (writing it from {exc.filename})"
    return f"{exc.filename}: {reason}"


def install_signal_handlers() -> None:
    """Make SIGTERM raise :class:`Terminated` (a KeyboardInterrupt) in the main thread, so that the
    staging helpers of :mod:`tadreamer.io.atomic` remove their temp files and folders."""

    def _raise(signum: int, frame: Any) -> None:
        raise Terminated()

    with contextlib.suppress(ValueError):  # not the main thread (embedded use): leave it alone
        signal.signal(signal.SIGTERM, _raise)


def _escape(text: str) -> str:
    return text.replace("[", r"\[")


# --------------------------------------------------------------------------- outputs


def preflight(
    *,
    files: Mapping[str, Path | None] | None = None,
    folders: Mapping[str, Path | None] | None = None,
    inputs: Mapping[str, Path | None] | None = None,
    force: bool = False,
) -> None:
    """Check every output of a command before it does any work (the overwrite policy).

    ``files`` and ``folders`` map each output's option (``--out``) to its path, ``inputs`` each
    input's option to its path; None paths are skipped. Raises the first problem as one line
    naming the option and the path: an output that is an input (or would replace a file inside an
    input folder), a folder where a file goes, a file above the path, a folder without write
    permission, two outputs on one path, or an existing file / non-empty folder without ``force``.
    """
    from tadreamer.io.atomic import OutputPathError, check_output_dir, check_output_file

    given = [(flag, path) for flag, path in (inputs or {}).items() if path is not None]
    seen: dict[Path, str] = {}
    outputs = [(f, p, "file") for f, p in (files or {}).items()]
    outputs += [(f, p, "folder") for f, p in (folders or {}).items()]
    for flag, path, kind in outputs:
        if path is None:
            continue
        key = Path(path).resolve()
        if key in seen:
            raise OutputPathError(path, f"is also given as {seen[key]}; each output needs its own path", flag)
        seen[key] = flag
        check = check_output_file if kind == "file" else check_output_dir
        check(path, force=force, inputs=given, flag=flag)


ForceOption = Annotated[bool, typer.Option("--force", help="Replace existing outputs (never an input).")]
QuietOption = Annotated[
    bool, typer.Option("--quiet", "-q", help="No progress on stderr (shown only on a terminal anyway).")
]


# --------------------------------------------------------------------------- progress


def progress_enabled(quiet: bool) -> bool:
    """Progress is drawn only on a terminal, and never with ``--quiet``."""
    return not quiet and err_console.is_terminal


@contextlib.contextmanager
def spinner(message: str, *, quiet: bool = False) -> Iterator[None]:
    """A spinner with elapsed time on stderr while a step of unknown length runs."""
    if not progress_enabled(quiet):
        yield
        return
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    columns = (SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn())
    with Progress(*columns, console=err_console, transient=True) as progress:
        progress.add_task(_escape(message), total=None)
        yield


class Steps:
    """A progress bar on stderr for work of known (or estimated) size, with lines printed above it.

    Quiet (every method a no-op) when stderr is not a terminal or with ``--quiet``. Use as a
    context manager; :meth:`advance` moves the bar, :meth:`line` prints a persistent line.
    """

    def __init__(self, description: str, total: float | None = None, *, quiet: bool = False) -> None:
        self.enabled = progress_enabled(quiet)
        self._description = description
        self._total = total
        self._progress: Any = None
        self._task: Any = None

    def __enter__(self) -> Steps:
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self._progress = Progress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(bar_width=20),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=err_console,
                transient=True,
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(_escape(self._description), total=self._total)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def advance(
        self, amount: float = 1.0, description: str | None = None, total: float | None = None
    ) -> None:
        """Move the bar by ``amount``; a new ``description`` or ``total`` when given."""
        if self._progress is not None:
            text = None if description is None else _escape(description)
            self._progress.update(self._task, advance=amount, description=text, total=total)

    def line(self, text: str) -> None:
        if self._progress is not None:
            self._progress.console.print(text, markup=False, highlight=False)


# --------------------------------------------------------------------------- shared options


DropNonfiniteOption = Annotated[
    bool,
    typer.Option(
        "--drop-nonfinite",
        help="Drop cloud points with NaN/inf coordinates (the count is reported) instead of refusing "
        "the file.",
    ),
]


def read_cloud_option(
    path: Path, flag: str, *, drop_nonfinite: bool, frame: Frame | str | None = None
) -> PointCloud:
    """The cloud given as ``flag``, with the one NaN policy: points with NaN/inf coordinates are an
    error naming the file and the count, or dropped with ``--drop-nonfinite`` (count on stderr)."""
    from tadreamer.errors import InputFileError
    from tadreamer.io.clouds import NonFiniteCloudError, read_cloud

    def dropped(count: int, total: int) -> None:
        warn(f"{flag} {path}: dropped {count} of {total} points with NaN/inf coordinates")

    try:
        return read_cloud(path, frame=frame, nonfinite="drop" if drop_nonfinite else "error", on_drop=dropped)
    except NonFiniteCloudError as exc:
        raise InputFileError(
            path,
            f"{exc.count} of {exc.total} points have NaN/inf coordinates; pass --drop-nonfinite to drop them",
        ) from None


#: An angle below this many degrees was most likely given in radians (no camera is that narrow).
RADIANS_SUSPECT_DEG = math.pi


def degrees_option(flag: str, value: float) -> float:
    """A field of view given in degrees, as radians: (0, 180) or an error naming ``flag``, and a
    warning when it looks like radians (``--hfov 1.21``)."""
    if not (math.isfinite(value) and 0.0 < value < 180.0):
        raise ConfigError(f"{flag} must be in (0, 180) degrees, but got {value:g}")
    if value <= RADIANS_SUSPECT_DEG:
        warn(
            f"{flag} {value:g} is read as degrees, but looks like radians; if it is, pass "
            f"{flag} {math.degrees(value):.2f}"
        )
    return math.radians(value)
