"""The clearance a plan keeps per mode: the body's radius plus what the tracking controller adds.

A robot follows its plan within a bound (``ground.tracking_error`` across the heading while
rolling, ``air.tracking_error`` in position while flying: the sim world's tracking model states
5 cm and 8 cm), so a path that keeps only the radius from an obstacle lets the executed body touch
it. The hard check, the optimiser's clearance cost and the guides' searches all use these two
numbers, so a plan keeps the bound as well; with both bounds 0 (the default) they are the radius
and the radius plus the safety margin, as before.
"""

from __future__ import annotations

from tadreamer.planning.config import RobotConfig
from tadreamer.types import Mode

__all__ = ["body_clearance", "safe_clearance", "tracking_error"]


def tracking_error(robot: RobotConfig, mode: Mode) -> float:
    """The tracking controller's bound (m) in ``mode``."""
    return float(robot.ground.tracking_error if mode is Mode.GROUND else robot.air.tracking_error)


def body_clearance(robot: RobotConfig, mode: Mode) -> float:
    """The least distance (m) a planned path keeps from obstacles in ``mode``: the radius plus
    the tracking bound (the hard check's limit)."""
    return float(robot.radius) + tracking_error(robot, mode)


def safe_clearance(robot: RobotConfig, mode: Mode) -> float:
    """The distance (m) the optimiser aims to keep in ``mode``: :func:`body_clearance` plus the
    planner's safety margin."""
    return body_clearance(robot, mode) + float(robot.planner.safety_margin)
