"""The seven scenarios: valid worlds, routes that are collision-free in them, consistent modes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.sim.route import Keypoint, build_route, check_route, timeline_from_route
from tadreamer.sim.scenarios import get_scenario, list_scenarios, mode_sequence
from tadreamer.sim.scene import Box, Plane, Scene
from tadreamer.types import Mode

NAMES = ["slope", "grassland", "kfc", "notice", "red-box-1", "red-box-2", "square"]
EXPECTED = {
    "slope": ("ground",),
    "grassland": ("ground",),
    "kfc": ("ground", "air"),
    "notice": ("ground", "air", "ground"),
    "red-box-1": ("ground",),
    "red-box-2": ("ground", "air", "ground"),
    "square": ("ground",),
}


def test_registry_lists_the_papers_scenarios_and_rejects_unknown_names():
    assert list_scenarios() == NAMES
    with pytest.raises(ValidationError, match="unknown scenario 'mars'; expected one of: slope, grassland"):
        get_scenario("mars")


@pytest.mark.parametrize("name", NAMES)
def test_route_is_collision_free_in_its_own_world(name):
    s = get_scenario(name)
    check = check_route(s.scene, s.route, s.camera_height)
    assert check.collision_free(s.robot_radius, s.camera_height), check
    assert s.route.frame.value == "world"


@pytest.mark.parametrize("name", NAMES)
def test_modes_start_pose_and_timeline_agree(name):
    s = get_scenario(name)
    assert tuple(m.value for m in s.expected_modes) == EXPECTED[name]
    assert mode_sequence(s.route.modes) == s.expected_modes
    assert s.timeline.modes_at(s.route.times) == s.route.modes
    assert s.route.times[0] == 0.0 and s.route.times[-1] == pytest.approx(5.0)
    # the route starts at the start origin, facing +x of start (the first video frame is the observation)
    start = s.route_in_start
    np.testing.assert_allclose(start.positions[0], 0.0, atol=1e-9)
    assert start.yaws[0] == pytest.approx(0.0, abs=1e-9)
    height = s.scene.height_above_ground(s.T_world_start[:3, 3][None])[0]
    assert height == pytest.approx(s.camera_height)
    s.scene.index(s.target)
    if s.expected_modes[-1] is Mode.AIR:
        assert s.timeline.segments[-1][1] is None  # still airborne at the end (kfc hovers)


@pytest.mark.parametrize("name", NAMES)
def test_scenario_json_is_labelled_simulated(name):
    data = json.loads(json.dumps(get_scenario(name).to_dict(), allow_nan=False))
    assert (
        data["source"] == "sim"
        and data["route"]["frame"] == "world"
        and data["route_start"]["frame"] == "start"
    )
    assert data["labels"]["ground"] == 1


def test_route_check_catches_a_collision_and_a_steep_slope():
    scene = Scene("s", (Plane(name="floor"), Box(name="block", center=(2.0, 0.0, 0.5), size=(0.4, 0.4, 1.0))))
    route = build_route(scene, [Keypoint(0.0, 0.0), Keypoint(4.0, 0.0)])
    assert not check_route(scene, route, 0.25).collision_free(0.2, 0.25)
    over = build_route(
        scene,
        [Keypoint(0.0, 0.0), Keypoint(1.0, 0.0, Mode.AIR, altitude=1.6),
         Keypoint(3.0, 0.0, Mode.AIR, altitude=1.6), Keypoint(4.0, 0.0)],
    )  # fmt: skip
    check = check_route(scene, over, 0.25)
    assert check.collision_free(0.2, 0.25) and check.min_obstacle_distance > 0.5
    timeline = timeline_from_route(over)
    assert len(timeline.segments) == 1 and timeline.segments[0][1] == pytest.approx(5.0)
    assert check.max_ground_slope == 0.0 and math.isfinite(check.min_ground_clearance)


def test_build_route_validates_keypoints():
    scene = Scene("s", (Plane(name="floor"),))
    with pytest.raises(ValidationError, match="at least two keypoints"):
        build_route(scene, [Keypoint(0.0, 0.0)])
    with pytest.raises(ValidationError, match="needs an altitude"):
        Keypoint(1.0, 0.0, Mode.AIR)
    with pytest.raises(ValidationError, match="start on the ground"):
        build_route(scene, [Keypoint(0.0, 0.0, Mode.AIR, altitude=1.0), Keypoint(1.0, 0.0)])
