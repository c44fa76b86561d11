"""The mission's files in a run folder (written as each iteration ends, atomically)::

    RUN/observation/                the first observation, as the loop saw it (frame, ToF cloud, poses)
    RUN/mission/iter-K/iteration.json   where it began, why it stopped, seconds per step, notes
                      map.json          the map update (returns, new voxels, dropped, size)
                      calibration.json  the re-calibration (how: cold / warm) and its Calibration
                      waypoints.json    the route still ahead, in ``world``
                      trajectory.json   the plan (the trajectory JSON contract), when there was one
    RUN/mission/executed.json       {"frame": "world", "samples": [{"t", "position", "mode"}]}
    RUN/mission/summary.json        the outcome, counts, timings, config
    RUN/mission/map.ply             the measured map at the end (``world``, each point's viewpoint index)
    RUN/mission/map.json            its voxel, size, frames and the viewpoints (sensor origins, ``world``)

A crash loses at most the iteration in progress.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tadreamer.io.atomic import write_json_atomic
from tadreamer.io.clouds import write_cloud
from tadreamer.io.observation import ObservationWriter
from tadreamer.io.trajectory import write_trajectory
from tadreamer.io.waypoints import waypoints_to_dict
from tadreamer.mission.loop import Iteration, MissionResult
from tadreamer.robot_state import Execution, Sensing
from tadreamer.types import Intrinsics, PointCloud, Trajectory

__all__ = [
    "FirstObservationRecorder",
    "executed_document",
    "write_first_observation",
    "write_iteration",
    "write_result",
]


def write_iteration(run: Path, iteration: Iteration) -> Path:
    """``RUN/mission/iter-K/`` for one iteration record; returns the folder."""
    folder = run / "mission" / f"iter-{iteration.index}"
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / "iteration.json", _clean(iteration.to_dict()))
    write_json_atomic(folder / "map.json", iteration.map_update.to_dict())
    if iteration.recalibration is not None:
        write_json_atomic(folder / "calibration.json", _clean(iteration.recalibration.to_dict()))
    if iteration.route is not None:
        write_json_atomic(folder / "waypoints.json", waypoints_to_dict(iteration.route))
    if iteration.plan is not None:
        write_trajectory(folder / "trajectory.json", iteration.plan.to_document())
    return folder


def executed_document(result: MissionResult) -> dict[str, Any]:
    """The executed.json contract: every executed state (the robot's estimates) in ``world``."""
    t, p, modes = result.executed_samples()
    return {
        "frame": "world",
        "samples": [
            {"t": float(ti), "position": [float(v) for v in pi], "mode": m.value}
            for ti, pi, m in zip(t, p, modes, strict=True)
        ],
    }


def write_result(run: Path, result: MissionResult, extra: dict[str, Any] | None = None) -> None:
    """``executed.json``, ``summary.json`` (plus ``extra`` keys) and ``map.ply`` of a finished mission."""
    folder = run / "mission"
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / "executed.json", executed_document(result), indent=None)
    write_json_atomic(folder / "summary.json", _clean({**result.summary(), **(extra or {})}))
    write_cloud(folder / "map.ply", result.measured.cloud())
    m = result.measured
    write_json_atomic(
        folder / "map.json",
        {
            "frame": "world",
            "voxel_m": m.voxel,
            "points": len(m),
            "frames": m.updates,
            "viewpoints": [[float(v) for v in p] for p in m.viewpoints],
        },
    )


def write_first_observation(out: Path, first: Sensing, instruction: str, camera: Intrinsics | None) -> None:
    """The first observation as an observation folder (one frame, the ToF cloud in its sensor
    frame, the extrinsics and ``T_world_start`` from the odometry): what the loop started from."""
    from tadreamer.frames import M_START_CAM

    T_cam_sensor = np.eye(4)
    T_cam_sensor[:3, :3] = M_START_CAM.T
    T_cam_sensor = T_cam_sensor @ first.T_body_sensor
    with ObservationWriter(out, source="mission") as obs:
        obs.describe_frames(kind="color", frame_id="camera")
        image = first.image if first.image is not None else np.zeros((2, 2, 3), dtype=np.uint8)
        obs.add_frame(image, round(first.stamp * 1e9))
        if camera is not None:
            obs.set_camera(camera)
        obs.set_measured(PointCloud(first.cloud.points, {}, first.cloud.frame), frame_id="tof", stamp_ns=0)
        obs.set_extrinsics(T_cam_sensor, "given", "the world's ToF mounting")
        obs.set_world(first.T_world_body, "odometry", detail="the first odometry estimate")
        obs.set_instruction(instruction)


class FirstObservationRecorder:
    """A world that also writes its first observation to ``out`` (``write_first_observation``):
    what `tadreamer mission --bag` and `tadreamer ros` keep of the frame the loop started from."""

    def __init__(self, world: Any, out: Path, instruction: str, camera: Intrinsics | None) -> None:
        self.world, self.out, self.instruction, self.camera = world, out, instruction, camera
        self.written = False

    def observe(self) -> Sensing:
        seen: Sensing = self.world.observe()
        if not self.written:
            self.written = True
            write_first_observation(self.out, seen, self.instruction, self.camera)
        return seen

    def execute(self, trajectory: Trajectory, until: float) -> Execution:
        result: Execution = self.world.execute(trajectory, until)
        return result


def _clean(value: Any) -> Any:
    """JSON-safe: NaN and inf become None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value
