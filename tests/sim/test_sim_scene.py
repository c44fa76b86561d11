"""Scenes: validation, lookups, edits and the geometric queries routes are checked with."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.errors import ValidationError
from tadreamer.sim.scene import Box, Label, Plane, Scene, Terrain, box_on_ground, sign_board, stairs, wall


def _scene() -> Scene:
    return Scene(
        "test",
        (
            Plane(name="floor"),
            box_on_ground("crate", (3.0, 0.0), (1.0, 1.0, 0.8)),
            *stairs("stairs", (5.0, 0.0), 0.0, 3, 0.2, 0.3, 1.0),
            wall("wall", (0.0, 2.0), (6.0, 2.0), 2.5),
        ),
    )


def test_scene_rejects_duplicates_unknown_names_and_bad_primitives():
    with pytest.raises(ValidationError, match="duplicate primitive names: \\['a'\\]"):
        Scene("s", (Plane(name="a"), Plane(name="a")))
    with pytest.raises(ValidationError, match="no primitive named 'nope'"):
        _scene().primitive("nope")
    with pytest.raises(ValidationError, match="unknown texture 'velvet'"):
        Plane(name="p", texture="velvet")
    with pytest.raises(ValidationError, match="size must be 3 positive"):
        Box(name="b", center=(0, 0, 0), size=(1, 0, 1))
    with pytest.raises(ValidationError, match="color must be 3 values"):
        Plane(name="p", color=(2.0, 0.0, 0.0))


def test_stairs_are_solid_steps_of_the_given_rise():
    steps = stairs("s", (0.0, 0.0), math.pi / 2, 4, 0.15, 0.3, 1.2)
    assert [s.name for s in steps] == ["s/step0", "s/step1", "s/step2", "s/step3"]
    tops = [s.center[2] + s.size[2] / 2 for s in steps]
    np.testing.assert_allclose(tops, [0.15, 0.3, 0.45, 0.6])
    # climbing along +y (yaw 90°): step k sits (k + 0.5)·run ahead
    np.testing.assert_allclose([s.center[1] for s in steps], [0.15, 0.45, 0.75, 1.05])


def test_ground_height_obstacle_distance_and_support():
    scene = _scene()
    np.testing.assert_allclose(scene.ground_height(np.array([0.0, 3.0]), np.array([0.0, 0.0])), [0.0, 0.0])
    # the crate's top is support, not ground
    assert scene.support_height(np.array([3.0]), np.array([0.0]))[0] == pytest.approx(0.8)
    d = scene.obstacle_distance(np.array([[1.5, 0.0, 0.4], [3.0, 0.0, 0.4]]))
    assert d[0] == pytest.approx(1.0) and d[1] == pytest.approx(-0.4)
    assert scene.height_above_ground(np.array([[1.0, 1.0, 0.25]]))[0] == pytest.approx(0.25)


def test_edits_return_new_scenes():
    scene = _scene()
    moved = scene.moved("crate", (0.0, 1.0, 0.0))
    assert moved.primitive("crate").center == (3.0, 1.0, 0.4)
    assert scene.primitive("crate").center == (3.0, 0.0, 0.4)
    assert "crate" not in scene.without(["crate"]).names
    assert len(scene.with_primitives([Plane(name="ceiling", height=3, facing_up=False)]).primitives) == 7


def test_sign_board_is_a_target_on_posts_and_terrain_slope():
    parts = sign_board("sign", (4.0, 0.0), math.pi, 2.0, 0.8, 1.5)
    assert parts[0].label is Label.TARGET and len(parts) == 3
    assert all(p.label is Label.OBSTACLE for p in parts[1:])
    ramp = Terrain.from_function(lambda x, y: 0.25 * x, (-5, 5, -5, 5), 0.1, name="ramp")
    assert float(ramp.slope(np.array([0.0]), np.array([0.0]))[0]) == pytest.approx(math.atan(0.25))
