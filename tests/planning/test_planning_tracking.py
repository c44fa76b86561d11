"""The tracking controller's bound in the clearance (issue 20): a robot that follows its plan
within ``ground.tracking_error`` / ``air.tracking_error`` gets a plan that keeps the radius plus
that bound from every obstacle, so the executed body does not touch one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tadreamer.planning import PlanningInfeasibleError, RobotConfig, plan, robot_config_from_dict
from tadreamer.planning.clearance import body_clearance, safe_clearance
from tadreamer.sim.fixtures.box_worlds import boxes_world
from tadreamer.types import Mode, Waypoints

#: A wall across the hall at x = 4-4.4, wall to wall but for a 0.9 m gap at y = 3.
WALL = [[4.0, 0.0, 0.0, 4.4, 2.55, 1.0], [4.0, 3.45, 0.0, 4.4, 6.5, 1.0]]


@pytest.fixture(scope="module")
def hall():
    return boxes_world(WALL, size=(8.0, 6.5), rng=3)


def _mission() -> Waypoints:
    pos = np.array([[1.0, 3.0, 0.2], [7.0, 3.0, 0.2]])
    return Waypoints.from_arrays("world", np.arange(2.0), pos, modes=["ground", "ground"])


def _clearance(hall, robot: RobotConfig) -> float:
    traj = plan(hall.cloud, _mission(), robot).trajectory
    return float(hall.clearance(traj.position).min())


def test_the_tracking_bound_is_kept_clear_on_the_ground(hall):
    robot = RobotConfig()  # radius 0.3: the 0.9 m gap leaves 0.45 m, enough for the bare body
    bare = _clearance(hall, robot)
    assert robot.radius <= bare  # through the gap

    def tracking(error: float) -> RobotConfig:
        return dataclasses.replace(robot, ground=dataclasses.replace(robot.ground, tracking_error=error))

    # a body 0.2 m off its plan would touch the gap's sides: no plan, rather than one that hits
    with pytest.raises(PlanningInfeasibleError, match=r"segment 0 \(ground"):
        plan(hall.cloud, _mission(), tracking(0.2))
    assert _clearance(hall, tracking(0.05)) >= robot.radius + 0.05 - 1e-3  # the gap still fits 0.35 m


def test_the_clearances_add_each_mode_s_bound():
    robot = robot_config_from_dict(
        {"radius": 0.2, "ground": {"tracking_error": 0.05}, "air": {"tracking_error": 0.08}}
    )
    assert body_clearance(robot, Mode.GROUND) == pytest.approx(0.25)
    assert body_clearance(robot, Mode.AIR) == pytest.approx(0.28)
    # the optimiser's aim: the radius plus the larger of the safety margin (0.1) and the bound
    assert safe_clearance(robot, Mode.AIR) == pytest.approx(0.3)
    wide = robot_config_from_dict({"radius": 0.2, "air": {"tracking_error": 0.15}})
    assert safe_clearance(wide, Mode.AIR) == pytest.approx(0.35)
    assert body_clearance(RobotConfig(), Mode.AIR) == RobotConfig().radius  # default: no bound
