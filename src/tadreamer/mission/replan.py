"""Replanning from the robot's current state, continuous with what it is executing.

- :func:`remaining_waypoints`: the calibrated route's waypoints still ahead of the robot (its
  progress along the route never goes back), behind the robot's own state as the first one.
- :func:`decision_time`: where on the executing trajectory the next decision falls (a horizon in
  distance or time), moved off a mode change so that a replan never starts inside one.
- :func:`splice`: the new plan joined to the old one. The planner starts from rest; the robot at
  the decision point does not. Over a blend window the command moves from the old trajectory to
  the new with a quintic smoothstep w (w, w′, w″ are 0 at the start and w′, w″ at the end), so
  position, velocity and acceleration are those of the old trajectory at the junction and those of
  the new one after the window; the mode is the same on both sides (mode changes happen at rest).
- :func:`contradictions`: samples of the plan ahead that new returns put inside the robot's body.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from tadreamer.frames import FloatArray, Frame
from tadreamer.types import Mode, Trajectory, Waypoint, Waypoints

__all__ = ["contradictions", "decision_time", "remaining_waypoints", "splice", "state_at", "tail"]


def remaining_waypoints(
    route: Waypoints, position: FloatArray, mode: Mode, progress: int
) -> tuple[Waypoints, int]:
    """The robot at ``position`` (``mode``) followed by the waypoints of ``route`` (``world``)
    after the last one it has reached; ``progress`` is that index so far (it never goes back).

    The robot is on the route's segment (i, i+1) nearest to it from ``progress`` on; it has
    reached i there, and i+1 when its foot on the segment is at i+1's end.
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
    rest = route.items[reached + 1 :] or route.items[-1:]
    head = Waypoint(min(route.items[reached].t, rest[0].t), p, None, mode)
    return Waypoints(Frame.WORLD, (head, *rest)), reached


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
    """(event time, time the robot is at rest again after it) per take-off and landing."""
    speed = np.linalg.norm(traj.velocity, axis=1)
    out = []
    for i in _change_indices(traj):
        j = i + 1
        while j < len(speed) and speed[j] > 1e-3 and traj.modes[j] is traj.modes[i]:
            j += 1
        out.append((float(traj.t[i]), float(traj.t[min(j, len(speed) - 1)])))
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


def splice(old: Trajectory, at: float, new: Trajectory, blend_s: float) -> tuple[Trajectory, float]:
    """The command from the decision point ``at`` (a time on ``old``) on: ``old`` blended into
    ``new`` (which starts at rest where ``old`` is at ``at``) over a window of at most
    ``blend_s``, shorter when either changes mode sooner. Returns the trajectory (time from 0) and
    the window used (0 when none was needed: the robot was at rest)."""
    cont = tail(old, at)
    speed = float(np.linalg.norm(cont.velocity[0]))
    window = min(blend_s, _first_change(cont), _first_change(new), float(new.t[-1]), float(cont.t[-1]))
    if speed < 1e-3 or window <= 1e-3:
        return new, 0.0
    t = new.t
    inside = t < window
    tb = t[inside]
    s = tb / window
    w = s**3 * (10 - 15 * s + 6 * s**2)
    dw = 30 * s**2 * (1 - s) ** 2 / window
    ddw = 60 * s * (1 - s) * (1 - 2 * s) / window**2
    po = np.stack([np.interp(tb, cont.t, cont.position[:, k]) for k in range(3)], axis=1)
    vo = np.stack([np.interp(tb, cont.t, cont.velocity[:, k]) for k in range(3)], axis=1)
    ao = np.stack([np.interp(tb, cont.t, cont.acceleration[:, k]) for k in range(3)], axis=1)
    pn, vn, an = new.position[inside], new.velocity[inside], new.acceleration[inside]
    W, dW, ddW = w[:, None], dw[:, None], ddw[:, None]
    P, V, A = new.position.copy(), new.velocity.copy(), new.acceleration.copy()
    P[inside] = (1 - W) * po + W * pn
    V[inside] = (1 - W) * vo + W * vn + dW * (pn - po)
    A[inside] = (1 - W) * ao + W * an + 2 * dW * (vn - vo) + ddW * (pn - po)
    yo = np.interp(tb, cont.t, np.unwrap(cont.yaw))
    yaw = new.yaw.copy()
    yn = np.unwrap(new.yaw)[inside]
    yaw[inside] = np.angle(np.exp(1j * ((1 - w) * yo + w * (yo + _wrap(yn - yo)))))
    return dataclasses.replace(new, position=P, velocity=V, acceleration=A, yaw=yaw), window


def _wrap(a: FloatArray) -> FloatArray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _first_change(traj: Trajectory) -> float:
    idx = _change_indices(traj)
    return float(traj.t[idx[0]] - traj.t[0]) if len(idx) else math.inf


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
