"""`tadreamer plan`: a mode-aware trajectory through world-frame waypoints on a measured map."""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from tadreamer.cli.common import (
    DropNonfiniteOption,
    ForceOption,
    QuietOption,
    console,
    err_console,
    handle_errors,
    preflight,
    read_cloud_option,
    spinner,
)

if TYPE_CHECKING:
    from tadreamer.planning import PlanResult

#: Suffixes of cloud files that carry no frame tag.
_UNTAGGED = (".pcd", ".npy")

_SUMMARY = "Plan a collision-free, mode-tagged trajectory (ground/air) and write it."
# One line per paragraph: rich re-wraps paragraphs to the terminal but keeps hard line breaks.
# Square brackets are escaped: the help is rich markup.
_HELP = "\n\n".join(
    [
        _SUMMARY,
        "--map is the measured cloud in 'world' (z up); --waypoints a JSON in 'world' where every "
        'waypoint has a mode: {"frame": "world", "waypoints": \\[{"t": 0.0, "position": \\[x, y, z], '
        '"yaw": null, "mode": "ground"}, {"t": 4.0, "position": \\[…], "yaw": 1.57, "mode": "air"}, …]} '
        "(t in s, yaw in rad or null). `tadreamer frames apply` moves start-frame waypoints (from "
        "tadreamer calibrate) and clouds into 'world'.",
        "--robot is a TOML file of the robot (radius, ride_height, \\[ground], \\[air], \\[takeoff], "
        "\\[landing], \\[power]) and the planner (\\[planner] …); every key is optional. "
        "--print-default-robot prints every key with its default and meaning (as examples/robot.toml).",
        "--out gets the trajectory JSON (robot, samples every 0.05 s with t, position, velocity, "
        "acceleration, yaw, mode, event, and metrics); --csv the samples as CSV; --path-bag a "
        "nav_msgs/Path bag; --px4-csv PX4 TrajectorySetpoint rows in local NED; --mavlink MAVLink 2 "
        "SET_POSITION_TARGET_LOCAL_NED packets (a *.tlog gets the telemetry-log timestamps; needs the "
        "px4 extra).",
        "When no feasible trajectory exists the command exits 1 naming the blocked segment. Outputs are "
        "written all or none; an existing one is replaced only with --force, an input never.",
    ]
)


def register(app: typer.Typer) -> None:
    """Add ``plan`` to ``app``."""
    app.command("plan", help=_HELP, short_help=_SUMMARY)(plan_command)


def _print_default_robot(value: bool) -> None:
    if value:
        typer.echo(robot_toml(), nl=False)
        raise typer.Exit()


