"""A robot beside its route joins it again where it can drive: the rebased route's first leg."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.sim.camera import body_pose
from tadreamer.sim.join import drivable
from tadreamer.sim.rebase import rebase_scenario
from tadreamer.sim.scenarios import get_scenario, list_scenarios
from tadreamer.types import Mode

#: Where square seed 0's robot stood when it re-imagined: beside the ramp, in front of the step.
BESIDE_THE_RAMP = (5.586, 6.728, 0.25)


@pytest.mark.parametrize("name", list_scenarios())
def test_every_ground_leg_of_a_scenarios_own_route_is_drivable(name):
    sc = get_scenario(name)
    P, m = sc.route.positions, sc.route.modes
    for k in range(len(P) - 1):
        if m[k] is Mode.GROUND and m[k + 1] is Mode.GROUND:
            assert drivable(sc.scene, P[k], P[k + 1], sc.robot_radius, sc.camera_height), (name, k)


def test_a_step_or_an_obstacle_on_the_line_is_not_drivable():
    sc = get_scenario("square")
    r, h = sc.robot_radius, sc.camera_height
    assert not drivable(sc.scene, np.array([5.5, 5.5, h]), np.array([5.5, 3.5, h]), r, h)  # the ramp's side
    assert drivable(sc.scene, np.array([1.0, 3.5, h]), np.array([5.5, 3.5, h]), r, h)  # up the ramp
    assert not drivable(sc.scene, np.array([3.0, 6.0, h]), np.array([1.0, 6.0, h]), r, h)  # lamp2 at (2, 6)


def test_a_robot_beside_the_ramp_joins_the_route_at_its_foot_not_across_its_edge():
    sc = get_scenario("square")
    rest = rebase_scenario(sc, body_pose(BESIDE_THE_RAMP, 0.335), Mode.GROUND).route
    P = rest.positions
    assert drivable(sc.scene, P[0], P[1], sc.robot_radius, sc.camera_height)
    assert P[1][0] < 3.3 and abs(P[1][1] - 3.5) < 1e-6  # the route's ramp leg, before the ramp rises
    np.testing.assert_allclose(P[-1], sc.route.positions[-1])


def test_a_robot_on_its_route_goes_on_from_its_nearest_point():
    sc = get_scenario("square")
    on = sc.route.positions[10] + np.array([0.1, 0.05, 0.0])
    rest = rebase_scenario(sc, body_pose(on, 0.0), Mode.GROUND).route
    np.testing.assert_allclose(rest.positions[1], sc.route.positions[11])
