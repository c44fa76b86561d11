"""Replanning from the robot's current state, continuous with what it is executing.

- :func:`remaining_waypoints`: the calibrated route's waypoints still ahead of the robot (its
  progress along the route never goes back), behind the robot's own state as the first one.
- :func:`decision_time`: where on the executing trajectory the next decision falls (a horizon in
  distance or time), moved off a mode change so that a replan never starts inside one.
- :func:`brake` and :func:`join`: the planner's trajectories start from rest; the robot at the
  decision point does not. It keeps to the path it is executing and slows to rest on it (its
  acceleration limit), while the new plan is made from that stop; the command is the braking piece
  then the new plan. Position and velocity are continuous (the velocity falls linearly to zero and
  the new plan starts from zero there) and so is the mode (it stays while braking; mode changes
  happen at rest). (Blending the old trajectory into a plan that starts at rest was tried first:
  continuous too, but it asked for 4-5 m/s² to catch a 1 m/s robot up with a plan starting at rest.)
- :func:`contradictions`: samples of the plan ahead that new returns put inside the robot's body.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from tadreamer.frames import FloatArray, Frame
from tadreamer.types import Event, Mode, Trajectory, Waypoint, Waypoints

__all__ = [
    "brake",
    "contradictions",
    "decision_time",
    "ground_on_map",
    "join",
    "near_xy",
    "remaining_waypoints",
    "state_at",
    "tail",
]

#: Sample spacing (s) of a braking piece, as the planner samples its trajectories.
SAMPLE_S = 0.05
#: Map points this far (m) above a ground waypoint are not the ground it stands on (a ceiling,
#: a canopy): the planner's own ``waypoint_height_tolerance`` by default, as far as a calibrated
#: height is trusted to be off.
CEILING_M = 1.0


def remaining_waypoints(
    route: Waypoints, position: FloatArray, mode: Mode, progress: int
) -> tuple[Waypoints, int]:
    """The robot at ``position`` (``mode``) followed by the waypoints of ``route`` (``world``)
    after the last one it has reached; ``progress`` is that index so far (it never goes back).

    The robot is on the route's segment (i, i+1) nearest to it from ``progress`` on; it has
    reached i there, and i+1 when its foot on the segment is at i+1's end. A replan continues
    the mode the robot is in: a flying robot that has reached a ground waypoint has taken off,
    so the rest of that ground run is behind it (a flying robot a hair short of the route's
    lift-off waypoint was replanned through it: a landing and a second take-off the route does
    not have).
    """
    P = route.positions
    n = len(P)
    p = np.asarray(position, dtype=np.float64)
    reached = min(progress, n - 1)
    if reached < n - 1:
        a, b = P[reached:-1], P[reached + 1 :]
        ab = b - a
        L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        u = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
        d = np.linalg.norm(a + u[:, None] * ab - p, axis=1)
        k = int(np.argmin(d))
        reached += k + (1 if u[k] >= 1.0 - 1e-9 else 0)
    reached = max(reached, _run_start(route.modes, reached, mode) - 1)
    rest = route.items[reached + 1 :] or route.items[-1:]
    head = Waypoint(min(route.items[reached].t, rest[0].t), p, None, mode)
    return Waypoints(Frame.WORLD, (head, *rest)), reached


def _run_start(modes: tuple[Mode, ...], reached: int, mode: Mode) -> int:
    """The first waypoint of the route's flight a flying robot is in, having reached waypoint
    ``reached`` of a ground run: the next air waypoint (a flying robot has taken off; rolling, it
    may have rolled past a lift-off point or landed, so nothing is inferred); else ``reached``."""
    if mode is not Mode.AIR or modes[reached] is Mode.AIR:
        return reached
    return next((i for i in range(reached + 1, len(modes)) if modes[i] is Mode.AIR), reached)


def ground_on_map(
    route: Waypoints,
    points: FloatArray,
    ride_height: float,
    radius: float = 0.4,
    min_points: int = 10,
    above_m: float = CEILING_M,
) -> Waypoints:
    """``route`` with each ground waypoint's height set to the measured ground under it plus the
    ride height (the low fifth of the map points within ``radius`` in x-y: the floor, not a box
    beside it); a waypoint with fewer than ``min_points`` map points near it keeps its height, but
    not below the last measured ground before it (red-box-1's calibrated route dipped 0.4 m behind
    the box, where the floor was not seen yet). Points more than ``above_m`` above the waypoint
    are not its ground: indoors, where the floor by a wall was hidden behind furniture, the
    ceiling's returns were all there was, and notice's stop was put 2.8 m up. A rolling
    robot's height is the ground's; the imagined route's is the calibration's, off by the vertical
    scale error (a stop 0.2 m below the floor is "inside an obstacle" to the planner)."""
    ground = np.array([w.mode is Mode.GROUND for w in route.items])
    if not ground.any() or len(points) == 0:
        return route
    P = route.positions.copy()
    near = _within_xy(points, P[ground, :2], radius)
    z = P[ground, 2].copy()
    last: float | None = None
    for k, idx in enumerate(near):  # one short list per waypoint
        below = points[idx, 2]
        below = below[below <= z[k] + above_m]
        if len(below) >= min_points:
            z[k] = last = float(np.percentile(below, 20)) + ride_height
        elif last is not None:  # beyond what was measured: not below the last measured ground
            z[k] = max(z[k], last)
    P[ground, 2] = z
    return route.with_positions(P)


def _within_xy(points: FloatArray, centres: FloatArray, radius: float) -> list[NDArray[np.intp]]:
    """Per centre (K, 2) the indices of ``points`` (N, ≥2) within ``radius`` (x-y, inclusive):
    the ball query a KD-tree over the whole map gave, for a handful of centres without building
    one (that took 0.12 s a replan on a 300 k-point map). The same squared distance as the
    tree's, ``dx² + dy²`` against ``radius²``; a box around the centres first (1 µm wider: it
    only narrows the candidates)."""
    if len(centres) == 0:
        return []
    lo, hi = centres.min(axis=0) - radius - 1e-6, centres.max(axis=0) + radius + 1e-6
    x, y = points[:, 0], points[:, 1]
    box = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    bx, by = x[box], y[box]
    r2 = radius * radius
    out = []
    for cx, cy in centres:  # a handful of waypoints
        dx, dy = bx - cx, by - cy
        out.append(box[dx * dx + dy * dy <= r2])
    return out


def near_xy(points: FloatArray, around: FloatArray, reach: float) -> FloatArray:
    """The ``points`` (N, 3) that may lie within ``reach`` (m, x-y) of one of ``around`` (K, ≥2):
    those in a cell of ``reach`` within two cells of a cell holding one of ``around`` (a
    superset: every point within ``reach`` is one, whatever the rounding), in their order. A
    KD-tree over these answers the queries of ``around`` within ``reach`` as one over all of
    ``points`` does, and costs what the overlap costs, not the whole map."""
    if len(points) == 0 or len(around) == 0:
        return np.zeros((0, 3))
    lo = around[:, :2].min(axis=0) - 3.0 * reach
    cells = np.floor((around[:, :2] - lo) / reach).astype(np.int64)
    shape = cells.max(axis=0) + 3
    raster = np.zeros(tuple(shape), dtype=bool)
    raster[cells[:, 0], cells[:, 1]] = True
    raster = ndimage.binary_dilation(raster, structure=np.ones((5, 5), dtype=bool))
    at = np.floor((points[:, :2] - lo) / reach).astype(np.int64)
    inside = np.flatnonzero(np.all((at >= 0) & (at < shape), axis=1))
    keep = inside[raster[at[inside, 0], at[inside, 1]]]
    return np.asarray(points[keep], dtype=np.float64)


def decision_time(traj: Trajectory, horizon_m: float, horizon_s: float, settle_s: float) -> float:
    """The time on ``traj`` of the next decision: after ``horizon_m`` of path or ``horizon_s``,
    whichever comes first, moved on to the rest point after a take-off or landing when it falls
    inside one or within ``settle_s`` before its event (a replan never starts in a mode change).
    The end of ``traj`` at the latest."""
    t, P = traj.t, traj.position
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    by_distance = float(np.interp(horizon_m, s, t)) if s[-1] > horizon_m else float(t[-1])
    until = min(by_distance, float(t[0]) + horizon_s, float(t[-1]))
    for begin, rest in _mode_changes(traj):
        if begin - settle_s <= until < rest:
            until = rest
    return min(until, float(t[-1]))


def _mode_changes(traj: Trajectory) -> list[tuple[float, float]]:
    """(time the vertical motion begins, time the robot is at rest again after it) per take-off
    and landing: a take-off's rise starts from rest after its event (the first samples of the
    climb are still at rest: kfc's decision fell there, the robot was "flying" at the lift-off
    point and the replan landed it on the route's lift-off waypoint and took off again); a
    landing's descent, before its touch-down, starts from the hover above the landing cell."""
    speed = np.linalg.norm(traj.velocity, axis=1)
    n = len(speed)
    out = []
    for i in _change_indices(traj):
        event = traj.events[i]
        if event is Event.LAND or (event is None and traj.modes[i] is Mode.GROUND):
            k = i - 1  # back over the (vertical) descent to the hover it started from
            while k > 0 and speed[k] <= 1e-3 and traj.modes[k] is Mode.AIR:
                k -= 1  # the touch-down's last, slowest samples
            while k > 0 and speed[k] > 1e-3 and abs(traj.velocity[k, 2]) >= 0.9 * speed[k]:
                k -= 1
            out.append((float(traj.t[k]), float(traj.t[i])))
            continue
        j = i + 1
        while j < n and speed[j] <= 1e-3 and traj.modes[j] is traj.modes[i]:
            j += 1  # the rest before the climb
        while j < n and speed[j] > 1e-3 and traj.modes[j] is traj.modes[i]:
            j += 1
        out.append((float(traj.t[i]), float(traj.t[min(j, n - 1)])))
    return out


