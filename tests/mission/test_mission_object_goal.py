"""The closed loop refines an object goal's stop once the object is measured (slow: one mission
in the simulated world, a minute or more on 2 cores).

red-box-2 ("go to the red box"): the calibrated imagination ends 0.3-0.45 m in front of the
imagined box; once the ToF has seen the real box over the barrier, the stop is put that far (at
least the clearance) in front of it."""

from __future__ import annotations

import re

import numpy as np
import pytest

from tadreamer.experiments.mission_bench import simulated_mission
from tadreamer.experiments.planner_missions import scenario_robot
from tadreamer.mission import MissionConfig
from tadreamer.mission.stop import surface_ahead
from tadreamer.planning.stop import move_threshold
from tadreamer.sim.scenarios import get_scenario

pytestmark = pytest.mark.slow


def test_the_loop_moves_the_stop_to_the_measured_objects_approach_side():
    result, _, _ = simulated_mission("red-box-2", 0, MissionConfig(loop="closed"))
    robot = scenario_robot(get_scenario("red-box-2"))
    moved = "object goal: the stop moved"
    refined = [it for it in result.iterations if any(w.startswith(moved) for w in it.warnings)]
    assert refined  # the box was measured on the way and the stop moved in front of it
    box = np.array([5.2, 0.2])  # the red box's centre (world; 0.55 m wide)
    for it in refined:
        stop = it.route[-1].position
        u = (box - stop[:2]) / np.linalg.norm(box - stop[:2])  # the robot comes from the -x side
        ground = stop[2] - robot.ride_height
        gap = surface_ahead(result.measured.points, stop, u, robot.radius, (ground + 0.25, ground + 1.5))
        # the stand-off kept: the imagined one, at least the clearance (the note states it)
        note = next(w for w in it.warnings if w.startswith(moved))
        standoff = float(re.search(r"([0-9.]+) m in front of the measured object", note).group(1))
        assert standoff >= move_threshold(robot) - 1e-9
        assert gap is not None and gap == pytest.approx(standoff, abs=0.1)
        assert stop[0] < box[0] - 0.275  # on the approach side, not on or beside the box
