"""A scenario seen from where the robot is now: the rest of its true route, from the current pose.

A re-imagination mid-mission starts from the robot's current frame, so the simulated video must
start there too: :func:`rebase_scenario` gives the scenario whose start pose is the robot's body
pose and whose route is the robot's position followed by the true route's samples after the
point of it nearest to the robot, re-timed over the clip's duration (an imagined video always
lasts the model's clip length); a robot past the route's end or beside it (its nearest point is
the end) gets the robot's position and the end. The world (``scene``) may be the one as it is now (a dynamic
variant's arrivals included). A pose within :data:`SAME_M` and :data:`SAME_RAD` of the
scenario's own start gives the scenario unchanged, so the first imagination of a mission is the
one it always was.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tadreamer.errors import ValidationError
from tadreamer.frames import FloatArray, as_transform, wrap_angle, yaw_from_rotation
from tadreamer.sim.camera import body_pose
from tadreamer.sim.join import ground_join
from tadreamer.sim.scenarios import ROUTE_DURATION_S, Scenario
from tadreamer.sim.scene import Scene
from tadreamer.types import Mode, Waypoints

__all__ = ["MIN_REST_M", "SAME_M", "SAME_RAD", "rebase_scenario"]

#: A pose this close (m, rad of yaw) to the scenario's start is the start.
SAME_M = 0.01
SAME_RAD = math.radians(0.5)
#: A robot this close (m) to the route's end has nothing left to imagine.
MIN_REST_M = 0.05


def rebase_scenario(
    scenario: Scenario, T_world_body: FloatArray, mode: Mode | None = None, scene: Scene | None = None
) -> Scenario:
    """``scenario`` from the level body pose of ``T_world_body`` (``world``; its yaw is kept,
        roll and pitch dropped as the sim's bodies are level), the robot in ``mode`` (None: the
        route's mode where the robot is), in ``scene``
        (default: the scenario's). ValidationError when the robot is less than :data:`MIN_REST_M` from
    the route's end."""
    T = as_transform(T_world_body, "T_world_body")
    p, yaw = np.asarray(T[:3, 3], dtype=np.float64), yaw_from_rotation(T[:3, :3])
    T0 = scenario.T_world_start
    same = (
        float(np.linalg.norm(p - T0[:3, 3])) < SAME_M
        and abs(wrap_angle(yaw - yaw_from_rotation(T0[:3, :3]))) < SAME_RAD
        and mode in (None, scenario.route[0].mode)
    )
    world = scene if scene is not None else scenario.scene
    if same:
        return scenario if world is scenario.scene else dataclasses.replace(scenario, scene=world)
    return dataclasses.replace(
        scenario,
        scene=world,
        T_world_start=body_pose(p, yaw),
        route=_rest_of_route(
            scenario.route, p, yaw, mode, world, scenario.robot_radius, scenario.camera_height
        ),
    )


def _rest_of_route(
    route: Waypoints,
    p: FloatArray,
    yaw: float,
    mode: Mode | None,
    scene: Scene | None = None,
    radius: float = 0.0,
    ride_height: float = 0.0,
) -> Waypoints:
    """``p`` then the samples of ``route`` after its point nearest to ``p`` (a projection on its
    polyline), on a clip of the route's own duration at constant speed. A rolling robot in
    ``scene`` that cannot drive straight there joins the route where it can
    (:func:`~tadreamer.sim.join.ground_join`, ``radius`` and ``ride_height`` its body's)."""
    P = route.positions
    a, b = P[:-1], P[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + u[:, None] * ab - p, axis=1)))
    after = np.arange(k + 1, len(P))
    if u[k] >= 1.0 - 1e-9:
        after = after[1:]
    if float(np.linalg.norm(P[-1] - p)) < MIN_REST_M:
        raise ValidationError(
            f"the robot at {np.round(p, 2).tolist()} is at the end of the scenario's route: "
            "nothing is left to imagine"
        )
    if not len(after):  # past the route's end or beside it, the end still ahead: go straight there
        after = np.array([len(P) - 1])
    if mode is None:
        mode = route.modes[k] if u[k] < 0.5 else route.modes[k + 1]
    if scene is not None and mode is Mode.GROUND:
        after = ground_join(scene, P, route.modes, p, after, radius, ride_height)
    positions = np.vstack([p, P[after]])
    seg = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    positions = positions[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    duration = float(route.times[-1]) if float(route.times[-1]) > 0 else ROUTE_DURATION_S
    times = s / s[-1] * duration
    yaws = np.concatenate([[yaw], route.yaws[after]])[keep]
    modes = [mode, *(route.modes[i] for i in after)]
    modes = [m for m, kept in zip(modes, keep, strict=True) if kept]
    return Waypoints.from_arrays("world", times, positions, yaws, modes)
