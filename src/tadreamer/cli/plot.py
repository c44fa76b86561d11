"""`tadreamer plot`: figures of a planned trajectory or of a calibration, from their files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tadreamer.cli.common import (
    DropNonfiniteOption,
    ForceOption,
    console,
    handle_errors,
    preflight,
    read_cloud_option,
)

plot_app = typer.Typer(
    help="Figures from the files other commands write (PNG, PDF or SVG by the suffix of --out).",
    no_args_is_help=True,
)

_OUT_HELP = "Figure to write (.png, .pdf or .svg)."


def _check_out(out: Path, inputs: dict[str, Path | None], force: bool) -> None:
    """The figure's path: a known suffix, and the output policy (before anything is read)."""
    from tadreamer.errors import ConfigError
    from tadreamer.report.plots import FIGURE_SUFFIXES

    preflight(files={"--out": out}, inputs=inputs, force=force)
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise ConfigError(
            f"--out {out}: unsupported figure format {out.suffix!r} (use {', '.join(FIGURE_SUFFIXES)})"
        )


@plot_app.callback()
def _plot() -> None:
    """Figures from the files other commands write (PNG, PDF or SVG by the suffix of --out)."""


def register(app: typer.Typer) -> None:
    """Add ``plot`` to ``app``."""
    app.add_typer(plot_app, name="plot")


@plot_app.command("trajectory")
@handle_errors
def trajectory_command(
    trajectory_path: Annotated[
        Path, typer.Argument(metavar="TRAJECTORY", help="Trajectory JSON written by `tadreamer plan`.")
    ],
    out: Annotated[Path, typer.Option("--out", help=_OUT_HELP)],
    map_path: Annotated[
        Path | None, typer.Option("--map", help="The map cloud the plan used ('world' frame), drawn below.")
    ] = None,
    waypoints_path: Annotated[
        Path | None, typer.Option("--waypoints", help="The planned waypoints JSON ('world' frame), marked.")
    ] = None,
    drop_nonfinite: DropNonfiniteOption = False,
    force: ForceOption = False,
) -> None:
    """Top view on the map, height profile along the path and speed over time, coloured by mode;
    a pink band where the path lies in unobserved space (the samples' `unobserved` flag)."""
    import numpy as np

    from tadreamer.errors import InputFileError
    from tadreamer.frames import Frame
    from tadreamer.io import read_waypoints
    from tadreamer.io.trajectory import read_trajectory
    from tadreamer.report.plots import save_figure, trajectory_figure

    inputs = {"TRAJECTORY": trajectory_path, "--map": map_path, "--waypoints": waypoints_path}
    _check_out(out, inputs, force)
    document = read_trajectory(trajectory_path)
    points = None
    if map_path is not None:
        points = read_cloud_option(map_path, "--map", drop_nonfinite=drop_nonfinite, frame=Frame.WORLD).points
    waypoints = None
    if waypoints_path is not None:
        waypoints = read_waypoints(waypoints_path)
        if waypoints.frame is not document.trajectory.frame:
            raise InputFileError(
                waypoints_path,
                f"waypoints are in the '{waypoints.frame.value}' frame, the trajectory in "
                f"'{document.trajectory.frame.value}'",
            )
    flags = document.sample_fields.get("unobserved")  # absent in files older than issue 22
    unobserved = None if flags is None else np.array([bool(f) for f in flags], dtype=bool)
    fig = trajectory_figure(document.trajectory, points, waypoints, document.robot, unobserved=unobserved)
    save_figure(fig, out)
    console.print(f"wrote {out}", highlight=False, markup=False)


@plot_app.command("calibration")
@handle_errors
def calibration_command(
    calibration_path: Annotated[
        Path, typer.Argument(metavar="CALIBRATION", help="Calibration JSON written by `tadreamer calibrate`.")
    ],
    imagined: Annotated[Path, typer.Option("--imagined", help="The imagined cloud that was calibrated.")],
    measured: Annotated[
        Path, typer.Option("--measured", help="The measured cloud it was calibrated against.")
    ],
    out: Annotated[Path, typer.Option("--out", help=_OUT_HELP)],
    drop_nonfinite: DropNonfiniteOption = False,
    force: ForceOption = False,
) -> None:
    """Imagined vs measured cloud before and after the calibration, top and side views."""
    from tadreamer.io.calibration import read_calibration
    from tadreamer.report.plots import calibration_figure, save_figure

    _check_out(out, {"CALIBRATION": calibration_path, "--imagined": imagined, "--measured": measured}, force)
    calibration = read_calibration(calibration_path).calibration
    imagined_points = read_cloud_option(imagined, "--imagined", drop_nonfinite=drop_nonfinite).points
    measured_points = read_cloud_option(measured, "--measured", drop_nonfinite=drop_nonfinite).points
    scale = ", ".join(f"{v:.3f}" for v in calibration.scale)
    summary = (
        f"{calibration.method}: scale [{scale}], rmse {calibration.rmse:.3f} m, "
        f"overlap {calibration.overlap:.2f}, {len(calibration.warnings)} warning(s)"
    )
    fig = calibration_figure(
        imagined_points, measured_points, calibration.apply_points(imagined_points), summary
    )
    save_figure(fig, out)
    console.print(f"wrote {out}", highlight=False, markup=False)
