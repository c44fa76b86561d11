"""`tadreamer sim`: list the built-in scenarios, render one's observation, imagine a candidate."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from tadreamer.cli.common import QuietOption, Steps, console, handle_errors, preflight

if TYPE_CHECKING:
    from tadreamer.sim.imagination import Imagination

#: Longest observation clip ``sim render`` makes (60 s at 4 frames/s; each frame takes ~0.3 s).
MAX_FRAMES = 240

sim_app = typer.Typer(
    help=(
        "Simulation suite: ground-truth worlds mirroring the paper's seven scenarios. Everything "
        'it writes is labelled simulated ("source": "sim").'
    ),
    no_args_is_help=True,
)


@sim_app.command("list")
@handle_errors
def list_command() -> None:
    """List the built-in scenarios with their instruction and expected modes."""
    from tadreamer.cli.sim_catalog import CATALOG  # builds no scenario: listing stays instant

    table = Table(title="tadreamer sim scenarios (simulated)")
    for col in ("name", "setting", "modes", "instruction"):
        table.add_column(col, overflow="fold")
    for s in CATALOG:
        table.add_row(s.name, "indoor" if s.indoor else "outdoor", " → ".join(s.modes), s.instruction)
    console.print(table)


@sim_app.command("render")
@handle_errors
def render_command(
    scenario: Annotated[
        str, typer.Argument(metavar="SCENARIO", help="Scenario name (see `tadreamer sim list`).")
    ],
    out: Annotated[
        Path, typer.Option("--out", metavar="DIR", help="Output folder (observation files + ground truth).")
    ],
    seed: Annotated[
        int, typer.Option("--seed", metavar="S", min=0, help="Seed of the sensor noise (and of --imagine).")
    ] = 0,
    frames: Annotated[
        int,
        typer.Option(
            "--frame-count",
            metavar="N",
            min=1,
            max=MAX_FRAMES,
            help="Observation clip length in frames (0.25 s apart).",
        ),
    ] = 5,
    imagine: Annotated[
        bool,
        typer.Option(
            "--imagine/--no-imagine", help="Also write a simulated candidate video and its reconstruction."
        ),
    ] = False,
    failure: Annotated[
        list[str] | None,
        typer.Option(
            "--failure",
            metavar="KIND",
            help="Inject a candidate failure (with --imagine): moving-object, new-actor, zoom-only, "
            "scene-cut. Repeatable.",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace a non-empty output folder.")] = False,
    quiet: QuietOption = False,
) -> None:
    """Render SCENARIO's observation and ground truth into a folder.

    Writes an observation folder as `tadreamer extract` does (frames/, frames.json, camera.json, \
measured.ply in the ToF's frame, measured_start.ply, observation.json), and tof_depth.npy/.png, \
tof_camera.json, odometry.json, instruction.txt, scenario.json (ground truth), route_world.json \
and route_start.json; with --imagine also a simulated candidate video (imagine/candidate.mp4 \
with its sim sidecar) and its reconstruction (reconstruct/, through the reconstruct stage).
    """
    from tadreamer.sim.observation import ObservationConfig, write_observation
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.sidecar import CandidateSpec, simulate_from_spec

    sc = get_scenario(scenario)
    if failure and not imagine:
        from tadreamer.errors import ConfigError

        raise ConfigError("--failure needs --imagine")
    preflight(folders={"--out": out}, force=force)
    candidate = spec = None
    steps = 2 if imagine else 1
    with Steps(f"{scenario} (simulated)", total=steps, quiet=quiet) as progress:
        if imagine:
            spec = CandidateSpec(scenario, seed=seed, failures=tuple(failure or ()))
            progress.advance(0, description=f"step 1/{steps}: imagining a candidate video for {scenario}")
            started = time.perf_counter()
            candidate = simulate_from_spec(spec, render_video=True)
            progress.advance(1)
            progress.line(f"step 1/{steps}: candidate imagined in {time.perf_counter() - started:.1f} s")
        progress.advance(0, description=f"step {steps}/{steps}: rendering {frames} frames, the ToF, odometry")
        started = time.perf_counter()
        summary = write_observation(
            sc, out, seed=seed, config=ObservationConfig(frames=frames), force=force, imagination=candidate,
            candidate_spec=spec, extra_writer=None if candidate is None else _reconstruct_writer(candidate),
        )  # fmt: skip
        progress.advance(1)
        progress.line(f"step {steps}/{steps}: observation written in {time.perf_counter() - started:.1f} s")
    console.print(
        f"[bold]{scenario}[/bold] (simulated) → {summary.out}: {summary.files} files, "
        f"{summary.measured_points} measured points, {summary.tof_valid_pixels} valid ToF pixels"
    )
    if candidate is not None:
        status = (
            "valid" if candidate.valid else "invalid: " + ", ".join(f.violation for f in candidate.failures)
        )
        console.print(
            f"candidate: {status}; first-frame hfov {candidate.to_dict()['first_frame_hfov_deg']:.1f}°"
        )


def _reconstruct_writer(candidate: Imagination) -> Callable[[Path], None]:
    """Write the candidate's ``reconstruct/`` files through the reconstruct stage (every pixel of
    every second row and column, no confidence floor or voxel grid, as this command always wrote)."""

    def write(folder: Path) -> None:
        from tadreamer.reconstruct import FusionOptions, assemble, write_reconstruct_outputs

        result = assemble(candidate.reconstruction, candidate.timeline, FusionOptions.raw(stride=2))
        write_reconstruct_outputs(folder / "reconstruct", result)

    return write


def register(app: typer.Typer) -> None:
    """Add the ``sim`` command group to ``app``."""
    app.add_typer(sim_app, name="sim")
