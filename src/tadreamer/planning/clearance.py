"""The clearance a plan keeps per mode: the body's radius plus what the tracking controller adds.

A robot follows its plan within a bound (``ground.tracking_error`` across the heading while
rolling, ``air.tracking_error`` in position while flying: the sim world's tracking model states
5 cm and 8 cm), so a path that keeps only the radius from an obstacle lets the executed body touch
it (red-box-1+box seed 3 passed the box that arrived at the bare radius plus 3 cm, and the 5 cm
tracking error took the body to 0.19 m of it). :func:`body_clearance`, the radius plus the bound,
is what the hard check demands of every sample, and what the guides' searches and the warm
start's check fall back to through a tight passage; :func:`safe_clearance`, what the optimiser
aims at, is the radius plus the larger of the safety margin and the bound (the default margin,
0.1 m, already covers the sim's bounds, so the plans it made stay as they were wherever they kept
the bound). With both bounds 0 (the default) everything is as before.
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
    """The distance (m) the optimiser aims to keep in ``mode``: the radius plus the larger of the
    planner's safety margin and the tracking bound."""
    return float(robot.radius) + max(float(robot.planner.safety_margin), tracking_error(robot, mode))
