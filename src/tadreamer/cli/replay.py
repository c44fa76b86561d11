"""`tadreamer mission --bag FILE`: the mission loop over a recorded bag (the robot's own motion).

The options are declared here and taken by ``tadreamer mission`` (cli/mission.py); their names
and defaults are those of ``tadreamer extract``. :func:`replay_imagination` is the one place that
says what a replay imagines with.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from tadreamer.cli.common import Steps, console, preflight

__all__ = [
    "BagOption",
    "CameraInfoTopicOption",
    "CloudTopicOption",
    "DurationOption",
    "ExtrinsicsOption",
    "ImageTopicOption",
    "InstructionOption",
    "MinConfidenceOption",
    "OdomTopicOption",
    "ReplayFlags",
    "ReplayImagination",
    "StartOption",
    "TCamSensorOption",
    "TfTopicOption",
    "replay_flags",
    "replay_imagination",
    "replay_mission",
]

_BAG = "Replay (--bag) only."
BagOption = Annotated[
    Path | None,
    typer.Option(
        "--bag",
        metavar="FILE",
        help="Replay a recorded bag (ROS 1 .bag, or a ROS 2 bag) instead of the simulated world: the "
        "loop re-calibrates and replans at each new cloud over the robot's recorded motion; no "
        "ground-truth verdict. Topics as for `tadreamer extract`.",
    ),
]
InstructionOption = Annotated[
    str | None,
    typer.Option(
        "--instruction",
        metavar="TEXT",
        help=f"The instruction the replay imagines from (default: \\[mission.sim] scenario's). {_BAG}",
    ),
]
CloudTopicOption = Annotated[
    str | None, typer.Option("--cloud-topic", help=f"PointCloud2 topic (default /odin1/cloud_raw). {_BAG}")
]
ImageTopicOption = Annotated[
    str | None,
    typer.Option(
        "--image-topic",
        help=f"Image topic (default /odin1/image_undistort, else /odin1/image). {_BAG}",
    ),
]
OdomTopicOption = Annotated[
    str | None,
    typer.Option("--odom-topic", help=f"nav_msgs/Odometry topic (default /odin1/odometry; needed). {_BAG}"),
]
CameraInfoTopicOption = Annotated[
    str | None,
    typer.Option(
        "--camera-info-topic", help=f"CameraInfo topic (default: the one beside the image topic). {_BAG}"
    ),
]
TfTopicOption = Annotated[
    str | None, typer.Option("--tf-topic", help=f"Static transforms topic (default /tf_static). {_BAG}")
]
StartOption = Annotated[
    float,
    typer.Option("--start", help=f"Replay from this many seconds after the bag's first message. {_BAG}"),
]
DurationOption = Annotated[
    float | None, typer.Option("--duration", help=f"Replay this many seconds (default: to the end). {_BAG}")
]
MinConfidenceOption = Annotated[
    float | None,
    typer.Option(
        "--min-confidence", help=f"Drop cloud points below this confidence (default 30 when present). {_BAG}"
    ),
]
ExtrinsicsOption = Annotated[
    Path | None,
    typer.Option(
        "--extrinsics", metavar="FILE", help=f"T_cam_sensor file, as for `tadreamer extract`. {_BAG}"
    ),
]
TCamSensorOption = Annotated[
    str | None,
    typer.Option("--t-cam-sensor", metavar="NUMBERS", help=f"T_cam_sensor as 'x y z qx qy qz qw'. {_BAG}"),
]


@dataclass(frozen=True)
class ReplayFlags:
    """The replay's options as given (None: extract's default)."""

    bag: Path
    instruction: str | None = None
    cloud_topic: str | None = None
    image_topic: str | None = None
    odom_topic: str | None = None
    camera_info_topic: str | None = None
    tf_topic: str | None = None
    start: float = 0.0
    duration: float | None = None
    min_confidence: float | None = None
    extrinsics: Path | None = None
    t_cam_sensor: str | None = None


def replay_flags(bag: Path | None, **values: Any) -> ReplayFlags | None:
    """The replay's options, or None without ``--bag`` (then a replay option given is an error
    naming it: the simulated mission has no topics)."""
    from tadreamer.errors import ConfigError

    if bag is not None:
        return ReplayFlags(bag, **values)
    defaults = ReplayFlags(Path())
    for name, value in values.items():
        if value != getattr(defaults, name):
            flag = "--" + name.replace("_", "-")
            raise ConfigError(f"{flag} applies to a replay only; add --bag FILE")
    return None


@dataclass(frozen=True)
class ReplayImagination:
    """What a replay imagines with: a fresh imaginer per mission (given the folder its imagine
    rounds go to), the robot model, the instruction used when none is given, and what to call it
    in the output."""

    imaginer: Callable[[Path], Any]
    robot: Any
    instruction: str
    label: str


#: The tracking bounds (m) the ROS node and a bag replay keep clear by default (a recording and a
#: robot's topics state none; a plan that keeps only the radius lets a body that strays touch what it
#: passes): the simulated world's tracking model's (SimWorldConfig ``lateral_error_m`` while rolling,
#: ``air_error_m`` while flying), with which every mission benchmark ran. A robot's own go in the run
#: config's ``[plan.robot.ground] tracking_error`` and ``[plan.robot.air] tracking_error``.
DEFAULT_TRACKING_M: dict[str, float] = {"ground": 0.05, "air": 0.08}


def config_robot(config: Path, scenario: Any) -> Any:
    """The robot a replay or the ROS node plans for: ``scenario``'s (radius, ride and body height)
    with the tracking bounds :data:`DEFAULT_TRACKING_M`, the run config's ``[plan.robot]`` table (or
    the robot TOML file ``[plan] robot`` names, relative to the config) over it key by key; a bad
    key is one error naming the file and ``plan.robot.KEY``."""
    from tadreamer.errors import ConfigError
    from tadreamer.experiments.mission_bench import robot_for
    from tadreamer.io.tomlfile import read_toml

    plan = read_toml(config, "config file", lambda f, msg: ConfigError(f"{f}: {msg}")).get("plan", {})
    table = plan.get("robot") if isinstance(plan, dict) else None
    source = str(config)
    if isinstance(table, str):
        path = config.parent / table
        source = str(path)
        table = read_toml(path, "robot file", lambda f, msg: ConfigError(f"{f}: {msg}"))
    elif table is not None and not isinstance(table, dict):
        raise ConfigError(f"{config}: plan.robot: must be a path or a table, got {table!r}")
    table = dict(table or {})
    for mode, bound in DEFAULT_TRACKING_M.items():  # under the file's own keys
        given = table.get(mode, {})
        table[mode] = {"tracking_error": bound, **given} if isinstance(given, dict) else given
    return robot_for(scenario, table=table, source=source)


def replay_imagination(config: Path, spec: Any) -> ReplayImagination:
    """The imagination of a replay, as `tadreamer mission` and `tadreamer ros` build it: the run
    config's ``[imagine]`` backends (checked and built now), else the ``SimImaginer`` of the
    ``[mission.sim]`` scenario and seed (``"source": "sim"``); the robot is that scenario's with
    the config's ``[plan.robot]`` over it (:func:`config_robot`)."""
    from tadreamer.pipeline.mission import stage_imaginer
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.world import SimImaginer

    sc = get_scenario(spec.scenario)
    robot = config_robot(config, sc)
    stage = stage_imaginer(config, scenario=spec.scenario)
    if stage is not None:
        kind = "simulated" if stage.simulated else "models"
        label = f"the config's [imagine] backends ({kind})"
        return ReplayImagination(stage.fresh, robot, sc.instruction, label)
    return ReplayImagination(
        lambda _folder: SimImaginer(sc, spec.seed),
        robot,
        sc.instruction,
        f"sim backends: {spec.scenario}, seed {spec.seed}",
    )


