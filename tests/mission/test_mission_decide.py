"""The loop's stop conditions: a pure function of its state, every branch with its reason."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.mission import MissionConfig, decide

CFG = MissionConfig(max_iterations=5, max_robot_s=100.0, max_wall_s=60.0)
AT_GOAL = np.array([0.1, 0.1, 0.05])
FAR = np.array([2.0, 0.0, 0.0])


def _decide(**kw):
    args = {
        "finished": False,
        "goal_offset": FAR,
        "mode_ok": True,
        "tolerance": 0.5,
        "collision": False,
        "iterations": 1,
        "robot_s": 1.0,
        "wall_s": 1.0,
        "config": CFG,
    }
    args.update(kw)
    return decide(**args)


def test_the_goal_is_reached_only_at_the_end_of_the_plan_in_the_expected_mode():
    assert _decide(finished=True, goal_offset=AT_GOAL).action == "reached"
    assert _decide(finished=False, goal_offset=AT_GOAL).action == "continue"  # passing by is not arriving
    wrong_mode = _decide(finished=True, goal_offset=AT_GOAL, mode_ok=False)
    assert wrong_mode.action == "continue"  # the closed loop replans (e.g. to land)
    open_cfg = MissionConfig(loop="open")
    assert _decide(finished=True, goal_offset=AT_GOAL, mode_ok=False, config=open_cfg).action == "stop"


def test_horizontal_and_vertical_tolerances_are_separate():
    assert _decide(finished=True, goal_offset=np.array([0.4, 0.3, 0.0])).action == "reached"  # 0.5 m
    assert _decide(finished=True, goal_offset=np.array([0.0, 0.0, 0.6])).action == "continue"


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"collision": True, "goal_offset": AT_GOAL, "finished": True}, "collision"),
        ({"no_plan": "segment 0 is blocked"}, "no plan: segment 0 is blocked"),
        ({"iterations": 5}, "max_iterations (5)"),
        ({"robot_s": 100.0}, "max_robot_s (100 s)"),
        ({"wall_s": 61.0}, "max_wall_s (60 s)"),
        ({"requested": "cancelled on /tadreamer/cancel"}, "cancelled on /tadreamer/cancel"),
        ({"halted": "the recording ends at 2.93 s"}, "the recording ends at 2.93 s"),
    ],
)
def test_each_stop_condition_says_why(kw, reason):
    d = _decide(**kw)
    assert d.action == "stop" and reason in d.reason


def test_the_open_loop_stops_at_the_end_of_its_one_plan():
    d = _decide(finished=True, config=MissionConfig(loop="open"))
    assert d.action == "stop" and "from the goal" in d.reason
    assert _decide(finished=True).action == "continue"  # the closed loop replans instead


def test_a_plan_that_ends_where_the_last_one_did_stops_the_loop():
    d = _decide(finished=True, stalled=True)
    assert d.action == "stop" and "get no closer" in d.reason
    assert _decide(finished=True, stalled=False).action == "continue"
    assert _decide(finished=True, stalled=True, goal_offset=AT_GOAL).action == "reached"


def test_a_stop_from_outside_or_the_world_yields_to_a_reached_goal_and_a_collision():
    outside = {"requested": "cancelled", "halted": "the recording ends"}
    assert _decide(finished=True, goal_offset=AT_GOAL, **outside).action == "reached"
    assert _decide(collision=True, **outside).reason == "collision"
    assert _decide(**outside).reason == "cancelled"


def test_no_progress_with_the_budget_spent_stops_with_its_reason():
    why = "4 iterations in a row brought the robot no 0.25 m farther along the route (5.20 of its 12.00 m)"
    d = _decide(no_progress=f"{why}; the re-imagination budget is spent (2 of max_reimaginations = 2)")
    assert d.action == "stop" and d.reason.startswith("4 iterations in a row")
    assert "budget is spent" in d.reason
    assert _decide(no_progress=why, finished=True, goal_offset=np.zeros(3)).action == "reached"
    assert _decide(no_progress=why, collision=True).reason == "collision"
    assert _decide(no_progress=None).action == "continue"
