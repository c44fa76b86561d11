"""Turning to look: when the rest of the route cannot be planned, face the way it goes first.

A forward-looking ToF sees about ±35° of the robot's heading. A route that leaves the start (or
a stop) at a wide angle runs over ground no frame has measured yet; the planner then has nothing
to roll on (square: the route turns 60° left at the start, and both loops planned nothing, "the
edge of the scan"). A robot that cannot plan turns in place toward the next waypoint, observes on
the way, and plans again on what it now sees. :func:`look_toward` gives that turn as a command the
world executes like any other: position held, yaw on a minimum-jerk profile, mode unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from tadreamer.frames import FloatArray, wrap_angle
from tadreamer.planning.yaw import turn_duration
from tadreamer.types import Mode, Trajectory, Waypoints

__all__ = ["LOOK_MIN_DEG", "LOOK_MIN_M", "look_target", "look_toward"]

#: A turn smaller than this (degrees) shows nothing new: the waypoint is already in view.
LOOK_MIN_DEG = 20.0
#: The waypoint looked at is the first one ahead at least this far (m, x-y) from the robot.
LOOK_MIN_M = 1.0
#: Sample spacing (s) of a turn, as the planner samples its trajectories.
SAMPLE_S = 0.05


def look_target(route: Waypoints, position: FloatArray) -> FloatArray | None:
    """The first waypoint of ``route`` (after its head, the robot) at least :data:`LOOK_MIN_M`
    from ``position`` in x-y; None when every one is nearer."""
    p = np.asarray(position, dtype=np.float64)
    for w in route.items[1:]:
        if float(np.hypot(*(w.position[:2] - p[:2]))) >= LOOK_MIN_M:
            return np.asarray(w.position, dtype=np.float64)
    return None


def look_toward(
    position: FloatArray, yaw: float, target: FloatArray, mode: Mode, max_yaw_rate: float
) -> Trajectory | None:
    """An in-place turn from ``yaw`` to face ``target`` (x-y) at ``position``, time from 0, peak
    rate ``max_yaw_rate`` (rad/s); None when the turn is under :data:`LOOK_MIN_DEG`."""
    p = np.asarray(position, dtype=np.float64)
    d = np.asarray(target, dtype=np.float64)[:2] - p[:2]
    delta = float(wrap_angle(math.atan2(d[1], d[0]) - yaw))
    if abs(delta) < math.radians(LOOK_MIN_DEG):
        return None
    duration = max(turn_duration(delta, max_yaw_rate), 2 * SAMPLE_S)
    tau = np.unique(np.concatenate([np.arange(0.0, duration, SAMPLE_S), [duration]]))
    u = tau / duration
    s = u**3 * (10 - 15 * u + 6 * u**2)
    n = len(tau)
    zeros = np.zeros((n, 3))
    return Trajectory(
        tau, np.repeat(p[None, :], n, axis=0), zeros, zeros.copy(), yaw + delta * s, (mode,) * n, (None,) * n
    )
