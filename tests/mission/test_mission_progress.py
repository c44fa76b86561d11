"""Partial plans that make no progress: counted, re-imagined, and a stop that says why."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.errors import ConfigError
from tadreamer.mission import MissionConfig
from tadreamer.mission.progress import PROGRESS_M, RouteProgress, along
from tadreamer.mission.reimagine import why_reimagine

ROUTE = np.array([[0.0, 0.0, 0.25], [3.0, 4.0, 0.25], [3.0, 6.0, 0.25]])


def test_along_is_the_robots_foot_on_the_route_and_the_routes_length():
    assert along(ROUTE, np.array([3.2, 5.0, 0.25])) == pytest.approx((6.0, 7.0))
    assert along(ROUTE, np.array([-1.0, -1.0, 0.25]))[0] == 0.0
    assert along(ROUTE[:1], ROUTE[0]) == (0.0, 0.0)


def _after(along_m: list[float], rounds: list[int] | None = None) -> RouteProgress:
    track = RouteProgress()
    for k, m in enumerate(along_m):
        track = track.update(m, 7.0, 0 if rounds is None else rounds[k])
    return track


def test_iterations_that_gain_less_than_the_threshold_count_until_the_limit():
    creeping = [1.0, 1.05, 1.1, 1.03, 1.08]  # square seed 0: a few cm per partial plan
    track = _after(creeping)
    assert track.idle == 4 and track.best_m == 1.0
    reason = track.stuck(4)
    assert reason is not None and "4 iterations in a row" in reason and "(1.00 of its 7.00 m)" in reason
    assert track.stuck(5) is None
    assert track.stuck(0) is None  # stall_iterations = 0: never


def test_progress_or_a_new_route_starts_the_count_over():
    gaining = [1.0, 1.1, 1.2, 1.0 + PROGRESS_M + 0.01]  # slope seed 4 crept 0.1 m per iteration
    assert _after(gaining).idle == 0 and _after(gaining).best_m == pytest.approx(1.26)
    assert _after([1.0, 1.0, 1.0, 1.0, 1.0], rounds=[0, 0, 0, 1, 1]).idle == 1  # re-imagined at the 4th
    assert _after([1.0, 1.0, 1.0, 1.0, 1.0]).stuck(4) is not None


def test_no_progress_is_a_reason_to_re_imagine_after_the_others():
    stuck = why_reimagine(None, None, "4 iterations")
    assert stuck is not None and stuck.startswith("the plans make no progress along the route (4")
    assert why_reimagine("blocked", None, "4 iterations").startswith("the route ahead cannot be planned")
    assert why_reimagine(None, "low-overlap", "4 iterations").startswith("the calibration is voided")
    assert why_reimagine(None, None) is None


def test_stall_iterations_is_a_mission_key_and_zero_turns_it_off():
    assert MissionConfig().stall_iterations == 4
    assert MissionConfig.from_dict({"stall_iterations": 0}).stall_iterations == 0
    with pytest.raises(ConfigError, match=r"mission\.stall_iterations: must be an integer"):
        MissionConfig.from_dict({"stall_iterations": 2.5})
    with pytest.raises(ConfigError, match=r"mission\.stall_iterations: must be a number >= 0"):
        MissionConfig.from_dict({"stall_iterations": -1})
