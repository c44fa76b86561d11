"""A replan warm-started from the trajectory it replaces (issue 20): the old path is the guide
where it still fits, so the optimiser starts from a smooth curve; where it does not, the replan
is exactly the cold one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.frames import Frame
from tadreamer.planning import RobotConfig, plan
from tadreamer.types import Mode, Waypoint, Waypoints


@pytest.fixture
def first(wall_map, wall_mission):
    return plan(wall_map, wall_mission, RobotConfig())


def _from_halfway(first, mission: Waypoints) -> Waypoints:
    """The mission from halfway along the first ground piece (the robot's stop there)."""
    traj = first.trajectory
    i = int(np.flatnonzero([m is Mode.GROUND for m in traj.modes])[0] + first.pieces[0].duration / 0.1)
    head = Waypoint(0.0, traj.position[i], None, Mode.GROUND)
    return Waypoints(Frame.WORLD, (head, *mission.items[1:]))


def test_a_warm_replan_follows_the_old_path_with_fewer_iterations(wall_map, wall_mission, first):
    robot = RobotConfig()
    rest = _from_halfway(first, wall_mission)
    cold = plan(wall_map, rest, robot)
    warm = plan(wall_map, rest, robot, warm_start=first.trajectory)
    assert warm.metrics.optimizer_iterations < cold.metrics.optimizer_iterations
    assert warm.metrics.min_clearance_m >= robot.radius
    assert [p.kind for p in warm.pieces] == [p.kind for p in cold.pieces]
    assert np.allclose(warm.trajectory.position[[0, -1]], cold.trajectory.position[[0, -1]])


def test_a_warm_start_that_no_longer_fits_gives_the_cold_plan(wall_map, wall_mission, first):
    robot = RobotConfig()
    rest = _from_halfway(first, wall_mission)
    cold = plan(wall_map, rest, robot)
    shifted = first.trajectory.position + np.array([0.0, 2.5, 0.0])
    away = dataclasses.replace(first.trajectory, position=shifted)
    moved = plan(wall_map, rest, robot, warm_start=away)
    assert len(moved.trajectory) == len(cold.trajectory)
    assert np.array_equal(moved.trajectory.position, cold.trajectory.position)


def test_a_warm_start_must_be_in_world(wall_map, wall_mission, first):
    local = dataclasses.replace(first.trajectory, frame=Frame.START)
    with pytest.raises(ValidationError, match="warm_start must be in the 'world' frame"):
        plan(wall_map, wall_mission, RobotConfig(), warm_start=local)
