"""Where a robot off its route joins it again on the ground: the first leg of a rebased route.

A re-imagination from a robot that has left its true route (a calibrated route that ran beside
it) imagines the robot going back to the route and on along it
(:mod:`tadreamer.sim.rebase`). Straight to the route's nearest point is what a video model would
show only where a rolling robot can drive that line: on square seed 0 the robot stood at
(5.6, 6.7), beside the ramp, and the nearest point of the route lay on the ramp behind its 0.3 m
side edge; the imagined route crossed the edge, and no plan could follow it. :func:`ground_join`
keeps the nearest point when the straight leg to it is drivable (no terrain step over
:data:`STEP_M` between samples :data:`SPACING_M` apart, nothing within the robot's radius of its
body on the way), else joins at the nearest route sample that is.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tadreamer.frames import FloatArray
from tadreamer.sim.scene import Scene
from tadreamer.types import Mode

__all__ = ["SPACING_M", "STEP_M", "drivable", "ground_join"]

#: A leg is checked every this many metres …
SPACING_M = 0.05
#: … and a height change of more than this (m) between two samples is a step a rolling robot
#: cannot take (31° over a sample; the planner's bounds are 25° and 5 cm of roughness, and the
#: scenarios' ramps and slopes are at most 11°).
STEP_M = 0.03


def drivable(scene: Scene, a: FloatArray, b: FloatArray, radius: float, ride_height: float) -> bool:
    """Whether a rolling robot can drive the straight line from ``a`` to ``b`` (``world``, x-y):
    the ground under it has no step over :data:`STEP_M` per :data:`SPACING_M`, and its body (at
    ``ride_height`` over the ground) stays ``radius`` (m) off every obstacle."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    n = max(2, math.ceil(float(np.hypot(*(b[:2] - a[:2]))) / SPACING_M) + 1)
    f = np.linspace(0.0, 1.0, n)[:, None]
    xy = a[:2] + f * (b[:2] - a[:2])
    z = scene.ground_height(xy[:, 0], xy[:, 1])
    if not np.all(np.isfinite(z)) or float(np.abs(np.diff(z)).max()) > STEP_M:
        return False
    body = np.column_stack([xy, z + ride_height])
    return bool(scene.obstacle_distance(body).min() >= radius)


def ground_join(
    scene: Scene,
    positions: FloatArray,
    modes: tuple[Mode, ...],
    p: FloatArray,
    after: NDArray[np.intp],
    radius: float,
    ride_height: float,
) -> NDArray[np.intp]:
    """The route samples (indices into ``positions``, (N, 3) ``world``) a rolling robot at ``p``
    goes through: ``after`` (those after its nearest point) when the leg to the first of them is
    :func:`drivable` or ends in the air; else every sample from the nearest ground sample it can
    drive straight to; ``after`` unchanged when there is none."""
    if not len(after) or modes[after[0]] is not Mode.GROUND:
        return after  # (a leg to a flight: the robot takes off where it is)
    if drivable(scene, p, positions[after[0]], radius, ride_height):
        return after
    order = np.argsort(np.linalg.norm(positions[:, :2] - np.asarray(p)[:2], axis=1), kind="stable")
    for j in order:
        if modes[j] is Mode.GROUND and drivable(scene, p, positions[j], radius, ride_height):
            return np.arange(int(j), len(positions))
    return after