def _change_indices(traj: Trajectory) -> NDArray[np.intp]:
    modes = np.array([m is Mode.AIR for m in traj.modes], dtype=np.int8)
    change = np.flatnonzero(np.diff(modes) != 0) + 1
    events = np.array([i for i, e in enumerate(traj.events) if e is not None], dtype=np.intp)
    return np.union1d(change, events).astype(np.intp)


def state_at(traj: Trajectory, t: float) -> tuple[FloatArray, FloatArray, FloatArray, float, Mode]:
    """Position, velocity, acceleration, yaw and mode of ``traj`` at time ``t`` (linear between
    samples; the mode of the sample at or before ``t``)."""
    tt = traj.t
    t = float(np.clip(t, tt[0], tt[-1]))
    p = np.array([np.interp(t, tt, traj.position[:, k]) for k in range(3)])
    v = np.array([np.interp(t, tt, traj.velocity[:, k]) for k in range(3)])
    a = np.array([np.interp(t, tt, traj.acceleration[:, k]) for k in range(3)])
    yaw = float(np.interp(t, tt, np.unwrap(traj.yaw)))
    i = max(0, int(np.searchsorted(tt, t, side="right")) - 1)
    return p, v, a, yaw, traj.modes[i]


def tail(traj: Trajectory, t: float) -> Trajectory:
    """``traj`` from time ``t`` on, re-timed to start at 0 (the first sample interpolated at ``t``)."""
    tt = traj.t
    keep = np.flatnonzero(tt > t + 1e-9)
    p, v, a, yaw, mode = state_at(traj, t)
    return Trajectory(
        np.concatenate([[0.0], tt[keep] - t]),
        np.vstack([p, traj.position[keep]]),
        np.vstack([v, traj.velocity[keep]]),
        np.vstack([a, traj.acceleration[keep]]),
        np.concatenate([[yaw], traj.yaw[keep]]),
        (mode, *(traj.modes[i] for i in keep)),
        (None, *(traj.events[i] for i in keep)),
    )


