"""Floor no return fell on, where the sensor's rays saw the space above it empty.

A forward-looking ToF does not see the floor just in front of a rolling robot: from the sim's
0.25 m camera height and its 27.5° lower field edge the first floor returns lie 0.48 m ahead,
while the planner's start footprint covers 0.4 m. After a landing, or a turn in place, that ring
was in no frame, and on red-box-2 seed 0 it closed the robot in: it had landed 1.18 m short of the
stop (the floor under the hover over the stop was in no frame either, and the planner keeps a
landing on measured floor), turned toward the stop, and every replan said "segment 0 (ground) is
blocked: the 0 m² the robot can reach from the start are closed off by unmapped ground".

The rays that measured the floor beyond the ring crossed the space above it: every voxel of a
column there between ``ground.max_step`` above the floor and the top of the robot's body was seen
empty (the map's ``seen_free``), so nothing the robot could hit stands in it; at 0.4 m ahead the
lowest ray is 4 cm above the floor. :func:`seen_floor` gives such columns a floor at the measured
floor's level when all of this holds (tolerance :data:`FLOOR_TOL_M`):

- no measured return lies in the column (what was measured stays as it is: a landing or a
  ground leg is never put on an obstacle's top);
- the measured ground within :data:`LEVEL_REACH_M` lies on one plane (RMS at most the tolerance,
  at least half of it within twice the tolerance): the measured floor fixes the level;
- no measured return there lies more than :data:`BELOW_M` below that plane (a pit, a lower floor).

What this cannot see is a hole narrower than the ring; the floor beyond it was measured at the
same level. Under a hovering robot the rays never come that low (the lowest pass 0.5 m above
the floor there on red-box-2), so a landing is still only put on measured floor. The loop uses
it only when a plan failed (:func:`with_floor` adds the points to the map, each with a
zero-length ray: its viewpoint at the point itself, so it carves no free space and is not seen
from below), so every plan that worked before is the same.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import TadreamerError
from tadreamer.frames import FloatArray, Frame
from tadreamer.mission.hidden import not_hidden
from tadreamer.mission.maps import MapBuilds
from tadreamer.mission.measured_map import MeasuredMap
from tadreamer.planning import RobotConfig, build_map, plan
from tadreamer.planning.mapping import PlanningMap
from tadreamer.planning.planner import PlanResult
from tadreamer.types import Mode, PointCloud, Trajectory, Waypoints

__all__ = ["BELOW_M", "FLOOR_TOL_M", "LEVEL_REACH_M", "plan_with_seen_floor", "seen_floor", "with_floor"]

#: The tolerance (m) of the floor plane: RMS residual of its inliers, and half the inlier band.
FLOOR_TOL_M = 0.05
#: The measured ground this near (m, x-y) the places asked about fixes the floor's level.
LEVEL_REACH_M = 4.0
#: A measured return this far (m) below the floor plane contradicts a flat floor.
BELOW_M = 0.2
#: Fewer ground points than this: no plane, no floor.
MIN_POINTS = 30


def seen_floor(
    world: PlanningMap, robot: RobotConfig, around: FloatArray, reach: float
) -> tuple[FloatArray, str | None]:
    """Floor points (M, 3, ``world``; 2 × 2 per cell) for the columns of ``world`` within ``reach``
    (m, x-y) of the points ``around`` (K, 3, ``world``) that hold no measured return and were seen
    empty above the floor (see the module docstring), and a note saying what was taken or why
    nothing was (None: no such column)."""
    none = np.zeros((0, 3))
    if world.seen_free is None or len(around) == 0:
        return none, None
    grid = world.terrain.grid
    here = world.to_local(np.asarray(around, dtype=np.float64).reshape(-1, 3))
    centres = grid.center_of(np.argwhere(np.ones(grid.shape, dtype=bool)))
    near = _within(centres, here, reach)
    measured = np.zeros(grid.shape, dtype=bool)
    for pts in (world.ground_points, world.obstacle_points, world.overhead_points):
        if len(pts):
            idx = grid.index(pts)
            measured[idx[:, 0], idx[:, 1]] = True
    cand = near.reshape(grid.shape) & ~measured & ~world.terrain.observed  # (observed: the start's footprint)
    if not cand.any():
        return none, None
    where = "(" + ", ".join(f"{v:.2f}" for v in world.to_world(here[0])[:2]) + ")"
    ground = world.ground_points[_within(world.ground_points, here, LEVEL_REACH_M)]
    plane = _plane(ground)
    if plane is None:
        return none, f"unmeasured floor near {where}: the measured ground around it is no plane"
    returns = np.concatenate([world.ground_points, world.obstacle_points])
    returns = returns[_within(returns, here, LEVEL_REACH_M)]
    deep = returns[:, 2] < _height(plane, returns) - BELOW_M
    if deep.any():
        return none, (
            f"unmeasured floor near {where}: {int(deep.sum())} measured returns lie more than "
            f"{BELOW_M:g} m below the measured floor"
        )
    cells = np.argwhere(cand)
    xy = grid.center_of(cells)
    floor = _height(plane, xy)
    empty = _seen_empty(world, robot, cells, floor)
    cells, xy, floor = cells[empty], xy[empty], floor[empty]
    if len(cells) == 0:
        return none, None
    res = grid.resolution
    sub = np.array([[-0.25, -0.25], [-0.25, 0.25], [0.25, -0.25], [0.25, 0.25]]) * res
    pts_xy = (xy[:, None, :] + sub[None]).reshape(-1, 2)
    pts = np.column_stack([pts_xy, _height(plane, pts_xy)])
    note = (
        f"{len(cells)} floor cells near {where} no return fell on, but seen empty above the floor, "
        f"taken as floor at the measured floor's level (z {float(np.median(world.to_world(pts)[:, 2])):+.2f} "
        "m, "
        f"a plane through the measured ground within {LEVEL_REACH_M:g} m, {FLOOR_TOL_M:g} m RMS at most)"
    )
    return world.to_world(pts), note


def with_floor(cloud: PointCloud, viewpoints: FloatArray, floor: FloatArray) -> tuple[PointCloud, FloatArray]:
    """``cloud`` (with its ``viewpoint`` attribute) and ``viewpoints`` with the ``floor`` points
    added, each its own viewpoint at the point itself: a zero-length ray carves no free space, and
    a point level with its viewpoint is not seen from below (the planner's visibility rules)."""
    if len(floor) == 0:
        return cloud, viewpoints
    index = np.asarray(cloud.attributes["viewpoint"], dtype=np.int64)
    vps = np.vstack([viewpoints, floor])
    own = len(viewpoints) + np.arange(len(floor), dtype=np.int64)
    pts = np.vstack([cloud.points, floor])
    return PointCloud(pts, {"viewpoint": np.concatenate([index, own])}, Frame.WORLD), vps


def _seen_empty(
    world: PlanningMap, robot: RobotConfig, cells: NDArray[np.int64], floor: FloatArray
) -> NDArray[np.bool_]:
    """Whether every voxel of each column (cells (N, 2), floor heights (N,), local) whose centre
    lies in the body's band, ``ground.max_step`` to ``ride_height + body_height / 2`` above the
    floor (the band field's), was crossed by a sensor ray."""
    assert world.seen_free is not None
    g3 = world.esdf.grid
    zc = g3.centers(2)
    lo = floor + robot.ground.max_step
    hi = floor + robot.ride_height + 0.5 * robot.body_height
    band = (zc[None, :] >= lo[:, None]) & (zc[None, :] <= hi[:, None])
    free = world.seen_free[cells[:, 0], cells[:, 1], :]
    return np.asarray(band.any(axis=1) & np.all(free | ~band, axis=1))


def _within(points: FloatArray, targets: FloatArray, radius: float) -> NDArray[np.bool_]:
    """Whether each point lies within ``radius`` (m, x-y) of any target."""
    d = np.full(len(points), np.inf)
    for t in targets:  # a handful of targets
        d = np.minimum(d, np.hypot(points[:, 0] - t[0], points[:, 1] - t[1]))
    return d <= radius


#: A plane z = a + b (x − x0) + c (y − y0): (a, b, c, x0, y0).
Plane = tuple[float, float, float, float, float]


def _plane(points: FloatArray) -> Plane | None:
    """A robust plane through ``points``: least squares on the inliers, from the median level down
    to a band of twice :data:`FLOOR_TOL_M`; None when it is no plane (too few points, fewer than
    half of them inliers, or an RMS above the tolerance)."""
    if len(points) < MIN_POINTS:
        return None
    x0, y0 = (float(v) for v in np.median(points[:, :2], axis=0))
    A = np.column_stack([np.ones(len(points)), points[:, 0] - x0, points[:, 1] - y0])
    z = points[:, 2]
    r = z - float(np.median(z))
    coef = np.zeros(3)
    for band in (8 * FLOOR_TOL_M, 4 * FLOOR_TOL_M, 2 * FLOOR_TOL_M, 2 * FLOOR_TOL_M):
        inl = np.abs(r) <= band
        if inl.sum() < MIN_POINTS:
            return None
        coef = np.linalg.lstsq(A[inl], z[inl], rcond=None)[0]
        r = z - A @ coef
    inl = np.abs(r) <= 2 * FLOOR_TOL_M
    if inl.mean() < 0.5 or float(np.sqrt(np.mean(r[inl] ** 2))) > FLOOR_TOL_M:
        return None
    return float(coef[0]), float(coef[1]), float(coef[2]), x0, y0


def _height(plane: Plane, points: FloatArray) -> FloatArray:
    a, b, c, x0, y0 = plane
    return np.asarray(a + b * (points[:, 0] - x0) + c * (points[:, 1] - y0), dtype=np.float64)


def plan_with_seen_floor(
    world: PlanningMap,
    measured: MeasuredMap,
    waypoints: Waypoints,
    imagined: PointCloud,
    robot: RobotConfig,
    modes: str,
    mode: Mode,
    warm: Trajectory | None,
    notes: list[str] | None,
    builds: MapBuilds | None = None,
) -> PlanResult:
    """The plan through ``waypoints`` on ``world`` (built from ``measured`` with ``imagined``; the
    robot in ``mode``); when it fails, the plan on that map plus the :func:`seen_floor` around the
    route's ground waypoints (within the landing search radius), whose note goes to ``notes``,
    less what is hidden behind measured obstacles (:mod:`tadreamer.mission.hidden`: the space
    above it was seen empty before an obstacle arrived there, as on red-box-1+box seed 2). Raises
    the first failure when there is no such floor or the plan fails on it too.
    ``builds``: the replan's maps (:class:`~tadreamer.mission.maps.MapBuilds`, on ``measured``
    and ``imagined``), so that a floor map the replan built already is not built again."""
    try:
        return plan(world, waypoints, robot, modes=modes, warm_start=warm)
    except TadreamerError as first:
        ground = [k for k, m in enumerate(waypoints.modes) if m is Mode.GROUND]
        floor, note = seen_floor(world, robot, waypoints.positions[ground], robot.landing.search_radius)
        floor = not_hidden(floor, measured, robot)
        if len(floor) == 0:
            raise
        cloud, viewpoints = with_floor(measured.cloud(), measured.viewpoints, floor)
        start = waypoints[0].position if mode is Mode.GROUND else None
        try:
            if builds is not None:
                again = builds.build(waypoints.positions, start, (cloud, viewpoints, floor))
            else:
                include = waypoints.positions
                again = build_map(
                    cloud, robot, include=include, viewpoints=viewpoints, start=start, imagined=imagined
                )
            result = plan(again, waypoints, robot, modes=modes, warm_start=warm)
        except TadreamerError:
            raise first from None
    if notes is not None and note is not None:
        notes.append(note)
    return result
