"""The stages as the pipeline runs them: each names its inputs (files by role, and options), writes its
run folder through the stage's library function, and reads its outputs back when it is skipped.

Stage folders other than ``imagine/`` are written staged (complete or not at all). ``imagine/`` is
written by the loop as it goes, so a crash keeps every finished candidate and every remote task's
state file (``candidate-J.task.json``) for the next run to resume.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tadreamer.errors import ConfigError, InputFileError, ValidationError
from tadreamer.io.atomic import read_json, staged_directory, write_json_atomic
from tadreamer.io.calibrate_result import CalibrateResult, read_calibrate_result, write_calibrate_result
from tadreamer.io.imagine_folder import ImagineFolder, read_imagine
from tadreamer.io.observation import Observation, read_observation
from tadreamer.io.reconstruct_record import (
    ReconstructRecord,
    read_reconstruct_record,
    write_reconstruct_record,
)
from tadreamer.io.rundir import StageOutputs
from tadreamer.io.trajectory import TrajectoryDocument
from tadreamer.pipeline.context import RunContext
from tadreamer.pipeline.feedback import Grounding, assess
from tadreamer.pipeline.observation import build_observation

if TYPE_CHECKING:
    from tadreamer.calibration import CalibrationOptions, MeasuredCloud
    from tadreamer.imagine.config import ImagineConfig
    from tadreamer.imagine.prompt_set import PromptSet
    from tadreamer.planning import RobotConfig
    from tadreamer.types import PointCloud

__all__ = [
    "ImagineFolder",
    "ReconstructRecord",
    "calibrate_inputs",
    "plan_inputs",
    "read_imagine",
    "reconstruct_inputs",
    "run_calibrate",
    "run_imagine",
    "run_observation",
    "run_plan",
    "run_reconstruct",
]


# --------------------------------------------------------------------------- observation


def run_observation(ctx: RunContext) -> Observation:
    settings = ctx.config.observation
    folder = ctx.root / "observation"
    files = {"source": settings.source}
    for role in ("measured", "camera", "extrinsics", "world"):
        path = getattr(settings, role)
        if path is not None:
            files[role] = path
    # the files by their content (above), not their paths: a source that moved but did not change
    # (the demo's temporary one) is the same observation
    paths = ("folder", "bag", "frames", "measured", "camera", "extrinsics", "world", "instruction")
    options = {"kind": settings.kind, **{k: v for k, v in settings.to_dict().items() if k not in paths}}

    def body(outputs: StageOutputs) -> Observation:
        obs = build_observation(settings, folder)
        outputs.reset()
        outputs.add_files(folder)
        ctx.run.record_stage(
            "observation",
            source=obs.source,
            frames=len(obs),
            measured_points=len(obs.measured),
            extrinsics=obs.extrinsics_source,
            world=obs.world_source,
            notes=list(obs.notes),
        )
        return obs

    return ctx.stage(
        "observation",
        files,
        options,
        body,
        lambda: read_observation(folder),
        folder=folder,
        describe=lambda o: f"{len(o)} frames, {len(o.measured)} measured points ({o.source})",
    )


def effective_instruction(ctx: RunContext, obs: Observation) -> str:
    text = ctx.config.observation.instruction or obs.instruction
    if not text:
        raise ConfigError(
            f"no instruction: {obs.folder / 'instruction.txt'} is missing; give one with --instruction TEXT"
        )
    return " ".join(text.split())


# --------------------------------------------------------------------------- imagine


def imagine_options(
    ctx: RunContext, instruction: str, config: ImagineConfig, prompts: PromptSet
) -> dict[str, Any]:
    from tadreamer.imagine.prompt_set import PROMPT_NAMES

    return {
        "instruction": instruction,
        "config": config.to_dict(),
        "prompts": {name: getattr(prompts, name) for name in PROMPT_NAMES},
        "backends": ctx.backends.choice.identity(),
    }


def run_imagine(
    ctx: RunContext,
    obs: Observation,
    *,
    stage: str = "imagine",
    folder: Path | None = None,
    config: ImagineConfig | None = None,
    prompts: PromptSet | None = None,
    extra: dict[str, Any] | None = None,
) -> ImagineFolder:
    """The imagine loop into ``folder`` (default ``imagine/``); a corrective round passes its own
    stage name, folder, loop config and prompts."""
    from tadreamer.imagine import artifacts
    from tadreamer.imagine.loop import ObservationFrame, imagine

    folder = folder or ctx.root / "imagine"
    config = config or ctx.config.imagine.config
    prompts = prompts or ctx.config.imagine.prompts
    instruction = effective_instruction(ctx, obs)
    options = {**imagine_options(ctx, instruction, config, prompts), **(extra or {})}
    frames_dir = obs.folder / "frames"

    def body(outputs: StageOutputs) -> ImagineFolder:
        if folder.exists():
            artifacts.clear_outputs(folder)
        folder.mkdir(parents=True, exist_ok=True)
        clip = tuple(ObservationFrame(f.path, f.t) for f in obs.frames)
        backends = ctx.backends
        result = imagine(
            obs.frames[0].path,
            instruction,
            backends.vlm,
            backends.video,
            folder,
            frames=clip,
            config=config,
            prompts=prompts,
            on_event=lambda e: ctx.emit("imagine", stage, e.message, imagine=e),
            budget=backends.budget,
        )
        outputs.reset()
        outputs.add_files(folder)
        ctx.run.record_stage(
            stage,
            backends=backends.names(),
            spend=result.spend.to_dict(),
            rounds=len(result.rounds),
            selection=result.selection.to_dict(),
            timings=dict(result.timings),
        )
        return read_imagine(folder)

    return ctx.stage(
        stage,
        {"frames": frames_dir},
        options,
        body,
        lambda: read_imagine(folder),
        describe=lambda o: f"selected {o.selection.video} after {o.rounds} round(s)",
    )


# --------------------------------------------------------------------------- reconstruct


def reconstruct_inputs(ctx: RunContext, video: Path, modes: Path) -> tuple[dict[str, Path], dict[str, Any]]:
    return {"video": video, "modes": modes}, {**ctx.config.reconstruct.to_dict()}


def run_reconstruct(ctx: RunContext, video: Path, modes: Path, candidate: str) -> ReconstructRecord:
    """The reconstruct stage of one candidate video into ``reconstruct/``; its record."""
    from tadreamer.io.video import probe_video
    from tadreamer.reconstruct import reconstruct_video, write_reconstruct_outputs
    from tadreamer.types import ModeTimeline

    folder = ctx.root / "reconstruct"
    settings = ctx.config.reconstruct
    files, options = reconstruct_inputs(ctx, video, modes)

    def body(outputs: StageOutputs) -> ReconstructRecord:
        info_video = probe_video(video)
        data = read_json(modes)
        try:
            timeline = ModeTimeline.from_dict(data, duration_s=info_video.duration_s)
        except (ValidationError, KeyError, TypeError, ValueError) as exc:
            raise InputFileError(modes, f"not a mode timeline: {exc}") from None
        backend = ctx.backends.recon
        result = reconstruct_video(video, backend, timeline=timeline, interval_s=settings.interval_s)
        record = ReconstructRecord(
            candidate=candidate,
            video=ctx.run.relative(video),
            modes=ctx.run.relative(modes),
            backend=backend.name,
            source=result.source,
            frames=len(result.reconstruction),
            points=len(result.cloud),
            hfov_deg=result.hfov_deg,
            modes_sequence=tuple(m.value for m in result.waypoints.modes),
            timing=dict(result.timing),
        )
        with staged_directory(folder) as tmp:
            write_reconstruct_outputs(tmp, result)
            write_reconstruct_record(tmp, record)
        outputs.reset()
        outputs.add_files(folder)
        ctx.run.record_stage(
            "reconstruct", backend=backend.name, candidate=candidate, timing=dict(record.timing)
        )
        return record

    return ctx.stage(
        "reconstruct",
        files,
        options,
        body,
        lambda: read_reconstruct_record(folder),
        folder=folder,
        describe=lambda o: f"{o.frames} frames, {o.points} points ({candidate})",
    )


# --------------------------------------------------------------------------- calibrate


def _observation_files(obs_folder: Path) -> dict[str, Path]:
    from tadreamer.io.odometry import ODOMETRY_FILE
    from tadreamer.io.tof import tof_files

    files = {"measured": obs_folder / "measured.ply"}
    for role, name in (
        ("observation", "observation.json"),
        ("camera", "camera.json"),
        ("odometry", ODOMETRY_FILE),
    ):
        if (obs_folder / name).is_file():
            files[role] = obs_folder / name
    return {**files, **tof_files(obs_folder)}


def calibrate_inputs(
    ctx: RunContext, recon_folder: Path, obs_folder: Path
) -> tuple[dict[str, Path], dict[str, Any]]:
    files = {
        "imagined": recon_folder / "imagined.ply",
        "waypoints": recon_folder / "waypoints.json",
        "hfov": recon_folder / "hfov.json",
        **_observation_files(obs_folder),
    }
    return files, {"calibrate": ctx.config.calibrate.to_dict(), "feedback": ctx.config.feedback.to_dict()}


def run_calibrate(
    ctx: RunContext,
    recon_folder: Path,
    obs: Observation,
    measured: Callable[[], MeasuredCloud] | None = None,
) -> CalibrateResult:
    """The calibrate stage into ``calibrate/`` (skipped on resume when its inputs are unchanged);
    ``measured`` gives the observation's measured cloud prepared once for every candidate."""
    folder = ctx.root / "calibrate"
    files, options = calibrate_inputs(ctx, recon_folder, obs.folder)

    def body(outputs: StageOutputs) -> CalibrateResult:
        result = calibrate_reconstruction(ctx, recon_folder, obs, measured)
        with staged_directory(folder) as tmp:
            write_calibrate_result(tmp, result)
        outputs.reset()
        outputs.add_files(folder)
        c = result.calibration
        ctx.run.record_stage(
            "calibrate",
            method=c.method,
            rmse=_finite(c.rmse),
            overlap=_finite(c.overlap),
            grounding=None if result.grounding is None else result.grounding.to_dict(),
            timing={k: float(v) for k, v in c.timing.items()},
        )
        return dataclasses.replace(result, folder=folder)

    def describe(o: CalibrateResult) -> str:
        c = o.calibration
        verdict = "usable" if o.usable else "REJECTED"
        rmse = "n/a" if not math.isfinite(c.rmse) else f"{c.rmse:.3f} m"
        overlap = c.overlap if math.isfinite(c.overlap) else 0.0
        scale = [round(float(v), 3) for v in c.scale]
        return f"scale {scale}, rmse {rmse}, overlap {overlap:.2f}: {verdict}"

    return ctx.stage(
        "calibrate",
        files,
        options,
        body,
        lambda: read_calibrate_result(folder),
        folder=folder,
        describe=describe,
    )


