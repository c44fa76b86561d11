"""A robot that can plan only a few metres of its route goes there and looks again.

On grassland seed 6 the swell's crest hid the ground 2.5 m ahead and the imagined ground beyond
it lay 0.2 m too high: no plan reached even a third of the route, so the loop re-imagined from
the start twice (each new route ran into the same crest) and stopped 11.62 m from the flag. The
route's next two waypoints could be planned on what the first frame measured."""

from __future__ import annotations

import pytest

from tadreamer.experiments.mission_bench import simulated_mission
from tadreamer.mission import MissionConfig
from tadreamer.mission.loop import _prefix_lengths


def test_shorter_routes_go_down_to_the_next_waypoint():
    assert _prefix_lengths(11) == [11, 8, 6, 4, 3, 2]
    assert _prefix_lengths(7) == [7, 5, 4, 3, 2]
    assert _prefix_lengths(4) == [4, 3, 2] and _prefix_lengths(2) == [2]
    for n in range(2, 30):
        out = _prefix_lengths(n)
        assert out[0] == n and out[-1] == 2 and out == sorted(set(out), reverse=True)


@pytest.mark.slow
def test_grassland_seed_6_rolls_to_the_crest_and_reaches_the_flag():
    result, checks, error = simulated_mission("grassland", 6, MissionConfig())
    assert all(checks.values()), (checks, result.decision)
    assert error < 0.5
    first = result.iterations[0]
    assert first.plan is not None  # it rolled off at once, no turn and no re-imagination from the start