def replay_mission(
    config: Path, spec: Any, settings: Any, target: Path, flags: ReplayFlags, *, force: bool, quiet: bool
) -> None:
    """Replay ``flags.bag`` through the mission loop into ``target`` (checked before anything runs;
    written whole or not at all). Prints what can be checked; there is no verdict."""
    from tadreamer.cli.extract import _check_numbers, _seven_numbers
    from tadreamer.errors import ConfigError
    from tadreamer.io.atomic import staged_directory
    from tadreamer.io.bag_replay import BagRecording
    from tadreamer.io.extract import ExtractOptions
    from tadreamer.mission import run_mission
    from tadreamer.mission.files import FirstObservationRecorder, write_iteration, write_result
    from tadreamer.mission.replay import ReplayWorld, replay_summary

    # 1. everything checked before the bag is read
    _check_numbers(flags.start, flags.duration, flags.min_confidence)
    if flags.instruction is not None and not flags.instruction.strip():
        raise ConfigError("--instruction is empty")
    preflight(
        folders={"--out": target},
        inputs={"--config": config, "--bag": flags.bag, "--extrinsics": flags.extrinsics},
        force=force,
    )
    imagination = replay_imagination(config, spec)
    instruction = flags.instruction or imagination.instruction
    options = ExtractOptions(
        cloud_topic=flags.cloud_topic,
        image_topic=flags.image_topic,
        odom_topic=flags.odom_topic,
        camera_info_topic=flags.camera_info_topic,
        start_s=flags.start,
        duration_s=flags.duration,
        min_confidence=flags.min_confidence,
        tf_topic=flags.tf_topic,
        extrinsics_file=flags.extrinsics,
        T_cam_sensor=None if flags.t_cam_sensor is None else _seven_numbers(flags.t_cam_sensor),
    )
    # 2. the replay, a line per iteration
    steps = Steps("mission (replay)", settings.max_iterations, quiet=quiet)
    with BagRecording(flags.bag, options) as recording, staged_directory(target) as tmp, steps:
        world = ReplayWorld(recording)

        def record(it: Any) -> None:
            write_iteration(tmp, it)
            plan = "planned" if it.plan is not None else f"no plan ({it.plan_error})"
            how = it.recalibration.how if it.recalibration is not None else "-"
            steps.line(f"iteration {it.index}: t={it.t:.1f} s, {how} calibration, {plan}, {it.stopped_by}")
            steps.advance(1)

        result = run_mission(
            FirstObservationRecorder(world, tmp / "observation", instruction, recording.camera),
            imagination.imaginer(tmp / "mission"),
            instruction,
            imagination.robot,
            settings,
            on_iteration=record,
        )
        checks = replay_summary(result, world)
        write_result(
            tmp,
            result,
            {"source": recording.source, "instruction": instruction, "imagination": imagination.label,
             "replay": checks},
        )  # fmt: skip
    # 3. the report, then what can be checked (no verdict: a recording has no ground truth)
    from tadreamer.errors import TadreamerError
    from tadreamer.report.html import write_report

    try:
        report: str = str(write_report(target))
    except TadreamerError as exc:  # the replay's files are written; say why the report is not
        report = f"not written ({exc})"
    console.print(
        f"replay of {flags.bag} ({'a SIMULATED bag, ' if checks['source'] == 'sim' else ''}"
        f"{checks['replayed_s']:.1f} s, {checks['clouds_used']} clouds; imagined with "
        f"{imagination.label}, source {result.imagination.source}): {result.decision.action} — "
        f"{result.decision.reason}; {len(result.iterations)} iterations, {checks['replans']} plans",
        highlight=False,
        markup=False,
    )
    last = checks["last_plan_end_to_goal_m"]
    bound = checks["plans"][-1]["goal_bound_m"] if checks["plans"] else None
    console.print(
        "no ground-truth verdict on a recording; the last plan ends "
        + ("-" if last is None else f"{last:.2f} m")
        + " from the calibrated goal"
        + ("" if bound is None else f" (its bound ±{bound:.2f} m)"),
        highlight=False,
        markup=False,
    )
    console.print(f"wrote {target}; report: {report}", highlight=False, markup=False)
