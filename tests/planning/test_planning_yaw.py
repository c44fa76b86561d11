from __future__ import annotations

import numpy as np

from tadreamer.planning.yaw import air_yaw, ground_yaw, rate_limit


def test_ground_yaw_follows_heading_and_holds_when_stopped():
    v = np.array([[0, 0, 0], [1, 1, 0], [0.0, 0.001, 0], [-1, 0, 0]], dtype=float)
    yaw, moving = ground_yaw(v, 0.05)
    assert moving
    assert np.allclose(yaw[:3], np.pi / 4) and np.isclose(np.remainder(yaw[3], 2 * np.pi), np.pi)


def test_air_yaw_passes_anchors_within_rate_limit():
    t = np.linspace(0, 10, 201)
    yaw = air_yaw(t, [0, 5, 10], [0.0, 1.0, 3.0], rate_max=1.0)
    assert (
        np.isclose(yaw[0], 0) and np.isclose(yaw[100], 1.0, atol=1e-6) and np.isclose(yaw[-1], 3.0, atol=1e-6)
    )
    assert np.all(np.abs(np.diff(yaw) / np.diff(t)) <= 1.0 + 1e-9)


def test_air_yaw_takes_the_short_way_round():
    t = np.linspace(0, 4, 81)
    yaw = air_yaw(t, [0, 4], [3.0, -3.0], rate_max=2.0)
    assert abs(yaw[-1] - yaw[0]) < 0.3 + 1e-9


def test_rate_limit_clamps():
    out = rate_limit(np.array([0.0, 1.0, 2.0]), np.array([0.0, 5.0, 5.0]), 1.0)
    assert np.allclose(out, [0, 1, 2])


def test_air_yaw_keeps_the_end_reachable_and_starts_where_it_is():
    t = np.linspace(0, 4, 401)
    # an early anchor far from the end: without the funnel the rate limit would miss the end
    yaw = air_yaw(t, [0, 1.5, 4], [0.0, 2.0, -1.0], rate_max=1.0)
    assert yaw[0] == 0.0 and np.isclose(yaw[-1], -1.0, atol=1e-9)
    assert np.all(np.abs(np.diff(yaw) / np.diff(t)) <= 1.0 + 1e-9)
    # unreachable (3 rad in 2 s at 1 rad/s): starts at the current yaw, gets as close as it can
    t2 = np.linspace(0, 2, 201)
    short = air_yaw(t2, [0, 2], [0.0, 3.0], rate_max=1.0)
    assert short[0] == 0.0 and np.isclose(short[-1], 2.0, atol=1e-9)