@handle_errors
def plan_command(
    map_path: Annotated[
        Path,
        typer.Option("--map", metavar="CLOUD", help="Measured cloud (PLY/PCD/NPY/NPZ) in 'world', z up."),
    ],
    waypoints_path: Annotated[
        Path,
        typer.Option("--waypoints", metavar="FILE", help="Waypoints JSON in 'world', every one with a mode."),
    ],
    out: Annotated[
        Path, typer.Option("--out", metavar="FILE", help="Trajectory JSON to write: robot, samples, metrics.")
    ],
    robot_path: Annotated[
        Path | None,
        typer.Option("--robot", metavar="FILE", help="Robot TOML (defaults for missing keys)."),
    ] = None,
    csv: Annotated[
        Path | None, typer.Option("--csv", metavar="FILE", help="Also write the samples as CSV.")
    ] = None,
    path_bag: Annotated[
        Path | None,
        typer.Option(
            "--path-bag",
            metavar="PATH",
            help="Also write the trajectory as a nav_msgs/Path bag (*.bag: ROS 1, else a rosbag2 folder).",
        ),
    ] = None,
    px4_csv: Annotated[
        Path | None,
        typer.Option(
            "--px4-csv",
            metavar="FILE",
            help="Also write PX4 TrajectorySetpoint rows (local NED: timestamp_us, position, velocity, "
            "acceleration, yaw, yawspeed, mode) as CSV.",
        ),
    ] = None,
    mavlink: Annotated[
        Path | None,
        typer.Option(
            "--mavlink",
            metavar="FILE",
            help="Also write MAVLink 2 SET_POSITION_TARGET_LOCAL_NED packets, one per sample (*.tlog: "
            "with timestamps); needs pymavlink: pip install 'tadreamer\\[px4]'.",
        ),
    ] = None,
    map_frame: Annotated[
        str | None,
        typer.Option(
            "--map-frame",
            metavar="FRAME",
            help="The clouds' frame where the files hold no tag (PCD, NPY) or a wrong one; only "
            "'world' plans.",
        ),
    ] = None,
    viewpoint: Annotated[
        list[str] | None,
        typer.Option(
            "--viewpoint",
            metavar="X,Y,Z",
            help="Sensor origin in 'world' (repeatable; with several, the cloud's 'viewpoint' "
            "attribute says which measured each point): free space along its rays is known, "
            "surfaces seen from below are overhead obstacles.",
        ),
    ] = None,
    imagined_path: Annotated[
        Path | None,
        typer.Option(
            "--imagined",
            metavar="CLOUD",
            help="Calibrated imagined cloud in 'world': its ground is used where the map has none.",
        ),
    ] = None,
    modes: Annotated[
        str,
        typer.Option(
            "--mode-policy",
            metavar="strict|repair",
            help="repair (the default, as in the pipeline): fly around blocked ground legs (and roll "
            "needless flights with --prefer-ground), every change a warning and an entry of the "
            "trajectory's repairs; strict: obey the waypoints' modes or fail naming the leg.",
        ),
    ] = "repair",
    prefer_ground: Annotated[
        bool,
        typer.Option(
            "--prefer-ground",
            help="Fly only if you must: with --mode-policy repair, a flight whose ground path is free "
            "rolls when that costs less energy.",
        ),
    ] = False,
    drop_nonfinite: DropNonfiniteOption = False,
    force: ForceOption = False,
    quiet: QuietOption = False,
    print_default_robot: Annotated[
        bool,
        typer.Option(
            "--print-default-robot",
            is_eager=True,
            callback=_print_default_robot,
            help="Print every robot and planner setting with its default and meaning as a --robot TOML "
            "file, then exit.",
        ),
    ] = False,
) -> None:
    from tadreamer.errors import ConfigError, InputFileError
    from tadreamer.frames import Frame
    from tadreamer.io import read_waypoints
    from tadreamer.planning import load_robot_config, plan

    # 1. Flags and outputs, before any file is read.
    if modes not in ("strict", "repair"):
        raise ConfigError(f"--mode-policy must be 'strict' or 'repair', but got {modes!r}")
    bag_is_folder = path_bag is not None and path_bag.suffix != ".bag"
    preflight(
        files={"--out": out, "--csv": csv, "--px4-csv": px4_csv, "--mavlink": mavlink,
               **({} if bag_is_folder else {"--path-bag": path_bag})},
        folders={"--path-bag": path_bag} if bag_is_folder else {},
        inputs={"--map": map_path, "--waypoints": waypoints_path, "--robot": robot_path,
                "--imagined": imagined_path},
        force=force,
    )  # fmt: skip
    if mavlink is not None:
        from tadreamer._deps import require

        require("pymavlink", extra="px4", purpose="--mavlink")
    origins = _viewpoints(viewpoint)
    # 2. The inputs.
    robot = load_robot_config(robot_path)
    waypoints = read_waypoints(waypoints_path, require_mode=True)
    if waypoints.frame is not Frame.WORLD:
        raise InputFileError(
            waypoints_path, f"waypoints are in the '{waypoints.frame.value}' frame; the planner needs 'world'"
        )
    cloud = _world_cloud(map_path, "--map", map_frame, drop_nonfinite)
    imagined = None
    if imagined_path is not None:
        imagined = _world_cloud(imagined_path, "--imagined", map_frame, drop_nonfinite)
    # 3. The plan, then every output or none.
    with spinner(f"planning {len(waypoints)} waypoints on {len(cloud)} map points …", quiet=quiet):
        result = plan(
            cloud,
            waypoints,
            robot,
            viewpoints=origins,
            imagined=imagined,
            modes=modes,
            prefer_ground=prefer_ground,
        )
    _write_outputs(result, out=out, csv=csv, path_bag=path_bag, px4_csv=px4_csv, mavlink=mavlink)
    m = result.metrics
    times = result.timing
    console.print(
        f"planned {m.duration_s:.1f} s, {m.length_m:.1f} m, {m.takeoffs} take-off(s), "
        f"min clearance {m.min_clearance_m:.3f} m, energy {m.energy_j / 1000:.2f} kJ, "
        f"planning {times['plan_s'] * 1000:.0f} ms (+ map {times.get('map_s', 0) * 1000:.0f} ms)",
        markup=False,
        highlight=False,
    )
    if result.repairs:  # each is also a warning below
        console.print(f"{len(result.repairs)} mode repair(s)")
    for warning in result.warnings:
        err_console.print(f"warning: {warning}", markup=False)
    written = ", ".join(str(p) for p in (out, csv, path_bag, px4_csv, mavlink) if p is not None)
    console.print(f"wrote {written}", markup=False, highlight=False)