def calibration_options(ctx: RunContext) -> CalibrationOptions:
    """The run's ``[calibrate.options]`` as calibration options; a bad one is a ConfigError."""
    from tadreamer.calibration import CalibrationOptions

    try:
        options: CalibrationOptions = CalibrationOptions.from_dict(dict(ctx.config.calibrate.options))
    except ValidationError as exc:
        raise ConfigError(f"[calibrate.options] {exc}") from None
    return options


def calibrate_reconstruction(
    ctx: RunContext,
    recon_folder: Path,
    obs: Observation,
    measured: Callable[[], MeasuredCloud] | None = None,
) -> CalibrateResult:
    """Calibrate ``recon_folder``'s imagined cloud against the observation's measured cloud in
    ``start`` (:func:`tadreamer.calibration.stage.calibrate_candidate`) and judge it for the
    geometric feedback (:func:`~tadreamer.pipeline.feedback.assess`)."""
    from tadreamer.calibration.stage import calibrate_candidate
    from tadreamer.io.clouds import read_cloud
    from tadreamer.io.tof import read_tof
    from tadreamer.io.waypoints import read_waypoints

    settings, feedback = ctx.config.calibrate, ctx.config.feedback
    options = calibration_options(ctx)
    imagined = read_cloud(recon_folder / "imagined.ply")
    waypoints = read_waypoints(recon_folder / "waypoints.json")
    hfov = read_json(recon_folder / "hfov.json")
    try:
        image_hfov = math.radians(float(hfov["hfov_deg"]))
    except (KeyError, TypeError, ValueError):
        raise InputFileError(recon_folder / "hfov.json", "lacks a numeric hfov_deg") from None
    camera_hfov = obs.intrinsics.hfov if settings.camera_hfov and obs.intrinsics is not None else None
    try:
        result = calibrate_candidate(
            imagined,
            waypoints,
            image_hfov,
            obs.measured_in_start() if measured is None else measured(),
            method=settings.method,
            camera_hfov=camera_hfov,
            options=options,
            tof=read_tof(obs.folder),
        )
    except ValidationError as exc:
        raise ConfigError(f"[calibrate] {exc}") from None
    c = result.calibration
    grounding = assess(
        c.warnings,
        c.rmse,
        result.waypoints,
        max_rmse_m=feedback.max_rmse_m,
        axis_extent_m=feedback.axis_extent_m,
    )
    if not feedback.enabled and not grounding.usable:
        would = ("feedback disabled; would reject:", *grounding.reasons, *grounding.doubts, *grounding.notes)
        grounding = Grounding(True, (), would)
    return dataclasses.replace(result, grounding=grounding)


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


