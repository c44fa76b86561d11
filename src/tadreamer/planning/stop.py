"""Goals that are objects: where the robot stops when the route ends on or in one.

"Stop at the red box" makes the imagined route end on or in the box, because the video's last
frame is taken at the object. The planner cannot stop there; it has to move that waypoint to
where the body fits, and which free place it picks decides whether the robot ends in front of
the box or beside or behind it.

The rule (:func:`is_object_goal`): the route's **last** waypoint is an object goal when the body
does not fit there because of an obstacle the route runs into: an obstacle column of the ground
band (a ground stop) or an occupied voxel (a flying stop) lies within the clearance the planner
keeps (radius + safety margin) plus a cell, and the nearest such one lies under the stop or ahead
of it (within 60° of the direction the route arrives in; a wall beside it is no object goal).
It is decided on the map alone, so it holds whatever named the object (the instruction, the
VLM's stop, or nothing at all); unknown, rough or steep ground that keeps the body out is not an
object, and the stop is then moved to the nearest free place as any waypoint.

The stop of an object goal (:func:`approach_side_stop`) is the first place where the body fits
on the line from the waypoint back towards the approach, the last earlier waypoint at least 1 m
away horizontally (a landing's descent does not say where the robot came from):
the free pose next to the object on the side the robot comes from, the body's clearance from
it (:func:`next_to_obstacle`: within radius + safety margin plus a cell of the obstacle). When
there is none within ``landing.search_radius``, or the first fit is farther from any obstacle
(rough, unknown or steep ground kept the body out on the way back), the nearest free place is
used, as for any other waypoint.

Moves are never silent (:func:`move_warnings`): a waypoint moved farther than the robot's radius
plus the safety margin (horizontally) is a warning in the plan, its trajectory JSON and the
report, naming the waypoint, the distance, where it went and why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.mapping import PlanningMap
from tadreamer.types import Mode

if TYPE_CHECKING:  # segments imports this module
    from tadreamer.planning.segments import PreparedWaypoint

__all__ = [
    "approach_reference",
    "approach_side_stop",
    "is_object_goal",
    "move_threshold",
    "move_warnings",
    "next_to_obstacle",
]

#: How the stop of an object goal was placed (PreparedWaypoint.placed).
APPROACH_SIDE = "approach side"
NEAREST_FREE = "nearest free place"
#: The approach is judged from a waypoint at least this far (m, horizontally) from the stop.
APPROACH_MIN_M = 1.0
#: An obstacle within this angle (deg) of the direction the route arrives in is ahead of the stop.
AHEAD_DEG = 60.0


def move_threshold(robot: RobotConfig) -> float:
    """How far (m, horizontally) a waypoint may be moved without a warning: radius + safety margin,
    the clearance the planner keeps (the free pose next to an object is that far from it)."""
    return robot.radius + robot.planner.safety_margin


def approach_reference(originals: Sequence[FloatArray], min_distance: float) -> FloatArray | None:
    """The last of ``originals`` (the route's waypoints, the stop last) at least ``min_distance``
    m, and at least ``APPROACH_MIN_M``, from the stop horizontally: where the robot comes from
    (None when all are that close). The waypoints of a landing's descent drift a few decimetres
    about the stop (red-box-2 seed 17: 0.44 m, to the side of the box), so the nearest ones do not
    say which side the robot comes from."""
    min_distance = max(min_distance, APPROACH_MIN_M)
    stop = np.asarray(originals[-1], dtype=np.float64)
    for p in reversed(originals[:-1]):
        q = np.asarray(p, dtype=np.float64)
        if float(np.linalg.norm(q[:2] - stop[:2])) >= min_distance:
            return q
    return None


def _nearest_obstacle(world: PlanningMap, p: FloatArray, reach: float) -> FloatArray | None:
    """The offset (2,) from ``p`` (local) to the nearest obstacle column of the ground band within
    ``reach`` m (a cell's centre is up to half a diagonal from the obstacle it stands for), or None."""
    obstacle = world.band.obstacle
    if obstacle is None or not obstacle.any():
        return None
    grid = world.terrain.grid
    c = grid.index(np.asarray(p, dtype=np.float64)[None, :2])[0]
    k = math.ceil(reach / grid.resolution) + 1
    lo = np.maximum(c - k, 0)
    hi = np.minimum(c + k + 1, np.asarray(grid.shape))
    ii, jj = np.nonzero(obstacle[lo[0] : hi[0], lo[1] : hi[1]])
    if len(ii) == 0:
        return None
    rel = grid.center_of(np.stack([ii + lo[0], jj + lo[1]], axis=1)) - np.asarray(p)[None, :2]
    dist = np.linalg.norm(rel, axis=1)
    i = int(np.argmin(dist))
    return rel[i] if dist[i] <= reach + 0.71 * grid.resolution else None


def is_object_goal(
    world: PlanningMap, p: FloatArray, mode: Mode, robot: RobotConfig, forward: FloatArray
) -> bool:
    """Whether a stop at ``p`` (local) lies in or against an obstacle ahead of it: the nearest
    obstacle within the clearance plus a cell, in the cone of ``AHEAD_DEG`` about the horizontal
    direction ``forward`` the route arrives in (a wall beside the stop is no object it runs into)."""
    reach = move_threshold(robot) + world.terrain.grid.resolution
    u = np.asarray(forward[:2], dtype=np.float64) / max(float(np.linalg.norm(forward[:2])), 1e-12)
    cos_cone = math.cos(math.radians(AHEAD_DEG))
    if mode is Mode.AIR:
        d, grad = world.esdf.query(np.asarray(p, dtype=np.float64)[None])
        towards = -grad[0, :2]  # the distance falls towards the nearest obstacle
        n = float(np.linalg.norm(towards))
        return bool(d[0] < reach and (d[0] <= 0 or (n > 1e-9 and towards @ u >= cos_cone * n)))
    rel = _nearest_obstacle(world, p, reach)
    if rel is None:
        return False
    dist = float(np.linalg.norm(rel))
    return bool(dist <= 0.71 * world.terrain.grid.resolution or rel @ u >= cos_cone * dist)


def next_to_obstacle(world: PlanningMap, q: FloatArray, mode: Mode, robot: RobotConfig) -> bool:
    """Whether a free pose ``q`` (local) is next to an obstacle: within the clearance plus a cell
    of one (the stop of an object goal must be; a first fit farther back along the approach was
    kept out by rough, unknown or steep ground, not by the object)."""
    reach = move_threshold(robot) + world.terrain.grid.resolution
    if mode is Mode.AIR:
        d, _ = world.esdf.query(np.asarray(q, dtype=np.float64)[None])
        return bool(d[0] <= reach)
    return _nearest_obstacle(world, q, reach) is not None


def approach_side_stop(
    p: FloatArray, reference: FloatArray, fits: Callable[[FloatArray], bool], max_distance: float, step: float
) -> FloatArray | None:
    """The first point (3,) on the horizontal line from ``p`` towards ``reference`` (at ``p``'s
    height) where ``fits`` holds, searched every ``step`` m up to ``max_distance`` m (and no
    farther than the reference); None when there is none."""
    d = np.asarray(reference[:2], dtype=np.float64) - p[:2]
    length = float(np.linalg.norm(d))
    if length < 1e-9:
        return None
    u = d / length
    for s in np.arange(step, min(max_distance, length) + 1e-9, step):
        q = np.array([p[0] + s * u[0], p[1] + s * u[1], p[2]])
        if fits(q):
            return q
    return None


def move_warnings(world: PlanningMap, prepared: Sequence[PreparedWaypoint], robot: RobotConfig) -> list[str]:
    """One warning per input waypoint moved farther than :func:`move_threshold` (horizontally)."""
    limit = move_threshold(robot)
    out = []
    last = max((w.index for w in prepared), default=-1)
    for w in prepared:
        if w.inserted or w.moved <= limit:
            continue
        what = "ground" if w.mode is Mode.GROUND else "air"
        why = "the body does not fit there" if w.mode is Mode.GROUND else "it lies in or too near an obstacle"
        head = f"waypoint {w.index} ({what}{', the stop' if w.index == last else ''}) moved {w.moved:.2f} m"
        where = f"from {world.show(w.original)} to {world.show(w.position)}"
        how = f" ({w.placed})" if getattr(w, "placed", "") else ""
        out.append(
            f"{head} {where}{how}, more than the {limit:.2f} m clearance (radius + safety margin): {why}; "
            "the plan goes elsewhere than the route asked"
        )
    return out
