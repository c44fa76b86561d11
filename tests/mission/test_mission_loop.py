"""The loop end to end in the simulated world (slow: each mission is a minute or more on 2 cores).

red-box-2 seed 0 is the scene where the one-shot plan misses the goal by more than a metre (the
imagined route's far end, extrapolated from the first ToF frame) and the closed loop, re-calibrated
on what it sees on the way, ends within the tolerance; red-box-1+box puts a box on the ground route
after the start."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tadreamer.experiments.mission_bench import simulated_mission
from tadreamer.mission import MissionConfig
from tadreamer.mission.replan import state_at
from tadreamer.sim.world import dynamic_variant
from tadreamer.types import Mode

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def red_box_2():
    return {loop: simulated_mission("red-box-2", 0, MissionConfig(loop=loop)) for loop in ("open", "closed")}


def test_the_open_loop_misses_the_goal_and_the_closed_loop_recalibrates_on_the_way(red_box_2):
    open_result, open_checks, open_error = red_box_2["open"]
    closed_result, closed_checks, _ = red_box_2["closed"]
    assert len(open_result.iterations) == 1 and not open_checks["reached"] and open_error > 0.5
    assert closed_checks["collision_free"] and closed_checks["modes_ok"] and len(closed_result.iterations) > 1
    hows = [it.recalibration.how for it in closed_result.iterations if it.recalibration is not None]
    assert hows[0] == "cold" and "warm" in hows[1:]


def test_the_closed_loop_reaches_the_goal_the_open_loop_misses(red_box_2):
    # a strict xfail until today: it landed on measured floor 1.2-1.3 m from the stop (the floor
    # under its hover was in no frame) and was closed in by the ToF's blind ring; mission.floor and
    # the goal refinement (mission.approach) each get it there (docs/mission.md, known misses)
    closed_result, closed_checks, closed_error = red_box_2["closed"]
    assert all(closed_checks.values()) and closed_error < 0.5
    assert closed_result.reached


def test_every_replan_continues_the_command_being_executed(red_box_2):
    result, _, _ = red_box_2["closed"]
    its = [it for it in result.iterations if it.command is not None]
    joined = 0
    for before, after in itertools.pairwise(its):
        if after.plan is None:  # the last command was kept
            continue
        if any(it.reimagination is not None for it in result.iterations[before.index + 1 : after.index]):
            continue  # a re-imagination came between: the robot was brought to rest, planned from its state
        p0, v0, _, _, m0 = state_at(before.command, before.until)
        p1, v1, _, _, m1 = state_at(after.command, 0.0)
        assert np.allclose(p0, p1, atol=1e-4) and np.allclose(v0, v1, atol=1e-4) and m0 is m1
        joined += 1
    assert joined >= 2
    t, _, modes = result.executed_samples()
    assert np.all(np.diff(t) > 0) and modes[0] is Mode.GROUND


def test_a_box_put_on_the_route_is_found_on_the_new_map_and_avoided():
    ((at, box),) = dynamic_variant("red-box-1+box")[1]
    result, checks, _ = simulated_mission("red-box-1+box", 0, MissionConfig(loop="closed"))
    assert all(checks.values())  # at the goal, around the box (judged on the true path)
    on_box = box.signed_distance(result.measured.points) < 0.05
    assert on_box.sum() >= 20  # the box is on the grown map
    replanned = [it for it in result.iterations if it.t > at and it.plan is not None]
    assert replanned  # and the loop planned again after it arrived
    assert any(
        it.stopped_by == "new geometry on the plan ahead" and it.t + it.until >= at
        for it in result.iterations
    )
    _, open_checks, _ = simulated_mission("red-box-1+box", 0, MissionConfig(loop="open"))
    assert not open_checks["collision_free"]  # the one-shot plan drives into it


def test_the_iteration_limit_stops_the_mission_and_says_so():
    result, _, _ = simulated_mission("red-box-2", 1, MissionConfig(max_iterations=1))
    assert result.decision.action == "stop" and "max_iterations (1)" in result.decision.reason
    assert len(result.iterations) == 1 and not result.reached


def test_a_route_leaving_the_first_frame_sideways_is_seen_by_turning_and_then_planned():
    # square: the route leaves the start 60° to the left, outside the ToF's ±35°: no plan on the
    # first frame (both loops planned nothing); the closed loop turns toward it and plans on
    result, _, _ = simulated_mission("square", 0, MissionConfig(max_iterations=3))
    first, second = result.iterations[:2]
    assert first.plan is None and any("turned in place" in n for n in first.warnings)
    assert np.allclose(first.command.position, first.position, atol=1e-9)  # a turn, not a move
    assert second.plan is not None
    _, p, _ = result.executed_samples()
    assert np.linalg.norm(p[-1, :2] - p[0, :2]) > 1.0  # and it went on along the route