def _write_outputs(result: PlanResult, **paths: Path | None) -> None:
    """Every requested file, all or none: each is staged beside its target and renamed at the end."""
    from tadreamer.io.atomic import atomic_path, staged_path
    from tadreamer.io.trajectory import trajectory_csv, trajectory_json, write_trajectory_bag
    from tadreamer.planning.export import mavlink_stream, px4_csv

    document = result.to_document()
    traj = document.trajectory
    texts: dict[str, Any] = {
        "out": lambda: trajectory_json(document),
        "csv": lambda: trajectory_csv(traj),
        "px4_csv": lambda: px4_csv(traj),
        "mavlink": lambda p: mavlink_stream(traj, tlog=p.suffix.lower() == ".tlog"),
    }
    with contextlib.ExitStack() as stack:
        for name, make in texts.items():
            path = paths.get(name)
            if path is None:
                continue
            data = make(path) if name == "mavlink" else make()
            tmp = stack.enter_context(atomic_path(path))
            tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        bag = paths.get("path_bag")
        if bag is not None:
            write_trajectory_bag(stack.enter_context(staged_path(bag)), traj)


def _world_cloud(path: Path, flag: str, declared: str | None, drop_nonfinite: bool) -> Any:
    """The cloud at ``path`` in ``world``: its own frame tag, or ``declared`` (--map-frame) where
    it has none (PCD, NPY) or overrides it; anything but 'world' is refused with the way to move it."""
    from tadreamer.errors import ConfigError, InputFileError, ValidationError
    from tadreamer.frames import Frame, parse_frame

    try:
        frame = None if declared is None else parse_frame(declared)
    except ValidationError as exc:
        raise ConfigError(f"--map-frame: {exc}") from None
    if frame is None and path.suffix.lower() in _UNTAGGED and path.is_file():
        raise InputFileError(
            path,
            f"{path.suffix} files carry no frame tag; if the cloud is in 'world' (z up), say so with "
            "--map-frame world",
        )
    cloud = read_cloud_option(path, flag, drop_nonfinite=drop_nonfinite, frame=frame)
    if cloud.frame is not Frame.WORLD:
        where = "declared" if frame is not None else "tagged (or, untagged, read as)"
        raise InputFileError(
            path,
            f"is {where} '{cloud.frame.value}'; the planner needs 'world': move it with "
            f"`tadreamer frames apply --in {path} --out MAP_world{path.suffix} --to world --transform OBS` "
            "(an observation folder or a T_world_start file), or give --map-frame world if it already is",
        )
    return cloud


def _viewpoints(values: list[str] | None) -> Any:
    """``--viewpoint X,Y,Z`` values as a (K, 3) array, or None."""
    import numpy as np

    from tadreamer.errors import ConfigError

    if not values:
        return None
    out = []
    for text in values:
        parts = text.replace(",", " ").split()
        try:
            xyz = [float(v) for v in parts]
        except ValueError:
            xyz = []
        if len(xyz) != 3 or not np.all(np.isfinite(xyz)):
            raise ConfigError(f"--viewpoint: expected three finite numbers 'X,Y,Z', but got {text!r}")
        out.append(xyz)
    return np.array(out)


# --------------------------------------------------------------------------- the default robot


def robot_toml() -> str:
    """Every RobotConfig setting with its default, each preceded by its meaning, as the TOML file
    ``--robot`` reads (``examples/robot.toml`` is this text; a test keeps them equal)."""
    from tadreamer.planning import RobotConfig

    lines = [
        "# tadreamer plan --robot: every robot and planner setting with its default.",
        "# Every key is optional; delete what you keep. Units: metres, seconds, radians unless the",
        "# key says _deg; power in watts. Written by `tadreamer plan --print-default-robot`.",
    ]
    _toml_record(RobotConfig(), "", lines)
    return "\n".join(lines).rstrip() + "\n"


def _toml_record(record: Any, name: str, lines: list[str]) -> None:
    if name:
        title = (type(record).__doc__ or "").strip().splitlines()[0].replace("``", "")
        lines += ["", f"[{name}]  # {title}"]
    nested = []
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        if dataclasses.is_dataclass(value):
            nested.append((f"{name}.{f.name}" if name else f.name, value))
            continue
        doc = f.metadata.get("doc", "")
        if doc:
            lines.append(f"# {doc}")
        lines.append(f"{f.name} = {_toml_value(value)}")
    for inner_name, inner in nested:
        _toml_record(inner, inner_name, lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)
