"""Ground-truth routes: mode-tagged polylines that follow the terrain, and their checks.

A route's positions are the robot's reference point — its camera's optical centre — in
``world``. On the ground that point rides ``camera_height`` above the terrain; in the air its
height is given per keypoint (above the ground under it). A segment is airborne when either end
is (take-off climbs and landing descents are flight; the touchdown point itself is ground),
matching :class:`tadreamer.types.ModeTimeline` ("landing completed at land_s").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, wrap_angle
from tadreamer.sim.scene import Scene, Terrain
from tadreamer.types import Mode, ModeTimeline, Waypoints

__all__ = [
    "Keypoint",
    "RouteCheck",
    "build_route",
    "check_route",
    "densify",
    "interpolate_route",
    "timeline_from_route",
]


@dataclass(frozen=True)
class Keypoint:
    """A route corner at (x, y); ``altitude`` (m above the ground) for air keypoints; optional
    heading ``yaw`` to hold there (e.g. face the target while hovering)."""

    x: float
    y: float
    mode: Mode = Mode.GROUND
    altitude: float | None = None
    yaw: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", Mode(self.mode))
        if self.mode is Mode.AIR and (self.altitude is None or self.altitude <= 0):
            raise ValidationError(f"air keypoint at ({self.x}, {self.y}) needs an altitude > 0")


def _keypoint_z(scene: Scene, kp: Keypoint, camera_height: float) -> float:
    ground = float(scene.ground_height(np.array([kp.x]), np.array([kp.y]))[0])
    if not math.isfinite(ground):
        raise ValidationError(f"keypoint ({kp.x}, {kp.y}) has no ground beneath it")
    return ground + (kp.altitude if kp.mode is Mode.AIR else camera_height)  # type: ignore[operator]


def build_route(
    scene: Scene,
    keypoints: Sequence[Keypoint],
    duration_s: float = 5.0,
    camera_height: float = 0.25,
    sample_dt: float = 0.25,
) -> Waypoints:
    """Waypoints (``world``) along the keypoint polyline at constant speed over ``duration_s``.

    Samples every ``sample_dt`` seconds plus every keypoint; ground samples follow the terrain
    (z = ground + camera_height), air samples interpolate height linearly between keypoints.
    Yaw is the heading of horizontal motion (held through vertical climbs), or a keypoint's own yaw.
    """
    if len(keypoints) < 2:
        raise ValidationError("a route needs at least two keypoints")
    if keypoints[0].mode is not Mode.GROUND:
        raise ValidationError("routes start on the ground (the robot observes before it moves)")
    kz = np.array([_keypoint_z(scene, kp, camera_height) for kp in keypoints])
    kxyz = np.array([[kp.x, kp.y, z] for kp, z in zip(keypoints, kz, strict=True)])
    seg_len = np.linalg.norm(np.diff(kxyz, axis=0), axis=1)
    if np.any(seg_len <= 0):
        raise ValidationError("route keypoints must be distinct")
    key_t = np.concatenate([[0.0], np.cumsum(seg_len)]) / seg_len.sum() * duration_s
    times = np.unique(np.concatenate([np.arange(0.0, duration_s + 1e-9, sample_dt), key_t]))
    times = times[np.concatenate([[True], np.diff(times) > 1e-6])]

    seg = np.clip(np.searchsorted(key_t, times, side="right") - 1, 0, len(keypoints) - 2)
    frac = (times - key_t[seg]) / (key_t[seg + 1] - key_t[seg])
    pos = kxyz[seg] + frac[:, None] * (kxyz[seg + 1] - kxyz[seg])
    air_seg = np.array(
        [
            keypoints[k].mode is Mode.AIR or keypoints[k + 1].mode is Mode.AIR
            for k in range(len(keypoints) - 1)
        ]
    )
    at_key = np.isclose(times[:, None], key_t[None, :], atol=1e-9)
    modes = [Mode.AIR if air_seg[s] else Mode.GROUND for s in seg]
    for i, j in zip(*np.nonzero(at_key), strict=True):
        modes[i] = keypoints[j].mode
    ground = np.array([m is Mode.GROUND for m in modes])
    pos[ground, 2] = scene.ground_height(pos[ground, 0], pos[ground, 1]) + camera_height

    heading = np.arctan2(np.diff(kxyz[:, 1]), np.diff(kxyz[:, 0]))
    horizontal = np.hypot(np.diff(kxyz[:, 0]), np.diff(kxyz[:, 1])) > 1e-6
    for k in range(len(heading)):  # vertical segments keep the previous heading
        if not horizontal[k]:
            heading[k] = heading[k - 1] if k > 0 else 0.0
    yaws = heading[seg].copy()
    for i, j in zip(*np.nonzero(at_key), strict=True):
        if keypoints[j].yaw is not None:
            yaws[i] = float(keypoints[j].yaw)  # type: ignore[arg-type]
        elif j > 0:
            yaws[i] = heading[j - 1]
    if keypoints[-1].yaw is not None:  # hold the final heading while approaching the last keypoint
        yaws[seg == len(keypoints) - 2] = np.where(
            frac[seg == len(keypoints) - 2] > 0.5, float(keypoints[-1].yaw), yaws[seg == len(keypoints) - 2]
        )
    return Waypoints.from_arrays("world", times, pos, wrap_angle(yaws), modes)


def timeline_from_route(route: Waypoints) -> ModeTimeline:
    """Airborne intervals of a route: take-off at its first air sample, landing completed at
    the first ground sample after it, so ``timeline.modes_at(route.times) == route.modes``."""
    t = route.times
    air = np.array([m is Mode.AIR for m in route.modes])
    segments: list[tuple[float, float | None]] = []
    k = 0
    while k < len(air):
        if air[k]:
            start = t[k]
            end = k
            while end < len(air) and air[end]:
                end += 1
            segments.append((float(start), float(t[end]) if end < len(air) else None))
            k = end
        else:
            k += 1
    return ModeTimeline(max(float(t[-1]), 1e-6), tuple(segments))


def interpolate_route(route: Waypoints, times: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Positions (T, 3) and yaws (T,) at ``times`` (linear; yaw unwrapped, so no 2π jumps)."""
    t = route.times
    p = route.positions
    yaw = np.unwrap(np.where(np.isnan(route.yaws), 0.0, route.yaws))
    q = np.clip(np.asarray(times, dtype=float), t[0], t[-1])
    pos = np.stack([np.interp(q, t, p[:, i]) for i in range(3)], axis=1)
    return pos, wrap_angle(np.interp(q, t, yaw))


