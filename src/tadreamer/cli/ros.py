"""`tadreamer ros`: a ROS 1 node that runs the mission loop on live Odin1 topics (see docs/ros.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from tadreamer.cli.common import ForceOption, console, handle_errors, preflight

_SUMMARY = "ROS 1 node: the mission loop on live Odin1 topics."


@handle_errors
def ros_command(
    ctx: typer.Context,
    config: Annotated[
        Path,
        typer.Option(
            "--config",
            help="Run config (TOML) with a \\[mission] table, as `tadreamer mission` reads it; "
            "\\[imagine] and \\[reconstruct] name the backends the node imagines through, as "
            "`tadreamer run` reads them (real services or sim); without \\[imagine], the simulator's "
            "imaginer. \\[mission.sim] picks the sim backends' scenario and seed.",
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Where each mission's files go (OUT/mission-N/); default: \\[run] out, else none."
        ),
    ] = None,
    force: ForceOption = False,
) -> None:
    """Subscribe to the Odin1 topics (/odin1/cloud_raw, /odin1/image_undistort, /odin1/odometry,
    /odin1/camera_info, /tf, /tf_static), start a mission on each std_msgs/String on
    /tadreamer/instruction (a std_msgs/Empty on /tadreamer/cancel stops it at its next decision
    point, says so on the status and publishes an empty Path), and publish /tadreamer/path
    (nav_msgs/Path, map frame), /tadreamer/modes (JSON list, one mode per pose), /tadreamer/status (JSON) and
    /tadreamer/markers. ROS arguments follow: remappings (`/odin1/cloud_raw:=/my/cloud`) and the
    private parameters `_map_frame:=map`, `_camera_frame:=` (default: the images' frame_id),
    `_execute_timeout_s:=10`, `_observe_timeout_s:=60`, `_tf_tolerance_s:=0.1`, `_queue:=100`.
    Needs Debian's ROS 1 packages (docs/ros.md); SIGINT shuts it down. With --out (or \\[run] out)
    each mission writes OUT/mission-N/ as `tadreamer mission` does: observation/ (the first
    observation) and mission/ (iter-K/ per iteration, executed.json, summary.json, map.ply; with
    \\[imagine] backends imagine-K/ per imagine round, re-imaginations included)."""
    from tadreamer.errors import ConfigError
    from tadreamer.mission import load_mission_file, run_mission
    from tadreamer.ros.node import MissionNode, import_rospy, ros_argv, world_config_from_params

    spec = load_mission_file(config)
    stray = [a for a in ctx.args if ":=" not in a]
    if stray:
        raise ConfigError(f"unexpected argument {stray[0]!r} (ROS arguments look like name:=value)")
    imaginer_for, robot, label = _imaginers(config, spec.scenario, spec.seed)
    target = out or spec.out
    if target is not None:
        preflight(folders={"--out": target}, inputs={"--config": config}, force=force)
    rospy = import_rospy()
    rospy.init_node("tadreamer", argv=["tadreamer", *ros_argv(ctx.args)], anonymous=False)
    world_config = world_config_from_params(rospy.get_param)

    missions = [0]

    def mission(world: Any, instruction: str, on_iteration: Any, stop: Any) -> Any:
        if target is None:
            return run_mission(
                world,
                imaginer_for(None),
                instruction,
                robot,
                spec.mission,
                on_iteration=on_iteration,
                stop=stop,
            )
        missions[0] += 1
        while (target / f"mission-{missions[0]}").exists():  # never over an earlier mission's files
            missions[0] += 1
        run = target / f"mission-{missions[0]}"
        return _recorded_mission(
            run,
            world,
            imaginer_for(run / "mission"),
            instruction,
            robot,
            spec.mission,
            on_iteration,
            stop,
        )

    node = MissionNode(rospy, mission, world_config)
    console.print(f"tadreamer ros: ready (imagining through {label}); waiting for "
                  f"an instruction on {node.topics.instruction}", markup=False)  # fmt: skip
    node.spin()
    console.print("tadreamer ros: shut down")


def _recorded_mission(
    run: Path,
    world: Any,
    imaginer: Any,
    instruction: str,
    robot: Any,
    config: Any,
    on_iteration: Any,
    stop: Any = None,
) -> Any:
    """One mission with its files in ``run`` (as `tadreamer mission` writes them), as it goes."""
    from tadreamer.mission import run_mission
    from tadreamer.mission.files import FirstObservationRecorder, write_iteration, write_result

    run.mkdir(parents=True, exist_ok=False)

    def record(it: Any) -> None:
        write_iteration(run, it)
        on_iteration(it)

    result = run_mission(
        FirstObservationRecorder(world, run / "observation", instruction, world.camera),
        imaginer,
        instruction,
        robot,
        config,
        on_iteration=record,
        stop=stop,
    )
    write_result(run, result, {"source": result.imagination.source, "instruction": instruction})
    return result


def _imaginers(config: Path, scenario: str, seed: int) -> tuple[Any, Any, str]:
    """A fresh imaginer per mission (``imaginer_for(folder)``: its imagine rounds under
    ``folder``, None for none kept), the robot (the scenario's, the config's ``[plan.robot]`` over
    it, default tracking bounds: :func:`~tadreamer.cli.replay.config_robot`) and what the node
    imagines through: the config's [imagine] backends (the same factory as `tadreamer mission`),
    else the sim imaginer of the scenario from ``seed``."""
    from tadreamer.cli.replay import config_robot
    from tadreamer.pipeline.mission import stage_imaginer
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.world import SimImaginer

    sc = get_scenario(scenario)
    robot = config_robot(config, sc)
    stage = stage_imaginer(config, scenario=scenario)
    if stage is not None:
        kind = "simulated" if stage.simulated else "models"
        return stage.fresh, robot, f"the config's [imagine] backends ({kind})"
    label = f"the sim imaginer: {scenario}, seed {seed}"
    return (lambda _folder: SimImaginer(sc, seed)), robot, label


def register(app: typer.Typer) -> None:
    """Add the ``ros`` command to ``app``."""
    app.command(
        "ros",
        short_help=_SUMMARY,
        context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    )(ros_command)
