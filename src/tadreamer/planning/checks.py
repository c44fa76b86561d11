"""Hard checks on an optimised curve: what the soft costs only encourage, verified densely.

A curve is accepted only when no dense sample comes closer than the radius to an obstacle (in
the air also to the terrain) and, on the ground, the planar curvature stays within κ_max
wherever the robot moves. The first violation found decides where a failing guide is split.
"""

from __future__ import annotations

import math

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning.bspline import UniformBSpline
from tadreamer.planning.clearance import body_clearance
from tadreamer.planning.config import RobotConfig
from tadreamer.planning.mapping import PlanningMap
from tadreamer.types import Mode

__all__ = ["planar_curvature", "violation"]


def violation(
    world: PlanningMap, spline: UniformBSpline, mode: Mode, robot: RobotConfig
) -> tuple[float, float] | None:
    """The worst hard-limit violation of a curve as (time s, badness), or None when it is clean.

    Dense samples (16 per knot and at most half a cell apart): a collision (closer than the
    radius plus the mode's tracking bound to an obstacle, :mod:`.clearance`; in the air also
    to the terrain) has badness 1 + depth (m); a ground curvature above κ_max where the planar
    speed is at least ``moving_speed``, κ/κ_max − 1.
    """
    n = len(spline.control_points)
    Q = spline.control_points
    arc = float(np.sum(np.linalg.norm(np.diff(Q, axis=0), axis=1)))
    m = max(16 * (n - 3), math.ceil(arc / (0.5 * world.terrain.grid.resolution)))
    t = np.linspace(0.0, spline.duration, m + 1)
    P, V, A = spline.evaluate(t)
    if mode is Mode.GROUND:
        d, _ = world.band.query(P)
    else:
        d, _ = world.esdf.query(P)
        h, _ = world.terrain.height_at(P)
        d = np.minimum(d, P[:, 2] - h)
    body = body_clearance(robot, mode)  # the radius and the tracking bound
    bad = d < body - 1e-3
    if bad.any():
        i = int(np.argmin(d))
        return float(t[i]), 1.0 + float(body - d[i])
    if mode is Mode.GROUND:
        kappa = planar_curvature(V, A, robot.planner.moving_speed)
        i = int(np.argmax(kappa))
        if kappa[i] > robot.ground.max_curvature * (1 + 1e-6):
            return float(t[i]), float(kappa[i] / robot.ground.max_curvature - 1.0)
    return None


def planar_curvature(V: FloatArray, A: FloatArray, moving_speed: float) -> FloatArray:
    """|vₓa_y − v_ya_x| / |v|³ (1/m) where the planar speed >= ``moving_speed``, else 0."""
    s = np.hypot(V[:, 0], V[:, 1])
    moving = s >= moving_speed
    out = np.zeros(len(V))
    out[moving] = np.abs(V[moving, 0] * A[moving, 1] - V[moving, 1] * A[moving, 0]) / s[moving] ** 3
    return out