def densify(route: Waypoints, spacing: float = 0.02) -> tuple[FloatArray, np.ndarray]:
    """Points (M, 3) every ``spacing`` metres along the route polyline and each point's mode
    (True = air), for collision checks."""
    p = route.positions
    modes = route.modes
    pts, air = [p[:1]], [modes[0] is Mode.AIR]
    for k in range(len(p) - 1):
        n = max(1, math.ceil(np.linalg.norm(p[k + 1] - p[k]) / spacing))
        f = np.arange(1, n + 1)[:, None] / n
        pts.append(p[k] + f * (p[k + 1] - p[k]))
        seg_air = modes[k] is Mode.AIR or modes[k + 1] is Mode.AIR
        air.extend([seg_air] * (n - 1) + [modes[k + 1] is Mode.AIR])
    return np.concatenate(pts), np.array(air)


@dataclass(frozen=True)
class RouteCheck:
    """How a route sits in its world.

    ``min_obstacle_distance``: smallest distance (m) from the densified route to any non-ground
    primitive. ``min_ground_clearance``: smallest height (m) of the densified route above the
    ground beneath it. ``max_ride_height_error``: largest |height above ground − camera height|
    (m) over the ground-mode waypoints. ``max_ground_slope``: steepest terrain (rad) under the
    densified ground segments.
    """

    min_obstacle_distance: float
    min_ground_clearance: float
    max_ride_height_error: float
    max_ground_slope: float

    def collision_free(
        self, robot_radius: float, camera_height: float, max_slope: float = math.radians(20.0)
    ) -> bool:
        """No obstacle within the robot's radius, the body never closer than 10 cm to the ground
        below its standing camera height (terrain bumps between waypoints), ground waypoints at
        ride height, and no ground segment steeper than ``max_slope``."""
        return (
            self.min_obstacle_distance > robot_radius
            and self.min_ground_clearance > camera_height - 0.1
            and self.max_ride_height_error < 1e-6
            and self.max_ground_slope <= max_slope
        )


def check_route(scene: Scene, route: Waypoints, camera_height: float, spacing: float = 0.02) -> RouteCheck:
    """Measure a route against its world (see :class:`RouteCheck`)."""
    pts, air = densify(route, spacing)
    obstacle = float(scene.obstacle_distance(pts).min())
    clearance = float(scene.height_above_ground(pts).min())
    on_ground = np.array([m is Mode.GROUND for m in route.modes])
    ride = scene.height_above_ground(route.positions[on_ground]) - camera_height
    ride_err = float(np.abs(ride).max()) if len(ride) else 0.0
    slope = 0.0
    g = pts[~air]
    if len(g):
        top = scene.ground_height(g[:, 0], g[:, 1])
        for terrain in scene.primitives:
            if isinstance(terrain, Terrain):
                under = np.isclose(terrain.top_height(g[:, 0], g[:, 1]), top)
                if np.any(under):
                    slope = max(slope, float(terrain.slope(g[under, 0], g[under, 1]).max()))
    return RouteCheck(obstacle, clearance, ride_err, slope)
