"""Time allocation for a B-spline piece and time re-allocation after optimisation.

Initial allocation places the control points along the guide path by a rest-to-rest
trapezoidal speed profile at the nominal speed and acceleration (``nominal_speed_fraction`` ×
the limits), so the ends start inside the limits. Re-allocation stretches the knot interval uniformly by
the worst limit ratio: scaling time by α divides speed and heading rate by α and acceleration by
α², while the geometry (clearance, curvature) is unchanged, so one stretch meets every limit.
"""

from __future__ import annotations

import math

import numpy as np

from tadreamer.frames import FloatArray
from tadreamer.planning.bspline import UniformBSpline
from tadreamer.planning.config import RobotConfig
from tadreamer.types import Mode

__all__ = [
    "allocate",
    "arc_to_parameter",
    "initial_control_points",
    "limit_ratio",
    "resample_polyline",
    "trapezoid",
]


def resample_polyline(poly: FloatArray, s: FloatArray) -> FloatArray:
    """Points (m, D) at arc lengths s (m,) m along a polyline (K, D)."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    return np.column_stack([np.interp(s, arc, poly[:, d]) for d in range(poly.shape[1])])


def trapezoid(length: float, speed: float, acceleration: float) -> tuple[float, FloatArray, FloatArray]:
    """Rest-to-rest trapezoidal speed profile over ``length`` m: duration T and a table (t, s)."""
    if length <= speed * speed / acceleration:
        speed = math.sqrt(length * acceleration)
    t_acc = speed / acceleration
    T = length / speed + t_acc
    t = np.linspace(0.0, T, 256)
    s = np.where(
        t < t_acc,
        0.5 * acceleration * t**2,
        np.where(
            t > T - t_acc,
            length - 0.5 * acceleration * (T - t) ** 2,
            0.5 * speed * t_acc + speed * (t - t_acc),
        ),
    )
    return T, t, np.clip(s, 0.0, length)


def allocate(
    length: float, speed: float, acceleration: float, knot_interval: float
) -> tuple[int, float, FloatArray, FloatArray]:
    """Control-point count n, knot interval Δt (s) and the (t, s) profile for a piece of ``length`` m."""
    T, t, s = trapezoid(length, speed, acceleration)
    inner = max(2, math.ceil(T / knot_interval))
    return inner + 5, T / (inner + 2), t, s


def initial_control_points(poly: FloatArray, n: int, profile: tuple[FloatArray, FloatArray]) -> FloatArray:
    """(n, 3) control points: three at each end, the rest along the polyline at the profile's pace."""
    t, s = profile
    inner = resample_polyline(poly, np.interp(np.linspace(0.0, t[-1], n - 4), t, s))
    return np.vstack([inner[:1], inner[:1], inner, inner[-1:], inner[-1:]])


def arc_to_parameter(arc: FloatArray, n: int, profile: tuple[FloatArray, FloatArray]) -> FloatArray:
    """Knot-unit spline parameters (K,) where the initial curve passes arc lengths ``arc`` (K,) m."""
    t, s = profile
    tau = np.interp(arc, s, t) / t[-1]
    return 1.0 + (n - 5) * tau


def limit_ratio(spline: UniformBSpline, mode: Mode, robot: RobotConfig, samples_per_knot: int = 8) -> float:
    """max(v/v_max, √(a/a_max), ω/ω_max) over dense samples; > 1 means a limit is exceeded."""
    n = len(spline.control_points)
    t = np.linspace(0.0, spline.duration, samples_per_knot * (n - 3) + 1)
    _, V, A = spline.evaluate(t)
    lim = robot.ground if mode is Mode.GROUND else robot.air
    ratio = max(
        float(np.sqrt(np.max(np.sum(V * V, axis=1)))) / lim.max_speed,
        math.sqrt(float(np.sqrt(np.max(np.sum(A * A, axis=1)))) / lim.max_acceleration),
    )
    if mode is Mode.GROUND:
        s2 = V[:, 0] ** 2 + V[:, 1] ** 2
        moving = s2 >= robot.planner.moving_speed**2
        if moving.any():
            rate = np.abs(V[:, 0] * A[:, 1] - V[:, 1] * A[:, 0])[moving] / s2[moving]
            ratio = max(ratio, float(rate.max()) / robot.ground.max_yaw_rate)
    return ratio