# --------------------------------------------------------------------------- plan


def robot_config(ctx: RunContext) -> RobotConfig:
    from tadreamer.planning import load_robot_config, robot_config_from_dict

    settings = ctx.config.plan
    if settings.robot_table:
        return robot_config_from_dict(dict(settings.robot_table), "[plan.robot]")
    return load_robot_config(settings.robot)


def plan_inputs(
    ctx: RunContext, calib_folder: Path, obs_folder: Path, modes: str = "strict"
) -> tuple[dict[str, Path], dict[str, Any]]:
    files = {
        "waypoints": calib_folder / "waypoints.json",
        "calibration": calib_folder / "calibration.json",
        "imagined": calib_folder.parent / "reconstruct" / "imagined.ply",
        **_observation_files(obs_folder),
    }
    for role in ("depth_reference", "depth_camera"):
        files.pop(role, None)
    settings = ctx.config.plan
    options = {
        "robot": robot_config(ctx).to_dict(),
        "bag": settings.bag,
        "modes": modes,
        "prefer_ground": settings.prefer_ground,
    }
    return files, options


def run_plan(
    ctx: RunContext, calib_folder: Path, obs: Observation, modes: str = "strict"
) -> TrajectoryDocument:
    """Plan on the measured cloud in ``world`` through the calibrated waypoints moved into ``world``
    (``T_world_start`` of the observation), with the planner's mode policy ``modes`` (``strict``:
    the video's labels; ``repair``: fly around blocked ground legs). Raises
    PlanningInfeasibleError naming the blocked leg."""
    from tadreamer.frames import Frame
    from tadreamer.io.trajectory import read_trajectory, write_trajectory_files
    from tadreamer.io.waypoints import read_waypoints, waypoints_to_dict
    from tadreamer.planning import plan

    folder = ctx.root / "plan"
    files, options = plan_inputs(ctx, calib_folder, obs.folder, modes)

    def body(outputs: StageOutputs) -> TrajectoryDocument:
        robot = robot_config(ctx)
        start = read_waypoints(calib_folder / "waypoints.json")
        if start.frame is not Frame.START:
            raise InputFileError(
                calib_folder / "waypoints.json", f"is in '{start.frame.value}', expected 'start'"
            )
        world = start.transformed(obs.T_world_start, Frame.WORLD)
        settings = ctx.config.plan
        result = plan(
            obs.measured_in_world(),
            world,
            robot,
            viewpoints=obs.T_world_sensor[:3, 3][None, :],
            imagined=_imagined_in_world(obs, calib_folder),
            modes=modes,
            prefer_ground=settings.prefer_ground,
        )
        document = result.to_document()
        with staged_directory(folder) as tmp:
            write_trajectory_files(
                document,
                tmp / "trajectory.json",
                tmp / "trajectory.csv",
                tmp / "path.bag" if ctx.config.plan.bag else None,
            )
            write_json_atomic(tmp / "waypoints.json", waypoints_to_dict(world))
        outputs.reset()
        outputs.add_files(folder)
        m = result.metrics
        ctx.run.record_stage(
            "plan",
            length_m=m.length_m,
            duration_s=m.duration_s,
            takeoffs=m.takeoffs,
            timing=dict(result.timing),
            warnings=list(result.warnings),
        )
        return read_trajectory(folder / "trajectory.json")

    def describe(doc: TrajectoryDocument) -> str:
        m = doc.metrics
        length, duration = m.get("length_m", 0), m.get("duration_s", 0)
        return f"{length:.1f} m, {duration:.1f} s, {m.get('takeoffs', 0)} take-off(s)"

    return ctx.stage(
        "plan",
        files,
        options,
        body,
        lambda: read_trajectory(folder / "trajectory.json"),
        folder=folder,
        describe=describe,
    )


def replace_prompts(prompts: PromptSet, gen: str) -> PromptSet:
    """``prompts`` with P_gen replaced (a corrective round's generation prompt)."""
    sources = {**prompts.sources, "gen": "pipeline: P_gen + geometric feedback"}
    return dataclasses.replace(prompts, gen=gen, sources=sources)


def _imagined_in_world(obs: Observation, calib_folder: Path) -> PointCloud:
    """The calibrated imagined cloud in ``world``: the planner uses it where the sensor measured no
    ground (behind what it saw), with extra clearance and less trust (docs/planning.md)."""
    from tadreamer.frames import Frame
    from tadreamer.io.calibration import read_calibration
    from tadreamer.io.clouds import read_cloud

    recon = calib_folder.parent / "reconstruct" / "imagined.ply"
    calibration = read_calibration(calib_folder / "calibration.json").calibration
    return calibration.apply_cloud(read_cloud(recon)).transformed(obs.T_world_start, Frame.WORLD)
