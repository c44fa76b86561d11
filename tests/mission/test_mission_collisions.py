"""Two closed-loop collisions of the seeds 0-9 benchmark (main 17bd6e6), now avoided: the plan
round an obstacle that arrived after the imagination hugged its unseen side, where the
imagination's floor ran up to the back of its measured faces (mission.hidden). Slow: a mission
each, a minute or two on 2 cores."""

from __future__ import annotations

import pytest

from tadreamer.experiments.mission_bench import simulated_mission
from tadreamer.mission import MissionConfig

pytestmark = pytest.mark.slow


@pytest.mark.parametrize(
    ("scenario", "seed"),
    [
        ("red-box-1+box", 2),  # rounded the box 0.10 m from its unseen corner: the body at 0.193 m
        ("square+person", 1),  # passed the person 0.15 m from its unseen back: the body at 0.197 m
    ],
)
def test_the_closed_loop_keeps_clear_of_the_unseen_side_of_an_arrived_obstacle(scenario, seed):
    result, checks, error = simulated_mission(scenario, seed, MissionConfig(loop="closed"))
    assert checks["collision_free"], result.decision.reason
    assert checks["reached"] and error <= 0.5
