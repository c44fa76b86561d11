"""The RGB renderer: non-empty, deterministic images whose depth agrees with the geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.frames import make_transform
from tadreamer.sim.camera import CameraConfig, body_pose, camera_pose, pixel_rays
from tadreamer.sim.render import render
from tadreamer.sim.scene import Box, Label, Plane, Scene
from tadreamer.types import Intrinsics


def _room() -> Scene:
    return Scene(
        "room",
        (
            Plane(name="floor", height=0.0),
            Box(name="far-wall", center=(6.0, 0.0, 1.5), size=(0.2, 20.0, 3.0), texture="brick"),
        ),
    )


def test_camera_pose_looks_along_body_x():
    T = camera_pose(body_pose((1.0, 2.0, 0.3), math.pi / 2))
    np.testing.assert_allclose(T[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)  # optical axis = body heading
    np.testing.assert_allclose(T[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)  # image down = world down
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 0.3])


def test_pixel_rays_have_unit_depth_component():
    K = Intrinsics.from_fov(math.radians(70), 40, 30)
    T = camera_pose(body_pose((0, 0, 1), 0.3))
    _, d = pixel_rays(K, T)
    np.testing.assert_allclose(d @ T[:3, 2], 1.0)


def test_render_depth_matches_wall_and_floor_geometry():
    cam = CameraConfig(width=80, height=60, hfov_deg=90.0)
    K = cam.intrinsics
    h = 0.4
    view = render(_room(), K, camera_pose(body_pose((0.0, 0.0, h), 0.0)))
    assert view.rgb.shape == (60, 80, 3) and view.rgb.dtype == np.uint8
    wall = view.label == Label.OBSTACLE
    np.testing.assert_allclose(view.depth[wall], 5.9, atol=1e-9)  # wall face at x = 5.9, depth = x
    rows = np.nonzero((view.label == Label.GROUND).all(axis=1))[0]
    assert len(rows) > 5
    v = rows.astype(float)
    np.testing.assert_allclose(view.depth[rows, 40], K.fy * h / (v - K.cy), rtol=1e-9)  # z = f·h / (v − cy)
    # world hit points sit on the floor
    np.testing.assert_allclose(view.points[rows, :, 2], 0.0, atol=1e-9)


def test_render_is_nonempty_textured_and_deterministic():
    cam = CameraConfig(width=64, height=48)
    T = camera_pose(body_pose((0.0, 0.0, 0.4), 0.1))
    a = render(_room(), cam.intrinsics, T)
    b = render(_room(), cam.intrinsics, T)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert a.valid.mean() > 0.5
    assert a.rgb.std() > 10.0  # texture and shading, not a flat fill
    sky = ~a.valid
    assert sky.any() and (a.instance[sky] == -1).all()


def test_render_respects_far_limit():
    K = CameraConfig(width=32, height=24).intrinsics
    view = render(
        _room(), K, make_transform(camera_pose(body_pose((0, 0, 0.4), 0.0))[:3, :3], (0, 0, 0.4)), t_max=3.0
    )
    assert view.depth.max() <= 3.0 + 1e-12
    assert not (view.label == Label.OBSTACLE).any()


@pytest.mark.parametrize("yaw", [0.0, 2.0])
def test_render_hits_are_on_the_reported_primitive(yaw):
    scene = _room()
    view = render(
        scene, CameraConfig(width=48, height=36).intrinsics, camera_pose(body_pose((0, 0, 0.5), yaw))
    )
    hit = view.instance >= 0
    for k, prim in enumerate(scene.primitives):
        pts = view.points[view.instance == k]
        if len(pts):
            np.testing.assert_allclose(prim.signed_distance(pts) if k else pts[:, 2], 0.0, atol=1e-8)
    assert hit.any()
