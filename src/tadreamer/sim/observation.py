"""Write a scenario's observation (what the robot would record) and its ground truth to a folder.

The folder is an observation folder like the one ``tadreamer extract`` writes from a bag, written
by the same writer (:class:`tadreamer.io.observation.ObservationWriter`, ``source="sim"``), so sim
and real data share one contract and one reader::

    frames/NNNNNN.png   RGB observation clip (the robot standing at its start pose)
    frames.json         frame files, stamps (ns) and times (s)
    camera.json         RGB intrinsics
    measured.ply        ToF cloud in its sensor frame ``tof`` (attributes label, instance, confidence)
    measured_start.ply  the same cloud in ``start``
    measured.json       the cloud's frame_id, stamp, fields
    observation.json    T_start_sensor (the ToF shares the camera's optical centre and axes, "given"),
                        T_world_start (the simulated odometry at the first frame, exact)
    instruction.txt     the language instruction

and the simulator's extras, beside them:

    tof_depth.npy       ToF depth image, float32 m, 0 = no return
    tof_depth.png       the same, 16-bit PNG in millimetres
    tof_confidence.npy  ToF confidence 0–100, float32
    tof_camera.json     ToF intrinsics, pose in ``start`` (T_start_tof) and noise model
    odometry.json       body poses at the frame times (``world``)
    scenario.json       ground truth: start pose, expected modes, route, labels
    route_world.json    ground-truth route (Waypoints JSON, ``world``)
    route_start.json    the same route in ``start``

and, with an imagined candidate (:func:`write_imagination`), ``imagine/candidate.mp4`` with its
JSON and, given its :class:`~tadreamer.sim.sidecar.CandidateSpec`, the sidecar
``imagine/candidate.sim.json`` the sim reconstruction backend reads. The reconstruct stage's files
are not the simulator's to write (it may not import the stage): a caller passes ``extra_writer``,
which runs inside the staged folder (``tadreamer sim render --imagine`` writes ``reconstruct/``
this way). Every JSON says ``"source": "sim"``. The folder is built in a temp sibling and renamed
at the end, so a failure never leaves a half-written folder.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import Frame, invert_transform, quaternion_from_rotation
from tadreamer.io.atomic import write_json_atomic
from tadreamer.io.observation import ObservationWriter
from tadreamer.io.odometry import ODOMETRY_FILE, OdometryLog, write_odometry
from tadreamer.io.tof import TofImage, write_tof
from tadreamer.io.waypoints import waypoints_to_dict
from tadreamer.sim.camera import CameraConfig, body_pose, camera_pose
from tadreamer.sim.imagination import Imagination
from tadreamer.sim.odometry import OdometryConfig, simulate_odometry
from tadreamer.sim.render import render
from tadreamer.sim.scenarios import Scenario
from tadreamer.sim.sidecar import CandidateSpec, write_sidecar
from tadreamer.sim.tof import ToFConfig, ToFMeasurement, measure

__all__ = [
    "ObservationConfig",
    "ObservationSummary",
    "write_imagination",
    "write_observation",
]


@dataclass(frozen=True)
class ObservationConfig:
    """The observation clip: ``frames`` images ``interval_s`` apart, the robot at its start pose
    with its head swaying ``sway_deg`` (so the clip is not a still)."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    tof: ToFConfig = field(default_factory=ToFConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    frames: int = 5
    interval_s: float = 0.25
    sway_deg: float = 1.5

    def __post_init__(self) -> None:
        if self.frames < 1 or self.interval_s <= 0:
            raise ValidationError(
                f"need frames >= 1 and interval_s > 0, got {self.frames}, {self.interval_s}"
            )


@dataclass(frozen=True)
class ObservationSummary:
    """What was written: the folder, file count, measured points and valid ToF pixels."""

    out: Path
    files: int
    measured_points: int
    tof_valid_pixels: int


