"""Goals that are objects (issue 20, item 6): a route ending in a box stops in front of it, on
the side the robot comes from, and a waypoint moved farther than the clearance says so."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.io.trajectory import read_trajectory, write_trajectory
from tadreamer.planning import RobotConfig, plan
from tadreamer.planning.stop import APPROACH_SIDE, move_threshold
from tadreamer.sim.fixtures.box_worlds import boxes_world
from tadreamer.types import Waypoints

#: A 0.6 m box (x 5.0-5.6, y 1.5-2.1) the route runs straight at from the -x side.
BOX = [5.0, 1.5, -0.1, 5.6, 2.1, 0.6]


@pytest.fixture(scope="module")
def box_world():
    return boxes_world([BOX], (8.0, 4.0))


def _mission(stop_x: float, robot: RobotConfig) -> Waypoints:
    z = robot.ride_height
    pos = np.array([[1.0, 1.8, z], [3.0, 1.8, z], [stop_x, 1.8, z]])
    return Waypoints.from_arrays("world", np.arange(3.0), pos, modes=["ground"] * 3)


def test_a_stop_inside_a_box_is_the_free_pose_on_the_approach_side(box_world):
    robot = RobotConfig()
    # 0.15 m from the far face: the nearest free place is behind the box, the approach side 0.9 m back
    result = plan(box_world.cloud, _mission(5.45, robot), robot)
    end = result.trajectory.position[-1]
    assert end[0] < BOX[0]  # in front of the box, where the robot comes from
    assert abs(end[1] - 1.8) < 0.05  # on the approach line, not beside the box
    gap = float(box_world.clearance(np.array([[end[0], end[1], 0.3]]))[0])
    res = robot.planner.resolution
    assert robot.radius <= gap <= move_threshold(robot) + res  # next to it: radius plus a margin
    assert result.waypoints[-1].placed == APPROACH_SIDE


def test_a_move_farther_than_the_clearance_is_a_warning_in_the_trajectory_json(box_world, tmp_path):
    robot = RobotConfig()
    result = plan(box_world.cloud, _mission(5.45, robot), robot)
    shift = result.metrics.max_waypoint_shift_m
    assert shift > move_threshold(robot)
    doc = read_trajectory(write_trajectory(tmp_path / "t.json", result.to_document()))
    moves = [w for w in doc.metrics["warnings"] if w.startswith("waypoint 2 (ground, the stop) moved")]
    assert len(moves) == 1 and f"{shift:.2f} m" in moves[0] and "approach side" in moves[0]
    stop = doc.extra["stop"]
    assert stop["placed"] == APPROACH_SIDE and stop["moved_m"] == pytest.approx(shift)
    assert stop["from"][0] == pytest.approx(5.45) and stop["to"][0] < BOX[0]


def test_a_stop_in_the_open_is_not_moved_and_says_nothing(box_world):
    robot = RobotConfig()
    result = plan(box_world.cloud, _mission(4.0, robot), robot)
    assert result.metrics.max_waypoint_shift_m < 1e-9
    assert not any(" moved " in w for w in result.warnings)
    assert result.waypoints[-1].placed == ""


def test_a_wall_beside_the_stop_is_no_object_goal():
    robot = RobotConfig()
    world = boxes_world([[2.0, 2.0, -0.1, 7.0, 2.6, 0.6]], (8.0, 4.0))  # a wall along the route
    result = plan(world.cloud, _mission(5.0, robot), robot)  # the stop 0.2 m from its side
    last = result.waypoints[-1]
    assert last.placed == "" and 0 < last.moved <= move_threshold(robot)  # stepped aside, not back
    assert abs(last.position[0] - 5.0) < 0.1
