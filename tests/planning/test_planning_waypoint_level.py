"""A ground waypoint moved out of an obstacle stays on the ground it asks for: never onto the top
of a box beside it (red-box-2 seed 1: the stop went onto the red box, 0.66 m up, the landing
followed it there and the robot came down into the box), nor onto a box top when the floor in
front of it is in no frame (red-box-2 seed 7)."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.frames import Frame
from tadreamer.planning import RobotConfig, build_map
from tadreamer.planning.errors import PlanningInfeasibleError
from tadreamer.planning.segments import prepare_waypoints
from tadreamer.types import PointCloud, Waypoints


def _grid(x: np.ndarray, y: np.ndarray, z: float | None = None, x_const: float | None = None) -> np.ndarray:
    a, b = np.meshgrid(x, y, indexing="ij")
    if x_const is not None:  # a vertical face at x = x_const: (y, z) grid
        return np.stack([np.full(a.size, x_const), a.ravel(), b.ravel()], axis=1)
    return np.stack([a.ravel(), b.ravel(), np.full(a.size, z)], axis=1)


def test_a_ground_waypoint_in_front_of_a_box_is_moved_on_the_floor_not_onto_the_box():
    # floor up to x = 3.6 (the floor beyond it unseen), a wall across at x = 3.3-3.4 leaving no
    # room in front of the box, and a box 0.55 m high from x = 4.0 whose top is all that was
    # measured past it: the nearest free cell is on the box (0.8 m), the nearest on the floor
    # behind the wall (1.1 m)
    step = 0.05
    floor = _grid(np.arange(0, 3.6, step), np.arange(0, 4.0, step), 0.0)
    floor = floor[(floor[:, 0] < 3.3) | (floor[:, 0] > 3.4)]
    top = _grid(np.arange(4.0, 7.0, step), np.arange(0, 4.0, step), 0.55)
    face = _grid(np.arange(0, 4.0, step), np.arange(0, 0.55, step), x_const=4.0)
    wall = np.vstack([_grid(np.arange(0, 4.0, step), np.arange(0, 1.5, step), x_const=x) for x in (3.3, 3.4)])
    cloud = PointCloud(np.vstack([floor, top, face, wall]), {}, Frame.WORLD)
    robot = RobotConfig()
    z = robot.ride_height
    wps = Waypoints.from_arrays("world", [0, 1], [[1.0, 2.0, z], [3.95, 2.0, z]], modes=["ground"] * 2)
    world = build_map(cloud, robot, include=wps.positions)
    stop = prepare_waypoints(world, wps.with_positions(world.to_local(wps.positions)), robot)[1]
    moved = world.to_world(stop.position)
    assert stop.moved > 0.1
    assert abs(moved[2] - z) < robot.ground.max_step  # on the floor
    assert moved[0] < 3.3  # behind the wall, where the floor is


def test_a_ground_waypoint_is_not_moved_onto_a_higher_level_when_no_floor_is_in_reach():
    # red-box-2 seed 7: the floor in front of the box was in no frame; the terrain ramped up from
    # a few returns onto the box's top, so the only free ground within the search radius of the
    # stop lay 0.45-0.55 m above the stop's floor, more than the body's height: the stop went
    # there (the robot landed on the box, into it). Now there is no such move, and no plan.
    step = 0.05
    floor = _grid(np.arange(0, 2.0, step), np.arange(0, 4.0, step), 0.0)
    xs = np.arange(2.6, 4.0, step)
    ramp = np.vstack(
        [_grid(np.array([x]), np.arange(0, 4.0, step), 0.45 + 0.1 * (x - 2.6) / 1.4) for x in xs]
    )
    top = _grid(np.arange(4.0, 7.0, step), np.arange(0, 4.0, step), 0.55)
    post = _grid(np.arange(1.8, 2.2, step), np.arange(0.6, 1.0, step), x_const=4.2)  # the stop's in it
    cloud = PointCloud(np.vstack([floor, ramp, top, post]), {}, Frame.WORLD)
    robot = RobotConfig()
    z = robot.ride_height
    # (the route arrives from 0.6 m: no approach side to judge, the stop goes to the nearest free place)
    wps = Waypoints.from_arrays("world", [0, 1], [[3.6, 2.0, z], [4.2, 2.0, z]], modes=["ground"] * 2)
    world = build_map(cloud, robot, include=wps.positions)
    local = wps.with_positions(world.to_local(wps.positions))
    assert robot.body_height < 0.45
    another_level = r"free terrain within 1.5 m lies on another level, 0.[45]\d m above"
    with pytest.raises(PlanningInfeasibleError, match=another_level):
        prepare_waypoints(world, local, robot)
