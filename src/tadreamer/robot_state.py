"""What a robot reports to the mission loop (its state, an observation, what an execution did)
and what an imagine round gives it.

Shared by the loop (:mod:`tadreamer.mission`) and every world that implements its interface (the
simulator, a bag replay, a ROS node), so it lives in the core: a world need not import the loop.
Every pose and state is the robot's *estimate* in ``world`` (its odometry frame); ground truth,
where a world has it, stays inside that world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, Frame, as_transform, transform_points
from tadreamer.types import Mode, ModeTimeline, PointCloud, Reconstruction, parse_mode

__all__ = ["Execution", "Imagination", "RobotState", "Sensing"]


@dataclass(frozen=True, eq=False)
class RobotState:
    """Where the robot believes it is: robot clock ``t`` (s), ``position`` and ``velocity`` (3,)
    in ``world`` (m, m/s), ``yaw`` (rad) and the locomotion ``mode``."""

    t: float
    position: FloatArray
    velocity: FloatArray
    yaw: float
    mode: Mode

    def __post_init__(self) -> None:
        for name in ("position", "velocity"):
            v = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValidationError(f"robot state {name} must be 3 finite values, got {v.tolist()}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "mode", parse_mode(self.mode))
        object.__setattr__(self, "t", float(self.t))
        object.__setattr__(self, "yaw", float(self.yaw))


@dataclass(frozen=True, eq=False)
class Sensing:
    """One observation: ``stamp`` (s, robot clock) of the ToF frame; ``cloud`` its returns in the
    sensor's own frame (:attr:`Frame.SENSOR`); ``T_world_body`` (4, 4) the odometry's estimate of
    the body pose at the stamp (FLU axes, origin at the camera centre: the ``start`` convention,
    so the first observation's is ``T_world_start``); ``T_body_sensor`` (4, 4) the ToF's
    extrinsics; ``state`` the robot's estimated state; ``image`` the RGB frame (H, W, 3) uint8, or
    None when the world has no camera."""

    stamp: float
    cloud: PointCloud
    T_world_body: FloatArray
    T_body_sensor: FloatArray
    state: RobotState
    image: NDArray[np.uint8] | None = None

    def __post_init__(self) -> None:
        if self.cloud.frame is not Frame.SENSOR:
            raise ValidationError(f"an observed cloud must be in the 'sensor' frame, not {self.cloud.frame}")
        object.__setattr__(self, "T_world_body", as_transform(self.T_world_body, "T_world_body"))
        object.__setattr__(self, "T_body_sensor", as_transform(self.T_body_sensor, "T_body_sensor"))

    @property
    def T_world_sensor(self) -> FloatArray:
        return np.asarray(self.T_world_body @ self.T_body_sensor)

    @property
    def origin(self) -> FloatArray:
        """The sensor's origin in ``world`` (3,)."""
        return np.asarray(self.T_world_sensor[:3, 3])

    def cloud_in_world(self) -> FloatArray:
        """The returns (N, 3) in ``world`` through the odometry's pose estimate."""
        return transform_points(self.T_world_sensor, self.cloud.points)


@dataclass(frozen=True, eq=False)
class Execution:
    """What the tracking controller did: states (estimates, ``world``) at times ``t`` (N,) with
    ``position`` (N, 3) and ``modes``; ``stopped`` says why it ended before ``until`` (e.g.
    ``"collision"``), None when it got there."""

    t: FloatArray
    position: FloatArray
    modes: tuple[Mode, ...]
    final: RobotState
    stopped: str | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        p = np.asarray(self.position, dtype=np.float64).reshape(-1, 3)
        if len(p) != len(t) or len(self.modes) != len(t):
            raise ValidationError(
                f"an execution has {len(t)} times, {len(p)} positions, {len(self.modes)} modes"
            )
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", p)


@dataclass(frozen=True, eq=False)
class Imagination:
    """One imagine round's result: the reconstruction of the chosen video (its first camera is the
    current ``start``), the mode timeline on the video's clock, and the real camera's hfov (rad)
    when known. ``source`` names what produced it ("sim" for the simulator)."""

    reconstruction: Reconstruction
    timeline: ModeTimeline
    camera_hfov: float | None
    source: str
    videos: int = 1
