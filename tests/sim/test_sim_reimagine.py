"""Imagining from where the robot is: the sim imaginer and the sim video backend render the rest of
the true route from the current pose, and the first round at the start is the candidate it always was."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.backends.video.sim import SimVideoGenerator
from tadreamer.errors import ValidationError
from tadreamer.imagine.protocols import VideoRequest
from tadreamer.sim.camera import body_pose
from tadreamer.sim.distortion import distortion_preset
from tadreamer.sim.imagination import ImaginationConfig, simulate_candidate
from tadreamer.sim.rebase import rebase_scenario
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.sidecar import CandidateSpec
from tadreamer.sim.world import SimImaginer, SimWorld
from tadreamer.types import Mode, Trajectory


def _forward(world: SimWorld, metres: float, speed: float = 0.4, dt: float = 0.05) -> None:
    """Drive the robot ``metres`` straight ahead along its heading on the ground."""
    T = world.scenario.T_world_start
    start, heading = T[:3, 3], T[:3, 0]
    t = np.arange(0.0, metres / speed + dt / 2, dt)
    p = start + np.outer(t * speed, heading)
    v = np.tile(heading * speed, (len(t), 1))
    yaw = np.full(len(t), math.atan2(heading[1], heading[0]))
    world.execute(
        Trajectory(t, p, v, np.zeros_like(p), yaw, (Mode.GROUND,) * len(t), (None,) * len(t)), t[-1]
    )


def _path_length(recon) -> float:
    c = recon.T_cam0_cam[:, :3, 3]
    return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum())


def _route_length(route) -> float:
    return float(np.linalg.norm(np.diff(route.positions, axis=0), axis=1).sum())


def test_the_start_pose_keeps_the_scenario_and_its_candidate():
    sc = get_scenario("red-box-2")
    assert rebase_scenario(sc, sc.T_world_start) is sc
    world = SimWorld(sc, 0)
    first = SimImaginer(sc, 0, world=world).imagine(world.observe(), sc.instruction)
    before = simulate_candidate(
        sc,
        seed=0,
        config=ImaginationConfig(camera=SimImaginer(sc).camera),
        distortion=distortion_preset("independent"),
    )
    assert np.array_equal(first.reconstruction.depth, before.reconstruction.depth)  # figures stay


def test_the_rest_of_the_route_starts_at_the_pose_and_ends_where_the_route_ends():
    sc = get_scenario("red-box-2")
    p = sc.route.positions[4] + np.array([0.05, -0.03, 0.0])
    rest = rebase_scenario(sc, body_pose(p, 0.1))
    assert np.allclose(rest.T_world_start[:3, 3], p) and np.allclose(rest.route.positions[0], p)
    assert np.allclose(rest.route.positions[-1], sc.route.positions[-1])
    assert rest.route.times[0] == 0.0 and math.isclose(rest.route.times[-1], sc.route.times[-1])
    assert _route_length(rest.route) < _route_length(sc.route) - 1.0
    assert rest.expected_modes == sc.expected_modes and rest.route.modes[-1] is sc.route.modes[-1]
    with pytest.raises(ValidationError, match="nothing is left to imagine"):
        rebase_scenario(sc, body_pose(sc.route.positions[-1], 0.0))


def test_past_the_routes_end_or_beside_it_the_rest_goes_straight_to_the_end():
    sc = get_scenario("slope")  # a ground route (red-box-2's ends in a vertical landing)
    P = sc.route.positions
    end, heading = P[-1], (P[-1] - P[-2]) / np.linalg.norm(P[-1] - P[-2])
    side = np.array([-heading[1], heading[0], 0.0])
    for p in (end + 0.8 * heading, end + 1.1 * side):  # overshot the end; stopped beside it
        rest = rebase_scenario(sc, body_pose(p, 0.2))
        assert np.allclose(rest.route.positions, [p, end]) and np.allclose(rest.T_world_start[:3, 3], p)
        assert rest.route.modes == (sc.route.modes[-1],) * 2 and rest.route.yaws[0] == pytest.approx(0.2)
        assert rest.route.times[0] == 0.0 and math.isclose(rest.route.times[-1], sc.route.times[-1])
    with pytest.raises(ValidationError, match="nothing is left to imagine"):  # at the end itself
        rebase_scenario(sc, body_pose(end + 0.03 * heading, 0.0))


def test_the_sim_imaginer_renders_from_the_robots_current_pose():
    sc = get_scenario("red-box-2")
    at_start = SimImaginer(sc, 3).imagine(SimWorld(sc, 3).observe(), sc.instruction)
    world = SimWorld(sc, 3)
    _forward(world, 1.2)
    moved = SimImaginer(sc, 3, world=world).imagine(world.observe(), sc.instruction)
    # the same distortion draw (seed 3), a route shorter by what the robot has driven
    rest = rebase_scenario(sc, body_pose(world.true_position, world.true_yaw))
    ratio = _path_length(moved.reconstruction) / _path_length(at_start.reconstruction)
    assert ratio == pytest.approx(_route_length(rest.route) / _route_length(sc.route), rel=0.1)
    assert ratio < 0.85


def test_the_sim_video_backend_renders_from_the_requests_first_pose(tmp_path):
    sc = get_scenario("notice")
    video = SimVideoGenerator("notice", config=ImaginationConfig())
    frame = tmp_path / "frame.png"
    T_start_body = body_pose([1.0, 0.2, 0.0], 0.05)
    request = VideoRequest(frame, "go", 7, first_pose=tuple(T_start_body.reshape(-1)))
    spec = video.spec_for(request)
    assert spec.start_pose is not None
    again = CandidateSpec.from_dict(spec.to_dict())  # the sidecar keeps the pose
    assert again.start_pose == spec.start_pose
    rendered = again.scenario_object()
    assert np.allclose(rendered.T_world_start, sc.T_world_start @ T_start_body)
    assert "start_pose" not in video.spec_for(VideoRequest(frame, "go", 7)).to_dict()  # as before
