"""The ``tadreamer`` application: each command module registers its commands here."""

from __future__ import annotations

import typer
import typer.core

from tadreamer import __version__
from tadreamer.cli import bench, calibrate, extract, plan, plot, sim

_display_type_rich = typer.core.TyperOption.display_type_rich


def _flag_aware_display_type(self: typer.core.TyperOption, ctx: typer.Context) -> str | None:
    """Typer labels on/off flags ``<bool>`` as if they took a value; show nothing for them."""
    return None if self.is_flag else _display_type_rich(self, ctx)


typer.core.TyperOption.display_type_rich = _flag_aware_display_type  # type: ignore[method-assign]

app = typer.Typer(
    name="tadreamer",
    help=(
        "Language-guided navigation for terrestrial-aerial bimodal robots via video imagination.\n\n"
        "Stages: imagine → reconstruct → calibrate → plan. Each stage reads and writes files, "
        "so any stage can run alone. Frames: 'start' (FLU at the first camera), 'world' (z up)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"tadreamer {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Root options."""


for module in (extract, calibrate, plan, plot, sim, bench):
    module.register(app)


def main() -> None:
    app()
