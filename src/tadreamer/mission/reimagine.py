"""Re-imagination: a new imagine round from where the robot is, when the old one no longer serves.

Three things void an imagination mid-mission: the rest of the route cannot be planned on what is
now measured (no plan, and nothing left of the executing command to follow), the re-calibration
is voided (a ``must_not_use`` warning: the imagined cloud no longer fits the grown map), or the
plans make no progress along the route (``[mission] stall_iterations`` iterations in a row,
:mod:`tadreamer.mission.progress`). Then, within the ``max_reimaginations`` budget,
:func:`reimagine_here` brings the robot to rest on the path it is executing, observes (frame,
cloud, odometry pose), imagines the route again from that observation and the instruction, and
gives back an :class:`ImaginedRoute`: the new imagination fused in its own first camera's frame
(the current ``start``), and the odometry pose that moves it into ``world``. The loop replaces the
remaining route with it and calibrates it cold against the part of the map in that camera's view
at its next iteration.

Every round is a :class:`Reimagination` (when, why, videos spent, seconds, a failure's message);
:class:`ReimaginationSpend` counts them against the budget and says why when it is spent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tadreamer.errors import TadreamerError, ValidationError
from tadreamer.frames import FloatArray
from tadreamer.mission.measured_map import MapUpdate, MeasuredMap
from tadreamer.mission.world import Imagination, Imaginer, World
from tadreamer.reconstruct import fuse_reconstruction, reconstruction_waypoints
from tadreamer.robot_state import Execution, RobotState
from tadreamer.types import PointCloud, Trajectory, Waypoints

__all__ = [
    "ImaginedRoute",
    "Reimagination",
    "ReimaginationSpend",
    "Reimagined",
    "reimagine_here",
    "why_reimagine",
]


@dataclass(frozen=True, eq=False)
class ImaginedRoute:
    """What the loop takes from one imagination: the fused imagined cloud and the route's
    waypoints (both in the imagination's ``start``: its first camera), the image hfov (rad), and
    ``T_world_start``, the odometry pose of the observation it was imagined from."""

    imagination: Imagination
    T_world_start: FloatArray
    fused: PointCloud
    route_start: Waypoints
    image_hfov: float

    @classmethod
    def of(cls, imagination: Imagination, T_world_start: FloatArray) -> ImaginedRoute:
        """Fuse ``imagination`` (stride 2, as the loop's first) and take its waypoints."""
        recon = imagination.reconstruction
        fused = fuse_reconstruction(recon, stride=2)
        if len(fused) == 0:
            raise ValidationError("the imagined reconstruction has no valid depth")
        route = reconstruction_waypoints(recon, imagination.timeline)
        hfov = float(recon.intrinsics[0].hfov)
        return cls(imagination, np.asarray(T_world_start, dtype=np.float64), fused, route, hfov)


@dataclass(frozen=True, eq=False)
class Reimagination:
    """One re-imagination round: at iteration ``iteration`` and robot time ``t`` (s), from
    ``position`` (``world``), for ``reason``; ``videos`` generated, wall ``seconds`` (bringing the
    robot to rest included), the imagination's ``source``, and ``error`` when it produced nothing
    usable (the mission goes on as without it). ``route`` is the new imagination when it worked."""

    iteration: int
    t: float
    position: FloatArray
    reason: str
    videos: int
    seconds: float
    source: str | None
    error: str | None = None
    route: ImaginedRoute | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "iteration": self.iteration,
            "t": self.t,
            "position": [float(v) for v in self.position],
            "reason": self.reason,
            "videos": self.videos,
            "seconds": self.seconds,
            "source": self.source,
            "error": self.error,
            "waypoints": None if self.route is None else len(self.route.route_start),
        }


@dataclass(frozen=True)
class ReimaginationSpend:
    """The re-imaginations so far against ``[mission] max_reimaginations`` (``limit``), and the
    videos of the mission's first imagination (``initial_videos``)."""

    limit: int
    initial_videos: int = 0
    rounds: tuple[Reimagination, ...] = field(default_factory=tuple)

    @property
    def count(self) -> int:
        return len(self.rounds)

    @property
    def left(self) -> int:
        return max(0, self.limit - self.count)

    @property
    def videos(self) -> int:
        return sum(r.videos for r in self.rounds)

    @property
    def seconds(self) -> float:
        return float(sum(r.seconds for r in self.rounds))

    def plus(self, round_: Reimagination) -> ReimaginationSpend:
        return ReimaginationSpend(self.limit, self.initial_videos, (*self.rounds, round_))

    def exhausted(self) -> str:
        """Why no re-imagination is made (for a decision or a note)."""
        if self.limit == 0:
            return "re-imagination is off (max_reimaginations = 0)"
        return f"the re-imagination budget is spent ({self.count} of max_reimaginations = {self.limit})"

    def to_dict(self) -> dict[str, Any]:
        return {
            "count": self.count,
            "max": self.limit,
            "videos": self.videos,
            "seconds": self.seconds,
            "reasons": [r.reason for r in self.rounds],
            "rounds": [r.to_dict() for r in self.rounds],
        }


def why_reimagine(no_plan: str | None, voided: str | None, stuck: str | None = None) -> str | None:
    """The reason for a new imagine round, None when the current imagination still serves:
    ``no_plan`` (the route ahead cannot be planned and no command is left to follow),
    ``voided`` (the re-calibration's voiding warnings) or ``stuck`` (the plans make no progress
    along the route, :meth:`~tadreamer.mission.progress.RouteProgress.stuck`)."""
    if no_plan is not None:
        return f"the route ahead cannot be planned on the measured map ({no_plan})"
    if voided is not None:
        return f"the calibration is voided ({voided})"
    if stuck is not None:
        return f"the plans make no progress along the route ({stuck})"
    return None


@dataclass(frozen=True, eq=False)
class Reimagined:
    """What :func:`reimagine_here` leaves: the round's record, the robot's state at rest, the
    map with the new frame, its update, and whether bringing the robot to rest collided."""

    record: Reimagination
    state: RobotState
    measured: MeasuredMap
    update: MapUpdate
    collision: bool


def reimagine_here(
    world: World,
    imaginer: Imaginer,
    instruction: str,
    *,
    stopping: Trajectory | None,
    measured: MeasuredMap,
    state: RobotState,
    iteration: int,
    reason: str,
    executed: list[Execution],
) -> Reimagined:
    """Bring the robot to rest along ``stopping`` (the braking piece of its command; None: it is
    at rest), observe, add the frame to ``measured`` and imagine from that observation. A failed
    imagination (a backend error, no usable video, no depth) is recorded with its message."""
    started = time.perf_counter()
    update = MapUpdate(0, 0, 0, len(measured))
    if stopping is not None and len(stopping) >= 2:
        execution = world.execute(stopping, float(stopping.t[-1]))
        executed.append(execution)
        state = execution.final
        if execution.stopped == "collision":
            record = Reimagination(
                iteration, float(state.t), np.asarray(state.position), reason, 0,
                time.perf_counter() - started, None, "the robot collided while coming to rest",
            )  # fmt: skip
            return Reimagined(record, state, measured, update, True)
    seen = world.observe()
    measured, update = measured.add(seen.cloud_in_world(), seen.origin)
    state = seen.state
    route: ImaginedRoute | None = None
    videos, source, error = 0, None, None
    try:
        imagination = imaginer.imagine(seen, instruction)
        videos, source = imagination.videos, imagination.source
        route = ImaginedRoute.of(imagination, seen.T_world_body)
    except TadreamerError as exc:
        error = str(exc)
    record = Reimagination(
        iteration, float(state.t), np.asarray(state.position), reason, videos,
        time.perf_counter() - started, source, error, route,
    )  # fmt: skip
    return Reimagined(record, state, measured, update, False)
