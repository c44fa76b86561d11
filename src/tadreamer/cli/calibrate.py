"""`tadreamer calibrate`: fit the imagined cloud to the measured metric cloud, write calibration JSON."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer

from tadreamer.cli.common import (
    DropNonfiniteOption,
    ForceOption,
    QuietOption,
    console,
    degrees_option,
    handle_errors,
    preflight,
    read_cloud_option,
    spinner,
)
from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.frames import Frame
from tadreamer.io import read_waypoints
from tadreamer.io.calibration import write_calibration
from tadreamer.types import PointCloud

METHOD_HELP = (
    "ours: the two stages (stage 1: κ from the fields of view, a global scale search and scale-only "
    "ICP; stage 2: per-axis scales, R and t) | raw: the reconstruction's own scale (identity) | "
    "global-median: one scale, the median range ratio (NavDreamer) | isotropic: one scale with R, t | "
    "stage1-only | stage2-only (ablations)."
)
_SUMMARY = "Two-stage anisotropic scale calibration: writes q = R·diag(scale)·p + t as JSON."
# One line per paragraph: rich re-wraps paragraphs to the terminal but keeps hard line breaks.
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "Both clouds are in 'start' (FLU at the first camera): --imagined is reconstruct/imagined.ply, "
        "--measured the observation's measured_start.ply. --hfov is the first imagined frame's "
        "horizontal field of view in degrees, as `tadreamer reconstruct` writes it to hfov.json "
        '("hfov_deg"); --camera-hfov is the real camera\'s (from its intrinsics), which fixes κ best.',
        "κ = s_y / s_x, the ratio of the lateral to the forward scale: a video model that widens or "
        "narrows the view stretches the scene sideways by about tan(hfov_camera/2) / tan(hfov_image/2). "
        "Stage 1 fixes κ (from --camera-hfov, else from the measured cloud's angular coverage), stage 2 "
        "refines all three scales.",
        "The JSON also records the options and the seed used (--options, --seed), the warnings (each "
        "with a code) and the calibrated --waypoints, each with its stated bound uncertainty_m (a 95 % "
        "radius in metres, [uncertainty] in --options). With --strict a warning whose code voids the "
        "result (low overlap, too few points, a scale at its bound, …) is an error and nothing is "
        "written.",
    ]
)


def _show_options(value: bool) -> None:
    if value:
        from tadreamer.calibration import options_toml

        typer.echo(options_toml(), nl=False)
        raise typer.Exit()


def register(app: typer.Typer) -> None:
    """Add ``calibrate`` to ``app``."""
    app.command("calibrate", help=_HELP, short_help=_SUMMARY)(calibrate_command)


@handle_errors
def calibrate_command(
    imagined: Annotated[
        Path, typer.Option("--imagined", help="Imagined (reconstructed) cloud, 'start' frame.")
    ],
    measured: Annotated[
        Path, typer.Option("--measured", help="Measured metric cloud (ToF/LiDAR), 'start' frame.")
    ],
    hfov: Annotated[
        float,
        typer.Option(
            "--hfov", help="Horizontal FoV of the first imagined frame, degrees (reconstruct/hfov.json)."
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Calibration JSON to write.")],
    camera_hfov: Annotated[
        float | None,
        typer.Option(
            "--camera-hfov", help="Real camera's horizontal FoV, degrees (preferred for κ = s_y / s_x)."
        ),
    ] = None,
    waypoints: Annotated[
        Path | None,
        typer.Option(
            "--waypoints", help="Imagined waypoints JSON ('start' frame) to calibrate into the output."
        ),
    ] = None,
    method: Annotated[str, typer.Option("--method", help=METHOD_HELP)] = "ours",
    options_file: Annotated[
        Path | None,
        typer.Option(
            "--options",
            help="Calibration settings: a TOML file with one table per group (search, stage2, icp.criteria, "
            "…); settings left out keep their defaults (see --show-options).",
        ),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option("--seed", min=0, help="Seed of every random subsample (default: the options' seed, 0)."),
    ] = None,
    show_options: Annotated[
        bool,
        typer.Option(
            "--show-options",
            is_eager=True,
            callback=_show_options,
            help="Print every setting with its default and help as an --options TOML file, then exit.",
        ),
    ] = False,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Exit 1 and write nothing when a warning's code says the result must not be used.",
        ),
    ] = False,
    drop_nonfinite: DropNonfiniteOption = False,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    from tadreamer.calibration import CalibrationOptions, calibrate, get_method
    from tadreamer.calibration.options import load_options

    try:
        get_method(method)
    except ValidationError as exc:
        raise ConfigError(f"--method: {exc}") from None
    hfov_rad = degrees_option("--hfov", hfov)
    camera_rad = None if camera_hfov is None else degrees_option("--camera-hfov", camera_hfov)
    inputs = {"--imagined": imagined, "--measured": measured, "--waypoints": waypoints}
    inputs["--options"] = options_file
    preflight(files={"--out": out}, inputs=inputs, force=force)
    options = CalibrationOptions() if options_file is None else load_options(options_file)
    if seed is not None:
        options = dataclasses.replace(options, seed=seed)

    imagined_cloud = _read_start_cloud(imagined, "--imagined", drop_nonfinite)
    measured_cloud = _read_start_cloud(measured, "--measured", drop_nonfinite)
    imagined_waypoints = None
    if waypoints is not None:
        imagined_waypoints = read_waypoints(waypoints)
        if imagined_waypoints.frame is not Frame.START:
            raise InputFileError(
                waypoints,
                f"waypoints are in the '{imagined_waypoints.frame}' frame; calibration needs 'start'",
            )

    with spinner(f"calibrating ({method}) …", quiet=quiet):
        result = calibrate(
            imagined_cloud, measured_cloud, hfov_rad, method=method, camera_hfov=camera_rad, options=options
        )
    if strict and result.must_not_use:
        voiding = "; ".join(str(w) for w in result.warnings if w.must_not_use)
        raise ConfigError(f"--strict: the calibration must not be used, nothing written: {voiding}")
    calibrated = None if imagined_waypoints is None else result.apply_waypoints(imagined_waypoints)
    write_calibration(out, result, calibrated)

    scale = ", ".join(f"{v:.4f}" for v in result.scale)
    console.print(
        f"{result.method}: scale [{scale}], rmse {result.rmse:.4f} m, overlap {result.overlap:.2f}, "
        f"{result.iterations} iterations, {result.timing['total_s']:.2f} s → {out}",
        highlight=False,
        markup=False,
    )
    for warning in result.warnings:
        console.print(f"warning: {warning}", style="yellow", highlight=False, markup=False)


def _read_start_cloud(path: Path, flag: str, drop_nonfinite: bool) -> PointCloud:
    cloud = read_cloud_option(path, flag, drop_nonfinite=drop_nonfinite)
    if cloud.frame is not Frame.START:
        raise InputFileError(path, f"the cloud is in the '{cloud.frame}' frame; calibration needs 'start'")
    return cloud
