"""The world the mission loop talks to: two calls, as a robot offers them.

``observe()`` gives what the robot senses now (an RGB frame, a ToF cloud in the sensor's frame
with its stamp, and the odometry's pose estimate); ``execute(trajectory, until)`` follows a
trajectory with the robot's own tracking controller up to a time on it and gives back the states
it reached. A simulator, a recorded bag or a ROS node each implement it (:class:`World`); the loop
never asks which one it has (the package never imports :mod:`tadreamer.sim`).

The records a world returns (:class:`RobotState`, :class:`Sensing`, :class:`Execution`) live in
the core (:mod:`tadreamer.robot_state`), so a world implements this without importing the loop.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from tadreamer.robot_state import Execution, Imagination, RobotState, Sensing
from tadreamer.types import Trajectory

__all__ = ["Execution", "Imagination", "Imaginer", "RobotState", "Sensing", "World"]


@runtime_checkable
class World(Protocol):
    """A robot in a world: sense now, or follow a trajectory up to a time on it."""

    def observe(self) -> Sensing:
        """The robot's observation at its current state."""
        ...

    def execute(self, trajectory: Trajectory, until: float) -> Execution:
        """Track ``trajectory`` (``world``, its own time axis from its first sample) up to
        ``until`` seconds on it (its end when larger) and give back the states reached."""
        ...


class Imaginer(Protocol):
    """Imagines the route from an observation and the instruction (generate, judge, reconstruct)."""

    def imagine(self, observation: Sensing, instruction: str) -> Imagination: ...
