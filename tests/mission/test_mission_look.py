"""Turning to look when the route ahead cannot be planned: an in-place turn toward the next
waypoint far enough away, position and mode held, and none when the robot already faces it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tadreamer.mission.look import LOOK_MIN_M, look_target, look_toward
from tadreamer.types import Mode, Waypoints


def test_the_turn_faces_the_next_waypoint_in_place_and_keeps_the_mode():
    route = Waypoints.from_arrays(
        "world", [0, 1, 2], [[0, 0, 0.25], [0.3, 0.4, 0.25], [1.0, 1.7, 0.25]], modes=[Mode.GROUND] * 3
    )
    target = look_target(route, np.array([0.0, 0.0, 0.25]))
    assert target is not None and np.allclose(target, [1.0, 1.7, 0.25])  # the near one is skipped
    turn = look_toward(np.array([0.0, 0.0, 0.25]), 0.0, target, Mode.GROUND, 1.5)
    assert turn is not None
    assert np.allclose(turn.position, [0.0, 0.0, 0.25]) and np.allclose(turn.velocity, 0.0)
    assert turn.yaw[0] == 0.0 and turn.yaw[-1] == pytest.approx(math.atan2(1.7, 1.0))
    rate = np.diff(turn.yaw) / np.diff(turn.t)
    assert rate.max() <= 1.5 * 1.01 and np.all(np.diff(turn.t) > 0)
    assert set(turn.modes) == {Mode.GROUND} and turn.t[0] == 0.0
    # across ±π: the short way round
    back = look_toward(np.zeros(3), 3.0, np.array([-1.0, -0.3, 0.0]), Mode.AIR, 1.0)
    assert back is not None and abs(back.yaw[-1] - back.yaw[0]) < 1.0 and set(back.modes) == {Mode.AIR}


def test_no_turn_when_already_facing_it_or_nothing_is_far_enough():
    assert look_toward(np.zeros(3), 0.0, np.array([2.0, 0.3, 0.0]), Mode.GROUND, 1.5) is None
    near = Waypoints.from_arrays(
        "world", [0, 1], [[0, 0, 0], [0.5 * LOOK_MIN_M, 0.1, 0]], modes=[Mode.GROUND] * 2
    )
    assert look_target(near, np.zeros(3)) is None
