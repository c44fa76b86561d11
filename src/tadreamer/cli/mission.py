"""`tadreamer mission`: the closed loop (execute, observe, re-calibrate, replan) in a simulated world."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from tadreamer.cli.common import ForceOption, QuietOption, Steps, console, handle_errors, preflight
from tadreamer.cli.replay import (
    BagOption,
    CameraInfoTopicOption,
    CloudTopicOption,
    DurationOption,
    ExtrinsicsOption,
    ImageTopicOption,
    InstructionOption,
    MinConfidenceOption,
    OdomTopicOption,
    StartOption,
    TCamSensorOption,
    TfTopicOption,
    replay_flags,
)

_SUMMARY = "Closed-loop mission (simulated, or replayed over a bag): observe, replan."


@handle_errors
def mission_command(
    config: Annotated[
        Path,
        typer.Option(
            "--config",
            help="Run config (TOML) with a \\[mission] table (horizon, tolerances, limits, "
            "max_reimaginations, refine_goal_m) and \\[mission.sim] (scenario, seed); \\[run] out is "
            "the output folder. With \\[imagine] (and \\[reconstruct]) tables the loop imagines through "
            "those backends, as `tadreamer run` does (sim or real services); without, through the simulator.",
        ),
    ],
    out: Annotated[Path | None, typer.Option("--out", help="Output folder (default: \\[run] out).")] = None,
    loop: Annotated[
        str | None,
        typer.Option(
            "--loop",
            help="'closed' (replan as the map grows) or 'open' (plan once); default: \\[mission] loop.",
        ),
    ] = None,
    bag: BagOption = None,
    instruction: InstructionOption = None,
    cloud_topic: CloudTopicOption = None,
    image_topic: ImageTopicOption = None,
    odom_topic: OdomTopicOption = None,
    camera_info_topic: CameraInfoTopicOption = None,
    tf_topic: TfTopicOption = None,
    start: StartOption = 0.0,
    duration: DurationOption = None,
    min_confidence: MinConfidenceOption = None,
    extrinsics: ExtrinsicsOption = None,
    t_cam_sensor: TCamSensorOption = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run one mission in the scenario's simulated world (sensor noise, odometry drift and tracking
    errors from the seed) and judge the robot's true path against the exact scene.

    When the route ahead cannot be planned or the calibration is voided, the loop re-imagines from
    the robot's current frame (at most \\[mission] max_reimaginations times); once, within
    \\[mission] refine_goal_m of the goal, it re-imagines from there to refine the goal.

    Writes OUT/observation/ (the first frame as the loop saw it) and OUT/mission/: iter-K/ per
    iteration (map update, calibration, remaining route, trajectory, re-imagination), executed.json,
    truth.json (the true path), summary.json and map.ply; with \\[imagine] backends also
    imagine-K/ per imagine round; and OUT/report.html (the map growing, each replan over the
    executed path, the waypoint bounds, re-imaginations, the ground-truth verdict). Exit 0 when
    the mission succeeded, 1 otherwise.

    With --bag FILE the world is the recording instead: the loop replans at each new cloud over the
    robot's recorded motion (the imagination: the \\[imagine] backends, else \\[mission.sim]'s
    simulator). The same files, no truth.json; summary.json's "replay" says what can be checked
    (each plan's end against the calibrated goal, the bounds, the replans); no verdict. Exit 0 when
    the replay ran."""
    from tadreamer.errors import ConfigError
    from tadreamer.experiments.mission_bench import simulated_mission
    from tadreamer.io.atomic import staged_directory
    from tadreamer.mission import load_mission_file
    from tadreamer.mission.config import LOOPS
    from tadreamer.pipeline.mission import stage_imaginer
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.world import SimWorldConfig, split_variant

    # 1. the config, checked whole, and the output folder, before anything runs
    spec = load_mission_file(config)
    target = out or spec.out
    if target is None:
        raise ConfigError(f"{config}: give --out or [run] out")
    settings = spec.mission
    if loop is not None:
        if loop not in LOOPS:
            raise ConfigError(f"--loop must be one of {', '.join(LOOPS)}, got {loop!r}")
        settings = dataclasses.replace(settings, loop=loop)
    replay = replay_flags(
        bag, instruction=instruction, cloud_topic=cloud_topic, image_topic=image_topic,
        odom_topic=odom_topic, camera_info_topic=camera_info_topic, tf_topic=tf_topic, start=start,
        duration=duration, min_confidence=min_confidence, extrinsics=extrinsics, t_cam_sensor=t_cam_sensor,
    )  # fmt: skip
    if replay is not None:
        from tadreamer.cli.replay import replay_mission

        replay_mission(config, spec, settings, target, replay, force=force, quiet=quiet)
        return
    from tadreamer.sim.world import DYNAMIC_VARIANTS

    if spec.scenario not in DYNAMIC_VARIANTS:
        get_scenario(spec.scenario)
    preflight(folders={"--out": target}, inputs={"--config": config}, force=force)
    # the [imagine] backends, checked and built before anything runs (None: the sim imaginer)
    hfov = math.radians(SimWorldConfig().camera.hfov_deg)
    stage = stage_imaginer(config, scenario=split_variant(spec.scenario)[0], camera_hfov=hfov)
    if stage is not None and not quiet:
        kind = "simulated" if stage.simulated else "models"
        console.print(f"imagining through the config's [imagine] backends ({kind})", markup=False)
    # 2. the mission, a line per iteration
    steps = Steps("mission (simulated)", settings.max_iterations, quiet=quiet)
    with staged_directory(target) as tmp, steps:

        def show(it: Any) -> None:
            plan = "planned" if it.plan is not None else f"no plan ({it.plan_error})"
            how = it.recalibration.how if it.recalibration is not None else "-"
            steps.line(f"iteration {it.index}: t={it.t:.1f} s, {how} calibration, {plan}, {it.stopped_by}")
            steps.advance(1)

        imaginer = None if stage is None else stage.fresh(tmp / "mission")
        result, checks, goal_error = simulated_mission(
            spec.scenario, spec.seed, settings, tmp, show, imaginer=imaginer
        )
    # 3. the report, then the verdict
    from tadreamer.errors import TadreamerError
    from tadreamer.report.html import write_report

    try:
        report: str = str(write_report(target))
    except TadreamerError as exc:  # the mission's files are written; say why the report is not
        report = f"not written ({exc})"
    ok = all(checks.values())
    console.print(
        f"{spec.scenario} seed {spec.seed} ({settings.loop} loop, simulated): {result.decision.action} — "
        f"{result.decision.reason}; {len(result.iterations)} iterations, {result.seconds:.0f} s"
    )
    console.print(
        "judged on the true path: "
        + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in checks.items())
        + f", goal error {goal_error:.2f} m → {'success' if ok else 'FAILED'}"
    )
    console.print(f"wrote {target}; report: {report}")
    if not ok:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add the ``mission`` command to ``app``."""
    app.command("mission", short_help=_SUMMARY)(mission_command)
