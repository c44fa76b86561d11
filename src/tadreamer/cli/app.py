"""The ``tadreamer`` application: a table of commands, each loaded from its module when used.

Command modules import numpy, scipy and the stages; loading them all costs most of a second.
``tadreamer --help`` needs only each command's name and one-line summary, so those live in
:data:`COMMANDS` and a module is imported only when its command runs or shows its own help.
``tests/cli/test_cli_app.py`` checks every summary against the command its module registers.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import typer
import typer.core
import typer.main

import tadreamer

_display_type_rich = typer.core.TyperOption.display_type_rich

#: One placeholder style in every --help: upper-case words (``FILE``, ``DIR``, ``N``, given as
#: metavars), and for an option without one the click-style name of its type instead of typer's
#: ``<path>``/``<str>``; choices stay as their values (``strict|repair``).
_PLACEHOLDERS = {"path": "PATH", "str": "TEXT", "float": "FLOAT", "int": "INTEGER"}


def _placeholder(shown: str | None) -> str | None:
    if shown is None or not (shown.startswith("<") and shown.endswith(">")):
        return shown
    inner = shown[1:-1]
    return inner if "|" in inner else _PLACEHOLDERS.get(inner, inner.upper())


def _flag_aware_display_type(self: typer.core.TyperOption, ctx: typer.Context) -> str | None:
    """Typer labels on/off flags ``<bool>`` as if they took a value; show nothing for them. A
    value's placeholder is upper case (:data:`_PLACEHOLDERS`)."""
    return None if self.is_flag else _placeholder(_display_type_rich(self, ctx))


def _argument_display_type(self: typer.core.TyperArgument, ctx: typer.Context) -> str | None:
    """An argument's upper-case name (``SPEC``, ``BAG``) is its placeholder: no ``<path>`` beside it."""
    return None


typer.core.TyperOption.display_type_rich = _flag_aware_display_type  # type: ignore[method-assign]
typer.core.TyperArgument.display_type_rich = _argument_display_type  # type: ignore[method-assign]

#: Help written to a pipe or a file (no terminal to measure) is this wide, not rich's 80 columns;
#: ``TERMINAL_WIDTH`` still wins. ``tests/cli/test_cli_help.py`` checks nothing is cut at 80.
PIPED_HELP_WIDTH = 100


def _piped_width(format_help: Callable[..., None]) -> Callable[..., None]:
    def wrapper(self: Any, ctx: typer.Context, formatter: Any) -> None:
        from typer import rich_utils

        if rich_utils.MAX_WIDTH is None and not os.environ.get("COLUMNS") and not sys.stdout.isatty():
            rich_utils.MAX_WIDTH = PIPED_HELP_WIDTH
        format_help(self, ctx, formatter)

    return wrapper


typer.core.TyperCommand.format_help = _piped_width(typer.core.TyperCommand.format_help)  # type: ignore[method-assign]
typer.core.TyperGroup.format_help = _piped_width(typer.core.TyperGroup.format_help)  # type: ignore[method-assign]


#: Flags renamed so that one name has one meaning across commands (issue 22): (command, old flag)
#: → (new flag, why). The old spellings are not accepted (each meant something else elsewhere);
#: using one says what it became.
RENAMED_FLAGS: dict[tuple[str, str], tuple[str, str]] = {
    ("plan", "--modes"): ("--mode-policy", "`reconstruct --modes` is the mode-timeline file"),
    ("plan", "--bag"): ("--path-bag", "`run --bag` and `mission --bag` read a recorded bag"),
    ("sim render", "--frames"): ("--frame-count", "`--frames` is a folder of images in `run` and `imagine`"),
    ("bench calibration", "--camera-hfov"): (
        "--use-camera-hfov",
        "`calibrate --camera-hfov` takes the FoV in degrees",
    ),
    ("bench calibration", "--no-camera-hfov"): (
        "--no-use-camera-hfov",
        "`calibrate --camera-hfov` takes the FoV in degrees",
    ),
}


def _one_line_usage_error(error: Any) -> None:
    """A usage error (unknown option, bad value, missing argument) as one ``error:`` line on stderr,
    like every other error of the project, with the help command to read; exit code 2 as click's."""
    if error.__class__.__name__ == "NoArgsIsHelpError":
        return
    from tadreamer.cli.common import err_console

    ctx = getattr(error, "ctx", None)
    hint = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
    message = " ".join(error.format_message().split())
    names, c = [], ctx
    while c is not None and c.parent is not None:  # the subcommand's names, below the program's
        names.insert(0, c.info_name)
        c = c.parent
    renamed = RENAMED_FLAGS.get((" ".join(names), str(getattr(error, "option_name", ""))))
    if renamed is not None:
        message = f"{error.option_name} was renamed {renamed[0]} ({renamed[1]})"
    err_console.print(f"[bold red]error:[/bold red] {message.replace('[', chr(92) + '[')}{hint}", markup=True)


@dataclass(frozen=True)
class CommandEntry:
    """A top-level command: the module whose ``register(app)`` adds it, and its one-line summary."""

    module: str
    summary: str