def brake(traj: Trajectory, at: float, deceleration: float) -> Trajectory:
    """``traj`` from ``at`` on, slowed to rest along its own path at ``deceleration`` (m/s²):
    position and velocity are those of ``traj`` at ``at``, the speed then falls linearly to zero,
    the mode stays. The path is the one being executed (checked on the map it was planned on), so
    the robot stops where it was going anyway. Time from 0; one sample when already at rest."""
    p0, v0, _, yaw0, mode = state_at(traj, at)
    speed = float(np.linalg.norm(v0))
    rest = tail(traj, at)
    if speed < 1e-3 or len(rest) < 2:
        return _single(p0, yaw0, mode)
    seg = np.linalg.norm(np.diff(rest.position, axis=0), axis=1)
    s_along = np.concatenate([[0.0], np.cumsum(seg)])
    stop_s = min(0.5 * speed**2 / deceleration, float(s_along[-1]))
    duration = speed / deceleration
    if stop_s < 0.5 * speed**2 / deceleration:  # the path ends sooner: it was stopping anyway
        cut = rest.t <= float(np.interp(stop_s, s_along, rest.t)) + 1e-9
        return Trajectory(
            rest.t[cut],
            rest.position[cut],
            rest.velocity[cut],
            rest.acceleration[cut],
            rest.yaw[cut],
            tuple(m for m, c in zip(rest.modes, cut, strict=True) if c),
            tuple(e for e, c in zip(rest.events, cut, strict=True) if c),
        )
    tau = np.unique(np.concatenate([np.arange(0.0, duration, SAMPLE_S), [duration]]))
    s = speed * tau - 0.5 * deceleration * tau**2
    pos = np.stack([np.interp(s, s_along, rest.position[:, k]) for k in range(3)], axis=1)
    ahead = np.diff(rest.position, axis=0) / np.maximum(seg, 1e-12)[:, None]
    idx = np.clip(np.searchsorted(s_along, s, side="right") - 1, 0, len(ahead) - 1)
    tangent = ahead[idx]
    tangent[0] = v0 / speed
    vel = tangent * (speed - deceleration * tau)[:, None]
    vel[-1] = 0.0
    acc = -deceleration * tangent
    yaw = np.interp(s, s_along, np.unwrap(rest.yaw))
    return Trajectory(tau, pos, vel, acc, yaw, (mode,) * len(tau), (None,) * len(tau))


