"""`tadreamer plan`: a mode-aware trajectory through world-frame waypoints on a measured map."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import typer

from tadreamer.cli.common import console, handle_errors


def register(app: typer.Typer) -> None:
    """Add ``plan`` to ``app``."""
    app.command("plan")(plan_command)


@handle_errors
def plan_command(
    map_path: Annotated[
        Path, typer.Option("--map", help="Measured cloud (PLY/PCD/NPY/NPZ) in the 'world' frame, z up.")
    ],
    waypoints_path: Annotated[
        Path, typer.Option("--waypoints", help="Waypoints JSON in the 'world' frame, with modes.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Trajectory JSON to write: robot, samples, metrics.")],
    robot_path: Annotated[
        Path | None, typer.Option("--robot", help="Robot TOML (defaults are used for missing keys).")
    ] = None,
    csv: Annotated[Path | None, typer.Option("--csv", help="Also write the samples as CSV.")] = None,
    bag: Annotated[
        Path | None,
        typer.Option(
            "--bag", help="Also write a nav_msgs/Path bag (*.bag: ROS 1, else a rosbag2 directory)."
        ),
    ] = None,
) -> None:
    """Plan a collision-free, mode-tagged trajectory (ground/air) and write it.

    Exits non-zero with a message naming the blocked segment when no feasible trajectory exists;
    then nothing is written.
    """
    import json

    from tadreamer.errors import InputFileError
    from tadreamer.frames import Frame
    from tadreamer.io import ensure_not_input, read_cloud, read_waypoints
    from tadreamer.io.atomic import atomic_path
    from tadreamer.planning import load_robot_config, plan
    from tadreamer.planning.export import trajectory_csv, write_path_bag

    ensure_not_input([out, csv, bag], [map_path, waypoints_path, robot_path])
    if bag is not None and bag.suffix != ".bag" and bag.exists():
        raise InputFileError(bag, "rosbag2 output directory already exists; choose a new path")
    robot = load_robot_config(robot_path)
    waypoints = read_waypoints(waypoints_path)
    if waypoints.frame is not Frame.WORLD:
        raise InputFileError(
            waypoints_path, f"waypoints are in the '{waypoints.frame.value}' frame; the planner needs 'world'"
        )
    # The command's contract: the map cloud is in 'world' (z up), whatever frame tag the file has.
    cloud = read_cloud(map_path, frame=Frame.WORLD, nonfinite="drop")
    result = plan(cloud, waypoints, robot)

    document = json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n"
    with contextlib.ExitStack() as stack:
        tmp_json = stack.enter_context(atomic_path(out))
        tmp_json.write_text(document, encoding="utf-8")
        if csv is not None:
            tmp_csv = stack.enter_context(atomic_path(csv))
            tmp_csv.write_text(trajectory_csv(result.trajectory), encoding="utf-8")
        if bag is not None:
            write_path_bag(bag, result.trajectory)
    m = result.metrics
    times = m["planning_time_s"]
    console.print(
        f"planned {m['duration_s']:.1f} s, {m['length_m']:.1f} m, {m['takeoffs']} take-off(s), "
        f"min clearance {m['min_clearance_m']:.3f} m, energy {m['energy_j'] / 1000:.2f} kJ, "
        f"planning {times['plan_s'] * 1000:.0f} ms (+ map {times.get('map_s', 0) * 1000:.0f} ms)"
    )
    console.print(f"wrote {out}" + (f", {csv}" if csv else "") + (f", {bag}" if bag else ""))