#: Top-level commands in the order ``--help`` lists them. A new command module adds one line here.
COMMANDS: dict[str, CommandEntry] = {
    "demo": CommandEntry(
        "tadreamer.cli.demo",
        "A closed-loop mission on a simulated scenario with the sim backends (offline; labelled simulated).",
    ),
    "run": CommandEntry(
        "tadreamer.cli.run",
        "Run the whole pipeline: observation → imagine → reconstruct → calibrate → plan → report.",
    ),
    "mission": CommandEntry(
        "tadreamer.cli.mission", "Closed-loop mission (simulated, or replayed over a bag): observe, replan."
    ),
    "ros": CommandEntry("tadreamer.cli.ros", "ROS 1 node: the mission loop on live Odin1 topics."),
    "batch": CommandEntry(
        "tadreamer.cli.batch",
        "Many runs from one spec (sources × instructions × seeds), in-process or on Ray, with a summary.",
    ),
    "extract": CommandEntry(
        "tadreamer.cli.extract", "Extract frames, the measured cloud, intrinsics and odometry from a ROS bag."
    ),
    "imagine": CommandEntry(
        "tadreamer.cli.imagine",
        "Imagine the navigation video: VLM navigation prompt, candidate videos judged in rounds, "
        "the selected video and its mode timeline.",
    ),
    "reconstruct": CommandEntry(
        "tadreamer.cli.reconstruct",
        "Reconstruct a video: imagined cloud in 'start', mode-labelled waypoints, frames.npz, hfov.",
    ),
    "calibrate": CommandEntry(
        "tadreamer.cli.calibrate",
        "Two-stage anisotropic scale calibration: writes q = R·diag(scale)·p + t as JSON.",
    ),
    "frames": CommandEntry("tadreamer.cli.frames", "Move waypoints and clouds between frames."),
    "plan": CommandEntry(
        "tadreamer.cli.plan", "Plan a collision-free, mode-tagged trajectory (ground/air) and write it."
    ),
    "plot": CommandEntry(
        "tadreamer.cli.plot",
        "Figures from the files other commands write (PNG, PDF or SVG by the suffix of --out).",
    ),
    "sim": CommandEntry(
        "tadreamer.cli.sim",
        "Simulation suite: ground-truth worlds mirroring the paper's seven scenarios. "
        'Everything it writes is labelled simulated ("source": "sim").',
    ),
    "bench": CommandEntry("tadreamer.cli.bench", "Benchmarks that run offline in the simulation suite."),
}

#: The pipeline's stages in order; the help names those that exist as commands.
PIPELINE_STAGES = ("imagine", "reconstruct", "calibrate", "plan")


def load_command(name: str) -> typer.core.TyperCommand | typer.core.TyperGroup:
    """Import the module of command ``name`` and build the click command its ``register`` adds."""
    entry = COMMANDS[name]
    holder = typer.Typer(add_completion=False)
    importlib.import_module(entry.module).register(holder)
    commands = typer.main.get_group(holder).commands
    if name not in commands:
        raise RuntimeError(f"{entry.module}.register() does not add the command {name!r}")
    return commands[name]  # type: ignore[return-value]


class _LazyGroup(typer.core.TyperGroup):
    """Lists commands from :data:`COMMANDS`; imports a command's module only to run it or show its help."""

    _listing = False

    def main(self, *args: Any, **kwargs: Any) -> Any:
        from typer import rich_utils

        rich_utils.rich_format_error = _one_line_usage_error  # type: ignore[assignment]
        return super().main(*args, **kwargs)

    def list_commands(self, ctx: typer.Context) -> list[str]:
        return [*COMMANDS, *(n for n in super().list_commands(ctx) if n not in COMMANDS)]

    def get_command(self, ctx: typer.Context, cmd_name: str) -> Any:
        if cmd_name in self.commands or cmd_name not in COMMANDS:
            return super().get_command(ctx, cmd_name)
        if self._listing:  # the group's own --help: the summary is enough
            return typer.core.TyperCommand(cmd_name, help=COMMANDS[cmd_name].summary)
        command = load_command(cmd_name)
        self.commands[cmd_name] = command
        return command

    def format_help(self, ctx: typer.Context, formatter: Any) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


def stage_line(commands: Iterable[str]) -> str:
    """The help's stage line, naming only the pipeline stages among ``commands`` (help never lists a
    command that does not exist)."""
    present = set(commands)
    stages = [s for s in PIPELINE_STAGES if s in present]
    return f"Stage commands: {' → '.join(stages)}." if stages else ""


app = typer.Typer(
    name="tadreamer",
    cls=_LazyGroup,
    help=(
        "Language-guided navigation for terrestrial-aerial bimodal robots via video imagination.\n\n"
        f"{stage_line(COMMANDS)} Each stage reads and writes files, so any stage can run alone. "
        "Frames: 'start' (FLU at the first camera), 'world' (z up)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"tadreamer {tadreamer.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Root options."""


def main() -> None:
    from tadreamer.cli.common import install_signal_handlers

    install_signal_handlers()  # SIGTERM cleans up like Ctrl-C (no temp files or folders left behind)
    app()