def _single(p: FloatArray, yaw: float, mode: Mode) -> Trajectory:
    z = np.zeros((1, 3))
    return Trajectory(np.zeros(1), p[None, :], z, z, np.array([yaw]), (mode,), (None,))


def connector(start: FloatArray, end: FloatArray, yaw: float, mode: Mode, speed: float) -> Trajectory:
    """A straight rest-to-rest move from ``start`` to ``end`` (quintic time scaling, peak speed at
    most ``speed``), time from 0: where the planner put its start a few centimetres from where the
    robot is (the start moved onto the terrain or into free space), the robot gets there first."""
    d = np.asarray(end, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    length = float(np.linalg.norm(d))
    duration = max(2 * SAMPLE_S, 1.875 * length / speed)
    tau = np.unique(np.concatenate([np.arange(0.0, duration, SAMPLE_S), [duration]]))
    u = tau / duration
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = 30 * u**2 * (1 - u) ** 2 / duration
    dds = 60 * u * (1 - u) * (1 - 2 * u) / duration**2
    pos = np.asarray(start) + s[:, None] * d
    n = len(tau)
    return Trajectory(tau, pos, ds[:, None] * d, dds[:, None] * d, np.full(n, yaw), (mode,) * n, (None,) * n)


def join(stopping: Trajectory, new: Trajectory, speed: float = 0.3) -> Trajectory:
    """``stopping`` (ending at rest) followed by ``new`` (starting at rest), through a
    :func:`connector` at ``speed`` when ``new`` starts elsewhere than ``stopping`` ends."""
    gap = float(np.linalg.norm(new.position[0] - stopping.position[-1]))
    if gap > 1e-6:
        link = connector(
            stopping.position[-1], new.position[0], float(stopping.yaw[-1]), stopping.modes[-1], speed
        )
        stopping = _concat(stopping, link)
    if len(stopping) < 2:
        return new
    return _concat(stopping, new)


def _concat(first: Trajectory, second: Trajectory) -> Trajectory:
    """``first`` then ``second`` (whose first sample is where ``first`` ends), on one time axis."""
    if len(first) < 2:
        return second
    offset = float(first.t[-1])
    later = second.t + offset > offset + 1e-9
    return Trajectory(
        np.concatenate([first.t, second.t[later] + offset]),
        np.vstack([first.position, second.position[later]]),
        np.vstack([first.velocity, second.velocity[later]]),
        np.vstack([first.acceleration, second.acceleration[later]]),
        np.concatenate([first.yaw, second.yaw[later]]),
        (*first.modes, *(m for m, k in zip(second.modes, later, strict=True) if k)),
        (*first.events, *(e for e, k in zip(second.events, later, strict=True) if k)),
    )


def contradictions(
    traj: Trajectory, points: FloatArray, radius: float, ride_height: float, step_m: float
) -> NDArray[np.intp]:
    """Indices of ``traj``'s samples that measured ``points`` (M, 3, ``world``) put within
    ``radius`` of the body: for a rolling sample only points above its ground (more than
    ``step_m`` over ``z − ride_height``: the ground it rolls on is no obstacle)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.intp)
    tree = cKDTree(points)
    near = tree.query_ball_point(traj.position, radius, return_length=False)
    ground = np.array([m is Mode.GROUND for m in traj.modes])
    floor = traj.position[:, 2] - ride_height + step_m
    hits = []
    for i, idx in enumerate(near):  # one short list per sample, not per point
        if not idx:
            continue
        z = points[idx, 2]
        if not ground[i] or bool(np.any(z > floor[i])):
            hits.append(i)
    return np.asarray(hits, dtype=np.intp)
