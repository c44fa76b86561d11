"""A robot that can plan only a few metres of its route goes there and looks again.

On grassland seed 6 the swell's crest hid the ground 2.5 m ahead and the imagined ground beyond
it lay 0.2 m too high: no plan reached even a third of the route, so the loop re-imagined from
the start twice (each new route ran into the same crest) and stopped 11.62 m from the flag. The
route's next two waypoints could be planned on what the first frame measured: once the robot has
turned to look from where it stands, the loop plans down to the next waypoint."""

from __future__ import annotations

import pytest

from tadreamer.experiments.mission_bench import simulated_mission
from tadreamer.mission import MissionConfig
from tadreamer.mission.loop import _prefix_lengths


def test_shorter_routes_go_down_to_the_next_waypoint_once_the_robot_has_looked():
    assert _prefix_lengths(11) == [11, 8, 6, 4]  # first: a third at least, then turn to look
    assert _prefix_lengths(11, nearest=True) == [11, 8, 6, 4, 3, 2]
    assert _prefix_lengths(7, nearest=True) == [7, 5, 4, 3, 2]
    assert _prefix_lengths(4, nearest=True) == [4, 3, 2] and _prefix_lengths(2, nearest=True) == [2]
    for n in range(2, 30):
        out = _prefix_lengths(n, nearest=True)
        assert out[0] == n and out[-1] == 2 and out == sorted(set(out), reverse=True)


@pytest.mark.slow
def test_grassland_seed_6_rolls_to_the_crest_and_reaches_the_flag():
    result, checks, error = simulated_mission("grassland", 6, MissionConfig())
    assert all(checks.values()), (checks, result.decision)
    assert error < 0.5
    first, second = result.iterations[:2]
    assert first.plan is None and any("turned in place" in n for n in first.warnings)
    assert second.plan is not None and second.reimagination is None  # then it rolls to the crest
    assert result.reimaginations <= 1  # the goal refinement at most, none from the start
