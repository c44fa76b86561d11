"""The imagination model: reconstruction-shaped output, determinism, injected failures, MP4."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.frames import Frame
from tadreamer.io.video import probe_video
from tadreamer.reconstruct import fuse_reconstruction, reconstruction_waypoints
from tadreamer.sim.distortion import Distortion, DistortionConfig, distortion_preset, fit_linear_map
from tadreamer.sim.imagination import Failure, ImaginationConfig, simulate_candidate
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.scene import Label
from tadreamer.types import Mode, Reconstruction


def test_output_has_the_types_of_a_real_reconstruction_backend(small_imagination):
    im = simulate_candidate(get_scenario("notice"), seed=2, config=small_imagination)
    rec = im.reconstruction
    assert isinstance(rec, Reconstruction) and rec.source == "sim"
    assert rec.depth.shape == (11, 48, 64) and rec.depth.dtype == np.float32
    np.testing.assert_allclose(rec.times, np.arange(11) * 0.5)
    np.testing.assert_allclose(rec.T_cam0_cam[0], np.eye(4), atol=1e-12)
    assert rec.confidence is not None and rec.images is not None
    assert ((rec.confidence > 0) == (rec.depth > 0)).all()
    assert im.valid and im.to_dict()["source"] == "sim" and im.to_dict()["violations"] == []
    # the imagined waypoints carry the true mode timeline (notice: ground → air → ground)
    wps = reconstruction_waypoints(rec, im.timeline)
    assert wps.frame is Frame.START and wps.modes[0] is Mode.GROUND and Mode.AIR in wps.modes
    assert wps.modes[-1] is Mode.GROUND


def test_deterministic_for_a_seed(small_imagination):
    scenario = get_scenario("red-box-2")
    a = simulate_candidate(scenario, seed=9, config=small_imagination)
    b = simulate_candidate(scenario, seed=9, config=small_imagination)
    c = simulate_candidate(scenario, seed=10, config=small_imagination)
    np.testing.assert_array_equal(a.reconstruction.depth, b.reconstruction.depth)
    np.testing.assert_array_equal(a.reconstruction.images, b.reconstruction.images)
    assert a.distortion.to_dict() == b.distortion.to_dict()
    assert not np.array_equal(a.reconstruction.depth, c.reconstruction.depth)


def test_default_distortion_is_far_from_metric(small_imagination):
    """Raw reconstructions are off by tens of percent (the paper's premise), never exactly metric."""
    scenario = get_scenario("red-box-1")
    ratios = []
    for seed in range(4):
        im = simulate_candidate(scenario, seed=seed, distortion=DistortionConfig(), config=small_imagination)
        ratios.append(abs(math.log(float(np.prod(im.distortion.scale)) ** (1 / 3))))
    assert max(ratios) > math.log(1.1)


def test_zoom_only_keeps_the_camera_still_and_zooms(small_imagination):
    im = simulate_candidate(
        get_scenario("slope"),
        seed=0,
        distortion=Distortion.identity(),
        failures=["zoom-only"],
        config=small_imagination,
    )
    assert [f.kind for f in im.failures] == [Failure.ZOOM_ONLY] and not im.valid
    np.testing.assert_allclose(im.T_start_cam_true[:, :3, 3], 0.0, atol=1e-9)
    fx = [K.fx for K in im.render_intrinsics]
    assert fx[-1] == pytest.approx(2.2 * fx[0]) and np.all(np.diff(fx) > 0)
    assert im.to_dict()["violations"] == ["zoom-only apparent motion"]


def test_scene_cut_jumps_and_new_actor_appears(small_imagination):
    im = simulate_candidate(get_scenario("red-box-1"), seed=0, distortion=Distortion.identity(),
                 failures=[(Failure.SCENE_CUT, 2.5), "new-actor"], config=small_imagination)  # fmt: skip
    steps = np.linalg.norm(np.diff(im.T_start_cam_true[:, :3, 3], axis=0), axis=1)
    assert steps[4] > 2.0 > steps[:4].max()  # the jump happens between t = 2.0 and 2.5 s
    assert (im.labels[:3] == Label.ACTOR).sum() == 0  # before the 1.5 s onset
    assert (im.labels[3:] == Label.ACTOR).sum() > 0
    assert {f.violation for f in im.failures} == {"scene cut", "newly introduced actor"}


def test_moving_object_moves_in_the_imagined_world(small_imagination):
    scenario = get_scenario("red-box-2")
    still = simulate_candidate(scenario, seed=0, distortion=Distortion.identity(), config=small_imagination)
    moving = simulate_candidate(
        scenario,
        seed=0,
        distortion=Distortion.identity(),
        failures=["moving-object"],
        config=small_imagination,
    )
    label = moving.failures[0]
    assert label.kind is Failure.MOVING_OBJECT and label.objects
    np.testing.assert_array_equal(
        still.reconstruction.depth[0], moving.reconstruction.depth[0]
    )  # before onset
    assert not np.array_equal(still.reconstruction.depth[-1], moving.reconstruction.depth[-1])


def test_failure_arguments_are_validated(small_imagination):
    with pytest.raises(ValidationError, match="unknown failure 'rain'"):
        simulate_candidate(get_scenario("kfc"), failures=["rain"], config=small_imagination)
    with pytest.raises(ValidationError, match="outside the clip"):
        simulate_candidate(get_scenario("kfc"), failures=[("scene-cut", 9.0)], config=small_imagination)
    with pytest.raises(ValidationError, match="injected once"):
        simulate_candidate(get_scenario("kfc"), failures=["scene-cut", "scene-cut"], config=small_imagination)


def test_writes_an_mp4_like_a_video_backend(tmp_path, small_imagination):
    path = tmp_path / "candidate.mp4"
    im = simulate_candidate(get_scenario("kfc"), seed=1, config=small_imagination, video_path=path)
    info = probe_video(path)
    assert (info.width, info.height, info.fps) == (64, 48, 4.0)
    assert info.frame_count == len(im.video_times) == 21
    np.testing.assert_array_equal(im.frames[0], im.reconstruction.images[0])


def test_moving_object_is_a_real_one_even_with_a_hallucination(small_imagination):
    scenario = get_scenario("red-box-2")
    cfg = DistortionConfig(hallucination_probability=1.0, vanish_probability=0.0)
    im = simulate_candidate(
        scenario, seed=2, distortion=cfg, failures=["moving-object"], config=small_imagination
    )
    assert im.distortion.hallucinated
    assert all(name in scenario.scene.names for name in im.failures[0].objects)


def test_config_round_trips_and_rejects_unknown_fields(small_imagination):
    assert ImaginationConfig.from_dict(small_imagination.to_dict()) == small_imagination
    assert ImaginationConfig.from_dict({}) == ImaginationConfig()
    with pytest.raises(ValidationError, match="unknown fields: zoom"):
        ImaginationConfig.from_dict({"zoom": 2.0})


def _linear_with_route(route: str) -> Distortion:
    """The invertible error (scale, tilt, focal error; γ = 1, no noise) with the given route model."""
    scenario = get_scenario("grassland")
    drawn = Distortion.sample(
        distortion_preset("linear"), scenario.scene, np.random.default_rng(3), scenario.T_world_start
    )
    return replace(drawn, route=route)


def test_the_tied_route_shares_the_depth_linear_error(small_imagination):
    """Issue 21, decision 2: the route gets the same linear error as frame 0's depth (the focal
    error's lateral and vertical factor included), so the map that fits the depth fits the route."""
    scenario = get_scenario("grassland")
    dist = _linear_with_route("tied")
    assert abs(dist.focal_error - 1.0) > 0.05  # a FoV error the depth has and A does not
    im = simulate_candidate(scenario, seed=1, distortion=dist, config=small_imagination)
    full = fuse_reconstruction(im.reconstruction, stride=1)
    truth0 = im.true_points[0].reshape(-1, 3)
    seen = np.isfinite(truth0).all(axis=1)
    depth_map, _ = fit_linear_map(truth0[seen], full.points[full.attributes["frame"] == 0])
    np.testing.assert_allclose(im.route_linear, depth_map, atol=1e-6)  # float32 depth
    centres = reconstruction_waypoints(im.reconstruction, im.timeline).positions
    np.testing.assert_allclose(centres, im.T_start_cam_true[:, :3, 3] @ im.route_linear.T, atol=1e-9)
    # the default draws the tied model; the preset keeps the route on A alone
    assert DistortionConfig().route == "tied" and distortion_preset("independent").route == "independent"
    untied = simulate_candidate(scenario, seed=1, distortion=_linear_with_route("independent"),
                                config=small_imagination)  # fmt: skip
    np.testing.assert_allclose(untied.route_linear, dist.linear, atol=1e-12)
    assert np.abs(untied.route_linear - depth_map).max() > 0.05


def test_the_tied_route_takes_the_focal_error_factor():
    dist = replace(Distortion(scale=[1.2, 1.1, 0.9]), focal_error=1.25, depth_gamma=0.9)
    np.testing.assert_allclose(dist.route_factor(), [1.0, 0.8, 0.8])
    np.testing.assert_allclose(replace(dist, route="independent").route_factor(), 1.0)
    with pytest.raises(ValidationError, match="route"):
        DistortionConfig(route="loose")
