"""Partial plans that make no progress: counted, re-imagined, and a stop that says why."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.errors import ConfigError
from tadreamer.mission import MissionConfig, decide
from tadreamer.mission.progress import PROGRESS_M, RouteProgress, to_go
from tadreamer.mission.reimagine import why_reimagine
from tadreamer.types import Mode, Waypoints


def _route(*xy: tuple[float, float]) -> Waypoints:
    p = np.array([[x, y, 0.25] for x, y in xy])
    n = len(p)
    return Waypoints.from_arrays("world", np.arange(n, dtype=float), p, np.zeros(n), [Mode.GROUND] * n)


def test_to_go_is_the_path_from_the_robot_through_the_waypoints_left():
    assert to_go(_route((0.0, 0.0), (3.0, 4.0), (3.0, 6.0))) == pytest.approx(7.0)
    assert to_go(_route((1.0, 1.0))) == 0.0


def _after(to_go_m: list[float], rounds: list[int] | None = None) -> RouteProgress:
    track = RouteProgress()
    for k, m in enumerate(to_go_m):
        track = track.update(m, 0 if rounds is None else rounds[k])
    return track


def test_iterations_that_gain_less_than_the_threshold_count_until_the_limit():
    creeping = [6.0, 5.95, 5.9, 5.97, 5.92]  # square seed 0: a few cm per partial plan
    track = _after(creeping)
    assert track.idle == 4 and track.best_m == 6.0
    reason = track.stuck(4)
    assert reason is not None and "4 iterations in a row" in reason and "6.00 m still to go" in reason
    assert track.stuck(5) is None
    assert track.stuck(0) is None  # stall_iterations = 0: never


def test_progress_or_a_new_route_starts_the_count_over():
    gaining = [6.0, 5.9, 5.8, 6.0 - PROGRESS_M - 0.01]  # slow, but it adds up
    assert _after(gaining).idle == 0 and _after(gaining).best_m == pytest.approx(5.74)
    assert _after([6.0, 6.0, 6.0, 6.0, 6.0], rounds=[0, 0, 0, 1, 1]).idle == 1  # re-imagined at the 4th
    assert _after([6.0, 6.0, 6.0, 6.0, 6.0]).stuck(4) is not None


def test_no_progress_is_a_reason_to_re_imagine_after_the_others():
    stuck = why_reimagine(None, None, "4 iterations")
    assert stuck is not None and stuck.startswith("the plans make no progress along the route (4")
    assert why_reimagine("blocked", None, "4 iterations").startswith("the route ahead cannot be planned")
    assert why_reimagine(None, "low-overlap", "4 iterations").startswith("the calibration is voided")
    assert why_reimagine(None, None) is None


def _decide(**kw):
    args = {
        "finished": False,
        "goal_offset": np.array([2.0, 0.0, 0.0]),
        "mode_ok": True,
        "tolerance": 0.5,
        "collision": False,
        "iterations": 1,
        "robot_s": 1.0,
        "wall_s": 1.0,
        "config": MissionConfig(),
    }
    args.update(kw)
    return decide(**args)


def test_no_progress_with_the_budget_spent_stops_with_its_reason():
    why = "4 iterations in a row brought the robot no 0.25 m closer along the route (5.20 m still to go)"
    d = _decide(no_progress=f"{why}; the re-imagination budget is spent (2 of max_reimaginations = 2)")
    assert d.action == "stop" and d.reason.startswith("4 iterations in a row")
    assert "budget is spent" in d.reason
    assert _decide(no_progress=why, finished=True, goal_offset=np.zeros(3)).action == "reached"
    assert _decide(no_progress=why, collision=True).reason == "collision"
    assert _decide(no_progress=None).action == "continue"


def test_stall_iterations_is_a_mission_key_and_zero_turns_it_off():
    assert MissionConfig().stall_iterations == 4
    assert MissionConfig.from_dict({"stall_iterations": 0}).stall_iterations == 0
    with pytest.raises(ConfigError, match=r"mission\.stall_iterations: must be an integer"):
        MissionConfig.from_dict({"stall_iterations": 2.5})
    with pytest.raises(ConfigError, match=r"mission\.stall_iterations: must be a number >= 0"):
        MissionConfig.from_dict({"stall_iterations": -1})