def write_observation(
    scenario: Scenario,
    out: str | Path,
    *,
    seed: int = 0,
    config: ObservationConfig | None = None,
    force: bool = False,
    imagination: Imagination | None = None,
    candidate_spec: CandidateSpec | None = None,
    extra_writer: Callable[[Path], None] | None = None,
) -> ObservationSummary:
    """Render and write the observation artifacts of ``scenario`` into ``out`` (see module doc).

    ``imagination`` (+ its ``candidate_spec`` for the sidecar) adds ``imagine/``; ``extra_writer``
    is called with the staged folder after everything else, before it is renamed into place.
    """
    cfg = config or ObservationConfig()
    rng = np.random.default_rng(seed)
    out_dir = Path(out)
    K = cfg.camera.intrinsics
    T_ws = scenario.T_world_start
    start_pos, start_yaw = T_ws[:3, 3], math.atan2(T_ws[1, 0], T_ws[0, 0])
    times = np.arange(cfg.frames) * cfg.interval_s
    period = max(float(times[-1]), 1e-9)
    sway = np.radians(cfg.sway_deg) * np.sin(2.0 * np.pi * times / period)
    bodies = np.stack([body_pose(start_pos, start_yaw + a) for a in sway])
    with ObservationWriter(out_dir, source="sim", force=force) as obs:
        tmp = obs.folder
        # 1. RGB clip.
        obs.describe_frames(kind="color", frame_id="camera", encoding="rgb8")
        stamps = [round(float(t) * 1e9) for t in times]
        for T_wb, stamp in zip(bodies, stamps, strict=True):
            obs.add_frame(render(scenario.scene, K, camera_pose(T_wb)).rgb, stamp)
        obs.set_camera(
            K, frame_id="camera", mounting="optical centre at the body origin, looking along body +x, level"
        )
        # 2. ToF frame from the start pose, in its own optical frame (it shares the camera's).
        T_world_cam0 = camera_pose(bodies[0])
        tof = measure(scenario.scene, camera_pose(T_ws), cfg.tof, rng)
        in_tof = tof.cloud_in(invert_transform(tof.T_world_sensor), Frame.SENSOR)
        obs.set_measured(in_tof, frame_id="tof", stamp_ns=stamps[0])
        obs.set_extrinsics(
            invert_transform(T_world_cam0) @ tof.T_world_sensor,
            "given",
            "simulator: the ToF shares the RGB camera's optical centre and axes",
        )
        _write_tof(tmp, tof, T_ws, cfg.tof)
        # 3. Odometry (the first estimate is exact: the map is anchored there), instruction, ground truth.
        est = simulate_odometry(bodies, cfg.odometry, rng)
        obs.set_world(
            est[0], "odometry", frame_id="world", detail="simulated odometry at the first frame (exact)"
        )
        write_odometry(
            tmp / ODOMETRY_FILE,
            OdometryLog(
                "sim", "world", "body", 0, stamps,
                [T[:3, 3] for T in est], [quaternion_from_rotation(T[:3, :3]) for T in est],
            ),
        )  # fmt: skip
        obs.set_instruction(scenario.instruction)
        write_json_atomic(tmp / "scenario.json", {**scenario.to_dict(), "seed": seed})
        routes = {"route_world.json": scenario.route, "route_start.json": scenario.route_in_start}
        for name, route in routes.items():  # the ground truth, labelled like every sim file
            write_json_atomic(tmp / name, {**waypoints_to_dict(route), "source": "sim"})
        if imagination is not None:
            write_imagination(tmp, imagination, candidate_spec)
        if extra_writer is not None:
            extra_writer(tmp)
    files = sum(1 for p in out_dir.rglob("*") if p.is_file())
    return ObservationSummary(out_dir, files, len(tof.cloud), int(tof.valid.sum()))


def _write_tof(folder: Path, tof: ToFMeasurement, T_world_start: np.ndarray, cfg: ToFConfig) -> None:
    T_start_tof = invert_transform(T_world_start) @ tof.T_world_sensor
    image = TofImage(
        tof.depth, tof.intrinsics, T_start_tof, tof.confidence, "sim", "tof", {"model": dict(cfg.__dict__)}
    )
    write_tof(folder, image)


def write_imagination(
    folder: str | Path, imagination: Imagination, spec: CandidateSpec | None = None
) -> None:
    """Write a simulated candidate like a video backend would: ``imagine/candidate.json`` and,
    when the clip was rendered, ``imagine/candidate.mp4`` (at the clip's frame rate) with, given
    ``spec``, its sidecar ``imagine/candidate.sim.json``."""
    root = Path(folder) / "imagine"
    root.mkdir(parents=True, exist_ok=True)
    meta = imagination.to_dict()
    if imagination.frames is not None:
        from tadreamer.io.video import write_video

        times = imagination.video_times
        fps = 1.0 / float(times[1] - times[0]) if times is not None and len(times) > 1 else 16.0
        write_video(root / "candidate.mp4", imagination.frames, fps=fps)
        meta["video"] = "candidate.mp4"
        if spec is not None:
            write_sidecar(root / "candidate.mp4", spec)
            meta["sidecar"] = "candidate.sim.json"
    elif spec is not None:
        raise ValidationError("a candidate sidecar needs the rendered clip (simulate with render_video=True)")
    write_json_atomic(root / "candidate.json", meta)
