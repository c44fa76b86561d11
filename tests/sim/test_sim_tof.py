"""ToF sensor: its noise, dropout and range behave as configured; the cloud matches the image."""

from __future__ import annotations

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.frames import Frame, invert_transform, make_transform, transform_points
from tadreamer.sim.camera import body_pose, camera_pose, pixel_rays
from tadreamer.sim.scene import Box, Label, Plane, Scene
from tadreamer.sim.tof import ToFConfig, measure


def _wall_scene(distance: float, color=(0.9, 0.9, 0.9)) -> Scene:
    return Scene(
        "wall", (Box(name="wall", center=(distance + 0.1, 0.0, 0.0), size=(0.2, 50.0, 50.0), color=color),)
    )


def _pose():
    return camera_pose(body_pose((0.0, 0.0, 0.0), 0.0))


def test_noise_statistics_match_the_configured_model():
    cfg = ToFConfig(width=200, height=150, noise_rel=0.02, dropout=0.1, min_confidence=0.0)
    m = measure(_wall_scene(3.0), _pose(), cfg, np.random.default_rng(7))
    valid = m.depth > 0
    np.testing.assert_allclose(m.true_depth[m.true_depth > 0], 3.0, atol=1e-9)
    rel = (m.depth[valid] - m.true_depth[valid]) / m.true_depth[valid]
    n = valid.sum()
    # 27k samples: σ̂ within ±4 standard errors, mean within ±4 σ/√n
    assert rel.std() == pytest.approx(0.02, abs=4 * 0.02 / np.sqrt(2 * n))
    assert abs(rel.mean()) < 4 * 0.02 / np.sqrt(n)
    drop = 1.0 - n / (m.true_depth > 0).sum()
    assert drop == pytest.approx(0.1, abs=4 * np.sqrt(0.1 * 0.9 / valid.size))


def test_absolute_noise_adds_in_quadrature():
    cfg = ToFConfig(width=120, height=90, noise_rel=0.0, noise_abs=0.01, dropout=0.0, min_confidence=0.0)
    m = measure(_wall_scene(2.0), _pose(), cfg, np.random.default_rng(3))
    valid = m.depth > 0
    ray_len = np.linalg.norm(pixel_rays(cfg.intrinsics, _pose())[1], axis=1).reshape(m.depth.shape)
    range_err = (m.depth[valid] - m.true_depth[valid]) * ray_len[valid]
    assert range_err.std() == pytest.approx(0.01, rel=0.05)


def test_range_limits_and_dark_surfaces_drop_returns():
    near = measure(_wall_scene(12.0), _pose(), ToFConfig(max_range=10.0), np.random.default_rng(0))
    assert not near.valid.any() and len(near.cloud) == 0
    dark = measure(_wall_scene(6.0, color=(0.02, 0.02, 0.02)), _pose(), ToFConfig(), np.random.default_rng(0))
    bright = measure(_wall_scene(6.0), _pose(), ToFConfig(), np.random.default_rng(0))
    assert dark.valid.mean() < 0.05 < 0.9 < bright.valid.mean()
    assert (bright.confidence[bright.valid] > dark.confidence[dark.valid].max(initial=0)).all()


def test_deterministic_for_a_seed_and_cloud_matches_depth():
    scene = Scene(
        "s", (Plane(name="floor", height=-0.3), Box(name="crate", center=(3, 0, 0), size=(1, 1, 1)))
    )
    T = camera_pose(body_pose((0.0, 0.0, 0.0), 0.2))
    a = measure(scene, T, None, np.random.default_rng(5))
    b = measure(scene, T, None, np.random.default_rng(5))
    np.testing.assert_array_equal(a.depth, b.depth)
    assert a.cloud.frame is Frame.WORLD
    assert set(np.unique(a.cloud.attributes["label"])) == {Label.GROUND, Label.OBSTACLE}
    # each cloud point re-projects to its pixel with the measured depth
    cam = transform_points(invert_transform(T), a.cloud.points)
    K = a.intrinsics
    u = np.round(K.fx * cam[:, 0] / cam[:, 2] + K.cx).astype(int)
    v = np.round(K.fy * cam[:, 1] / cam[:, 2] + K.cy).astype(int)
    np.testing.assert_allclose(a.depth[v, u], cam[:, 2], rtol=1e-6)
    # in start: the first camera's frame mapped by FLU axes
    T_world_start = make_transform(T[:3, :3] @ np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0.0]]), T[:3, 3])
    start = a.cloud_in_start(T_world_start)
    np.testing.assert_allclose(start.points[:, 0], cam[:, 2], atol=1e-9)  # forward = depth


def test_config_validation_names_the_value():
    with pytest.raises(ValidationError, match="dropout must be in"):
        ToFConfig(dropout=1.5)
    with pytest.raises(ValidationError, match="min_range < max_range"):
        ToFConfig(min_range=5.0, max_range=1.0)
